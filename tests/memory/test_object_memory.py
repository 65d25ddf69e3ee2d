"""ObjectMemory: round trips, updates, merges, removal, errors and verification."""

import sqlite3

import numpy as np
import pytest
from memory_helpers import D, make_arrays, make_volume, same_volume, snapshot

from lifelong_manip.memory import (
    MemoryFileError,
    ObjectMemory,
    UnknownObjectError,
)


def test_round_trip_bit_for_bit(filled):
    memory, ids, data = filled
    assert ids == ["obj-000001", "obj-000002"]
    assert memory.ids() == ids and len(memory) == 2 and ids[0] in memory
    for object_id, (model, features, centers) in data.items():
        assert same_volume(memory.load_model(object_id), model)
        f, c = memory.load_features(object_id), memory.load_centers(object_id)
        assert f.dtype == np.float32 and f.tobytes() == features.tobytes()
        assert c.dtype == np.float32 and c.tobytes() == centers.tobytes()
    info = memory.info(ids[1])
    assert info["name"] == "thing-2" and info["task_count"] == 0 and info["model_version"] == 1
    assert (info["n_features"], info["n_centers"], info["feature_dim"]) == (32, 5, D)
    assert info["files"]["model"]["path"] == "objects/obj-000002/model-v1.tsdf"
    assert memory.verify() == []


def test_reopen_and_float64_input_stored_as_float32(tmp_path):
    features, centers = make_arrays(3)
    with ObjectMemory(tmp_path / "m") as memory:
        object_id = memory.add(make_volume(), features.astype(np.float64), centers)
    with ObjectMemory(tmp_path / "m", create=False) as memory:
        assert memory.ids() == [object_id]
        assert np.array_equal(memory.load_features(object_id), features)


def test_all_centers(filled):
    memory, ids, data = filled
    got_ids, centers, owner = memory.all_centers()
    assert got_ids == ids
    assert centers.shape == (4 + 5, D) and owner.tolist() == [0] * 4 + [1] * 5
    assert np.array_equal(centers[owner == 1], data[ids[1]][2])


def test_all_centers_of_empty_memory(memory):
    ids, centers, owner = memory.all_centers()
    assert ids == [] and centers.shape == (0, 0) and owner.shape == (0,)


def test_update_bumps_version_and_removes_old_files(filled):
    memory, ids, data = filled
    object_id = ids[0]
    old = memory.info(object_id)["files"]
    features, _ = make_arrays(10, n=50)
    assert memory.update(object_id, features=features) == 2
    model = make_volume(7)
    assert memory.update(object_id, model=model, increment_tasks=False) == 3
    info = memory.info(object_id)
    assert info["model_version"] == 3 and info["task_count"] == 1 and info["n_features"] == 50
    assert info["files"]["features"]["path"].endswith("features-v2.npy")
    assert info["files"]["model"]["path"].endswith("model-v3.tsdf")
    assert info["files"]["centers"] == old["centers"]
    assert not (memory.root / old["features"]["path"]).exists()
    assert not (memory.root / old["model"]["path"]).exists()
    assert sorted(p.name for p in (memory.objects_dir / object_id).iterdir()) == [
        ".lock",
        "centers-v1.npy",
        "features-v2.npy",
        "model-v3.tsdf",
    ]
    assert same_volume(memory.load_model(object_id), model)
    assert np.array_equal(memory.load_features(object_id), features)
    assert memory.update(object_id) == 3  # no data: only the task count
    assert memory.info(object_id)["task_count"] == 2
    assert memory.verify() == []


def test_merge_keeps_model_with_more_observed_voxels(filled):
    memory, (a, b), data = filled  # b's model has more observed voxels
    memory.update(a)
    memory.update(b)
    memory.update(b)
    assert memory.merge(a, b) == 2
    assert memory.ids() == [a]
    assert not (memory.objects_dir / b).exists()
    info = memory.info(a)
    assert info["task_count"] == 3 and info["name"] == "thing-1"
    assert info["n_features"] == 31 + 32 and info["n_centers"] == 4 + 5
    assert same_volume(memory.load_model(a), data[b][0])
    assert np.array_equal(memory.load_features(a), np.concatenate([data[a][1], data[b][1]]))
    assert np.array_equal(memory.load_centers(a), np.concatenate([data[a][2], data[b][2]]))
    assert memory.verify() == []


