import numpy as np
import pytest

from lifelong_manip.geometry.grid_boxes import grid_cells_in_boxes
from lifelong_manip.geometry.se3 import make_transform
from lifelong_manip.geometry.so3 import random_rotation


def _centres(origin, spacing, shape, T):
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)
    local = origin + spacing * idx
    return local @ T[:3, :3].T + T[:3, 3]


def test_matches_a_direct_test_of_rotated_boxes():
    rng = np.random.default_rng(0)
    shape, spacing, origin = (20, 16, 12), 0.01, np.array([-0.1, -0.08, -0.06])
    T_grid = make_transform(random_rotation(rng), np.array([0.3, -0.2, 0.1]))
    boxes = [
        (make_transform(random_rotation(rng), T_grid[:3, 3] + rng.uniform(-0.05, 0.05, 3)), h)
        for h in (np.array([0.05, 0.03, 0.08]), np.array([0.02, 0.1, 0.02]))
    ]
    candidates = rng.random(shape) < 0.7
    got = grid_cells_in_boxes(candidates, origin, spacing, T_grid, boxes)
    world = _centres(origin, spacing, shape, T_grid)
    want = np.zeros(len(world), bool)
    for T_box, half in boxes:
        local = (world - T_box[:3, 3]) @ T_box[:3, :3]
        want |= np.all(np.abs(local) <= half, axis=1)
    want = want.reshape(shape) & candidates
    assert want.any() and not want.all()
    np.testing.assert_array_equal(got, want)


def test_no_boxes_and_bad_shapes():
    cand = np.ones((3, 3, 3), bool)
    assert not grid_cells_in_boxes(cand, np.zeros(3), 0.1, np.eye(4), []).any()
    with pytest.raises(ValueError, match="3-D"):
        grid_cells_in_boxes(np.ones((3, 3)), np.zeros(3), 0.1, np.eye(4), [])
    with pytest.raises(ValueError, match="T_world_grid"):
        grid_cells_in_boxes(cand, np.zeros(3), 0.1, np.eye(3), [(np.eye(4), np.ones(3))])


def test_depth_pixels_match_a_direct_test_of_their_points():
    from lifelong_manip.geometry.camera import CameraModel
    from lifelong_manip.geometry.grid_boxes import depth_pixels_in_boxes
    from lifelong_manip.geometry.se3 import look_at

    rng = np.random.default_rng(1)
    T_cam = look_at(np.array([0.0, -0.6, 0.5]), np.zeros(3), np.array([0.0, 0.0, 1.0]))
    camera = CameraModel.from_intrinsics(70.0, 70.0, 40.0, 30.0, 80, 60, T_cam)
    depth = rng.uniform(0.5, 1.2, camera.shape)
    depth[rng.random(camera.shape) < 0.1] = 0.0
    depth[0, :5] = np.nan
    boxes = [(make_transform(random_rotation(rng), rng.uniform(-0.1, 0.1, 3)), np.full(3, 0.12))]
    got = depth_pixels_in_boxes(depth, camera.K, camera.T_world_cam, boxes)
    valid = np.nan_to_num(depth) > 0
    world = camera.depth_to_points(np.nan_to_num(depth), valid, frame="world")
    local = (world - boxes[0][0][:3, 3]) @ boxes[0][0][:3, :3]
    want = np.zeros(camera.shape, bool)
    want[valid] = np.all(np.abs(local) <= boxes[0][1], axis=1)
    assert want.any() and not want.all()
    np.testing.assert_array_equal(got, want)
    assert not depth_pixels_in_boxes(depth, camera.K, camera.T_world_cam, []).any()
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        depth_pixels_in_boxes(depth[None], camera.K, camera.T_world_cam, boxes)
