"""The ``lifelong-manip fuse`` subcommand."""

import re

import numpy as np
import pytest
import trimesh

from lifelong_manip.cli import main
from lifelong_manip.geometry import CameraModel, look_at
from lifelong_manip.geometry.frame import RGBDFrame
from lifelong_manip.tsdf.recording import write_recording

# A box 20 x 20 x 10 cm on the floor z = 0, seen from six cameras around it.
BOX_LO = np.array([-0.1, -0.1, 0.0])
BOX_HI = np.array([0.1, 0.1, 0.1])


def render(cam):
    """Analytic depth (H, W) float32 metres and box mask."""
    rays = cam.pixel_rays() @ cam.T_world_cam[:3, :3].T
    eye = cam.position
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (BOX_LO - eye) / rays
        t1 = (BOX_HI - eye) / rays
        t_near = np.nanmax(np.minimum(t0, t1), axis=-1)
        t_far = np.nanmin(np.maximum(t0, t1), axis=-1)
        box = np.where((t_near <= t_far) & (t_far > 0), t_near, np.inf)
        floor = np.where(rays[..., 2] < 0, -eye[2] / rays[..., 2], np.inf)
    depth = np.minimum(box, floor)
    return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32), box < floor


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    base = CameraModel.from_intrinsics(100.0, 100.0, 63.5, 47.5, 128, 96)
    frames, masks = [], []
    for angle in np.linspace(0.0, 2 * np.pi, 6, endpoint=False):
        eye = np.array([0.6 * np.cos(angle), 0.6 * np.sin(angle), 0.5])
        cam = base.with_pose(look_at(eye, np.array([0.0, 0.0, 0.05])))
        depth, mask = render(cam)
        rgb = np.where(mask[..., None], [30, 160, 40], [120, 120, 120]).astype(np.uint8)
        frames.append(RGBDFrame(rgb, depth, cam))
        masks.append(mask)
    return write_recording(tmp_path_factory.mktemp("cli") / "seq-01", frames, masks=masks)


def box_distance(points):
    """Distance of points on or outside the box (or on the floor) to the nearest surface."""
    outside = np.linalg.norm(np.maximum(np.maximum(BOX_LO - points, points - BOX_HI), 0), axis=1)
    inside = -np.min(np.minimum(points - BOX_LO, BOX_HI - points), axis=1)
    box = np.where(outside > 0, outside, np.abs(inside))
    return np.minimum(box, np.abs(points[:, 2]))


def test_fuse_writes_mesh(recording, tmp_path, capsys):
    out = tmp_path / "out" / "mesh.ply"
    argv = ["fuse", str(recording), "--voxel-size", "0.02", "--max-depth", "1.2", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert re.search(r"fused 6 frames .* \(\d+(\.\d+)? frames per second\)", text)
    assert re.search(r"volume \d+ x \d+ x \d+ = [\d,]+ voxels of 20 mm", text)
    assert str(out) in text
    mesh = trimesh.load(out, force="mesh")
    assert len(mesh.vertices) > 100
    dist = box_distance(np.asarray(mesh.vertices))
    assert np.median(dist) < 0.01 and np.quantile(dist, 0.9) < 0.04  # 2 voxels


def test_fuse_with_masks_options_and_obj(recording, tmp_path, capsys):
    out = tmp_path / "box.obj"
    argv = [
        "fuse",
        str(recording),
        "--voxel-size=0.01",
        "--frames=3",
        "--stride=2",
        "--depth-scale=1000",
        "--intrinsics=100,100,63.5,47.5",
        f"--mask-dir={recording / 'masks'}",
        f"--out={out}",
    ]
    assert main(argv) == 0
    assert "fused 3 frames" in capsys.readouterr().out
    vertices = np.asarray(trimesh.load(out, force="mesh").vertices)
    assert np.all(vertices.min(axis=0) > BOX_LO - 0.08)
    assert np.all(vertices.max(axis=0) < BOX_HI + 0.08)
    dist = box_distance(vertices)
    assert np.median(dist) < 0.01 and np.quantile(dist, 0.9) < 0.02  # 2 voxels


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--voxel-size", "0"], "voxel_size must be positive"),
        (["--voxel-size", "0.001", "--max-depth", "3"], "MiB"),
        (["--voxel-size", "0.02", "--intrinsics", "1,2,3"], "--intrinsics"),
        (["--voxel-size", "0.02", "--stride", "0"], "stride"),
    ],
)
def test_fuse_errors_exit_2(recording, tmp_path, capsys, extra, message):
    argv = ["fuse", str(recording), *extra, "--out", str(tmp_path / "m.ply")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("lifelong-manip fuse: error: ")
    assert message in err
    assert not (tmp_path / "m.ply").exists()


def test_fuse_missing_folder_and_bad_extension(tmp_path, recording, capsys):
    assert main(["fuse", str(tmp_path / "none"), "--voxel-size", "0.02", "--out", "m.ply"]) == 2
    assert "does not exist" in capsys.readouterr().err
    out = str(tmp_path / "m.xyz")
    assert main(["fuse", str(recording), "--voxel-size", "0.02", "--out", out]) == 2
    assert ".ply" in capsys.readouterr().err
