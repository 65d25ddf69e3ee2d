"""The benchmark's numpy peer: render and score many poses as fast as numpy allows.

For every pose, the model's surface points are transformed (float32, one batched
matrix product), points facing away from the camera are culled (the same test as
ours: ``normal . (eye - point) >= 0``), the rest are projected to the RoI and
each covers a ``k x k`` pixel footprint (``k`` from the point spacing and its
depth, as our splats do, or 1); a z-buffer keeps the nearest depth per pixel
(``np.minimum.at`` into a float32 buffer, or by sorting one int64 key per drawn
pixel); the pixel inliers are counted per pose. Poses are processed in chunks
on a thread pool (numpy's sort, products and reductions release the GIL).

Used only by ``bench_pose.py``, which times it against ours on the same poses,
model and RoI.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

_Z_STEPS = 20_000.0  # depth quantisation of the sort key: 0.05 mm
_Z_BITS = 21  # depths up to 2**21 / 20000 = 104 m


def render_and_score(
    points: np.ndarray,
    normals: np.ndarray,
    Ts_cam_obj: np.ndarray,
    K: np.ndarray,
    roi: tuple[int, int, int, int],
    observed: np.ndarray,
    threshold: float,
    spacing: float = 0.0,
    chunk: int = 16,
    threads: int | None = None,
    zbuffer: str = "at",
) -> np.ndarray:
    """Pixel inliers ``(P,)`` of a point model rendered at ``P`` poses (numpy, threaded).

    Parameters
    ----------
    points, normals : (n, 3) float
        Surface points (m) and unit outward normals, object frame.
    Ts_cam_obj : (P, 4, 4) float
        Poses of the object in the camera frame.
    K : (3, 3) float
        Full-image intrinsics.
    roi : (x0, y0, w, h) int
        The window scored, full-image pixels.
    observed : (h, w) float
        Observed object depth in the RoI (m), 0 = none.
    threshold : float
        Inlier threshold on ``|rendered - observed|`` (m).
    spacing : float
        Point spacing (m); each point covers ``ceil(fx spacing / z)`` pixels square
        (at most 4). 0 draws one pixel per point.
    chunk : int
        Poses per task.
    threads : int, optional
        Worker threads; default the CPU count.
    zbuffer : {"at", "sort"}
        Nearest depth per pixel by ``np.minimum.at`` into a float32 buffer per
        chunk (numpy 2's buffered ``ufunc.at``), or by sorting int64 keys (pixel
        index high, depth in 0.05 mm steps low) and taking the first of each run.

    Returns
    -------
    (P,) int64
    """
    points = np.ascontiguousarray(points, dtype=np.float32)
    normals = np.ascontiguousarray(normals, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3 or normals.shape != points.shape:
        raise ValueError(
            f"points and normals must both have shape (n, 3), got {points.shape}, {normals.shape}"
        )
    Ts = np.asarray(Ts_cam_obj, dtype=np.float32).reshape(-1, 4, 4)
    x0, y0, w, h = roi
    obs = np.ascontiguousarray(observed, dtype=np.float32).reshape(-1)
    if obs.size != w * h:
        raise ValueError(f"observed must have the RoI's {h * w} pixels, got {obs.size}")
    nd = np.einsum("ij,ij->i", normals, points)  # n . p, for the facing test
    intr = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]) - x0, float(K[1, 2]) - y0)
    if zbuffer not in ("at", "sort"):
        raise ValueError(f"zbuffer must be 'at' or 'sort', got {zbuffer!r}")
    starts = range(0, len(Ts), chunk)

    def task(start: int) -> np.ndarray:
        return _chunk(
            points,
            normals,
            nd,
            Ts[start : start + chunk],
            intr,
            w,
            h,
            obs,
            threshold,
            spacing,
            zbuffer,
        )

    with ThreadPoolExecutor(threads or os.cpu_count() or 1) as pool:
        parts = list(pool.map(task, starts))
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


def _chunk(points, normals, nd, Ts, intr, w, h, obs, threshold, spacing, zbuffer) -> np.ndarray:
    fx, fy, cx, cy = intr
    P = len(Ts)
    R, t = Ts[:, :3, :3], Ts[:, :3, 3]
    eye = -np.einsum("pji,pj->pi", R, t)  # camera centre in the object frame, (P, 3)
    facing = eye @ normals.T >= nd  # (P, n)
    cam = points @ R.transpose(0, 2, 1) + t[:, None, :]  # (P, n, 3)
    z = cam[..., 2]
    keep = facing & (z > 1e-3)
    p_idx, i_idx = np.nonzero(keep)
    z = z[p_idx, i_idx]
    inv = 1.0 / z
    u = cam[p_idx, i_idx, 0] * inv * fx + cx
    v = cam[p_idx, i_idx, 1] * inv * fy + cy
    if spacing > 0:
        k = np.clip(np.ceil(fx * spacing * inv), 1, 4).astype(np.int32)
        u0 = np.floor(u - 0.5 * (k - 1) + 0.5).astype(np.int32)
        v0 = np.floor(v - 0.5 * (k - 1) + 0.5).astype(np.int32)
        us, vs, zs, ps = [], [], [], []
        for size in range(1, 5):  # one broadcast per footprint size
            m = k == size
            if not m.any():
                continue
            dy, dx = (g.reshape(-1).astype(np.int32) for g in np.mgrid[:size, :size])
            us.append((u0[m, None] + dx).reshape(-1))
            vs.append((v0[m, None] + dy).reshape(-1))
            zs.append(np.repeat(z[m], size * size))
            ps.append(np.repeat(p_idx[m], size * size))
        u, v, z, p_idx = (np.concatenate(a) for a in (us, vs, zs, ps))
    else:
        u = np.floor(u + 0.5).astype(np.int32)
        v = np.floor(v + 0.5).astype(np.int32)
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    flat = (p_idx[ok].astype(np.int64) * h + v[ok]) * w + u[ok]
    if zbuffer == "at":
        zbuf = np.full(P * w * h, np.inf, dtype=np.float32)
        np.minimum.at(zbuf, flat, z[ok])
        zbuf = zbuf.reshape(P, w * h)
        inlier = (obs > 0) & (np.abs(zbuf - obs) < threshold)
        return np.count_nonzero(inlier, axis=1).astype(np.int64)
    key = (flat << _Z_BITS) | np.minimum((z[ok] * _Z_STEPS).astype(np.int64), (1 << _Z_BITS) - 1)
    key.sort()
    flat = key >> _Z_BITS
    first = np.empty(len(flat), dtype=bool)
    first[:1] = True
    np.not_equal(flat[1:], flat[:-1], out=first[1:])
    flat = flat[first]
    depth = (key[first] & ((1 << _Z_BITS) - 1)).astype(np.float32) / _Z_STEPS
    o = obs[flat % (w * h)]
    inlier = (o > 0) & (np.abs(depth - o) < threshold)
    return np.bincount(flat[inlier] // (w * h), minlength=P).astype(np.int64)
