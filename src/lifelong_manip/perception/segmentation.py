"""Table plane and single-object segmentation from depth alone.

One object per task, as in the paper: the object is the largest connected
blob of pixels that stand above the table, inside the workspace, and are not
the robot (whose pixels come from its own model and joint state, see
:meth:`lifelong_manip.robot.RobotModel.pixel_mask`, passed in here as
``exclude``). No simulator segmentation is read.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from ..geometry.frame import RGBDFrame
from ..geometry.plane import Plane, fit_plane_ransac

__all__ = ["SegmentationConfig", "find_table", "segment_object"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SegmentationConfig:
    """Thresholds of the table and object segmentation (metres, pixels).

    Attributes
    ----------
    plane_threshold : float
        RANSAC inlier distance of the table plane.
    min_height : float
        Points less than this above the table are the table (the depth noise at
        0.7 m is about 1.5 mm).
    max_height : float
        Points higher than this above the table are ignored (not a task object).
    min_pixels : int
        Smallest object blob accepted.
    open_px : int
        Radius of the morphological opening that removes speckle and thin edges.
    """

    plane_threshold: float = 0.006
    min_height: float = 0.006
    max_height: float = 0.40
    min_pixels: int = 200
    open_px: int = 1


def find_table(
    frame: RGBDFrame,
    rng: np.random.Generator,
    up: np.ndarray | None = (0.0, 0.0, 1.0),
    exclude: np.ndarray | None = None,
    config: SegmentationConfig | None = None,
    max_points: int = 20_000,
) -> Plane:
    """Fit the support plane, normal pointing ``up`` (world frame).

    Parameters
    ----------
    frame : RGBDFrame
    rng : numpy.random.Generator
        Subsampling and RANSAC randomness.
    up : (3,) float or None
        Rough world up direction; the plane's normal is oriented along it.
        ``None``: the normal points to the camera's side (for frames whose world
        is the camera frame, with no known up).
    exclude : (H, W) bool, optional
        Pixels not to use (e.g. the robot's).
    config : SegmentationConfig, optional
    max_points : int
        Points subsampled for RANSAC.

    Raises
    ------
    ValueError
        If the frame has too few valid pixels or no dominant plane.
    """
    config = config or SegmentationConfig()
    valid = frame.valid.copy()
    if exclude is not None:
        valid &= ~_check_mask(exclude, frame, "exclude")
    points = frame.points(mask=valid, frame="world")
    if len(points) < 100:
        raise ValueError(
            f"need at least 100 valid depth pixels to find the table, got {len(points)}"
        )
    if len(points) > max_points:
        points = points[rng.choice(len(points), max_points, replace=False)]
    plane, _ = fit_plane_ransac(
        points,
        rng,
        threshold=config.plane_threshold,
        iterations=300,
        up_hint=None if up is None else np.asarray(up, dtype=np.float64),
    )
    if up is None and plane.signed_distance(frame.camera.position[None])[0] < 0:
        plane = plane.flipped()
    return plane


def segment_object(
    frame: RGBDFrame,
    table: Plane,
    exclude: np.ndarray | None = None,
    workspace: tuple[np.ndarray, np.ndarray] | None = None,
    config: SegmentationConfig | None = None,
    prefer: str = "largest",
) -> np.ndarray:
    """The pixels of the single object on the table, ``(H, W) bool``.

    Parameters
    ----------
    frame : RGBDFrame
    table : Plane
        Support plane, normal pointing up (see :func:`find_table`).
    exclude : (H, W) bool, optional
        Pixels that are not the object: the robot's (from its own model) and
        anything else known.
    workspace : ((3,), (3,)) float, optional
        World box (min, max) the object stands in; points outside it are
        ignored (e.g. the target bin, the robot's base).
    config : SegmentationConfig, optional
    prefer : {"largest", "central"}
        Which blob of at least ``config.min_pixels`` pixels is the object: the
        largest, or the one whose centroid is nearest the image centre (when other
        things, such as a bin, stand on the table and no workspace is known).

    Returns
    -------
    (H, W) bool
        The chosen connected blob of above-table pixels.

    Raises
    ------
    ValueError
        If no blob of at least ``config.min_pixels`` pixels is found (no object in
        view), or an input has the wrong shape.
    """
    config = config or SegmentationConfig()
    points = frame.camera.backproject(frame.depth)  # camera frame, NaN where invalid
    T = frame.camera.T_world_cam
    world = points @ T[:3, :3].T + T[:3, 3]
    with np.errstate(invalid="ignore"):
        height = world @ table.normal + table.d
        candidate = frame.valid & (height > config.min_height) & (height < config.max_height)
        if workspace is not None:
            lo, hi = (np.asarray(b, dtype=np.float64) for b in workspace)
            if lo.shape != (3,) or hi.shape != (3,):
                raise ValueError(f"workspace must be two (3,) corners, got {lo.shape}, {hi.shape}")
            candidate &= np.all((world >= lo) & (world <= hi), axis=-1)
    if exclude is not None:
        candidate &= ~_check_mask(exclude, frame, "exclude")
    mask = candidate.astype(np.uint8)
    if config.open_px > 0:
        k = 2 * config.open_px + 1
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        raise ValueError("no object found: no pixel stands above the table in the workspace")
    if prefer not in ("largest", "central"):
        raise ValueError(f"prefer must be 'largest' or 'central', got {prefer!r}")
    sizes = stats[1:, cv2.CC_STAT_AREA]
    if sizes.max() < config.min_pixels:
        raise ValueError(
            f"no object found: the largest blob above the table has {sizes.max()} pixels, "
            f"fewer than {config.min_pixels}"
        )
    if prefer == "largest":
        best = int(np.argmax(sizes)) + 1
    else:
        h, w = mask.shape
        d = np.linalg.norm(centroids[1:] - [(w - 1) / 2, (h - 1) / 2], axis=1)
        d[sizes < config.min_pixels] = np.inf
        best = int(np.argmin(d)) + 1
    logger.debug("object blob of %d pixels (%d blobs)", sizes[best - 1], n - 1)
    return labels == best


def _check_mask(mask: np.ndarray, frame: RGBDFrame, name: str) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.shape != frame.depth.shape:
        raise ValueError(f"{name} must have shape {frame.depth.shape}, got {mask.shape}")
    return mask.astype(bool)
