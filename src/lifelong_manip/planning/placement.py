"""Placement in the target region: the 24 axis-aligned orientations of the object's box.

As in the paper: ``B_place`` is the largest box inside the target region (for
the bin, its inner volume less a margin on every side), ``B_O`` the minimum
oriented box enclosing Ô. ``B_O`` is put at the centre of ``B_place`` in each of
the 24 rotations that map its axes onto the region's axes (the proper
rotations among the signed permutations); an orientation is kept when the
rotated box fits inside ``B_place``. ``B_place`` keeps its margin from the
walls, not from the floor the object rests on nor from the open top.
Vertically the box rests on the region's floor, released ``drop`` above it
(the centre of ``B_place`` in x and y).
Ours: when none of the 24 fits, each of them turned about the vertical
(``yaws``, both ways), so that a long object may lie along the region's
diagonal: kept when the turned box's footprint fits.
Whether a grasp and an arm can put it there is the planner's question
(:mod:`lifelong_manip.planning.planner`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..geometry.se3 import invert_transform, so3_log
from ..robot.region import TargetRegion
from .estimate import ObjectEstimate

__all__ = [
    "PLACE_MARGIN",
    "Placement",
    "axis_rotations",
    "footprint_inside",
    "placements",
    "settles_inside",
    "tilted_placement",
    "tipped_footprint",
]

#: Room ``B_place`` keeps to the region's walls (m).
PLACE_MARGIN = 0.004


def axis_rotations() -> np.ndarray:
    """The 24 rotations ``(24, 3, 3)`` that permute and flip the axes (determinant +1)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = np.zeros((3, 3))
            for row, (col, sign) in enumerate(zip(perm, signs, strict=True)):
                R[row, col] = sign
            if np.linalg.det(R) > 0:
                out.append(R)
    return np.array(out)


@dataclass(frozen=True)
class Placement:
    """One orientation of ``B_O`` that fits in ``B_place``.

    Attributes
    ----------
    index : int
        Which of the 24 rotations (before a turn about the vertical, if any).
    R_region_box : (3, 3) float64
        The box's axes in the region frame.
    T_world_obj : (4, 4) float64
        Object pose at the placement (released ``drop`` above the floor).
    clearance : (3,) float64
        Room left along the region's axes (m).
    turn : (3, 3) float64 or None
        For a turned placement (:func:`tilted_placement`), the rotation in the
        region frame that turned the level one about its box's centre; None
        for a level placement.
    """

    index: int
    R_region_box: np.ndarray
    T_world_obj: np.ndarray
    clearance: np.ndarray
    turn: np.ndarray | None = None

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "index": self.index,
            "T_world_obj": self.T_world_obj.tolist(),
            "clearance": self.clearance.tolist(),
        }


def placements(
    estimate: ObjectEstimate,
    region: TargetRegion,
    margin: float = PLACE_MARGIN,
    drop: float = 0.006,
    yaws: tuple[float, ...] = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0),
) -> list[Placement]:
    """The orientations of ``B_O`` that fit in ``B_place``, most room first.

    Parameters
    ----------
    estimate : ObjectEstimate
        Its ``box`` is ``B_O`` (object frame).
    region : TargetRegion
    margin : float
        ``B_place`` is the region shrunk by this from each wall (m); not from the
        floor, which the object rests on, nor from the open top, below which it
        only has to end.
    drop : float
        Height above the floor the object is released at (m).
    yaws : tuple of float
        Turns about the region's vertical (degrees, each taken both ways) tried
        when none of the 24 orientations fits; empty for none.
    """
    inner = np.asarray(region.inner_size, dtype=np.float64) - np.array([2, 2, 0]) * margin
    if np.any(inner <= 0):
        return []
    T_obj_box = estimate.box.T_world_box
    extents = estimate.box.extents

    def fitting(turn: float) -> list[Placement]:
        c, s_ = np.cos(turn), np.sin(turn)
        R_turn = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        fits = []
        for k, R_axes in enumerate(axis_rotations()):
            R = R_turn @ R_axes
            size = np.abs(R) @ extents  # the box's bounds in the region frame
            room = inner - size
            if np.any(room < 0):
                continue
            T_region_box = np.eye(4)
            T_region_box[:3, :3] = R
            T_region_box[2, 3] = -region.inner_size[2] / 2 + size[2] / 2 + drop
            T_world_box = region.T_world_region @ T_region_box
            T_world_obj = T_world_box @ invert_transform(T_obj_box)
            fits.append(Placement(k, R, T_world_obj, room))
        return fits

    out = fitting(0.0)
    if not out:
        for y in yaws:
            out += fitting(np.deg2rad(y)) + fitting(-np.deg2rad(y))
    out.sort(key=lambda pl: -float(np.min(pl.clearance[:2])))
    return out