def test_merge_keeps_own_model_when_it_has_more(filled):
    memory, (a, b), data = filled
    memory.merge(b, a)
    assert memory.ids() == [b]
    assert same_volume(memory.load_model(b), data[b][0])
    assert memory.info(b)["files"]["model"]["path"].endswith("model-v1.tsdf")
    assert memory.verify() == []


def test_remove_and_ids_never_reused(filled):
    memory, (a, b), _ = filled
    memory.remove(b)
    assert memory.ids() == [a] and not (memory.objects_dir / b).exists()
    features, centers = make_arrays(5)
    assert memory.add(make_volume(), features, centers) == "obj-000003"
    assert memory.verify() == []


@pytest.mark.parametrize("call", ["load_model", "load_features", "info", "remove", "update"])
def test_unknown_id(filled, call):
    memory = filled[0]
    with pytest.raises(UnknownObjectError, match="obj-000001, obj-000002") as err:
        getattr(memory, call)("obj-999999")
    assert isinstance(err.value, KeyError) and isinstance(err.value, ValueError)
    with pytest.raises(UnknownObjectError, match="obj-999999"):
        memory.merge("obj-000001", "obj-999999")


def _bad_calls():
    f, c = make_arrays(0)
    vol = make_volume()
    return {
        "1-D features": lambda m, i: m.add(vol, f[0], c),
        "int features": lambda m, i: m.add(vol, (f * 10).astype(int), c),
        "empty features": lambda m, i: m.add(vol, f[:0], c),
        "NaN features": lambda m, i: m.add(vol, np.full_like(f, np.nan), c),
        "centers dim": lambda m, i: m.add(vol, f, c[:, :3]),
        "memory dim": lambda m, i: m.add(vol, f[:, :4], c[:, :4]),
        "not a model": lambda m, i: m.add("model", f, c),
        "bad name": lambda m, i: m.add(vol, f, c, name=3),
        "update shape": lambda m, i: m.update(i[0], features=f[:, :3]),
        "update centers": lambda m, i: m.update(i[0], model=vol, centers=c[None]),
        "update model": lambda m, i: m.update(i[0], model=np.zeros(3)),
        "update unknown": lambda m, i: m.update("obj-5", model=vol),
        "merge self": lambda m, i: m.merge(i[0], i[0]),
        "merge unknown": lambda m, i: m.merge(i[0], "nope"),
        "remove unknown": lambda m, i: m.remove("nope"),
    }


@pytest.mark.parametrize("case", list(_bad_calls()))
def test_failed_operation_leaves_memory_unchanged(filled, case):
    memory, ids, _ = filled
    before = snapshot(memory.root)
    with pytest.raises(ValueError) as err:
        _bad_calls()[case](memory, ids)
    if "dim" in case or "shape" in case or "centers" in case:
        assert "shape" in str(err.value) and "got" in str(err.value)
    assert snapshot(memory.root) == before


def test_failed_write_midway_leaves_memory_unchanged(filled, monkeypatch):
    memory, ids, _ = filled
    before = snapshot(memory.root)

    def failing_write(path, data, fsync=True):
        raise OSError("disk full")

    monkeypatch.setattr("lifelong_manip.memory.store.atomic_write_bytes", failing_write)
    features, centers = make_arrays(9)
    with pytest.raises(OSError, match="disk full"):  # after the model file was written
        memory.update(ids[0], model=make_volume(9), features=features, centers=centers)
    assert snapshot(memory.root) == before
    with pytest.raises(OSError, match="disk full"):
        memory.merge(ids[0], ids[1])
    assert snapshot(memory.root) == before
    with pytest.raises(OSError, match="disk full"):
        memory.add(make_volume(9), features, centers)
    files, rows = snapshot(memory.root)
    assert files == before[0]
    assert rows["objects"] == before[1]["objects"] and rows["files"] == before[1]["files"]


