"""The small interface through which an object estimate plugs into the pipeline.

:class:`ObjectEstimator` is what the pipeline drives, whichever system it runs:

``initialize(frame, mask, table)``
    Build the estimate from the first view of the object on the table.
``grasped(T_world_ee)``
    The hand has the object: its motion from this end-effector pose on moves the
    object (optional to call; the first :meth:`update` otherwise starts it).
``update(frame, T_world_ee, robot_mask)``
    Track the object in a frame taken while the hand (at ``T_world_ee``) holds
    it, and fuse the frame at the tracked pose. Returns an :class:`UpdateResult`
    (``ok``, ``reason``): a frame with no object pixels, a fit that does not
    converge or an object that left the view is a clean failure, counted by the
    pipeline, never an exception.
``exclude_space(boxes)``
    Boxes where the object cannot be (the static cell's) leave U.
``estimate()``
    The :class:`~lifelong_manip.planning.estimate.ObjectEstimate` (S, U's shell,
    the box of Ô, the pose) that the planner consumes.

Two implementations:

- :class:`OccupancyEstimator`, the baseline of Mitash et al. 2020: an
  :class:`~lifelong_manip.baseline.occupancy.OccupancyGrid` tracked by
  point-to-plane ICP (:mod:`lifelong_manip.geometry.icp`). Every object is new:
  it takes no object memory and imports nothing from :mod:`lifelong_manip.memory`.
- :class:`TSDFEstimator`, the proposed system's adapter around
  :class:`~lifelong_manip.tsdf.TSDFVolume` and :class:`~lifelong_manip.pose.Tracker`
  (a registered model from the memory comes in as an already built volume and
  pose through :meth:`TSDFEstimator.from_model`; the adapter itself reads no memory).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..geometry.frame import RGBDFrame
from ..geometry.icp import ICPConfig, depth_points_and_normals, icp_point_to_plane
from ..geometry.plane import Plane
from ..geometry.se3 import invert_transform
from ..planning.estimate import ObjectEstimate
from ..pose.tracker import pixel_points, pixels_in_box
from .occupancy import FREE, OccupancyConfig, OccupancyGrid

__all__ = [
    "ObjectEstimator",
    "OccupancyEstimator",
    "OccupancyEstimatorConfig",
    "TSDFEstimator",
    "UpdateResult",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class UpdateResult:
    """One tracked frame.

    Attributes
    ----------
    ok : bool
        The frame was tracked and fused.
    reason : str
        Why not ("" when ``ok``).
    T_world_obj : (4, 4) float64
        The object's pose after the frame (the hand's prediction when not ``ok``).
    seconds : float
        Time of tracking and fusion.
    fitness : float
        The tracker's agreement with the frame (ICP inlier fraction, or the
        particle filter's support), 0 when nothing was matched.
    lost : bool
        The object is lost until the estimator is re-initialised or reset.
    """

    ok: bool
    reason: str
    T_world_obj: np.ndarray
    seconds: float = 0.0
    fitness: float = 0.0
    lost: bool = False


@runtime_checkable
class ObjectEstimator(Protocol):
    """An object estimate the pipeline can build, track and hand to the planner."""

    def initialize(self, frame: RGBDFrame, mask: np.ndarray, table: Plane) -> None:
        """Build the estimate from the first view (``mask (H, W) bool`` the object's pixels)."""

    def grasped(self, T_world_ee: np.ndarray) -> None:
        """The hand holds the object from this end-effector pose ``(4, 4)`` on."""

    def moved(self, T_world_ee: np.ndarray) -> None:
        """The holding hand is now at ``T_world_ee (4, 4)``, with no frame since the last.

        The pose follows the hand rigidly, so that the estimate read before the
        next frame (to plan from the hand) is where the object is now.
        """

    def update(
        self,
        frame: RGBDFrame,
        T_world_ee: np.ndarray,
        robot_mask: np.ndarray | None = None,
        static_mask: np.ndarray | None = None,
    ) -> UpdateResult:
        """Track and fuse one in-hand frame.

        ``robot_mask (H, W) bool``: the robot's pixels (they neither match, fuse
        nor carve); ``static_mask (H, W) bool``: pixels of the static cell (the
        table, the bin), which are not the object's but still carve free space.
        """

    def reset(self, T_world_obj: np.ndarray) -> None:
        """Put the object at a new pose ``(4, 4)`` (it was let go), not held, not lost."""

    def exclude_space(self, boxes) -> int:
        """Mark unseen space in ``boxes`` (``(T_world_box (4, 4), half_extents (3,))``) free."""

    def estimate(self) -> ObjectEstimate:
        """The planner's object estimate at the current pose."""


def _check_pose(T, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be a finite (4, 4) matrix, got shape {T.shape}")
    return T


def _check_mask(mask, shape, name: str) -> np.ndarray | None:
    if mask is None:
        return None
    mask = np.asarray(mask)
    if mask.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {mask.shape}")
    return mask.astype(bool)


@dataclass(frozen=True)
class OccupancyEstimatorConfig:
    """Parameters of the baseline estimator.

    Attributes
    ----------
    grid : OccupancyConfig
    icp : ICPConfig
    min_in_view : float
        Fraction of the grid's occupied cells that must project into the image at
        the predicted pose; fewer: "the object left the camera's view".
    lost_after : int
        Failed frames in a row after which the object is reported lost.
    box_margin : float
        Observed points up to this far (m) outside the grid's box, at the
        predicted pose, still count as the object's.
    """

    grid: OccupancyConfig = OccupancyConfig()
    icp: ICPConfig = ICPConfig()
    min_in_view: float = 0.5
    lost_after: int = 3
    box_margin: float = 0.0


class OccupancyEstimator:
    """The baseline (Mitash et al. 2020): occupancy grid + point-to-plane ICP, every object new.

    Parameters
    ----------
    rng : numpy.random.Generator
        Thins the ICP source.
    config : OccupancyEstimatorConfig, optional
    """

    def __init__(
        self, rng: np.random.Generator, config: OccupancyEstimatorConfig | None = None
    ) -> None:
        self.rng = rng
        self.config = config or OccupancyEstimatorConfig()
        self.grid: OccupancyGrid | None = None
        self.T_world_obj: np.ndarray | None = None
        self._ee: np.ndarray | None = None
        self._failed = 0
        self._lost = ""

    # ---------------------------------------------------------------- protocol
    def initialize(self, frame: RGBDFrame, mask: np.ndarray, table: Plane) -> None:
        """Build the grid from the first view (see :meth:`OccupancyGrid.from_first_view`).

        Raises
        ------
        ValueError
            If the mask has the wrong shape or no valid object pixel (nothing to
            build from: the pipeline cannot start a task without an object).
        """
        self.grid = OccupancyGrid.from_first_view(frame, mask, table, self.config.grid)
        self.T_world_obj = self.grid.T_world_obj.copy()
        self._ee = None
        self._failed = 0
        self._lost = ""

    def grasped(self, T_world_ee: np.ndarray) -> None:
        """The hand holds the object from this end-effector pose ``(4, 4)`` (world) on."""
        self._ee = _check_pose(T_world_ee, "T_world_ee")

    def moved(self, T_world_ee: np.ndarray) -> None:
        """The holding hand moved to ``T_world_ee (4, 4)`` since the last frame: follow it.

        Does nothing before :meth:`grasped`.
        """
        ee = _check_pose(T_world_ee, "T_world_ee")
        if self._ee is None or self.T_world_obj is None:
            return
        self.T_world_obj = ee @ invert_transform(self._ee) @ self.T_world_obj
        self._ee = ee

    def reset(self, T_world_obj: np.ndarray) -> None:
        """Put the object at a new pose ``(4, 4)`` (it was let go): not held, not lost."""
        self.T_world_obj = _check_pose(T_world_obj, "T_world_obj")
        self._ee = None
        self._failed = 0
        self._lost = ""

    @property
    def lost(self) -> bool:
        """Whether the object is lost."""
        return bool(self._lost)

    def update(
        self,
        frame: RGBDFrame,
        T_world_ee: np.ndarray,
        robot_mask: np.ndarray | None = None,
        static_mask: np.ndarray | None = None,
    ) -> UpdateResult:
        """ICP the frame's object points against the grid from the hand's prediction, then fuse.

        Parameters
        ----------
        frame : RGBDFrame
        T_world_ee : (4, 4) float
            End-effector pose at this frame (forward kinematics).
        robot_mask : (H, W) bool, optional
            The robot's pixels; they neither match nor fuse.
        static_mask : (H, W) bool, optional
            The static cell's pixels (:meth:`StaticCell.pixel_mask`): they do not
            match and are not marked as the object, but carve free space.

        Returns
        -------
        UpdateResult
            ``ok`` False with the reason for no object points, a failed ICP or an
            object out of view (the pose is then the hand's prediction, nothing is
            fused); ``lost`` after ``lost_after`` failures in a row.

        Raises
        ------
        RuntimeError
            Before :meth:`initialize`.
        ValueError
            On wrong shapes.
        """
        t0 = time.perf_counter()
        if self.grid is None or self.T_world_obj is None:
            raise RuntimeError("update() before initialize()")
        cfg = self.config
        ee = _check_pose(T_world_ee, "T_world_ee")
        robot_mask = _check_mask(robot_mask, frame.depth.shape, "robot_mask")
        static_mask = _check_mask(static_mask, frame.depth.shape, "static_mask")
        prev = ee if self._ee is None else self._ee
        self._ee = ee
        predicted = ee @ invert_transform(prev) @ self.T_world_obj

        def failed(reason: str, fitness: float = 0.0) -> UpdateResult:
            self.T_world_obj = predicted
            self._failed += 1
            if not self._lost and self._failed >= cfg.lost_after:
                self._lost = f"{self._failed} failed frames in a row, the last: {reason}"
                logger.info("baseline tracking lost: %s", self._lost)
            return UpdateResult(
                False,
                self._lost or reason,
                predicted.copy(),
                time.perf_counter() - t0,
                fitness,
                bool(self._lost),
            )

        if self._lost:
            return failed(self._lost)
        camera = frame.camera
        grid = self.grid
        points, _ = grid.surface_points()
        if len(points) == 0:
            return failed("the grid has no occupied cell")
        T_cam_pred = camera.T_cam_world @ predicted
        uv, z = camera.project(points @ T_cam_pred[:3, :3].T + T_cam_pred[:3, 3])
        in_view = (z > 0) & camera.in_image(uv)
        if in_view.mean() < cfg.min_in_view:
            return failed(
                f"the object left the camera's view: {in_view.mean():.0%} of its cells in "
                f"the image at the predicted pose (need {cfg.min_in_view:.0%})"
            )
        depth = np.asarray(frame.depth, dtype=np.float32)
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0.0))
        if robot_mask is not None:
            depth = np.where(robot_mask, np.float32(0.0), depth)
        obj_mask = self._pixels_in_grid(depth, camera, predicted)
        if static_mask is not None:
            obj_mask &= ~static_mask
        source, normals = depth_points_and_normals(depth, camera, obj_mask)
        R = camera.T_world_cam[:3, :3]
        result = icp_point_to_plane(
            source @ R.T + camera.T_world_cam[:3, 3],
            points,
            grid.surface_points()[1],
            predicted,
            camera_position=camera.position,
            config=cfg.icp,
            rng=self.rng,
            source_normals=normals @ R.T,
        )
        if not result.ok:
            return failed(result.reason, result.fitness)
        self.T_world_obj = result.T_world_obj
        self._failed = 0
        mask = self._pixels_in_grid(depth, camera, self.T_world_obj, not_free=True)
        if static_mask is not None:
            mask &= ~static_mask
        grid.integrate(depth, camera, camera.T_cam_world @ self.T_world_obj, mask=mask)
        return UpdateResult(
            True, "", self.T_world_obj.copy(), time.perf_counter() - t0, result.fitness
        )

    def exclude_space(self, boxes) -> int:
        """:meth:`OccupancyGrid.exclude_space` at the current pose; returns cells freed."""
        if self.grid is None or self.T_world_obj is None:
            raise RuntimeError("exclude_space() before initialize()")
        return self.grid.exclude_space(boxes, self.T_world_obj)

    def estimate(self) -> ObjectEstimate:
        """The grid's :class:`ObjectEstimate` at the tracked pose.

        Raises ``RuntimeError`` before :meth:`initialize`.
        """
        if self.grid is None or self.T_world_obj is None:
            raise RuntimeError("estimate() before initialize()")
        return self.grid.to_estimate(self.T_world_obj)

    # ----------------------------------------------------------------- helpers
    def _pixels_in_grid(self, depth, camera, T_world_obj, not_free: bool = False) -> np.ndarray:
        """Valid pixels whose points lie in the grid's box at ``T_world_obj``, ``(H, W) bool``.

        With ``not_free``, only those in cells not known free: a point in a carved
        cell is something else near the object (the table, a bin wall, the other
        arm) and is not marked as the object's.
        """
        lo, hi = self.grid.bounds
        lo = lo - self.config.box_margin
        hi = hi + self.config.box_margin
        T_cam_obj = camera.T_cam_world @ T_world_obj
        mask = pixels_in_box(depth, camera, T_cam_obj, lo, hi)
        if not_free and mask.any():
            v, u, points = pixel_points(depth, camera, T_cam_obj, mask)
            index, inside = self.grid.cell_index(points)
            free = self.grid.state[index[:, 0], index[:, 1], index[:, 2]] == FREE
            mask[v[free | ~inside], u[free | ~inside]] = False
        return mask


