import numpy as np

from lifelong_manip.geometry import CameraModel, depth_points_and_normals

CAMERA = CameraModel.from_intrinsics(300.0, 300.0, 39.5, 29.5, 80, 60)


def _plane_depth(normal, offset):
    """Depth of the plane ``n . p = offset`` (camera frame) at every pixel."""
    v, u = np.mgrid[0:60, 0:80]
    x, y = (u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy
    rays = np.stack([x, y, np.ones(u.shape)], -1)
    return (offset / (rays @ normal)).astype(np.float32)


def test_normals_of_a_tilted_plane_face_the_camera():
    n = np.array([0.3, -0.2, -1.0])
    n /= np.linalg.norm(n)
    depth = _plane_depth(n, -0.5 * 1.0)  # the plane about 0.5 m in front of the camera
    mask = np.zeros(depth.shape, bool)
    mask[10:50, 10:70] = True
    points, normals = depth_points_and_normals(depth, CAMERA, mask)
    assert points.shape == normals.shape == (mask.sum(), 3)
    np.testing.assert_allclose(points @ n, -0.5, atol=1e-5)  # back-projected onto the plane
    np.testing.assert_allclose(normals, np.broadcast_to(n, normals.shape), atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)


def test_edges_get_the_viewing_direction_or_are_dropped():
    depth = np.full((60, 80), 0.5, np.float32)
    depth[:, 40:] = 0.8  # a step of 30 cm between two fronto-parallel faces
    mask = depth > 0
    points, normals = depth_points_and_normals(depth, CAMERA, mask, max_jump=0.02, step=3)
    view = -points / np.linalg.norm(points, axis=1, keepdims=True)
    near_step = np.abs(np.nonzero(mask)[1] - 39.5) < 3
    np.testing.assert_allclose(normals[near_step], view[near_step], atol=1e-9)
    kept, kept_normals = depth_points_and_normals(depth, CAMERA, mask, step=3, drop_edges=True)
    assert len(kept) < len(points)
    np.testing.assert_allclose(kept_normals[:, 2], -1.0, atol=1e-9)  # the faces' own normal


def test_an_empty_mask_gives_no_points():
    depth = np.full((60, 80), 0.5, np.float32)
    points, normals = depth_points_and_normals(depth, CAMERA, np.zeros(depth.shape, bool))
    assert points.shape == normals.shape == (0, 3)
