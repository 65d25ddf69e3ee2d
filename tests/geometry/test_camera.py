import numpy as np
import pytest

from lifelong_manip.geometry.camera import CameraModel
from lifelong_manip.geometry.frame import RGBDFrame, decode_depth, encode_depth
from lifelong_manip.geometry.se3 import look_at


@pytest.fixture
def camera():
    T = look_at(np.array([0.0, 0.0, 0.6]), np.array([0.4, 0.0, 0.0]))
    return CameraModel.from_intrinsics(459.906, 460.156, 347.191, 256.039, 640, 480, T)


def test_project_backproject_round_trip(camera):
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 2.0, size=camera.shape).astype(np.float32)
    pts_cam = camera.depth_to_points(depth, frame="camera")
    uv, z = camera.project(pts_cam)
    v, u = np.nonzero(depth > 0)
    np.testing.assert_allclose(uv[:, 0], u, atol=1e-6)
    np.testing.assert_allclose(uv[:, 1], v, atol=1e-6)
    np.testing.assert_allclose(z, depth[v, u], rtol=1e-6)
    pts_world = camera.depth_to_points(depth, frame="world")
    uv_w, _ = camera.project_world(pts_world)
    np.testing.assert_allclose(uv_w, uv, atol=1e-6)


def test_backproject_marks_invalid_pixels(camera):
    depth = np.full(camera.shape, 0.8, np.float32)
    depth[10, 20] = 0.0
    depth[30, 40] = np.nan
    points = camera.backproject(depth)
    assert np.isnan(points[10, 20]).all() and np.isnan(points[30, 40]).all()
    assert len(camera.depth_to_points(depth)) == depth.size - 2
    np.testing.assert_allclose(points[..., 2][depth > 0], depth[depth > 0], rtol=1e-6)


def test_pixel_rays_hit_principal_point(camera):
    rays = camera.pixel_rays()
    assert rays.shape == (480, 640, 3)
    np.testing.assert_allclose(rays[..., 2], 1.0)
    uv, _ = camera.project(rays[100:102, 200:202].reshape(-1, 3))
    np.testing.assert_allclose(uv, [[200, 100], [201, 100], [200, 101], [201, 101]], atol=1e-9)


def test_points_behind_camera_project_to_nan(camera):
    uv, z = camera.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]))
    assert np.isnan(uv[0]).all() and z[0] == -1.0
    np.testing.assert_allclose(uv[1], [camera.cx, camera.cy])


def test_frustum(camera):
    corners = camera.frustum_corners(0.2, 1.5)
    assert corners.shape == (8, 3)
    uv, z = camera.project_world(corners)
    np.testing.assert_allclose(z, [0.2] * 4 + [1.5] * 4)
    np.testing.assert_allclose(uv[:4], uv[4:], atol=1e-9)
    np.testing.assert_allclose(uv[0], [-0.5, -0.5], atol=1e-9)
    np.testing.assert_allclose(uv[2], [639.5, 479.5], atol=1e-9)
    centre = camera.cam_to_world(np.array([[0.0, 0.0, 1.0]]))
    behind = camera.cam_to_world(np.array([[0.0, 0.0, -1.0]]))
    assert camera.in_frustum(np.vstack([centre, behind]), 0.2, 1.5).tolist() == [True, False]


def test_crop_sees_the_same_pixels(camera):
    crop = camera.crop(100, 50, 160, 120)
    pts = camera.cam_to_world(np.array([[0.01, -0.02, 0.7]]))
    uv_full, _ = camera.project_world(pts)
    uv_crop, _ = crop.project_world(pts)
    np.testing.assert_allclose(uv_crop, uv_full - [100, 50])


def test_dict_round_trip(camera):
    again = CameraModel.from_dict(camera.to_dict())
    np.testing.assert_allclose(again.K, camera.K)
    np.testing.assert_allclose(again.T_world_cam, camera.T_world_cam)
    assert again.shape == camera.shape
    with pytest.raises(ValueError, match="lacks the key"):
        CameraModel.from_dict({"width": 640})


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"width": 0}, "width must be a positive integer"),
        ({"height": -3}, "height must be a positive integer"),
        ({"width": 640.5}, "width must be a positive integer"),
        ({"K": np.eye(2)}, r"K must have shape \(3, 3\), got \(2, 2\)"),
        ({"K": np.diag([-1.0, 1.0, 1.0])}, "focal lengths must be positive"),
        ({"K": np.array([[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]])}, "K must be"),
        ({"T_world_cam": np.eye(3)}, r"T_world_cam must have shape \(4, 4\), got \(3, 3\)"),
        ({"T_world_cam": np.diag([2.0, 1, 1, 1])}, "rotation matrix"),
    ],
)
def test_invalid_camera(kwargs, message):
    args = {
        "width": 640,
        "height": 480,
        "K": np.diag([450.0, 450.0, 1.0]),
        "T_world_cam": np.eye(4),
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        CameraModel(**args)


def test_wrong_depth_shape_is_named(camera):
    with pytest.raises(ValueError, match=r"depth must have shape \(480, 640\).*got \(10, 10\)"):
        camera.depth_to_points(np.zeros((10, 10)))
    with pytest.raises(ValueError, match=r"points_cam must have shape \(n, 3\), got \(4,\)"):
        camera.project(np.zeros(4))


def test_frame_validation_and_depth_codec(camera):
    rgb = np.zeros((480, 640, 3), np.uint8)
    depth = np.full((480, 640), 0.7123, np.float32)
    depth[0, 0] = np.nan
    frame = RGBDFrame(rgb, depth, camera)
    assert frame.depth[0, 0] == 0 and frame.valid.sum() == depth.size - 1
    assert frame.points().shape == (depth.size - 1, 3)
    with pytest.raises(ValueError, match=r"rgb must have shape \(480, 640, 3\)"):
        RGBDFrame(rgb[:10], depth, camera)
    with pytest.raises(ValueError, match=r"depth must have shape \(480, 640\)"):
        RGBDFrame(rgb, depth[:, :5], camera)
    png = encode_depth(frame.depth, 4000.0)
    assert png.dtype == np.uint16 and png[1, 1] == 2849
    np.testing.assert_allclose(decode_depth(png, 4000.0), frame.depth, atol=0.000125 + 1e-7)
    with pytest.raises(ValueError, match="does not fit in 16 bits"):
        encode_depth(np.full((2, 2), 20.0), 4000.0)
