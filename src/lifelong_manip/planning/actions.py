"""The planner's decisions as data: pick, active perception, handoff, place.

Every action names its arm(s), the poses it was planned for and the joint
paths that carry it out, each path a ``(n, 7)`` array of waypoints (rad) that
starts after the arm's position at the end of the previous step. Actions print
as one line and serialise to JSON (:meth:`to_dict`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ActivePerception", "Handoff", "Pick", "Place", "PutDown", "TaskPlan"]


def _arr(a) -> list | None:
    return None if a is None else np.asarray(a).tolist()


@dataclass
class Pick:
    """Pick the object from the table.

    Attributes
    ----------
    arm : str
    tool : {"suction", "gripper"}
    T_obj_tool : (4, 4) float64
        Where the tool holds the object (object frame).
    T_world_tool : (4, 4) float64
        The tool at the grasp.
    approach, descend, lift : (n, 7) float64
        From the arm's current position to 10 cm back along the approach, down to
        the grasp, and up and away with the object.
    """

    arm: str
    tool: str
    T_obj_tool: np.ndarray
    T_world_tool: np.ndarray
    approach: np.ndarray
    descend: np.ndarray
    lift: np.ndarray
    kind: str = "pick"

    def __str__(self) -> str:
        p = self.T_world_tool[:3, 3]
        return f"pick with the {self.arm} arm's {self.tool} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "kind": self.kind,
            "arm": self.arm,
            "tool": self.tool,
            "T_obj_tool": _arr(self.T_obj_tool),
            "T_world_tool": _arr(self.T_world_tool),
            "approach": _arr(self.approach),
            "descend": _arr(self.descend),
            "lift": _arr(self.lift),
        }


@dataclass
class ActivePerception:
    """Bring the held object in front of the camera and turn it 180 degrees about z.

    Attributes
    ----------
    arm : str
    to_view : (n, 7) float64
        To the viewing pose.
    turn : (n, 7) float64
        The turn (the last joint, in steps) while frames are tracked and fused.
    angle : float
        The turn's angle about the vertical (rad).
    """

    arm: str
    to_view: np.ndarray
    turn: np.ndarray
    angle: float
    kind: str = "active_perception"

    def __str__(self) -> str:
        turn = np.rad2deg(self.angle)
        return f"active perception: the {self.arm} arm turns the object {turn:.0f} deg"

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "kind": self.kind,
            "arm": self.arm,
            "to_view": _arr(self.to_view),
            "turn": _arr(self.turn),
            "angle": self.angle,
        }


@dataclass
class Handoff:
    """Pass the object from one arm to the other in the handoff zone.

    Attributes
    ----------
    giver, taker : str
    T_obj_tool : (4, 4) float64
        Where the taker's tool holds the object.
    giver_path : (n, 7) float64
        The giver to the handoff pose.
    taker_approach, taker_descend : (n, 7) float64
        The taker to 10 cm back along its approach, then to its grasp.
    giver_retreat, taker_retreat : (n, 7) float64
        After the exchange: the giver back home, the taker away with the object.
    """

    giver: str
    taker: str
    T_obj_tool: np.ndarray
    giver_path: np.ndarray
    taker_approach: np.ndarray
    taker_descend: np.ndarray
    giver_retreat: np.ndarray
    taker_retreat: np.ndarray
    kind: str = "handoff"

    def __str__(self) -> str:
        return f"handoff from the {self.giver} arm to the {self.taker} arm"

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "kind": self.kind,
            "giver": self.giver,
            "taker": self.taker,
            "T_obj_tool": _arr(self.T_obj_tool),
            "giver_path": _arr(self.giver_path),
            "taker_approach": _arr(self.taker_approach),
            "taker_descend": _arr(self.taker_descend),
            "giver_retreat": _arr(self.giver_retreat),
            "taker_retreat": _arr(self.taker_retreat),
        }


@dataclass
class Place:
    """Put the held object into the target region and let go.

    Attributes
    ----------
    arm : str
    placement : int
        Which of the 24 orientations.
    T_world_obj : (4, 4) float64
        The object's planned pose at release.
    to_above, descend, retreat : (n, 7) float64
        Over the region, down to the release pose, back up and home.
    guard : (k, 7) float64
        After the descent, further straight down; the descent's last step and
        this are one guarded motion (it stops where the object meets the floor):
        the estimate's bottom may be unseen space below the object, and letting
        go there would drop it. Empty for none.
    """

    arm: str
    placement: int
    T_world_obj: np.ndarray
    to_above: np.ndarray
    descend: np.ndarray
    retreat: np.ndarray
    kind: str = "place"
    guard: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))

    def __str__(self) -> str:
        return f"place with the {self.arm} arm in orientation {self.placement}"

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "kind": self.kind,
            "arm": self.arm,
            "placement": self.placement,
            "T_world_obj": _arr(self.T_world_obj),
            "to_above": _arr(self.to_above),
            "descend": _arr(self.descend),
            "guard": _arr(self.guard),
            "retreat": _arr(self.retreat),
        }


@dataclass
class PutDown:
    """Put the held object back where it was picked, let go, and back off.

    When nothing can be planned from the hand after active perception, the
    object goes back onto the table to be picked again with what was learnt.

    Attributes
    ----------
    arm : str
    tool : {"suction", "gripper"}
    path : (n, 7) float64
        Back the way it came (the turn, the way to the camera, the lift) to
        ``rise`` above where the object rested.
    retreat : (n, 7) float64
        From the grasp back along its approach, and home.
    rise : float
        Height above its resting pose at which the object is let go (m).
    """

    arm: str
    tool: str
    path: np.ndarray
    retreat: np.ndarray
    rise: float
    kind: str = "put_down"

    def __str__(self) -> str:
        lift = 1000 * self.rise
        return f"put down with the {self.arm} arm's {self.tool} {lift:.0f} mm above the table"

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "kind": self.kind,
            "arm": self.arm,
            "tool": self.tool,
            "path": _arr(self.path),
            "retreat": _arr(self.retreat),
            "rise": self.rise,
        }


Action = Pick | ActivePerception | Handoff | Place | PutDown


@dataclass
class TaskPlan:
    """What the planner decided for one task.

    Attributes
    ----------
    success : bool
        A complete sequence was found (or, with ``replan_after``, a sequence up
        to an active perception after which planning resumes).
    actions : list
        ``Pick``, ``ActivePerception``, ``Handoff``, ``Place`` (or ``PutDown``) in order.
    reason : str
        Why planning failed, or notes.
    replan_after : bool
        The sequence ends with active perception: plan again with the new estimate.
    time_s : float
        Planning time (s).
    """

    success: bool
    actions: list = field(default_factory=list)
    reason: str = ""
    replan_after: bool = False
    time_s: float = 0.0

    def __str__(self) -> str:
        steps = "; ".join(str(a) for a in self.actions) or "no action"
        state = "plan" if self.success else f"no plan ({self.reason})"
        return f"{state}: {steps}"

    @property
    def kinds(self) -> list[str]:
        """The actions' kinds, in order."""
        return [a.kind for a in self.actions]

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "success": self.success,
            "reason": self.reason,
            "replan_after": self.replan_after,
            "time_s": self.time_s,
            "actions": [a.to_dict() for a in self.actions],
        }
