"""The coarse scene TSDF of one RGB-D frame, for rejecting pose hypotheses.

Algorithm 1 of the paper starts with "Generate scene TSDF volume V_scene from
I, E, C": a coarse TSDF of the whole scene seen in the current frame. A pose
hypothesis of a known object model is rejected when many of its points would
lie in space the camera saw through (free space) or below the table.

:class:`SceneTSDF` wraps a :class:`TSDFVolume` whose object frame is the world
frame (``T_world_obj = I``), integrated from one frame with every valid pixel
as surface. All queries take world points ``(n, 3)`` float64 in metres.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..geometry.plane import Plane
from ..geometry.validation import check_points
from .volume import TSDFConfig, TSDFVolume

__all__ = ["SceneTSDF", "default_scene_bounds"]

logger = logging.getLogger(__name__)


def default_scene_bounds(
    frame: RGBDFrame, max_depth: float = 3.0, margin: float = 0.05
) -> np.ndarray:
    """The box of a frame's valid points nearer than ``max_depth``, grown by ``margin``.

    Parameters
    ----------
    frame : RGBDFrame
        The frame; its points are taken in the world frame.
    max_depth : float
        Readings farther than this (metres along the optical axis) are ignored.
    margin : float
        Growth of the box on every side, metres.

    Returns
    -------
    (2, 3) float64
        World box (min corner, max corner), metres.

    Raises
    ------
    ValueError
        If no pixel has a valid depth up to ``max_depth``.
    """
    near = frame.valid & (frame.depth <= max_depth)
    points = frame.points(mask=near, frame="world")
    if len(points) == 0:
        raise ValueError(f"the frame has no valid depth up to {max_depth} m to bound the scene")
    return np.stack([points.min(axis=0) - margin, points.max(axis=0) + margin])


class SceneTSDF:
    """A scene TSDF in the world frame with free-space and below-table queries.

    Parameters
    ----------
    volume : TSDFVolume
        A volume whose object frame is the world frame.
    camera : CameraModel
        The camera of the integrated frame; its side of a table plane is "above".

    Attributes
    ----------
    volume : TSDFVolume
        The voxels (``tsdf > 0`` free, ``weight == 0`` never observed).
    camera : CameraModel
        The camera that observed the scene.
    """

    def __init__(self, volume: TSDFVolume, camera: CameraModel) -> None:
        self.volume = volume
        self.camera = camera

    @classmethod
    def from_frame(
        cls,
        frame: RGBDFrame,
        bounds_world: np.ndarray | None = None,
        voxel_size: float = 0.005,
        truncation_voxels: float = 3.0,
        max_depth: float = 3.0,
        margin: float = 0.05,
        memory_limit_bytes: int | None = None,
    ) -> SceneTSDF:
        """Integrate one frame, every valid pixel counting as surface.

        Parameters
        ----------
        frame : RGBDFrame
            Depth (metres) and camera (``T_world_cam``) of the scene.
        bounds_world : (2, 3) float, optional
            World box (min corner, max corner) to cover, metres. Default:
            :func:`default_scene_bounds` (the valid points nearer than
            ``max_depth``, grown by ``margin``). The free air far in front of the
            surface lies outside that box and is therefore *unknown*; pass a box
            that reaches towards the camera where that matters. Cost grows with
            the voxel count: 1 m³ at 5 mm is 8 M voxels (88 MiB).
        voxel_size : float
            Voxel edge, metres.
        truncation_voxels : float
            Truncation band in voxels.
        max_depth : float
            Depth cut-off of the default bounds, metres.
        margin : float
            Growth of the default bounds, metres.
        memory_limit_bytes : int, optional
            Largest volume allowed; default the library's (1 GiB).

        Returns
        -------
        SceneTSDF

        Raises
        ------
        ValueError
            For bad bounds or parameters, a frame without valid depth (default
            bounds) or a volume beyond the memory limit.
        """
        if bounds_world is None:
            bounds = default_scene_bounds(frame, max_depth=max_depth, margin=margin)
        else:
            bounds = np.asarray(bounds_world, dtype=np.float64)
            if bounds.shape != (2, 3) or not np.all(np.isfinite(bounds)):
                raise ValueError(f"bounds_world must be a finite (2, 3) box, got {bounds.shape}")
            if not np.all(bounds[1] > bounds[0]):
                raise ValueError(f"bounds_world needs max > min on every axis, got {bounds}")
        limit = TSDFConfig.memory_limit_bytes if memory_limit_bytes is None else memory_limit_bytes
        config = TSDFConfig(
            voxel_size=voxel_size,
            truncation_voxels=truncation_voxels,
            margin=0.0,
            memory_limit_bytes=int(limit),
        )
        start = time.perf_counter()
        volume = TSDFVolume.from_bounds(bounds[0], bounds[1], config)
        camera = frame.camera
        volume.integrate(frame.depth, camera, camera.T_cam_world)
        logger.info(
            "scene TSDF %s voxels of %g mm in %.3f s",
            " x ".join(map(str, volume.shape)),
            voxel_size * 1000,
            time.perf_counter() - start,
        )
        return cls(volume, camera)

    # ------------------------------------------------------------ properties
    @property
    def bounds(self) -> np.ndarray:
        """World box ``(2, 3)`` covered by the voxels, metres."""
        return self.volume.bounds

    @property
    def voxel_size(self) -> float:
        """Voxel edge, metres."""
        return self.volume.voxel_size

    # --------------------------------------------------------------- lookups
    def tsdf_at(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trilinear TSDF values at world points (vectorised numpy).

        Parameters
        ----------
        points : (n, 3) float
            World points, metres.

        Returns
        -------
        values : (n,) float64
            Interpolated signed distance, metres; ``NaN`` where not observed.
        observed : (n,) bool
            The point lies inside :attr:`bounds` and the observed voxels among the
            8 around it (clamped at the border) carry at least half of its
            trilinear weight; the value interpolates those voxels only.
        """
        points = check_points(points, "points")
        vol = self.volume
        n_cells = np.array(vol.shape)
        grid = (points - vol.origin) / vol.voxel_size
        inside = np.all((grid >= -0.5) & (grid <= n_cells - 0.5), axis=1)
        grid = np.clip(grid[inside], 0.0, n_cells - 1)
        base = np.clip(np.floor(grid).astype(np.int64), 0, np.maximum(n_cells - 2, 0))
        frac = grid - base
        upper = np.minimum(base + 1, n_cells - 1)

        # Interpolate over the observed corners only: a few scattered unobserved
        # voxels (depth dropouts) must not turn the free air around them unknown.
        value = np.zeros(len(grid))
        seen_weight = np.zeros(len(grid))
        for corner in range(8):
            pick = [(corner >> axis) & 1 for axis in range(3)]
            idx = tuple(np.where(pick[a], upper[:, a], base[:, a]) for a in range(3))
            w = np.prod([frac[:, a] if pick[a] else 1.0 - frac[:, a] for a in range(3)], axis=0)
            w = w * (vol.weight[idx] > 0)
            value += w * vol.tsdf[idx]
            seen_weight += w
        seen = seen_weight >= 0.5
        value[seen] /= seen_weight[seen]

        values = np.full(len(points), np.nan)
        observed = np.zeros(len(points), dtype=bool)
        observed[inside] = seen
        values[observed] = value[seen]
        return values, observed

    def in_free_space(self, points: np.ndarray, margin: float | None = None) -> np.ndarray:
        """Whether world points lie in observed free space.

        A point is free when it is observed (see :meth:`tsdf_at`: inside the
        bounds, mostly surrounded by observed voxels) and its TSDF value is
        more than ``margin`` in front of the surface. Points outside the bounds
        or in never-observed voxels are unknown, hence not free.

        Parameters
        ----------
        points : (n, 3) float
            World points, metres.
        margin : float, optional
            Required distance in front of the surface, metres; default
            ``min(voxel_size, truncation / 2)``, which absorbs sensor noise at the
            surface itself.

        Returns
        -------
        (n,) bool
        """
        if margin is None:
            margin = min(self.voxel_size, 0.5 * self.volume.truncation)
        values, observed = self.tsdf_at(points)
        free = np.zeros(len(values), dtype=bool)
        free[observed] = values[observed] > margin
        return free

    def below_table(self, points: np.ndarray, table: Plane, tolerance: float = 0.005) -> np.ndarray:
        """Whether world points lie more than ``tolerance`` below a table plane.

        "Up" is the side of the plane the camera is on: a plane whose normal
        points away from the camera is used flipped.

        Parameters
        ----------
        points : (n, 3) float
            World points, metres.
        table : Plane
            The table plane, world frame (normal pointing up, preferably).
        tolerance : float
            Allowed depth below the plane, metres.

        Returns
        -------
        (n,) bool
            Signed distance (positive up) below ``-tolerance``.
        """
        points = check_points(points, "points")
        distance = table.signed_distance(points)
        if table.signed_distance(self.camera.position[None])[0] < 0:
            distance = -distance
        return distance < -tolerance

    def free_space_ratio(self, points: np.ndarray, margin: float | None = None) -> float:
        """Fraction of the points in free space (:meth:`in_free_space`); 0.0 for none."""
        free = self.in_free_space(points, margin)
        return float(free.mean()) if len(free) else 0.0

    def below_table_ratio(
        self, points: np.ndarray, table: Plane, tolerance: float = 0.005
    ) -> float:
        """Fraction of the points below the table (:meth:`below_table`); 0.0 for none."""
        below = self.below_table(points, table, tolerance)
        return float(below.mean()) if len(below) else 0.0
