"""Reading 7-Scenes / 3DMatch style recordings and fusing them."""

import logging

import cv2
import numpy as np
import pytest

from lifelong_manip.geometry import CameraModel, look_at
from lifelong_manip.geometry.frame import RGBDFrame
from lifelong_manip.tsdf.recording import (
    SEVEN_SCENES_INTRINSICS,
    RecordingFolder,
    frusta_bounds,
    fuse_recording,
    read_intrinsics,
    read_pose,
    write_recording,
)

# A sphere resting above the floor plane z = 0, seen by cameras on a circle.
CENTER = np.array([0.0, 0.0, 0.15])
RADIUS = 0.1
SPHERE_RGB = (200, 40, 30)
FLOOR_RGB = (90, 90, 90)


def intrinsic_camera(width=96, height=72, f=90.0):
    return CameraModel.from_intrinsics(f, f, (width - 1) / 2, (height - 1) / 2, width, height)


def ring_poses(n, radius=0.6, height=0.45):
    angles = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    eyes = np.stack([radius * np.cos(angles), radius * np.sin(angles), np.full(n, height)], 1)
    return [look_at(eye, CENTER) for eye in eyes]


def render(camera):
    """Analytic depth (H, W) float32 metres, colour and sphere mask of the test scene."""
    rays = camera.pixel_rays() @ camera.T_world_cam[:3, :3].T  # world directions, z_cam = 1
    eye = camera.position
    oc = eye - CENTER
    a = np.einsum("hwi,hwi->hw", rays, rays)
    b = 2.0 * rays @ oc
    c = oc @ oc - RADIUS**2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        s_sphere = np.where(disc >= 0, (-b - np.sqrt(disc)) / (2 * a), np.inf)
        s_floor = np.where(rays[..., 2] < 0, -eye[2] / rays[..., 2], np.inf)
    sphere = s_sphere < s_floor
    depth = np.minimum(s_sphere, s_floor)
    depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    rgb = np.empty((*camera.shape, 3), np.uint8)
    rgb[:] = FLOOR_RGB
    rgb[sphere] = SPHERE_RGB
    return depth, rgb, sphere


def make_frames(n=6, **kwargs):
    base = intrinsic_camera(**kwargs)
    frames, masks = [], []
    for T in ring_poses(n):
        cam = base.with_pose(T)
        depth, rgb, mask = render(cam)
        frames.append(RGBDFrame(rgb, depth, cam))
        masks.append(mask)
    return frames, masks


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    frames, masks = make_frames()
    path = write_recording(tmp_path_factory.mktemp("rec") / "seq-01", frames, masks=masks)
    return path, frames, masks


def sphere_distance(points):
    return np.abs(np.linalg.norm(points - CENTER, axis=1) - RADIUS)


# ------------------------------------------------------------------ reading
def test_read_back(synthetic):
    path, frames, masks = synthetic
    rec = RecordingFolder(path, mask_dir=path / "masks")
    assert len(rec) == len(frames)
    assert rec.frame_ids == [f"{n:06d}" for n in range(len(frames))]
    assert rec.image_shape == (72, 96)
    np.testing.assert_allclose(rec.K, frames[0].camera.K)
    for i, expected in enumerate(frames):
        cam = rec.camera(i)
        np.testing.assert_allclose(cam.T_world_cam, expected.camera.T_world_cam, atol=1e-9)
        depth = rec.depth(i)
        assert depth.dtype == np.float32 and depth.shape == (72, 96)
        np.testing.assert_array_equal(depth > 0, expected.depth > 0)
        assert np.abs(depth - expected.depth).max() <= 0.0005 + 1e-6
        frame = rec.frame(i)
        np.testing.assert_array_equal(frame.rgb, expected.rgb)
        assert frame.time == float(i)
        np.testing.assert_array_equal(rec.mask(i), masks[i])


def test_iteration_limit_and_stride(synthetic):
    path, frames, _ = synthetic
    rec = RecordingFolder(path)
    assert rec.mask(0) is None
    assert len(list(rec)) == len(frames)
    assert rec.indices(stride=2) == [0, 2, 4]
    assert rec.indices(limit=2, stride=2) == [0, 2]
    got = list(rec.frames(limit=2, stride=3))
    assert [f.time for f in got] == [0.0, 3.0]
    with pytest.raises(ValueError, match="stride"):
        rec.indices(stride=0)
    with pytest.raises(IndexError):
        rec.camera(len(frames))


def test_pose_and_intrinsics_files(tmp_path):
    T = look_at(np.array([1.0, 2.0, 3.0]), np.zeros(3))
    np.savetxt(tmp_path / "p.txt", T, fmt="%.7e")
    np.testing.assert_allclose(read_pose(tmp_path / "p.txt"), T, atol=1e-6)
    (tmp_path / "bad.txt").write_text("-inf " * 16)
    assert read_pose(tmp_path / "bad.txt") is None
    (tmp_path / "k.txt").write_text("585\t0\t320\n0\t585\t240\n0\t0\t1\n")
    np.testing.assert_allclose(read_intrinsics(tmp_path / "k.txt")[:2, 2], [320, 240])


