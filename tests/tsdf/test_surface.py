"""Zero crossings of TSDF grids (numba) against analytic surfaces."""

import numpy as np
import pytest

from lifelong_manip.tsdf.surface import zero_crossings


def test_plane_crossings_are_exact_and_coloured_by_the_nearer_voxel():
    shape = (6, 5, 4)
    i = np.arange(shape[0], dtype=np.float32)[:, None, None]
    tsdf = np.broadcast_to(2.3 - i, shape).astype(np.float32)  # surface at x = 2.3
    weight = np.ones(shape, np.float32)
    color = np.zeros((*shape, 3), np.uint8)
    color[2] = (10, 20, 30)
    color[3] = (200, 100, 50)
    grid, colors = zero_crossings(tsdf, weight, color, truncation=3.0)
    assert grid.shape == (shape[1] * shape[2], 3)
    np.testing.assert_allclose(grid[:, 0], 2.3, atol=1e-6)
    np.testing.assert_array_equal(colors, np.tile([10, 20, 30], (len(grid), 1)))
    # Unobserved or truncated neighbours give no crossing.
    weight[3] = 0.0
    assert len(zero_crossings(tsdf, weight, color, 3.0)[0]) == 0
    weight[3] = 1.0
    assert len(zero_crossings(tsdf, weight, color, 0.5)[0]) == 0


def test_sphere_crossings_lie_on_the_sphere():
    n, r = 24, 8.3
    idx = np.indices((n, n, n)).astype(np.float32) - (n - 1) / 2
    tsdf = (np.linalg.norm(idx, axis=0) - r).clip(-3, 3).astype(np.float32)
    grid, _ = zero_crossings(tsdf, np.ones_like(tsdf), np.zeros((n, n, n, 3), np.uint8), 3.0)
    radius = np.linalg.norm(grid - (n - 1) / 2, axis=1)
    assert len(grid) > 500
    assert np.abs(radius - r).max() < 0.05


def test_shapes_are_checked():
    with pytest.raises(ValueError, match=r"color \(nx, ny, nz, 3\)"):
        zero_crossings(np.zeros((3, 3, 3)), np.zeros((3, 3, 3)), np.zeros((3, 3, 3)), 1.0)
