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
Whether a grasp and an arm can put it there is the planner's question
(:mod:`lifelong_manip.planning.planner`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..geometry.se3 import invert_transform
from ..robot.region import TargetRegion
from .estimate import ObjectEstimate

__all__ = ["Placement", "axis_rotations", "placements"]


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
        Which of the 24 rotations.
    R_region_box : (3, 3) float64
        The box's axes in the region frame.
    T_world_obj : (4, 4) float64
        Object pose at the placement (released ``drop`` above the floor).
    clearance : (3,) float64
        Room left along the region's axes (m).
    """

    index: int
    R_region_box: np.ndarray
    T_world_obj: np.ndarray
    clearance: np.ndarray

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "index": self.index,
            "T_world_obj": self.T_world_obj.tolist(),
            "clearance": self.clearance.tolist(),
        }


def placements(
    estimate: ObjectEstimate, region: TargetRegion, margin: float = 0.004, drop: float = 0.006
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
    """
    inner = np.asarray(region.inner_size, dtype=np.float64) - np.array([2, 2, 0]) * margin
    if np.any(inner <= 0):
        return []
    T_obj_box = estimate.box.T_world_box
    extents = estimate.box.extents
    out = []
    for k, R in enumerate(axis_rotations()):
        size = np.abs(R) @ extents
        room = inner - size
        if np.any(room < 0):
            continue
        T_region_box = np.eye(4)
        T_region_box[:3, :3] = R
        T_region_box[2, 3] = -region.inner_size[2] / 2 + size[2] / 2 + drop
        T_world_box = region.T_world_region @ T_region_box
        T_world_obj = T_world_box @ invert_transform(T_obj_box)
        out.append(Placement(k, R, T_world_obj, room))
    out.sort(key=lambda pl: -float(np.min(pl.clearance[:2])))
    return out