def test_intrinsics_in_parent_folder(tmp_path):
    frames, _ = make_frames(2)
    seq = write_recording(tmp_path / "scene" / "seq-01", frames)
    (seq / "camera-intrinsics.txt").rename(tmp_path / "scene" / "camera-intrinsics.txt")
    rec = RecordingFolder(seq)
    np.testing.assert_allclose(rec.K, frames[0].camera.K)


def test_explicit_intrinsics(tmp_path):
    frames, _ = make_frames(2)
    seq = write_recording(tmp_path / "seq", frames)
    (seq / "camera-intrinsics.txt").unlink()
    with pytest.raises(FileNotFoundError, match="camera-intrinsics.txt.*585"):
        RecordingFolder(seq)
    rec = RecordingFolder(seq, intrinsics=SEVEN_SCENES_INTRINSICS)
    assert (rec.camera(0).fx, rec.camera(0).cx, rec.camera(0).cy) == (585.0, 320.0, 240.0)
    rec = RecordingFolder(seq, intrinsics=frames[0].camera.K)
    np.testing.assert_allclose(rec.K, frames[0].camera.K)
    with pytest.raises(ValueError, match="intrinsics"):
        RecordingFolder(seq, intrinsics=(1.0, 2.0, 3.0))


def test_jpg_colour_resized_and_invalid_depth(tmp_path, caplog):
    frames, _ = make_frames(2)
    seq = write_recording(tmp_path / "seq", frames, color_ext="jpg")
    big = cv2.resize(cv2.imread(str(seq / "frame-000001.color.jpg")), (192, 144))
    cv2.imwrite(str(seq / "frame-000001.color.jpg"), big)
    depth = cv2.imread(str(seq / "frame-000000.depth.png"), cv2.IMREAD_UNCHANGED)
    depth[:5] = 65535
    cv2.imwrite(str(seq / "frame-000000.depth.png"), depth)

    rec = RecordingFolder(seq, depth_scale=1000.0)
    rgb = rec.rgb(0)
    assert rgb.shape == (72, 96, 3)
    assert np.abs(rgb.astype(int) - frames[0].rgb).mean() < 8  # jpeg loss only
    with caplog.at_level(logging.WARNING):
        assert rec.rgb(1).shape == (72, 96, 3)
    assert "resized" in caplog.text
    assert np.all(rec.depth(0)[:5] == 0)


def test_depth_scale(tmp_path):
    frames, _ = make_frames(1)
    seq = write_recording(tmp_path / "seq", frames, depth_scale=5000.0)
    rec = RecordingFolder(seq, depth_scale=5000.0)
    assert np.abs(rec.depth(0) - frames[0].depth).max() <= 0.0001 + 1e-6


def test_bad_poses_are_skipped(tmp_path, caplog):
    frames, _ = make_frames(3)
    seq = write_recording(tmp_path / "seq", frames)
    (seq / "frame-000001.pose.txt").write_text("nan " * 16)
    with caplog.at_level(logging.WARNING):
        rec = RecordingFolder(seq)
    assert rec.frame_ids == ["000000", "000002"]
    assert "000001" in caplog.text
    np.testing.assert_allclose(rec.camera(1).T_world_cam, frames[2].camera.T_world_cam, atol=1e-9)
    for name in ("000000", "000002"):
        (seq / f"frame-{name}.pose.txt").write_text("inf " * 16)
    with pytest.raises(ValueError, match="no frame with a valid pose"):
        RecordingFolder(seq)


# ------------------------------------------------------------------- errors
@pytest.fixture
def small_seq(tmp_path):
    frames, masks = make_frames(2)
    return write_recording(tmp_path / "seq", frames, masks=masks)


def test_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        RecordingFolder(tmp_path / "nowhere")


def test_no_frames(tmp_path):
    (tmp_path / "camera-intrinsics.txt").write_text("1 0 0 0 1 0 0 0 1")
    with pytest.raises(ValueError, match=f"{tmp_path.name}.*no frame"):
        RecordingFolder(tmp_path)


def test_missing_pose(small_seq):
    (small_seq / "frame-000001.pose.txt").unlink()
    with pytest.raises(FileNotFoundError, match="frame-000001.pose.txt"):
        RecordingFolder(small_seq)


@pytest.mark.parametrize(
    ("text", "match"),
    [("1 0 0 0 " * 3 + "0 0 0", "expected 16 numbers, found 15"), ("a " * 16, "non-number")],
)
def test_malformed_pose(small_seq, text, match):
    (small_seq / "frame-000000.pose.txt").write_text(text)
    with pytest.raises(ValueError, match=match) as err:
        RecordingFolder(small_seq)
    assert "frame-000000.pose.txt" in str(err.value)


def test_pose_not_rigid(small_seq):
    (small_seq / "frame-000000.pose.txt").write_text("2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1")
    with pytest.raises(ValueError, match="not a rotation"):
        RecordingFolder(small_seq)


