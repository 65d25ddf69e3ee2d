import numpy as np
import pytest

from lifelong_manip.geometry.camera import CameraModel
from lifelong_manip.sim.noise import DepthNoiseModel, surface_normals_from_depth


@pytest.fixture
def camera():
    return CameraModel.from_intrinsics(459.906, 460.156, 347.191, 256.039, 640, 480)


def _plane(camera, z=0.7):
    return np.full(camera.shape, z, np.float32)


def test_axial_noise_is_millimetres_at_07m(camera):
    model = DepthNoiseModel()
    noisy = model.apply_depth(_plane(camera), camera, np.random.default_rng(0))
    valid = noisy > 0
    err = noisy[valid] - 0.7
    assert 0.001 <= err.std() <= 0.002, err.std()
    assert abs(err.mean()) < 1e-4
    far = model.apply_depth(_plane(camera, 1.5), camera, np.random.default_rng(0))
    assert far[far > 0].std() > 1.5 * err.std()  # noise grows with distance


def test_quantised_to_quarter_millimetre(camera):
    noisy = DepthNoiseModel().apply_depth(_plane(camera), camera, np.random.default_rng(1))
    steps = noisy[noisy > 0] / 0.00025
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-2)


def test_random_dropouts_are_few(camera):
    noisy = DepthNoiseModel().apply_depth(_plane(camera), camera, np.random.default_rng(2))
    missing = 1.0 - (noisy > 0).mean()
    assert 0.0005 < missing < 0.01


def test_depth_edges_lose_pixels(camera):
    depth = _plane(camera, 0.9)
    depth[:, 320:] = 0.6
    noisy = DepthNoiseModel().apply_depth(depth, camera, np.random.default_rng(3))
    edge_missing = 1 - (noisy[:, 318:322] > 0).mean()
    flat_missing = 1 - (noisy[:, 100:104] > 0).mean()
    assert edge_missing > 0.2 > 10 * flat_missing


def test_grazing_surfaces_lose_depth(camera):
    # A plane through (0, 0, 2.0) whose normal is 86 degrees from the optical axis.
    a = np.deg2rad(86.0)
    n = np.array([0.0, np.sin(a), np.cos(a)])
    rays = camera.pixel_rays()
    denom = rays @ n
    depth = np.where(denom > 1e-6, 2.0 * n[2] / np.maximum(denom, 1e-6), 0.0)
    depth = np.where(depth < 3.0, depth, 0.0).astype(np.float32)
    normals = surface_normals_from_depth(depth, camera)
    assert np.isfinite(normals[260:300, 100:200]).all()
    np.testing.assert_allclose(np.abs(normals[280, 150] @ n), 1.0, atol=1e-3)
    noisy = DepthNoiseModel().apply_depth(depth, camera, np.random.default_rng(4))
    facing = DepthNoiseModel().apply_depth(_plane(camera), camera, np.random.default_rng(4))
    grazing_rows = slice(252, 282)  # viewing angle above about 83 degrees
    assert (noisy[grazing_rows] == 0).mean() > 0.3 > 10 * (facing[grazing_rows] == 0).mean()
    assert (noisy[420:470] == 0).mean() < 0.05  # the same plane seen at ~63 degrees keeps its depth


def test_seeded_and_disableable(camera):
    depth = _plane(camera)
    a = DepthNoiseModel().apply_depth(depth, camera, np.random.default_rng(5))
    b = DepthNoiseModel().apply_depth(depth, camera, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    clean = DepthNoiseModel(enabled=False).apply_depth(depth, camera, np.random.default_rng(5))
    np.testing.assert_allclose(clean, 0.7, atol=0.000125)


def test_rgb_noise_is_mild(camera):
    rgb = np.full((*camera.shape, 3), 120, np.uint8)
    noisy = DepthNoiseModel().apply_rgb(rgb, np.random.default_rng(6))
    assert noisy.dtype == np.uint8
    assert 1.0 < np.abs(noisy.astype(int) - 120).mean() < 4.0
    with pytest.raises(ValueError, match=r"rgb must have shape \(H, W, 3\)"):
        DepthNoiseModel().apply_rgb(rgb[..., 0], np.random.default_rng(0))


def test_wrong_shape(camera):
    with pytest.raises(ValueError, match=r"depth must have shape \(480, 640\), got \(4, 4\)"):
        DepthNoiseModel().apply_depth(np.zeros((4, 4)), camera, np.random.default_rng(0))
