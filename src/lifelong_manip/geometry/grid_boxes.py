"""Which cells of a regular grid, or pixels of a depth image, lie in any of a set of oriented boxes.

Numba kernels. The grid's is used to take space where an object cannot be (the
static cell's boxes, the outside of the objects' area) out of an object model's
unseen volume, for the millions of voxels of a 1 mm TSDF in a fraction of a
second; the depth image's to tell which pixels of every tracked frame see the
static cell (:meth:`lifelong_manip.robot.StaticCell.pixel_mask`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numba as nb
import numpy as np

__all__ = ["depth_pixels_in_boxes", "grid_cells_in_boxes"]


@nb.njit(cache=True, inline="always")
def _in_any(wx, wy, wz, box_R, box_t, box_h) -> bool:  # pragma: no cover
    for b in range(box_R.shape[0]):
        dx, dy, dz = wx - box_t[b, 0], wy - box_t[b, 1], wz - box_t[b, 2]
        inside = True
        for a in range(3):
            local = box_R[b, 0, a] * dx + box_R[b, 1, a] * dy + box_R[b, 2, a] * dz
            if abs(local) > box_h[b, a]:
                inside = False
                break
        if inside:
            return True
    return False


@nb.njit(parallel=True, cache=True)
def _kernel(candidates, origin, spacing, R, t, box_R, box_t, box_h, out):  # pragma: no cover
    nx, ny, nz = candidates.shape
    for i in nb.prange(nx):
        x = origin[0] + spacing * i
        for j in range(ny):
            y = origin[1] + spacing * j
            for k in range(nz):
                if not candidates[i, j, k]:
                    continue
                z = origin[2] + spacing * k
                wx = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
                wy = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
                wz = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
                out[i, j, k] = _in_any(wx, wy, wz, box_R, box_t, box_h)


@nb.njit(parallel=True, cache=True)
def _depth_kernel(depth, fx, fy, cx, cy, R, t, box_R, box_t, box_h, out):  # pragma: no cover
    height, width = depth.shape
    for v in nb.prange(height):
        for u in range(width):
            z = depth[v, u]
            if not z > 0:  # 0 and NaN: invalid
                continue
            x = (u - cx) / fx * z
            y = (v - cy) / fy * z
            wx = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
            wy = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
            wz = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
            out[v, u] = _in_any(wx, wy, wz, box_R, box_t, box_h)


def grid_cells_in_boxes(
    candidates: np.ndarray,
    origin: np.ndarray,
    spacing: float,
    T_world_grid: np.ndarray,
    boxes: Sequence[tuple[np.ndarray, np.ndarray]],
) -> np.ndarray:
    """Cells of a grid whose centres lie in any box.

    Parameters
    ----------
    candidates : (nx, ny, nz) bool
        Only these cells are tested (the others come back False).
    origin : (3,) float
        Centre of cell ``(0, 0, 0)`` in the grid's frame (m).
    spacing : float
        Cell edge (m).
    T_world_grid : (4, 4) float
        Pose of the grid's frame in the world.
    boxes : sequence of (T_world_box (4, 4), half_extents (3,))
        Oriented boxes in the world frame.

    Returns
    -------
    (nx, ny, nz) bool
    """
    candidates = np.ascontiguousarray(candidates, dtype=np.bool_)
    if candidates.ndim != 3:
        raise ValueError(f"candidates must be a 3-D bool grid, got shape {candidates.shape}")
    out = np.zeros(candidates.shape, dtype=np.bool_)
    if not boxes:
        return out
    T = np.asarray(T_world_grid, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_world_grid must have shape (4, 4), got {T.shape}")
    _kernel(
        candidates, np.asarray(origin, dtype=np.float64), float(spacing), *_frames(T, boxes), out
    )
    return out


def depth_pixels_in_boxes(
    depth: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    boxes: Sequence[tuple[np.ndarray, np.ndarray]],
) -> np.ndarray:
    """Pixels of a depth image whose points lie in any box.

    Parameters
    ----------
    depth : (H, W) float
        Depth along the optical axis (m); 0 or NaN is invalid (never inside).
    K : (3, 3) float
        Pinhole intrinsics.
    T_world_cam : (4, 4) float
        The camera's pose (OpenCV optical frame: x right, y down, z forward).
    boxes : sequence of (T_world_box (4, 4), half_extents (3,))
        Oriented boxes in the world frame.

    Returns
    -------
    (H, W) bool
    """
    depth = np.ascontiguousarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image, got shape {depth.shape}")
    out = np.zeros(depth.shape, dtype=np.bool_)
    if not boxes:
        return out
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    if K.shape != (3, 3) or T.shape != (4, 4):
        raise ValueError(f"K must be (3, 3) and T_world_cam (4, 4), got {K.shape} and {T.shape}")
    _depth_kernel(depth, K[0, 0], K[1, 1], K[0, 2], K[1, 2], *_frames(T, boxes), out)
    return out


def _frames(T: np.ndarray, boxes) -> tuple[np.ndarray, ...]:
    """What the kernels take: ``T``'s rotation and translation, the boxes' too, their halves.

    Contiguous ``R (3, 3)``, ``t (3,)``, ``box_R (n, 3, 3)``, ``box_t (n, 3)``, ``box_h (n, 3)``.
    """
    box_T = np.array([np.asarray(b[0], dtype=np.float64) for b in boxes])
    box_h = np.array([np.asarray(b[1], dtype=np.float64) for b in boxes])
    if box_T.shape[1:] != (4, 4) or box_h.shape[1:] != (3,):
        raise ValueError("boxes must be pairs of T_world_box (4, 4) and half_extents (3,)")
    return tuple(
        np.ascontiguousarray(a)
        for a in (T[:3, :3], T[:3, 3], box_T[:, :3, :3], box_T[:, :3, 3], box_h)
    )
