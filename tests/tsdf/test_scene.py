"""The coarse scene TSDF: free space and below-table queries."""

import numpy as np
import pytest

from lifelong_manip.geometry import CameraModel, Plane, look_at
from lifelong_manip.geometry.frame import RGBDFrame
from lifelong_manip.tsdf.scene import SceneTSDF, default_scene_bounds

# A table z = 0 with a 10 cm box on it, seen from above and in front.
BOX_LO = np.array([-0.05, -0.05, 0.0])
BOX_HI = np.array([0.05, 0.05, 0.1])
EYE = np.array([0.0, -0.35, 0.55])
BOUNDS = np.array([[-0.3, -0.3, -0.05], [0.3, 0.3, 0.3]])
TABLE = Plane(np.array([0.0, 0.0, 1.0]), 0.0)


def render_frame():
    T = look_at(EYE, np.array([0.0, 0.0, 0.03]))
    cam = CameraModel.from_intrinsics(110.0, 110.0, 63.5, 47.5, 128, 96, T)
    rays = cam.pixel_rays() @ T[:3, :3].T  # world directions with z_cam = 1
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (BOX_LO - EYE) / rays
        t1 = (BOX_HI - EYE) / rays
        t_near = np.nanmax(np.minimum(t0, t1), axis=-1)
        t_far = np.nanmin(np.maximum(t0, t1), axis=-1)
        box = np.where((t_near <= t_far) & (t_far > 0), t_near, np.inf)
        table = np.where(rays[..., 2] < 0, -EYE[2] / rays[..., 2], np.inf)
    depth = np.minimum(box, table)
    depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    rgb = np.full((*cam.shape, 3), 128, np.uint8)
    return RGBDFrame(rgb, depth, cam)


@pytest.fixture(scope="module")
def frame():
    return render_frame()


@pytest.fixture(scope="module")
def scene(frame):
    return SceneTSDF.from_frame(frame, bounds_world=BOUNDS, voxel_size=0.005)


def grid_in(lo, hi, n=6):
    axes = [np.linspace(lo[a], hi[a], n) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def air_points(frame, fractions=(0.3, 0.5, 0.7)):
    """Points on the camera rays to table pixels away from the image border, part of the way."""
    interior = np.zeros(frame.camera.shape, bool)
    interior[8:-8, 8:-8] = True
    surface = frame.points(mask=interior)
    surface = surface[surface[:, 2] < 0.002][::37]
    pts = np.concatenate([EYE + f * (surface - EYE) for f in fractions])
    inside = np.all((pts > BOUNDS[0] + 0.01) & (pts < BOUNDS[1] - 0.01), axis=1)
    return pts[inside]


def test_volume_is_world_framed(scene):
    assert scene.voxel_size == 0.005
    np.testing.assert_allclose(scene.volume.T_world_obj, np.eye(4))
    assert np.all(scene.bounds[0] <= BOUNDS[0] + 0.005)
    assert np.all(scene.bounds[1] >= BOUNDS[1] - 0.005)
    assert scene.volume.truncation == pytest.approx(0.015)


def test_air_between_camera_and_table_is_free(scene, frame):
    air = air_points(frame)
    assert len(air) > 50
    assert scene.in_free_space(air).mean() > 0.97
    assert scene.free_space_ratio(air) > 0.97
    values, observed = scene.tsdf_at(air)
    assert observed.mean() > 0.97 and np.nanmin(values) > 0


def test_inside_box_and_behind_table_are_not_free(scene):
    inside = grid_in(BOX_LO + 0.01, BOX_HI - 0.01)
    assert not scene.in_free_space(inside).any()
    assert scene.free_space_ratio(inside) == 0.0
    under = grid_in([-0.25, -0.25, -0.04], [0.25, 0.25, -0.01])
    assert not scene.in_free_space(under).any()


def test_surface_is_not_free(scene, frame):
    assert scene.in_free_space(frame.points()[::5]).mean() < 0.02


def test_outside_bounds_is_unknown(scene):
    outside = np.array([[1.0, 0.0, 0.2], [0.0, -0.32, 0.2], [0.0, 0.0, 0.5], [0.0, -0.3, 0.5]])
    assert not scene.in_free_space(outside).any()
    values, observed = scene.tsdf_at(outside)
    assert not observed.any() and np.all(np.isnan(values))


def test_below_table(scene):
    pts = np.array([[0.1, 0.1, -0.02], [0.0, 0.0, -0.006], [0.1, 0.0, 0.0], [0.1, 0.1, 0.05]])
    expected = [True, True, False, False]
    np.testing.assert_array_equal(scene.below_table(pts, TABLE), expected)
    np.testing.assert_array_equal(scene.below_table(pts, TABLE.flipped()), expected)
    np.testing.assert_array_equal(scene.below_table(pts, TABLE, tolerance=0.01), [1, 0, 0, 0])
    assert scene.below_table_ratio(pts, TABLE) == 0.5
    assert scene.below_table_ratio(np.zeros((0, 3)), TABLE) == 0.0
    assert scene.free_space_ratio(np.zeros((0, 3))) == 0.0


def test_default_bounds_cover_the_visible_scene(frame):
    bounds = default_scene_bounds(frame, max_depth=3.0, margin=0.02)
    points = frame.points()
    assert np.all(bounds[0] <= points.min(axis=0) - 0.02 + 1e-9)
    scene = SceneTSDF.from_frame(frame, voxel_size=0.01)
    inside = grid_in(BOX_LO + 0.02, BOX_HI - 0.02, 4)
    assert not scene.in_free_space(inside).any()
    # More than truncation (3 cm) + one voxel above the box top, inside the default bounds.
    above_box = np.array([[0.0, 0.0, 0.142], [0.0, -0.03, 0.145]])
    assert scene.in_free_space(above_box).all()


def test_bad_arguments(frame):
    with pytest.raises(ValueError, match="bounds_world"):
        SceneTSDF.from_frame(frame, bounds_world=np.zeros(3))
    with pytest.raises(ValueError, match="max > min"):
        SceneTSDF.from_frame(frame, bounds_world=BOUNDS[::-1])
    with pytest.raises(ValueError, match="MiB"):
        SceneTSDF.from_frame(frame, bounds_world=[[-5, -5, -5], [5, 5, 5]], voxel_size=0.005)
    empty = RGBDFrame(frame.rgb, np.zeros_like(frame.depth), frame.camera)
    with pytest.raises(ValueError, match="no valid depth"):
        SceneTSDF.from_frame(empty)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        SceneTSDF.from_frame(frame, bounds_world=BOUNDS).in_free_space(np.zeros(3))
