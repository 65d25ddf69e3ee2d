import numpy as np
import pytest

from lifelong_manip.geometry import plane as plane_module
from lifelong_manip.geometry.plane import Plane, fit_plane_ransac


def noisy_plane_scene(seed, n_in=600, n_out=400, noise=0.001):
    """Points on a tilted 1 m plane patch (1 mm noise) plus 40 % uniform outliers."""
    rng = np.random.default_rng(seed)
    normal = np.array([0.1, -0.2, 1.0]) + 0.2 * rng.standard_normal(3)
    normal /= np.linalg.norm(normal)
    centre = np.array([0.4, -0.1, 0.75])
    u = np.cross(normal, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    ab = rng.uniform(-0.5, 0.5, (n_in, 2))
    inliers = centre + ab[:, :1] * u + ab[:, 1:] * v + rng.normal(0, noise, (n_in, 1)) * normal
    outliers = centre + rng.uniform(-0.5, 0.5, (n_out, 3))
    points = np.concatenate([inliers, outliers])
    is_inlier = np.r_[np.ones(n_in, bool), np.zeros(n_out, bool)]
    order = rng.permutation(len(points))
    return points[order], is_inlier[order], normal, -normal @ centre


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ransac_recovers_noisy_plane_with_outliers(seed):
    points, is_inlier, normal, d = noisy_plane_scene(seed)
    plane, mask = fit_plane_ransac(points, np.random.default_rng(seed), up_hint=normal)
    angle = np.degrees(np.arccos(np.clip(plane.normal @ normal, -1, 1)))
    assert angle < 1.0
    assert abs(plane.d - d) < 0.002
    assert mask.shape == (len(points),) and mask.dtype == bool
    assert mask[is_inlier].mean() > 0.98
    assert mask[~is_inlier].mean() < 0.05


def test_up_hint_orients_normal():
    points, _, normal, d = noisy_plane_scene(4)
    up, _ = fit_plane_ransac(points, np.random.default_rng(0), up_hint=normal)
    down, _ = fit_plane_ransac(points, np.random.default_rng(0), up_hint=-normal)
    assert up.normal @ normal > 0.999 and up.d == pytest.approx(d, abs=0.002)
    assert down.normal @ normal < -0.999 and down.d == pytest.approx(-d, abs=0.002)
    above = np.array([[0.4, -0.1, 0.75]]) + 0.1 * normal
    assert up.signed_distance(above)[0] > 0 > down.signed_distance(above)[0]


def test_deterministic_given_seed():
    points, *_ = noisy_plane_scene(5)
    a, mask_a = fit_plane_ransac(points, np.random.default_rng(7))
    b, mask_b = fit_plane_ransac(points, np.random.default_rng(7))
    np.testing.assert_array_equal(a.normal, b.normal)
    np.testing.assert_array_equal(mask_a, mask_b)


def test_blocked_scoring_matches_unblocked(monkeypatch):
    points, *_ = noisy_plane_scene(6)
    normals, offsets = plane_module._hypotheses(points, np.random.default_rng(0), 50)
    full = plane_module._count_inliers(points, normals, offsets, 0.005)
    monkeypatch.setattr(plane_module, "_SCORE_BLOCK", 3 * len(points))
    blocked = plane_module._count_inliers(points, normals, offsets, 0.005)
    np.testing.assert_array_equal(full, blocked)


def test_plane_basics():
    plane = Plane.from_point_normal([0.0, 0.0, 1.0], [0.0, 0.0, 2.0])
    np.testing.assert_allclose(plane.normal, [0.0, 0.0, 1.0])
    assert plane.d == pytest.approx(-1.0)
    pts = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(plane.signed_distance(pts), [2.0, -2.0])
    proj = plane.project(pts)
    np.testing.assert_allclose(proj, [[1.0, 2.0, 1.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(plane.signed_distance(proj), 0.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(plane.origin, [0.0, 0.0, 1.0])
    scaled = Plane([0.0, 0.0, 2.0], -2.0)  # normalised together with d
    np.testing.assert_allclose(scaled.normal, plane.normal)
    assert scaled.d == pytest.approx(plane.d)
    flipped = plane.flipped()
    np.testing.assert_allclose(flipped.signed_distance(pts), [-2.0, 2.0])


def test_too_few_points_and_no_plane():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="at least 3 points, got 2"):
        fit_plane_ransac(np.zeros((2, 3)), rng)
    line = np.linspace(0, 1, 50)[:, None] * np.array([[1.0, 1.0, 0.0]])
    with pytest.raises(ValueError, match="no plane found"):
        fit_plane_ransac(line, rng)
    cloud = rng.uniform(-1, 1, (500, 3))
    with pytest.raises(ValueError, match="no plane found.*min_inliers"):
        fit_plane_ransac(cloud, rng, threshold=0.001, min_inliers=200)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"points": np.zeros((10, 2))}, r"\(10, 2\)"),
        ({"points": np.full((10, 3), np.nan)}, "finite"),
        ({"threshold": 0.0}, "threshold"),
        ({"iterations": 0}, "iterations"),
        ({"up_hint": np.zeros(2)}, r"\(2,\)"),
    ],
)
def test_bad_arguments(kwargs, match):
    args = {"points": noisy_plane_scene(0)[0], "rng": np.random.default_rng(0)} | kwargs
    with pytest.raises(ValueError, match=match):
        fit_plane_ransac(**args)


def test_plane_validation():
    with pytest.raises(ValueError, match=r"\(2,\)"):
        Plane(np.zeros(2), 0.0)
    with pytest.raises(ValueError, match="non-zero"):
        Plane(np.zeros(3), 0.0)
    with pytest.raises(ValueError, match=r"\(5, 4\)"):
        Plane([0.0, 0.0, 1.0], 0.0).signed_distance(np.zeros((5, 4)))
