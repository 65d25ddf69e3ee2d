import json

import cv2
import numpy as np
import pytest

from lifelong_manip.cli import main
from lifelong_manip.sim.objects import builtin_object
from lifelong_manip.sim.tasks import Task, paper_protocol


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene")
    assert main(["scene", "--seed", "0", "--task", "3", "--out", str(out / "s")]) == 0
    return out / "s"


def test_register_command_on_a_rendered_frame(scene_dir, tmp_path, capsys):
    task = Task.from_dict(json.loads((scene_dir / "task.json").read_text()))
    assert task == paper_protocol(0)[3]
    asset = builtin_object(task.object_name)
    model = tmp_path / "model.ply"
    asset.mesh.export(model)
    cam = json.loads((scene_dir / "camera.json").read_text())
    intr = f"{cam['fx']},{cam['fy']},{cam['cx']},{cam['cy']}"
    capsys.readouterr()
    code = main(
        [
            "register",
            "--model",
            str(model),
            "--rgb",
            str(scene_dir / "rgb.png"),
            "--depth",
            str(scene_dir / "depth.png"),
            "--depth-scale",
            "4000",
            "--intrinsics",
            intr,
            "--out",
            str(tmp_path / "overlay.png"),
            "--particles",
            "400",
            "--iterations",
            "40",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    rows = [line.strip(" []") for line in out.splitlines()[1:5]]
    T_cam_obj = np.array([[float(x) for x in row.split()] for row in rows])
    # The true pose: the task's resting pose (the object settles by well under 5 mm).
    T_world_obj = task.pose(asset)
    T_true = np.linalg.inv(np.array(cam["T_world_cam"])) @ T_world_obj
    assert np.linalg.norm(T_cam_obj[:3, 3] - T_true[:3, 3]) < 0.015
    assert "inlier ratio" in out
    overlay = cv2.imread(str(tmp_path / "overlay.png"))
    assert overlay.shape == (480, 640, 3)


def test_register_bad_input(scene_dir, tmp_path, capsys):
    args = [
        "register",
        "--rgb",
        str(scene_dir / "rgb.png"),
        "--depth-scale",
        "4000",
        "--intrinsics",
        "459.9,460.2,347.2,256.0",
    ]
    assert (
        main(
            [*args, "--model", str(tmp_path / "none.ply"), "--depth", str(scene_dir / "depth.png")]
        )
        == 2
    )
    assert "none.ply does not exist" in capsys.readouterr().err
    model = tmp_path / "m.ply"
    builtin_object("sugar_box").mesh.export(model)
    assert main([*args, "--model", str(model), "--depth", str(scene_dir / "rgb.png")]) == 2
    assert "must be 16-bit single channel" in capsys.readouterr().err
    assert (
        main([*args[:-1], "1,2,3", "--model", str(model), "--depth", str(scene_dir / "depth.png")])
        == 2
    )
    assert "--intrinsics must be four numbers" in capsys.readouterr().err
