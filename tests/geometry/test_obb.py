import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lifelong_manip.geometry.obb import OrientedBox
from lifelong_manip.geometry.se3 import invert_transform, make_transform, transform_points

EXTENTS = np.array([0.3, 0.1, 0.05])


def box_surface_samples(rng, extents, n):
    """Uniform-ish samples on the surface of an axis-aligned box centred at the origin."""
    pts = rng.uniform(-0.5, 0.5, (n, 3)) * extents
    axis = rng.integers(0, 3, n)
    pts[np.arange(n), axis] = rng.choice([-0.5, 0.5], n) * extents[axis]
    return pts


def known_box(seed):
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=rng).as_matrix()
    T_world_box = make_transform(R, rng.uniform(-1, 1, 3))
    pts = transform_points(T_world_box, box_surface_samples(rng, EXTENTS, 3000))
    return T_world_box, pts


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_from_points_recovers_known_box(seed):
    T_true, pts = known_box(seed)
    box = OrientedBox.from_points(pts)
    np.testing.assert_allclose(box.extents, np.sort(EXTENTS), rtol=0, atol=1e-3)
    assert np.all(np.diff(box.extents) >= 0)
    assert box.volume == pytest.approx(np.prod(EXTENTS), rel=0.03)
    np.testing.assert_allclose(box.center, T_true[:3, 3], rtol=0, atol=1e-3)
    R = box.T_world_box[:3, :3]
    assert np.linalg.det(R) == pytest.approx(1.0)
    # The recovered axes are the true ones up to sign and permutation.
    alignment = np.abs(T_true[:3, :3].T @ R)
    np.testing.assert_allclose(np.sort(alignment.max(axis=0)), 1.0, rtol=0, atol=1e-4)


@pytest.mark.parametrize("seed", [0, 1])
def test_contains_and_corners_of_recovered_box(seed):
    T_true, pts = known_box(seed)
    box = OrientedBox.from_points(pts)
    rng = np.random.default_rng(100 + seed)
    inside = transform_points(T_true, rng.uniform(-0.49, 0.49, (500, 3)) * EXTENTS)
    assert box.contains(inside).all()
    assert box.contains(pts).all()
    # Push each point 5 mm beyond a random face.
    outside_local = rng.uniform(-0.5, 0.5, (500, 3)) * EXTENTS
    axis = rng.integers(0, 3, 500)
    sign = rng.choice([-1.0, 1.0], 500)
    outside_local[np.arange(500), axis] = sign * (EXTENTS[axis] / 2 + 0.005)
    outside = transform_points(T_true, outside_local)
    assert not box.contains(outside).any()
    assert box.contains(outside, tol=0.006).all()
    # Every corner is a corner of the true box.
    corners_local = transform_points(invert_transform(T_true), box.corners())
    assert corners_local.shape == (8, 3)
    np.testing.assert_allclose(
        np.abs(corners_local), np.tile(EXTENTS / 2, (8, 1)), rtol=0, atol=1e-3
    )


