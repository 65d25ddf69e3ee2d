"""Numba kernel that ray-marches a TSDF volume: the reference depth renderer.

The public entry point is :func:`lifelong_manip.tsdf.render.raycast_depth`, which
validates its inputs and calls :func:`raycast_kernel`. The kernel works in
float64 and favours correctness over speed: every ray is sampled at a fixed step
of half a voxel, and a surface is only reported between two samples whose eight
trilinear-interpolation voxels are all observed (weight > 0).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["raycast_kernel"]


@njit(cache=True, fastmath=False)
def _sample(tsdf, weight, gx, gy, gz):
    """Trilinear TSDF value at fractional voxel coordinates ``(gx, gy, gz)`` (numba).

    Returns ``(value, ok)``; ``ok`` is False when the point is outside the grid of
    voxel centres or one of the eight surrounding voxels was never observed.
    """
    nx, ny, nz = tsdf.shape
    i = int(math.floor(gx))
    j = int(math.floor(gy))
    k = int(math.floor(gz))
    if i < 0 or j < 0 or k < 0 or i >= nx - 1 or j >= ny - 1 or k >= nz - 1:
        return 0.0, False
    fx = gx - i
    fy = gy - j
    fz = gz - k
    value = 0.0
    for di in range(2):
        wx = fx if di else 1.0 - fx
        for dj in range(2):
            wy = fy if dj else 1.0 - fy
            for dk in range(2):
                if weight[i + di, j + dj, k + dk] <= 0.0:
                    return 0.0, False
                wz = fz if dk else 1.0 - fz
                value += wx * wy * wz * tsdf[i + di, j + dj, k + dk]
    return value, True


@njit(cache=True, fastmath=False)
def _slab(o, d, lo, hi):
    """Ray parameters ``(t_enter, t_exit)`` of ``o + t d`` in the box ``[lo, hi]`` (numba)."""
    t0 = -np.inf
    t1 = np.inf
    for a in range(3):
        if abs(d[a]) < 1e-15:
            if o[a] < lo[a] or o[a] > hi[a]:
                return 1.0, 0.0
            continue
        ta = (lo[a] - o[a]) / d[a]
        tb = (hi[a] - o[a]) / d[a]
        if ta > tb:
            ta, tb = tb, ta
        t0 = max(t0, ta)
        t1 = min(t1, tb)
    return t0, t1


@njit(cache=True, fastmath=False)
def _march(tsdf, weight, o, d, t_start, t_end, step, trunc):
    """First ``+`` to ``-`` zero crossing of the TSDF along ``o + t d`` (numba).

    ``o`` and ``d`` are in voxel coordinates, ``t`` is the camera-frame depth. Returns
    the linearly refined ``t`` of the crossing, or 0 if there is none.
    """
    prev_ok = False
    prev_t = 0.0
    prev_f = 0.0
    n_steps = int(math.ceil((t_end - t_start) / step)) + 1
    for s in range(n_steps):
        t = min(t_start + s * step, t_end)
        f, ok = _sample(tsdf, weight, o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2])
        # Saturated values (|f| = truncation) are no evidence of a nearby surface.
        ok = ok and abs(f) < trunc
        if ok and prev_ok and prev_f > 0.0 and f <= 0.0:
            return prev_t + (t - prev_t) * prev_f / (prev_f - f)
        prev_ok = ok
        prev_t = t
        prev_f = f
    return 0.0


@njit(parallel=True, cache=True, fastmath=False)
def raycast_kernel(
    tsdf, weight, origin, voxel_size, trunc, Ts, fx, fy, cx, cy, col_lo, col_hi, row_lo, row_hi, out
):
    """Ray-march every RoI pixel of every pose (numba, parallel over pose x row).

    Parameters
    ----------
    tsdf, weight : (nx, ny, nz) float32
        The volume's arrays.
    origin : (3,) float64
        Object-frame centre of voxel ``(0, 0, 0)``.
    voxel_size, trunc : float
        Voxel edge and truncation distance, metres.
    Ts : (P, 4, 4) float64
        ``T_cam_obj`` of every pose.
    fx, fy, cx, cy : float
        Intrinsics with the principal point already shifted into the RoI.
    col_lo, col_hi, row_lo, row_hi : int
        Output pixels ``[row_lo, row_hi) x [col_lo, col_hi)`` lie in the image; the
        others stay 0.
    out : (P, h, w) float32
        Zero-filled output, depth along the optical axis in metres.
    """
    n_poses = Ts.shape[0]
    n_rows = row_hi - row_lo
    inv_vs = 1.0 / voxel_size
    lo = np.zeros(3)
    hi = np.empty(3)
    for a in range(3):
        hi[a] = tsdf.shape[a] - 1.0
    for job in prange(n_poses * n_rows):
        p = job // n_rows
        row = row_lo + job % n_rows
        R = Ts[p, :3, :3]
        t = Ts[p, :3, 3]
        # Camera centre in voxel coordinates: R^T (0 - t), then object -> voxel.
        o = np.empty(3)
        d = np.empty(3)
        for a in range(3):
            o[a] = -(R[0, a] * t[0] + R[1, a] * t[1] + R[2, a] * t[2])
            o[a] = (o[a] - origin[a]) * inv_vs
        qy = (row - cy) / fy
        for col in range(col_lo, col_hi):
            qx = (col - cx) / fx
            # Ray with unit z in the camera frame, so that the parameter is the depth.
            for a in range(3):
                d[a] = (R[0, a] * qx + R[1, a] * qy + R[2, a]) * inv_vs
            t0, t1 = _slab(o, d, lo, hi)
            t0 = max(t0, 1e-6)
            if t0 >= t1:
                continue
            # Half a voxel along the ray, expressed in depth units.
            step = 0.5 / math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            out[p, row, col] = _march(tsdf, weight, o, d, t0, t1, step, trunc)