def tilted_placement(
    estimate: ObjectEstimate,
    region: TargetRegion,
    placement: Placement,
    R_world: np.ndarray,  # noqa: N803 (robotics frame notation)
    margin: float = PLACE_MARGIN,
) -> Placement | None:
    """``placement`` turned by ``R_world`` about its box's centre, if it still fits.

    For a grasp whose tool would lean at an axis-aligned placement: turned so
    that the tool points straight down, the hand keeps away from the walls on
    the way in. A turned box's corners reach past the object, so fit and height
    are those of Ô's shell (``estimate.shell``, which bounds the object): its
    axis-aligned bounds in the region frame must fit ``B_place``, and its lowest
    point stays at the height of the placement's box bottom (``drop`` above the
    floor, or higher for a raised placement).

    Parameters
    ----------
    estimate : ObjectEstimate
    region : TargetRegion
    placement : Placement
        One of :func:`placements` for ``estimate``.
    R_world : (3, 3) float
        The turn, in the world frame.
    margin : float
        As in :func:`placements` (m).

    Returns
    -------
    Placement or None
        With the same ``index``; None when the turned shell does not fit.
    """
    R_world = np.asarray(R_world, dtype=np.float64)
    if R_world.shape != (3, 3):
        raise ValueError(f"R_world must have shape (3, 3), got {R_world.shape}")
    if len(estimate.shell) == 0:
        return None
    inner = np.asarray(region.inner_size, dtype=np.float64) - np.array([2, 2, 0]) * margin
    T_region_world = invert_transform(region.T_world_region)
    T_region_box = T_region_world @ placement.T_world_obj @ estimate.box.T_world_box
    bottom = T_region_box[2, 3] - (np.abs(placement.R_region_box) @ estimate.box.extents)[2] / 2
    # The turn about the box's centre, in the region frame.
    R = T_region_world[:3, :3] @ R_world @ region.T_world_region[:3, :3]
    T_turn = np.eye(4)
    T_turn[:3, :3] = R
    T_turn[:3, 3] = T_region_box[:3, 3] - R @ T_region_box[:3, 3]
    T_region_obj = T_turn @ T_region_world @ placement.T_world_obj
    shell = estimate.shell @ T_region_obj[:3, :3].T + T_region_obj[:3, 3]
    lo, hi = shell.min(axis=0), shell.max(axis=0)
    room = inner - (hi - lo)
    if np.any(room < 0):
        return None
    # Centred in x and y like the box, lowest point at the box's bottom.
    centre = (lo + hi) / 2
    T_region_obj[:3, 3] += np.array([-centre[0], -centre[1], bottom - lo[2]])
    return Placement(
        placement.index,
        R @ placement.R_region_box,
        region.T_world_region @ T_region_obj,
        room,
        turn=R,
    )


def tipped_footprint(
    estimate: ObjectEstimate, region: TargetRegion, placement: Placement
) -> np.ndarray | None:
    """Where the object let go at ``placement`` comes to rest: its bounds in x and y.

    A level placement rests on a face of ``B_O`` where it is let go. A turned
    one (:func:`tilted_placement`) is let go on an edge and tips: back to
    level, about its lowest point, when its centre (``B_O``'s) lies on the
    level side of that point, else forward onto another face, which is not
    predicted.

    Parameters
    ----------
    estimate : ObjectEstimate
    region : TargetRegion
    placement : Placement
        One of :func:`placements` or :func:`tilted_placement` for ``estimate``
        (shifted or not).

    Returns
    -------
    (2, 2) float64 or None
        ``[[x_min, y_min], [x_max, y_max]]`` of Ô's shell at rest, in the region
        frame (m); None when it tips forward or Ô has no shell.
    """
    if len(estimate.shell) == 0:
        return None
    T_region_obj = invert_transform(region.T_world_region) @ placement.T_world_obj
    shell = estimate.shell @ T_region_obj[:3, :3].T + T_region_obj[:3, 3]
    R = placement.turn
    rotvec = np.zeros(3) if R is None else so3_log(R)
    angle = float(np.linalg.norm(rotvec))
    if angle > 1e-6:
        axis = rotvec / angle
        pivot = shell[np.argmin(shell[:, 2])]
        centre = (T_region_obj @ estimate.box.T_world_box)[:3, 3]
        # Gravity's torque about the pivot, along the turn's axis: tipping back
        # (undoing the turn) turns the object by -angle about ``axis``.
        if float(np.cross(centre - pivot, [0.0, 0.0, -1.0]) @ axis) >= 0.0:
            return None
        shell = (shell - pivot) @ R + pivot  # R^T applied about the pivot
    return np.stack([shell[:, :2].min(axis=0), shell[:, :2].max(axis=0)])


def settles_inside(
    estimate: ObjectEstimate,
    region: TargetRegion,
    placement: Placement,
    margin: float = PLACE_MARGIN,
) -> bool:
    """Whether the object let go at ``placement`` comes to rest inside ``B_place``.

    Its :func:`tipped_footprint` must keep ``margin`` from the region's walls;
    a forward tip counts as not settling inside.

    Parameters
    ----------
    estimate : ObjectEstimate
    region : TargetRegion
    placement : Placement
    margin : float
        Room kept to the walls (m).
    """
    return footprint_inside(tipped_footprint(estimate, region, placement), region, margin)


def footprint_inside(footprint: np.ndarray | None, region: TargetRegion, margin: float) -> bool:
    """Whether a :func:`tipped_footprint` keeps ``margin`` (m) to the walls (None: no)."""
    if footprint is None:
        return False
    half = (np.asarray(region.inner_size[:2], dtype=np.float64) - 2 * margin) / 2
    return bool(np.all(footprint[0] >= -half) and np.all(footprint[1] <= half))