def test_corner_order_is_as_documented():
    R = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix()
    box = OrientedBox(make_transform(R, [1.0, 2.0, 3.0]), [0.2, 0.4, 0.6])
    local = transform_points(invert_transform(box.T_world_box), box.corners())
    expected = np.array([[x, y, z] for z in (-0.3, 0.3) for y in (-0.2, 0.2) for x in (-0.1, 0.1)])
    np.testing.assert_allclose(local, expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(box.half_extents, [0.1, 0.2, 0.3])
    assert box.volume == pytest.approx(0.048)


def test_contains_boundary_and_tolerance():
    box = OrientedBox(np.eye(4), [2.0, 2.0, 2.0])
    pts = np.array([[1.0, 0.0, 0.0], [1.0 + 1e-6, 0.0, 0.0], [0.0, -0.5, 0.99]])
    np.testing.assert_array_equal(box.contains(pts), [True, False, True])
    np.testing.assert_array_equal(box.contains(pts, tol=1e-5), [True, True, True])
    np.testing.assert_array_equal(box.contains(pts, tol=-0.05), [False, False, False])


def test_axis_aligned():
    rng = np.random.default_rng(5)
    pts = rng.uniform([-1, 0, 2], [1, 0.5, 2.2], (200, 3))
    box = OrientedBox.axis_aligned(pts)
    np.testing.assert_array_equal(box.T_world_box[:3, :3], np.eye(3))
    np.testing.assert_allclose(box.extents, np.ptp(pts, axis=0))
    np.testing.assert_allclose(box.center, (pts.min(0) + pts.max(0)) / 2)
    assert box.contains(pts).all()


def test_coplanar_points_give_flat_min_area_rectangle():
    rng = np.random.default_rng(6)
    local = rng.uniform(-0.5, 0.5, (400, 3)) * [0.2, 0.1, 0.0]
    local[:4] = [[-0.1, -0.05, 0], [0.1, -0.05, 0], [-0.1, 0.05, 0], [0.1, 0.05, 0]]
    T = make_transform(Rotation.random(random_state=rng).as_matrix(), [0.3, 0.2, 0.1])
    pts = transform_points(T, local)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        box = OrientedBox.from_points(pts)
    np.testing.assert_allclose(box.extents, [0.0, 0.1, 0.2], rtol=0, atol=1e-9)
    assert box.volume == pytest.approx(0.0, abs=1e-12)
    assert box.contains(pts).all()
    np.testing.assert_allclose(box.center, T[:3, 3], rtol=0, atol=1e-9)
    # The thin axis is the plane normal.
    np.testing.assert_allclose(abs(box.T_world_box[:3, 0] @ T[:3, 2]), 1.0, rtol=0, atol=1e-9)


def test_collinear_points():
    t = np.linspace(0.0, 1.0, 10)[:, None]
    pts = np.array([0.1, 0.2, 0.3]) + t * np.array([1.0, 2.0, 2.0]) / 3.0
    box = OrientedBox.from_points(pts)
    np.testing.assert_allclose(box.extents, [0.0, 0.0, 1.0], rtol=0, atol=1e-12)
    assert box.contains(pts).all()


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (np.zeros((3, 3)), "at least 4 points, got 3"),
        (np.zeros((10, 2)), r"\(10, 2\)"),
        (np.zeros(3), r"\(3,\)"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan]]), "finite"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.inf]]), "finite"),
    ],
)
def test_from_points_bad_input(points, match):
    with pytest.raises(ValueError, match=match):
        OrientedBox.from_points(points)


def test_constructor_validation():
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        OrientedBox(np.eye(3), [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"\(2,\)"):
        OrientedBox(np.eye(4), [1.0, 1.0])
    with pytest.raises(ValueError, match="non-negative"):
        OrientedBox(np.eye(4), [1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        OrientedBox(np.eye(4), [1.0, 1.0, 1.0]).contains(np.zeros((4, 2)))


def test_upright_box_keeps_the_vertical_axis():
    rng = np.random.default_rng(0)
    # A 21 x 6 x 16 cm box standing, yawed 30 degrees, its points a little noisy.
    half = np.array([0.105, 0.03, 0.08])
    pts = rng.uniform(-half, half, (4000, 3))
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    pts = pts @ R.T + rng.normal(0, 0.002, pts.shape)
    box = OrientedBox.upright(pts)
    vertical = np.argmax(np.abs(box.T_world_box[2, :3]))
    assert abs(box.T_world_box[2, vertical]) == pytest.approx(1.0)
    assert box.extents[vertical] == pytest.approx(0.16, abs=0.01)
    np.testing.assert_allclose(np.sort(box.extents), [0.06, 0.16, 0.21], atol=0.012)
    with pytest.raises(ValueError, match="up"):
        OrientedBox.upright(pts, up=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="at least 3"):
        OrientedBox.upright(pts[:2])
