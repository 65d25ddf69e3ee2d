"""The target region: the inner volume of a box-shaped bin on the table.

The region an object must end up in is the bin's inner volume, from the top
of its floor up to the rim. The default (0.27 x 0.24 x 0.17 m) is shallower
than any built-in object standing up is tall: each must be laid down in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .layout import SceneLayout

__all__ = ["TargetRegion"]


@dataclass(frozen=True)
class TargetRegion:
    """The inner volume of the bin.

    Attributes
    ----------
    T_world_region : (4, 4) float64
        Frame at the centre of the inner volume, axes along the bin's sides.
    inner_size : (3,) float64
        Inner length, width and depth (m).
    wall : float
        Wall and floor thickness (m).
    """

    T_world_region: np.ndarray
    inner_size: np.ndarray
    wall: float

    @classmethod
    def from_layout(cls, layout: SceneLayout) -> TargetRegion:
        """The bin of a layout, standing on the table (z = 0)."""
        size = np.asarray(layout.bin_inner_size, dtype=np.float64)
        T = np.eye(4)
        T[:2, 3] = layout.bin_center_xy
        T[2, 3] = layout.bin_wall + size[2] / 2
        return cls(T, size, float(layout.bin_wall))

    @property
    def floor_z(self) -> float:
        """Height of the inside of the bin's floor (m)."""
        return float(self.T_world_region[2, 3] - self.inner_size[2] / 2)

    def corners(self) -> np.ndarray:
        """The eight corners of the inner volume, world frame ``(8, 3)``."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        local = signs * self.inner_size / 2
        return local @ self.T_world_region[:3, :3].T + self.T_world_region[:3, 3]

    def contains(self, points_world: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Whether world points ``(n, 3)`` lie in the inner volume grown by ``tol``: (n,) bool."""
        points = np.asarray(points_world, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points_world must have shape (n, 3), got {points.shape}")
        T = self.T_world_region
        local = (points - T[:3, 3]) @ T[:3, :3]
        return np.all(np.abs(local) <= self.inner_size / 2 + tol, axis=1)

    def wall_boxes(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The bin's floor and four walls as boxes in the region frame.

        Returns
        -------
        list of (name, half_extents (3,), centre (3,))
            Names ``bin_floor``, ``bin_wall_x+``, ``bin_wall_x-``, ``bin_wall_y+``,
            ``bin_wall_y-``; centres in the region frame (m).
        """
        lx, ly, lz = self.inner_size
        w = self.wall
        parts = [
            ("bin_floor", (lx / 2 + w, ly / 2 + w, w / 2), (0.0, 0.0, -lz / 2 - w / 2)),
            ("bin_wall_x+", (w / 2, ly / 2 + w, lz / 2), (lx / 2 + w / 2, 0.0, 0.0)),
            ("bin_wall_x-", (w / 2, ly / 2 + w, lz / 2), (-lx / 2 - w / 2, 0.0, 0.0)),
            ("bin_wall_y+", (lx / 2, w / 2, lz / 2), (0.0, ly / 2 + w / 2, 0.0)),
            ("bin_wall_y-", (lx / 2, w / 2, lz / 2), (0.0, -ly / 2 - w / 2, 0.0)),
        ]
        return [(n, np.array(h), np.array(c)) for n, h, c in parts]
