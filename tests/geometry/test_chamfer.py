import numpy as np
import pytest

from lifelong_manip.geometry.chamfer import (
    chamfer_one_sided,
    chamfer_symmetric,
    nearest_distances,
)


def sphere(rng, radius, n):
    v = rng.standard_normal((n, 3))
    return radius * v / np.linalg.norm(v, axis=1, keepdims=True)


def test_concentric_spheres():
    rng = np.random.default_rng(0)
    r1, r2 = 0.10, 0.12
    inner, outer = sphere(rng, r1, 20000), sphere(rng, r2, 20000)
    assert chamfer_one_sided(inner, outer) == pytest.approx(r2 - r1, abs=5e-4)
    assert chamfer_one_sided(outer, inner) == pytest.approx(r2 - r1, abs=5e-4)
    assert chamfer_symmetric(inner, outer) == pytest.approx(r2 - r1, abs=5e-4)
    # Every nearest distance is at least the radial gap.
    assert nearest_distances(inner, outer).min() >= (r2 - r1) - 1e-12


def test_identical_clouds_are_zero():
    pts = np.random.default_rng(1).uniform(-1, 1, (1000, 3))
    assert chamfer_one_sided(pts, pts) == 0.0
    assert chamfer_symmetric(pts, pts) == 0.0


def test_translated_cloud_is_at_most_the_shift():
    pts = np.random.default_rng(2).uniform(-1, 1, (5000, 3))
    shifted = pts + [0.01, 0.0, 0.0]
    d = nearest_distances(pts, shifted)
    assert d.shape == (5000,)
    assert np.all(d <= 0.01 + 1e-12)
    assert 0.0 < chamfer_symmetric(pts, shifted) <= 0.01 + 1e-12


def test_translated_sparse_grid_is_exactly_the_shift():
    g = np.arange(10) * 0.05
    grid = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3)
    shifted = grid + [0.01, 0.0, 0.0]
    assert chamfer_one_sided(grid, shifted) == pytest.approx(0.01, abs=1e-12)
    assert chamfer_symmetric(grid, shifted) == pytest.approx(0.01, abs=1e-12)


def test_distances_are_unsquared():
    P = np.array([[0.0, 0.0, 0.0]])
    Q = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])
    assert chamfer_one_sided(P, Q) == pytest.approx(2.0)
    np.testing.assert_allclose(nearest_distances(Q, P), [5.0, 2.0])
    assert chamfer_symmetric(P, Q) == pytest.approx(0.5 * (2.0 + 3.5))


def test_one_sided_is_asymmetric_for_a_subset():
    rng = np.random.default_rng(3)
    full = rng.uniform(-0.1, 0.1, (2000, 3))
    part = full[full[:, 0] < 0]  # a reconstruction missing half the object
    assert chamfer_one_sided(part, full) == 0.0
    missing = chamfer_one_sided(full, part)
    assert missing > 0.01
    assert chamfer_symmetric(full, part) == pytest.approx(0.5 * missing)


@pytest.mark.parametrize("func", [nearest_distances, chamfer_one_sided, chamfer_symmetric])
def test_bad_input(func):
    ok = np.zeros((4, 3))
    with pytest.raises(ValueError, match="empty"):
        func(np.zeros((0, 3)), ok)
    with pytest.raises(ValueError, match="empty"):
        func(ok, np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        func(ok, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="finite"):
        func(np.full((2, 3), np.nan), ok)
