"""The vector z-buffer intrinsics against plain numpy."""

import numba
import numpy as np
import pytest

from lifelong_manip.tsdf.zbuffer import FAR, drain_depth8, row_min8, splat_min4x4, store_fence

W = 11  # image row length
H = 7


@numba.njit
def _splat(buf, start, z0, g_c, g_r, n_c, n_r):
    splat_min4x4(
        buf,
        numba.uint64(start),
        numba.uint64(W),
        np.float32(z0),
        np.float32(g_c),
        np.float32(g_r),
        np.float32(n_c),
        np.float32(n_r),
    )


@numba.njit
def _row(buf, start, z0, g_c, count):
    row_min8(buf, numba.uint64(start), np.float32(z0), np.float32(g_c), count)


@numba.njit
def _drain(dst, src, empty):
    for k in range(dst.size // 8):
        q = numba.uint64(8 * k)
        drain_depth8(dst, q, src, q, np.float32(empty))
    store_fence()


def _image(rng):
    """An H x W image of depths in [1, 2] with slack for a splat's unused rows."""
    buf = np.full(H * W + 3 * W + 8, FAR, np.float32)
    buf[: H * W] = rng.uniform(1.0, 2.0, H * W).astype(np.float32)
    return buf


@pytest.mark.parametrize("n_c", [0, 1, 2, 3, 4])
@pytest.mark.parametrize("n_r", [0, 1, 2, 3, 4])
def test_splat_min4x4_writes_exactly_its_rectangle(n_c, n_r):
    if n_r == 0:
        n_c = 0  # the intrinsic's contract: an empty splat has no columns either
    rng = np.random.default_rng(10 * n_c + n_r)
    buf = _image(rng)
    r0, c0 = 2, 5
    z0, g_c, g_r = 1.5, -0.1, 0.05
    expected = buf.copy()
    for dr in range(n_r):
        for dc in range(n_c):
            q = (r0 + dr) * W + c0 + dc
            depth = np.float32(np.float32(z0 + dc * np.float32(g_c)) + dr * np.float32(g_r))
            expected[q] = min(expected[q], depth)
    _splat(buf, r0 * W + c0, z0, g_c, g_r, n_c, n_r)
    np.testing.assert_allclose(buf, expected, rtol=1e-6, atol=0)
    if n_c * n_r == 0:
        np.testing.assert_array_equal(buf, expected)  # nothing drawn, nothing touched


def test_splat_min4x4_keeps_nearer_pixels():
    buf = np.full(H * W + 3 * W + 8, 0.5, np.float32)
    _splat(buf, 0, 1.0, 0.0, 0.0, 4, 4)
    assert np.all(buf == 0.5)
    _splat(buf, 0, 0.25, 0.0, 0.0, 4, 4)
    assert np.count_nonzero(buf == 0.25) == 16


@pytest.mark.parametrize("count", range(9))
def test_row_min8_writes_count_lanes(count):
    rng = np.random.default_rng(count)
    buf = _image(rng)
    expected = buf.copy()
    depths = (np.float32(1.2) + np.arange(8, dtype=np.float32) * np.float32(0.1))[:count]
    expected[3 : 3 + count] = np.minimum(expected[3 : 3 + count], depths)
    _row(buf, 3, 1.2, 0.1, count)
    np.testing.assert_allclose(buf, expected, rtol=1e-6, atol=0)


def test_drain_depth8_moves_depths_and_empties_the_scratch():
    rng = np.random.default_rng(3)
    src = np.where(rng.random(64) < 0.5, rng.uniform(0.2, 3.0, 64), FAR).astype(np.float32)
    expected = np.where(src < 5e8, src, 0.0)
    raw = np.full(64 + 8, -1.0, np.float32)
    offset = (-raw.ctypes.data % 32) // 4  # the intrinsic needs a 32-byte aligned target
    dst = raw[offset : offset + 64]
    _drain(dst, src, 5e8)
    np.testing.assert_array_equal(dst, expected)
    assert np.all(src == FAR)
