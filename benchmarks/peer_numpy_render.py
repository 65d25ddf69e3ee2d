"""The benchmark peer: a straightforward vectorised numpy renderer and scorer.

For every particle, transform the model's surface points, project them to the
RoI and keep the nearest depth per pixel (``np.minimum.at``), then count the
pixel inliers. One point per pixel, no splat footprint: the simplest correct
z-buffer. Used only by ``bench_pose.py`` to compare one iteration of Algorithm 1.
"""

from __future__ import annotations

import numpy as np


def render_and_score(points, Ts_cam_obj, K, roi, observed, threshold, chunk=64):
    """Pixel inliers ``(P,)`` of ``points (n, 3)`` rendered at ``Ts_cam_obj (P, 4, 4)``."""
    x0, y0, w, h = roi
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    P = len(Ts_cam_obj)
    scores = np.zeros(P, dtype=np.int64)
    obs = observed.reshape(-1)
    for start in range(0, P, chunk):
        Ts = Ts_cam_obj[start : start + chunk]
        cam = np.einsum("pij,nj->pni", Ts[:, :3, :3], points) + Ts[:, None, :3, 3]
        z = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.round(fx * cam[..., 0] / z + cx - x0).astype(np.int64)
            v = np.round(fy * cam[..., 1] / z + cy - y0).astype(np.int64)
        ok = (z > 1e-3) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        p_idx = np.broadcast_to(np.arange(len(Ts))[:, None], z.shape)[ok]
        flat = p_idx * (w * h) + v[ok] * w + u[ok]
        zbuf = np.full(len(Ts) * w * h, np.inf)
        np.minimum.at(zbuf, flat, z[ok])
        zbuf = zbuf.reshape(len(Ts), h * w)
        drawn = np.isfinite(zbuf)
        inlier = drawn & (obs[None] > 0) & (np.abs(zbuf - obs[None]) < threshold)
        scores[start : start + chunk] = inlier.sum(axis=1)
    return scores
