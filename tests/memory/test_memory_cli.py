"""The ``memory`` subcommand, through a parser built with add_memory_parser."""

import argparse

import pytest
import trimesh
from memory_helpers import make_arrays, make_volume

from lifelong_manip.memory import ObjectMemory
from lifelong_manip.memory.cli import add_memory_parser


def run(*argv):
    parser = argparse.ArgumentParser(prog="lifelong-manip")
    sub = parser.add_subparsers(dest="command", required=True)
    add_memory_parser(sub)
    args = parser.parse_args(["memory", *argv])
    return args.func(args)


@pytest.fixture
def root(tmp_path):
    path = tmp_path / "mem"
    with ObjectMemory(path) as memory:
        memory.add(make_volume(1), *make_arrays(1), name="mug")
        memory.add(make_volume(2, observed_slices=3), *make_arrays(2, n=12))
    return path


def test_list_and_show(root, capsys):
    assert run("--memory", str(root), "list") == 0
    out = capsys.readouterr().out
    assert "ID" in out and "obj-000001" in out and "mug" in out and "12 x 8" in out
    assert "2 objects" in out
    assert run("show", "obj-000002", "--memory", str(root)) == 0  # --memory after the command
    out = capsys.readouterr().out
    assert "revision: 1" in out and "10 x 10 x 10 voxels of 2 mm" in out
    assert "objects/obj-000002/model-v1.tsdf" in out


def test_list_empty(tmp_path, capsys):
    ObjectMemory(tmp_path / "m").close()
    assert run("--memory", str(tmp_path / "m"), "list") == 0
    assert "holds no objects" in capsys.readouterr().out


def test_default_memory_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    ObjectMemory(tmp_path / "object_memory").close()
    assert run("list") == 0
    assert "holds no objects" in capsys.readouterr().out


def test_export_mesh(root, tmp_path, capsys):
    out = tmp_path / "out" / "mug.ply"
    assert run("--memory", str(root), "export", "obj-000001", "--mesh", str(out)) == 0
    assert "wrote the mesh of obj-000001" in capsys.readouterr().out
    mesh = trimesh.load(out)
    assert len(mesh.faces) > 0
    assert run("--memory", str(root), "export", "obj-000001", "--mesh", "x.txt") == 2
    assert "--mesh must end in" in capsys.readouterr().err


def test_remove_and_merge(root, capsys):
    assert run("--memory", str(root), "merge", "obj-000001", "obj-000002") == 0
    assert "merged obj-000002 into obj-000001" in capsys.readouterr().out
    assert run("--memory", str(root), "remove", "obj-000001") == 0
    assert "removed obj-000001" in capsys.readouterr().out
    with ObjectMemory(root) as memory:
        assert memory.ids() == []


def test_verify_statuses(root, capsys):
    assert run("--memory", str(root), "verify") == 0
    assert "2 objects, no problems" in capsys.readouterr().out
    stray = root / "objects" / "obj-000001" / ".model-v2.tsdf.abc.tmp"
    stray.write_bytes(b"partial")
    assert run("--memory", str(root), "verify") == 1
    assert "warning: unindexed file" in capsys.readouterr().out
    assert run("--memory", str(root), "verify", "--repair") == 0
    assert "(deleted)" in capsys.readouterr().out and not stray.exists()
    features = root / "objects" / "obj-000002" / "features-v1.npy"
    features.write_bytes(features.read_bytes()[:-4])
    assert run("--memory", str(root), "verify", "--repair") == 1
    out = capsys.readouterr().out
    assert "error:" in out and "features-v1.npy" in out and "1 errors" in out
    assert features.exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["show", "obj-000042"], "no object 'obj-000042'"),
        (["remove", "nope"], "known ids: obj-000001, obj-000002"),
        (["merge", "obj-000001", "obj-000001"], "with itself"),
    ],
)
def test_errors_exit_2(root, capsys, argv, message):
    assert run("--memory", str(root), *argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("lifelong-manip memory: error: ") and message in err


def test_missing_or_foreign_memory_exit_2(tmp_path, capsys):
    assert run("--memory", str(tmp_path / "absent"), "list") == 2
    assert "no object memory" in capsys.readouterr().err
    assert not (tmp_path / "absent").exists()  # the CLI never creates a memory
    (tmp_path / "notes.txt").write_text("x")
    assert run("--memory", str(tmp_path), "verify") == 2
    assert "is not an object memory" in capsys.readouterr().err
