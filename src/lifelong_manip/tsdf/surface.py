"""Zero crossings of a TSDF grid: the observed surface S as points (numba).

A crossing lies between two voxels that are neighbours along x, y or z, both
observed (weight > 0), both inside the truncation band (``|d| < truncation``)
and of opposite sign (``d > 0`` against ``d <= 0``). Its position is the linear
interpolation of the two values. This is what
:meth:`lifelong_manip.tsdf.TSDFVolume.surface_points` returns, found in two
parallel passes over x-slices (count, then fill) so that nothing is allocated per
crossing.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["zero_crossings"]


def zero_crossings(
    tsdf: np.ndarray, weight: np.ndarray, color: np.ndarray, truncation: float
) -> tuple[np.ndarray, np.ndarray]:
    """Zero crossings of a TSDF grid (numba, parallel over x-slices).

    Parameters
    ----------
    tsdf, weight : (nx, ny, nz) float32
        Signed distances and observation weights.
    color : (nx, ny, nz, 3) uint8
        Voxel colours.
    truncation : float
        The band ``|d| < truncation`` in which values are distances.

    Returns
    -------
    grid : (n, 3) float64
        Crossings in voxel coordinates (voxel ``(i, j, k)`` at ``(i, j, k)``),
        ordered by the lower voxel (C order), then by axis.
    colors : (n, 3) uint8
        Colour of the voxel nearer to each crossing.
    """
    tsdf = np.ascontiguousarray(tsdf, dtype=np.float32)
    weight = np.ascontiguousarray(weight, dtype=np.float32)
    color = np.ascontiguousarray(color, dtype=np.uint8)
    if tsdf.ndim != 3 or weight.shape != tsdf.shape or color.shape != (*tsdf.shape, 3):
        raise ValueError(
            f"tsdf, weight must be (nx, ny, nz) and color (nx, ny, nz, 3), got "
            f"{tsdf.shape}, {weight.shape}, {color.shape}"
        )
    trunc = np.float32(truncation)
    counts = _count(tsdf, weight, trunc)
    offsets = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    grid = np.empty((offsets[-1], 3), dtype=np.float64)
    colors = np.empty((offsets[-1], 3), dtype=np.uint8)
    _fill(tsdf, weight, color, trunc, offsets, grid, colors)
    return grid, colors


@nb.njit(cache=True, inline="always")
def _in_band(d, w, trunc):
    return w > 0 and abs(d) < trunc


@nb.njit(parallel=True, cache=True)
def _count(tsdf, weight, trunc):
    nx, ny, nz = tsdf.shape
    counts = np.zeros(nx, dtype=np.int64)
    for i in nb.prange(nx):
        n = 0
        for j in range(ny):
            for k in range(nz):
                d = tsdf[i, j, k]
                if not _in_band(d, weight[i, j, k], trunc):
                    continue
                if i + 1 < nx and _in_band(tsdf[i + 1, j, k], weight[i + 1, j, k], trunc):
                    n += (d > 0) != (tsdf[i + 1, j, k] > 0)
                if j + 1 < ny and _in_band(tsdf[i, j + 1, k], weight[i, j + 1, k], trunc):
                    n += (d > 0) != (tsdf[i, j + 1, k] > 0)
                if k + 1 < nz and _in_band(tsdf[i, j, k + 1], weight[i, j, k + 1], trunc):
                    n += (d > 0) != (tsdf[i, j, k + 1] > 0)
        counts[i] = n
    return counts


@nb.njit(cache=True, inline="always")
def _emit(grid, colors, q, i, j, k, axis, da, db, ca, cb):
    t = da / (da - db)
    grid[q, 0], grid[q, 1], grid[q, 2] = i, j, k
    grid[q, axis] += t
    for c in range(3):
        colors[q, c] = ca[c] if t < 0.5 else cb[c]


@nb.njit(parallel=True, cache=True)
def _fill(tsdf, weight, color, trunc, offsets, grid, colors):
    nx, ny, nz = tsdf.shape
    for i in nb.prange(nx):
        q = offsets[i]
        for j in range(ny):
            for k in range(nz):
                d = tsdf[i, j, k]
                if not _in_band(d, weight[i, j, k], trunc):
                    continue
                da = np.float64(d)
                if i + 1 < nx and _in_band(tsdf[i + 1, j, k], weight[i + 1, j, k], trunc):
                    if (d > 0) != (tsdf[i + 1, j, k] > 0):
                        db = np.float64(tsdf[i + 1, j, k])
                        _emit(
                            grid, colors, q, i, j, k, 0, da, db, color[i, j, k], color[i + 1, j, k]
                        )
                        q += 1
                if j + 1 < ny and _in_band(tsdf[i, j + 1, k], weight[i, j + 1, k], trunc):
                    if (d > 0) != (tsdf[i, j + 1, k] > 0):
                        db = np.float64(tsdf[i, j + 1, k])
                        _emit(
                            grid, colors, q, i, j, k, 1, da, db, color[i, j, k], color[i, j + 1, k]
                        )
                        q += 1
                if k + 1 < nz and _in_band(tsdf[i, j, k + 1], weight[i, j, k + 1], trunc):
                    if (d > 0) != (tsdf[i, j, k + 1] > 0):
                        db = np.float64(tsdf[i, j, k + 1])
                        _emit(
                            grid, colors, q, i, j, k, 2, da, db, color[i, j, k], color[i, j, k + 1]
                        )
                        q += 1