def _flip_byte(path, offset=-10):
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("role", ["model", "features", "centers"])
def test_corrupted_file_detected(filled, role):
    memory, (a, b), _ = filled
    path = memory.root / memory.info(a)["files"][role]["path"]
    _flip_byte(path)
    loader = getattr(memory, f"load_{role}")
    with pytest.raises(MemoryFileError, match=rf"{path.name}.*{a}.*damaged"):
        loader(a)
    loader(b)  # the other object is fine
    problems = memory.verify()
    assert len(problems) == 1 and problems[0].severity == "error"
    assert problems[0].object_id == a and problems[0].path == path
    assert path.name in str(problems[0])
    assert memory.verify(repair=True)[0].repaired is False  # repair never touches indexed data
    assert path.exists()
    if role == "centers":
        with pytest.raises(MemoryFileError):
            memory.all_centers()


def test_missing_file_named(filled):
    memory, (a, _), _ = filled
    path = memory.root / memory.info(a)["files"]["features"]["path"]
    path.unlink()
    with pytest.raises(MemoryFileError, match=rf"features file .*{path.name} of object {a} is"):
        memory.load_features(a)
    (problem,) = memory.verify()
    assert "missing" in problem.message and problem.severity == "error"


def test_merge_refuses_damaged_input(filled):
    memory, (a, b), _ = filled
    _flip_byte(memory.root / memory.info(b)["files"]["model"]["path"])
    before = snapshot(memory.root)
    with pytest.raises(MemoryFileError):
        memory.merge(a, b)
    assert snapshot(memory.root) == before


def test_stray_files_reported_and_repaired(filled):
    memory, (a, b), _ = filled
    folder = memory.objects_dir / a
    (folder / ".features-v2.npy.k3j4.tmp").write_bytes(b"half")
    (folder / "model-v2.tsdf").write_bytes(b"unindexed")
    (memory.objects_dir / "obj-000009").mkdir()
    (memory.objects_dir / "obj-000009" / "model-v1.tsdf").write_bytes(b"x")
    problems = memory.verify()
    assert len(problems) == 3 and all(p.severity == "warning" for p in problems)
    assert {p.path.name for p in problems} == {
        ".features-v2.npy.k3j4.tmp",
        "model-v2.tsdf",
        "obj-000009",
    }
    repaired = memory.verify(repair=True)
    assert len(repaired) == 3 and all(p.repaired for p in repaired)
    assert memory.verify() == []
    assert memory.ids() == [a, b]
    for object_id in (a, b):
        memory.load_model(object_id)
        memory.load_features(object_id)
        memory.load_centers(object_id)


def test_newer_schema_refused(filled):
    memory, _, _ = filled
    memory.close()
    conn = sqlite3.connect(memory.root / "index.sqlite")
    conn.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    conn.commit()
    conn.close()
    with pytest.raises(ValueError, match="newer than this library supports"):
        ObjectMemory(memory.root)


def test_not_a_memory_refused(tmp_path):
    (tmp_path / "photos").mkdir()
    (tmp_path / "photos" / "cat.png").write_bytes(b"png")
    with pytest.raises(ValueError, match=r"photos is not an object memory"):
        ObjectMemory(tmp_path / "photos")
    assert [p.name for p in (tmp_path / "photos").iterdir()] == ["cat.png"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        ObjectMemory(tmp_path / "file")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "index.sqlite").write_bytes(b"not sqlite at all" * 100)
    with pytest.raises(ValueError, match="index.sqlite"):
        ObjectMemory(tmp_path / "junk")


def test_create_false(tmp_path):
    with pytest.raises(FileNotFoundError, match="no object memory"):
        ObjectMemory(tmp_path / "absent", create=False)
    assert not (tmp_path / "absent").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="empty folder"):
        ObjectMemory(tmp_path / "empty", create=False)
    with ObjectMemory(tmp_path / "empty") as memory:  # create=True accepts an empty folder
        assert memory.ids() == []
