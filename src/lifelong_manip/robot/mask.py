"""The robot's own depth image and pixel mask, rasterised from its link meshes.

A z-buffered triangle rasteriser (a numba kernel, one thread): every link's
collision mesh is placed by forward kinematics, projected through the camera
model and drawn as its nearest depth per pixel. The collision meshes are the
links' convex shells, slightly larger than the visual meshes, which is what a
mask wants; a small dilation covers calibration error and depth edges.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["rasterize_depth"]


@nb.njit(cache=True)
def _raster(verts_cam, faces, fx, fy, cx, cy, near, depth):
    h, w = depth.shape
    n_f = faces.shape[0]
    for f in range(n_f):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        za, zb, zc = verts_cam[a, 2], verts_cam[b, 2], verts_cam[c, 2]
        if za < near or zb < near or zc < near:
            continue
        ua = fx * verts_cam[a, 0] / za + cx
        va = fy * verts_cam[a, 1] / za + cy
        ub = fx * verts_cam[b, 0] / zb + cx
        vb = fy * verts_cam[b, 1] / zb + cy
        uc = fx * verts_cam[c, 0] / zc + cx
        vc = fy * verts_cam[c, 1] / zc + cy
        area = (ub - ua) * (vc - va) - (vb - va) * (uc - ua)
        if area == 0.0:
            continue
        u0 = max(int(np.floor(min(ua, min(ub, uc)))), 0)
        u1 = min(int(np.ceil(max(ua, max(ub, uc)))), w - 1)
        v0 = max(int(np.floor(min(va, min(vb, vc)))), 0)
        v1 = min(int(np.ceil(max(va, max(vb, vc)))), h - 1)
        if u0 > u1 or v0 > v1:
            continue
        inv_area = 1.0 / area
        iza, izb, izc = 1.0 / za, 1.0 / zb, 1.0 / zc
        for v in range(v0, v1 + 1):
            py = v + 0.5
            for u in range(u0, u1 + 1):
                px = u + 0.5
                w0 = ((ub - px) * (vc - py) - (vb - py) * (uc - px)) * inv_area
                w1 = ((uc - px) * (va - py) - (vc - py) * (ua - px)) * inv_area
                w2 = 1.0 - w0 - w1
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                z = 1.0 / (w0 * iza + w1 * izb + w2 * izc)
                d = depth[v, u]
                if d == 0.0 or z < d:
                    depth[v, u] = z
    return depth


def rasterize_depth(
    vertices_cam: np.ndarray,
    faces: np.ndarray,
    K: np.ndarray,
    shape: tuple[int, int],
    near: float = 0.02,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Nearest depth of a triangle mesh per pixel.

    Parameters
    ----------
    vertices_cam : (n, 3) float64
        Vertices in the camera frame (OpenCV axes, metres).
    faces : (m, 3) int64
        Triangles (either winding: both sides are drawn).
    K : (3, 3) float
        Intrinsics.
    shape : (H, W)
    near : float
        Triangles with a vertex nearer than this are skipped (m).
    out : (H, W) float32, optional
        Depth image to draw into (0 = empty); drawn onto, not cleared.

    Returns
    -------
    (H, W) float32
        Depth along the optical axis (m), 0 where nothing was drawn.
    """
    v = np.ascontiguousarray(vertices_cam, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices_cam must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape (m, 3), got {f.shape}")
    if out is None:
        out = np.zeros(shape, dtype=np.float32)
    elif out.shape != tuple(shape) or out.dtype != np.float32:
        raise ValueError(
            f"out must be float32 of shape {tuple(shape)}, got {out.dtype} {out.shape}"
        )
    return _raster(v, f, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), near, out)
