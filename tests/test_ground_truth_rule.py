"""Only the simulator and the evaluation may read simulator ground truth.

Perception, pose, recognition, memory and planning see RGB-D, camera models and
joint states; they must not import pybullet or the ``sim`` package.
"""

import ast
from pathlib import Path

import lifelong_manip

PACKAGE = Path(lifelong_manip.__file__).parent
ALLOWED = {"sim", "experiments", "cli.py", "pipeline.py"}
FORBIDDEN = ("pybullet", "lifelong_manip.sim")


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = []
    rel = path.relative_to(PACKAGE)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(rel.parts[:-1])[: len(rel.parts) - node.level]
                module = ".".join(["lifelong_manip", *base, *(node.module or "").split(".")])
                names.append(module.rstrip("."))
            else:
                names.append(node.module or "")
    return names


def test_no_module_outside_sim_reads_the_simulator():
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] in ALLOWED:
            continue
        for name in _imports(path):
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN):
                offenders.append(f"{rel}: {name}")
    assert not offenders, offenders


def test_the_scan_sees_relative_imports(tmp_path):
    # The check itself must be able to fail: a relative import of sim is caught.
    fake = PACKAGE / "geometry" / "camera.py"
    assert "lifelong_manip.geometry.frame" not in _imports(fake)
    names = _imports(PACKAGE / "sim" / "world.py")
    assert "lifelong_manip.sim.judge" in names and "pybullet" in names
