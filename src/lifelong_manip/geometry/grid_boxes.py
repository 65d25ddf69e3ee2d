"""Which cells of a regular grid lie in any of a set of oriented boxes (a numba kernel).

Used to take space where an object cannot be (the static cell's boxes, the
outside of the objects' area) out of an object model's unseen volume, for the
millions of voxels of a 1 mm TSDF in a fraction of a second.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba as nb
import numpy as np

__all__ = ["grid_cells_in_boxes"]


@nb.njit(parallel=True, cache=True)
def _kernel(candidates, origin, spacing, R, t, box_R, box_t, box_h, out):  # pragma: no cover
    nx, ny, nz = candidates.shape
    n_boxes = box_R.shape[0]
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
                for b in range(n_boxes):
                    dx, dy, dz = wx - box_t[b, 0], wy - box_t[b, 1], wz - box_t[b, 2]
                    inside = True
                    for a in range(3):
                        local = box_R[b, 0, a] * dx + box_R[b, 1, a] * dy + box_R[b, 2, a] * dz
                        if abs(local) > box_h[b, a]:
                            inside = False
                            break
                    if inside:
                        out[i, j, k] = True
                        break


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
    box_T = np.array([np.asarray(b[0], dtype=np.float64) for b in boxes])
    box_h = np.array([np.asarray(b[1], dtype=np.float64) for b in boxes])
    if box_T.shape[1:] != (4, 4) or box_h.shape[1:] != (3,):
        raise ValueError("boxes must be pairs of T_world_box (4, 4) and half_extents (3,)")
    _kernel(
        candidates,
        np.asarray(origin, dtype=np.float64),
        float(spacing),
        np.ascontiguousarray(T[:3, :3]),
        np.ascontiguousarray(T[:3, 3]),
        np.ascontiguousarray(box_T[:, :3, :3]),
        np.ascontiguousarray(box_T[:, :3, 3]),
        np.ascontiguousarray(box_h),
        out,
    )
    return out
