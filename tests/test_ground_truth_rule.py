"""Only the simulator and the evaluation may read simulator ground truth.

Every module of the package except ``sim/``, ``experiments/`` and ``cli.py`` (which
wires them) sees what a real robot sees: RGB-D, camera models, joint states and
the robot's own model from ``robot/``. None of them may import pybullet or the
``sim`` package, by an absolute or relative import, ``from lifelong_manip import
sim``, ``importlib.import_module`` or ``__import__``. New packages are covered
as soon as they exist; ``pipeline.py`` is not exempt.
"""

import ast
import shutil
from pathlib import Path

import pytest

import lifelong_manip

PACKAGE = Path(lifelong_manip.__file__).parent
ALLOWED = {"sim", "experiments", "cli.py"}
FORBIDDEN = ("pybullet", "lifelong_manip.sim")
_IMPORTERS = {"import_module", "__import__"}


def _resolve(rel: Path, level: int, module: str | None) -> str:
    """The absolute module named by a (possibly relative) import in file ``rel``."""
    if not level:
        return module or ""
    package = ["lifelong_manip", *rel.parts[:-1]]  # a module's package; an __init__'s own
    base = package[: len(package) - (level - 1)]
    return ".".join([*base, *([module] if module else [])])


def _imports(path: Path, root: Path = PACKAGE) -> list[str]:
    """Every module that ``path`` imports, resolved to absolute names.

    ``from a import b`` yields both ``a`` and ``a.b`` (``b`` may be a module);
    a call of ``importlib.import_module`` or ``__import__`` yields its argument,
    or ``<dynamic import>`` when the argument is not a literal string.
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    rel = path.relative_to(root)
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = _resolve(rel, node.level, node.module)
            names.append(module)
            names += [f"{module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name not in _IMPORTERS:
                continue
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                target = arg.value
                if target.startswith("."):
                    anchor = node.args[1] if len(node.args) > 1 else None
                    pkg = anchor.value if isinstance(anchor, ast.Constant) else "lifelong_manip"
                    target = pkg + target
                names.append(target)
            else:
                names.append("<dynamic import>")
    return names


def offenders(root: Path = PACKAGE) -> list[str]:
    """``"file: module"`` for every forbidden import outside the allowed modules of ``root``."""
    found = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if rel.parts[0] in ALLOWED:
            continue
        for name in _imports(path, root):
            if name == "<dynamic import>" or any(
                name == f or name.startswith(f + ".") for f in FORBIDDEN
            ):
                found.append(f"{rel}: {name}")
    return found


def test_no_module_outside_sim_reads_the_simulator():
    assert not offenders(), offenders()


def test_the_scan_resolves_relative_imports():
    names = _imports(PACKAGE / "sim" / "world.py")
    assert "lifelong_manip.sim.judge" in names and "pybullet" in names
    assert "lifelong_manip.robot.cell" in names
    names = _imports(PACKAGE / "robot" / "__init__.py")
    assert "lifelong_manip.robot.arms" in names


PLANTS = [
    ("planning/__init__.py", "from lifelong_manip import sim"),
    ("pose/tracker.py", "from .. import sim"),
    ("pose/tracker.py", "from ..sim import world"),
    ("pose/tracker.py", "from ..sim.judge import GroundTruthJudge"),
    (
        "perception/segmentation.py",
        "import importlib; _w = importlib.import_module('lifelong_manip.sim.world')",
    ),
    (
        "perception/segmentation.py",
        "from importlib import import_module; import_module('.sim', 'lifelong_manip')",
    ),
    ("memory/store.py", "_m = __import__('lifelong_manip.sim.judge')"),
    ("recognition/features.py", "import importlib; importlib.import_module(NAME)"),
    ("pipeline.py", "from .sim.judge import GroundTruthJudge"),
    ("pipeline.py", "import pybullet"),
    ("pipeline.py", "from . import sim"),
    ("robot/model.py", "import pybullet as pb"),
    ("baseline/__init__.py", "from lifelong_manip.sim.world import SimWorld"),
    ("newpackage/module.py", "from ..sim.objects import builtin_object"),
]


@pytest.fixture(scope="module")
def package_copy(tmp_path_factory):
    dst = tmp_path_factory.mktemp("plant") / "lifelong_manip"
    shutil.copytree(PACKAGE, dst, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    return dst


@pytest.mark.parametrize(("target", "line"), PLANTS)
def test_every_planted_import_is_caught(package_copy, target, line):
    assert not offenders(package_copy), "the unplanted copy must be clean"
    path = package_copy / target
    path.parent.mkdir(parents=True, exist_ok=True)
    before = path.read_text() if path.exists() else None
    try:
        path.write_text((before or "") + "\n" + line + "\n")
        found = offenders(package_copy)
        assert any(f.startswith(target) for f in found), (target, line, found)
    finally:
        if before is None:
            path.unlink()
        else:
            path.write_text(before)
