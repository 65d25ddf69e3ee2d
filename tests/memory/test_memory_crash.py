"""A process killed (SIGKILL) in the middle of a write leaves the memory consistent."""

import signal

import numpy as np
import pytest
from memory_helpers import make_arrays, make_volume, run_child, same_volume, snapshot

from lifelong_manip.memory import ObjectMemory
from lifelong_manip.memory._crash import CRASH_ENV, CRASH_POINTS

CHILD = """
import sys
from pathlib import Path
import numpy as np
from lifelong_manip.memory import ObjectMemory
from lifelong_manip.tsdf import TSDFVolume

root, scratch, op = sys.argv[1:4]
s = Path(scratch)
memory = ObjectMemory(root, create=False)
model = TSDFVolume.load(s / "model.tsdf")
features, centers = np.load(s / "features.npy"), np.load(s / "centers.npy")
if op == "update":
    memory.update("obj-000001", model=model, features=features, centers=centers)
elif op == "add":
    memory.add(model, features, centers, name="new")
elif op == "merge":
    memory.merge("obj-000001", "obj-000002")
elif op == "remove":
    memory.remove("obj-000001")
"""


def _state(memory, object_id):
    return (
        memory.load_model(object_id),
        memory.load_features(object_id),
        memory.load_centers(object_id),
    )


def _same(a, b):
    return same_volume(a[0], b[0]) and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


@pytest.mark.parametrize("point", CRASH_POINTS)
def test_killed_write_leaves_old_or_new_state(tmp_path, point):
    op, when = point.split(":")
    committed = when == "after-commit"
    root = tmp_path / "mem"
    with ObjectMemory(root) as memory:
        for seed in (1, 2):
            memory.add(make_volume(seed, observed_slices=3 * seed), *make_arrays(seed))
        old = {i: _state(memory, i) for i in memory.ids()}
    before = snapshot(root)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    new_model = make_volume(5)
    new_model.save(scratch / "model.tsdf")
    new_features, new_centers = make_arrays(5, n=60, k=6)
    np.save(scratch / "features.npy", new_features)
    np.save(scratch / "centers.npy", new_centers)

    child = run_child(CHILD, root, scratch, op, env={CRASH_ENV: point})
    assert child.returncode == -signal.SIGKILL, child.stderr

    with ObjectMemory(root, create=False) as memory:
        assert [p for p in memory.verify() if p.severity == "error"] == []
        ids = memory.ids()
        if not committed:
            assert snapshot(root)[1]["objects"] == before[1]["objects"]
            assert snapshot(root)[1]["files"] == before[1]["files"]
            assert ids == ["obj-000001", "obj-000002"]
            for object_id in ids:
                assert _same(_state(memory, object_id), old[object_id])
        elif op == "update":
            assert _same(_state(memory, "obj-000001"), (new_model, new_features, new_centers))
            assert memory.info("obj-000001")["model_version"] == 2
        elif op == "merge":
            assert ids == ["obj-000001"]
            merged = _state(memory, "obj-000001")
            assert same_volume(merged[0], old["obj-000002"][0])
            assert np.array_equal(
                merged[1], np.concatenate([old["obj-000001"][1], old["obj-000002"][1]])
            )
        elif op == "remove":
            assert ids == ["obj-000002"]
        # Leftovers are only warnings, and repair removes them without touching data.
        memory.verify(repair=True)
        assert memory.verify() == []
        for object_id in memory.ids():
            _state(memory, object_id)
        # The memory stays writable: the interrupted operation can simply be redone.
        if op == "update":
            memory.update("obj-000001", model=new_model, features=new_features)
        elif op == "add":
            assert memory.add(new_model, new_features, new_centers).startswith("obj-00000")
        assert memory.verify() == []


def test_child_without_crash_point_completes(tmp_path):
    root = tmp_path / "mem"
    with ObjectMemory(root) as memory:
        memory.add(make_volume(1), *make_arrays(1))
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    make_volume(5).save(scratch / "model.tsdf")
    features, centers = make_arrays(5)
    np.save(scratch / "features.npy", features)
    np.save(scratch / "centers.npy", centers)
    child = run_child(CHILD, root, scratch, "update")
    assert child.returncode == 0, child.stderr
    with ObjectMemory(root) as memory:
        assert memory.info("obj-000001")["model_version"] == 2
        assert memory.verify() == []