def test_malformed_intrinsics(small_seq):
    (small_seq / "camera-intrinsics.txt").write_text("585 0 320 0 585 240 0 0")
    with pytest.raises(ValueError, match="camera-intrinsics.txt.*expected 9 numbers, found 8"):
        RecordingFolder(small_seq)


def test_depth_not_16_bit(small_seq):
    path = small_seq / "frame-000001.depth.png"
    cv2.imwrite(str(path), np.zeros((72, 96), np.uint8))
    rec = RecordingFolder(small_seq)
    with pytest.raises(ValueError, match="frame-000001.depth.png.*16-bit"):
        rec.depth(1)
    cv2.imwrite(str(small_seq / "frame-000000.depth.png"), np.zeros((72, 96), np.uint8))
    with pytest.raises(ValueError, match="frame-000000.depth.png.*16-bit"):
        RecordingFolder(small_seq)


def test_missing_colour(small_seq):
    (small_seq / "frame-000001.color.png").unlink()
    with pytest.raises(FileNotFoundError, match="frame-000001.color"):
        RecordingFolder(small_seq).frame(1)


def test_mask_errors_and_plain_names(small_seq, tmp_path):
    with pytest.raises(FileNotFoundError, match="mask folder"):
        RecordingFolder(small_seq, mask_dir=tmp_path / "none")
    masks = small_seq / "masks"
    mask0 = cv2.imread(str(masks / "frame-000000.mask.png"), cv2.IMREAD_UNCHANGED)
    (masks / "frame-000000.mask.png").rename(masks / "frame-000000.png")
    (masks / "frame-000001.mask.png").unlink()
    rec = RecordingFolder(small_seq, mask_dir=masks)
    np.testing.assert_array_equal(rec.mask(0), mask0 > 0)
    with pytest.raises(FileNotFoundError, match="frame-000001.mask.png"):
        rec.mask(1)
    cv2.imwrite(str(masks / "frame-000001.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="shape"):
        rec.mask(1)


# ------------------------------------------------------------------- fusion
def test_frusta_bounds_hold_every_frustum():
    cams = [intrinsic_camera().with_pose(T) for T in ring_poses(4)]
    lo, hi = frusta_bounds(cams, 0.1, 1.0)
    for cam in cams:
        corners = cam.frustum_corners(0.1, 1.0)
        assert np.all(corners >= lo - 1e-12) and np.all(corners <= hi + 1e-12)


def test_fuse_with_masks_reconstructs_the_sphere(synthetic):
    path, frames, _ = synthetic
    rec = RecordingFolder(path, mask_dir=path / "masks")
    voxel = 0.01
    volume, stats = fuse_recording(rec, voxel_size=voxel, max_depth=1.5)
    assert stats.n_frames == len(frames)
    assert stats.shape == volume.shape
    assert stats.fps > 0 and stats.seconds >= stats.integrate_seconds
    np.testing.assert_allclose(volume.T_world_obj, np.eye(4))
    lo, hi = stats.bounds
    assert np.all(lo < CENTER - RADIUS) and np.all(hi > CENTER + RADIUS)
    assert np.all(hi - lo < 2 * RADIUS + 0.15)  # a tight box, not the frusta

    mesh = volume.mesh()
    assert len(mesh.vertices) > 100
    dist = sphere_distance(np.asarray(mesh.vertices))
    assert np.median(dist) < 0.5 * voxel
    assert np.quantile(dist, 0.95) < 2 * voxel
    points, _, colors = volume.surface_points()
    assert np.quantile(sphere_distance(points), 0.95) < 2 * voxel
    assert np.median(colors[:, 0]) > 150  # red sphere


def test_fuse_without_masks_covers_the_frusta(synthetic):
    path, frames, _ = synthetic
    volume, stats = fuse_recording(path, voxel_size=0.02, frames=3, stride=2, max_depth=1.2)
    assert stats.n_frames == 3
    cams = [RecordingFolder(path).camera(i) for i in (0, 2, 4)]
    lo, hi = frusta_bounds(cams, 0.1, 1.2)
    assert np.all(stats.bounds[0] <= lo + 0.02) and np.all(stats.bounds[1] >= hi - 0.02)
    points, _, _ = volume.surface_points()
    on_sphere = sphere_distance(points) < 0.04
    on_floor = np.abs(points[:, 2]) < 0.04
    assert on_sphere.sum() > 50 and on_floor.sum() > 50
    assert np.mean(on_sphere | on_floor) > 0.95


def test_fuse_errors(synthetic):
    path, _, _ = synthetic
    with pytest.raises(ValueError, match="voxel_size"):
        fuse_recording(path, voxel_size=0.0)
    with pytest.raises(ValueError, match="MiB"):
        fuse_recording(path, voxel_size=0.001, max_depth=3.0)
    with pytest.raises(ValueError, match="max_depth"):
        fuse_recording(path, voxel_size=0.02, max_depth=0.05)
    with pytest.raises(ValueError, match="mask folder"):
        fuse_recording(path, voxel_size=0.02, use_masks=True)