class TSDFEstimator:
    """The proposed system behind the same interface: TSDF model + particle-filter tracker.

    Parameters
    ----------
    rng : numpy.random.Generator
    tsdf_config : lifelong_manip.tsdf.TSDFConfig, optional
    tracker_config : lifelong_manip.pose.TrackerConfig, optional
    drop_pockets : bool
        Before each estimate, free the pockets of U that observed free space cuts
        off from the object (:meth:`TSDFVolume.drop_detached_unseen`). Off by
        default: the pipeline's figures are measured without it (its effect on
        the paper protocol is not yet settled).
    """

    def __init__(
        self,
        rng: np.random.Generator,
        tsdf_config=None,
        tracker_config=None,
        drop_pockets: bool = False,
    ) -> None:
        self.rng = rng
        self.tsdf_config = tsdf_config
        self.tracker_config = tracker_config
        self.drop_pockets = bool(drop_pockets)
        self.volume = None
        self.tracker = None
        self.T_world_obj: np.ndarray | None = None
        self._ee: np.ndarray | None = None
        self._changed = True

    @classmethod
    def from_model(
        cls,
        volume,
        T_world_obj: np.ndarray,
        rng: np.random.Generator,
        tracker_config=None,
        drop_pockets: bool = False,
    ) -> TSDFEstimator:
        """An estimator around an existing model (e.g. one registered from the memory).

        ``volume`` is a :class:`~lifelong_manip.tsdf.TSDFVolume`, ``T_world_obj (4, 4)``
        its registered pose.
        """
        est = cls(rng, volume.config, tracker_config, drop_pockets)
        est.volume = volume
        est.T_world_obj = _check_pose(T_world_obj, "T_world_obj")
        return est

    def initialize(self, frame: RGBDFrame, mask: np.ndarray, table: Plane) -> None:
        """Build the TSDF from the first view (:meth:`TSDFVolume.from_first_view`)."""
        from ..tsdf.volume import TSDFVolume

        self.volume = TSDFVolume.from_first_view(frame, mask, table, self.tsdf_config)
        self.T_world_obj = self.volume.T_world_obj.copy()
        self.tracker = None
        self._ee = None
        self._changed = True

    def grasped(self, T_world_ee: np.ndarray) -> None:
        """The hand holds the object from this end-effector pose ``(4, 4)`` on."""
        self._ee = _check_pose(T_world_ee, "T_world_ee")

    def moved(self, T_world_ee: np.ndarray) -> None:
        """The holding hand moved to ``T_world_ee (4, 4)`` since the last frame: follow it.

        The tracker's pose and particles move with it (:meth:`Tracker.move`); does
        nothing before :meth:`grasped`.
        """
        ee = _check_pose(T_world_ee, "T_world_ee")
        if self._ee is None or self.T_world_obj is None:
            return
        u = ee @ invert_transform(self._ee)
        self.T_world_obj = u @ self.T_world_obj
        if self.tracker is not None:
            self.tracker.move(u)
        self._ee = ee
        self._changed = True

    def reset(self, T_world_obj: np.ndarray) -> None:
        """Put the object at a new pose ``(4, 4)`` (it was let go): not held, not lost.

        The tracker starts again from there at the next grasp.
        """
        self.T_world_obj = _check_pose(T_world_obj, "T_world_obj")
        if self.tracker is not None:
            self.tracker.reset(self.T_world_obj)
        self._ee = None
        self._changed = True

    def update(
        self,
        frame: RGBDFrame,
        T_world_ee: np.ndarray,
        robot_mask: np.ndarray | None = None,
        static_mask: np.ndarray | None = None,
    ) -> UpdateResult:
        """One :meth:`lifelong_manip.pose.Tracker.step` (tracking and fusion).

        ``robot_mask`` is the step's ``exclude``, ``static_mask`` its ``not_object``.
        Raises ``RuntimeError`` before :meth:`initialize`, ``ValueError`` on wrong shapes.
        """
        from ..pose.tracker import Tracker

        t0 = time.perf_counter()
        if self.volume is None or self.T_world_obj is None:
            raise RuntimeError("update() before initialize()")
        ee = _check_pose(T_world_ee, "T_world_ee")
        robot_mask = _check_mask(robot_mask, frame.depth.shape, "robot_mask")
        static_mask = _check_mask(static_mask, frame.depth.shape, "static_mask")
        prev = ee if self._ee is None else self._ee
        self._ee = ee
        if self.tracker is None:
            self.tracker = Tracker(self.volume, self.T_world_obj, self.rng, self.tracker_config)
        r = self.tracker.step(frame, prev, ee, exclude=robot_mask, not_object=static_mask)
        self.T_world_obj = r.T_world_obj
        self._changed = True
        ok = not r.lost and r.support >= self.tracker.config.min_support
        reason = r.reason if r.lost else ("" if ok else f"weak support {r.support:.2f}")
        return UpdateResult(
            ok, reason, r.T_world_obj.copy(), time.perf_counter() - t0, r.support, r.lost
        )

    def exclude_space(self, boxes) -> int:
        """:meth:`TSDFVolume.exclude_space` at the current pose; returns voxels freed."""
        if self.volume is None or self.T_world_obj is None:
            raise RuntimeError("exclude_space() before initialize()")
        self._changed = True
        return self.volume.exclude_space(boxes, self.T_world_obj)

    def estimate(self) -> ObjectEstimate:
        """:meth:`ObjectEstimate.from_tsdf` at the tracked pose.

        With ``drop_pockets``, pockets of U that observed free space has cut off
        from the object since the last estimate are freed first
        (:meth:`TSDFVolume.drop_detached_unseen`).
        """
        if self.volume is None or self.T_world_obj is None:
            raise RuntimeError("estimate() before initialize()")
        if self.drop_pockets and self._changed:
            freed = self.volume.drop_detached_unseen()
            if freed:
                logger.debug("%d voxels of unseen space cut off from the object freed", freed)
            self._changed = False
        return ObjectEstimate.from_tsdf(self.volume, self.T_world_obj)
