"""Carry out a :class:`~lifelong_manip.planning.actions.TaskPlan` through the robot interface.

Each action's joint paths are followed in order with frames handed to the
caller's callback (where the pipeline tracks and fuses); the tools are switched
where the action says. The first step that fails (a motion that is blocked, a
seal that does not hold, a gripper that closes on nothing, an object lost on
the way) ends the execution with its reason.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..robot.interface import DEFAULT_FPS, ActionResult, FrameCallback, MotionResult, Robot
from .actions import ActivePerception, Handoff, Pick, Place, PutDown, TaskPlan

__all__ = ["ExecutionResult", "HoldCallback", "execute_plan", "let_go"]

#: ``on_hold(arm, holding)``: called when a tool has taken the object (``holding``
#: True, after its grasp held) or let it go (False, after its release).
HoldCallback = Callable[[str, bool], None]

logger = logging.getLogger(__name__)


@dataclass
class ExecutionResult:
    """How the execution of a plan went.

    Attributes
    ----------
    success : bool
        Every step worked (whether the task succeeded is the judge's word).
    reason : str
        What failed.
    done : list of str
        The kinds of the actions carried out completely.
    frames : int
        Frames handed to the callback.
    """

    success: bool
    reason: str = ""
    done: list[str] = field(default_factory=list)
    frames: int = 0

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "success": self.success,
            "reason": self.reason,
            "done": list(self.done),
            "frames": self.frames,
        }


class _Failed(Exception):
    pass


class _Runner:
    def __init__(
        self,
        robot: Robot,
        on_frame: FrameCallback | None,
        fps: float,
        on_hold: HoldCallback | None = None,
    ) -> None:
        self.robot, self.on_frame, self.fps, self.on_hold = robot, on_frame, fps, on_hold
        self.frames = 0
        self.held: set[str] = set()

    def move(
        self,
        arm: str,
        path: np.ndarray,
        what: str,
        contact_ok: bool = False,
        stop_at_contact: bool = False,
    ) -> str:
        """Follow a path; a failure ends the execution unless ``contact_ok``.

        ``contact_ok`` is for the last approach to a grasp, which ends against the
        object: stopping short there is what a guarded move does, and the tool
        itself then says whether it holds. ``stop_at_contact`` asks the robot for
        a guarded motion (it stops where the held object meets something).
        Returns the motion's failure reason.
        """
        path = np.asarray(path, dtype=np.float64)
        if path.size == 0:
            return ""
        # Frames are for the object in hand: with empty hands the camera is not read.
        on_frame = self.on_frame if self.held else None
        result: MotionResult = self.robot.follow_path(
            arm, path, on_frame, self.fps, stop_at_contact=stop_at_contact
        )
        self.frames += result.frames
        dropped = sorted(a for a in self.held if result.holding.get(a) is False)
        if dropped:
            # The tool's own sensor (vacuum, finger gap) says the object is gone.
            for a in dropped:
                self.held.discard(a)
                if self.on_hold is not None:
                    self.on_hold(a, False)
            raise _Failed(f"{what}: the {dropped[0]} arm's tool lost the object")
        if not result.success and not contact_ok:
            raise _Failed(f"{what}: {result.reason}")
        return result.reason

    def tool(self, result: ActionResult, what: str) -> None:
        if not result.success:
            raise _Failed(f"{what}: {result.reason}")

    def grab(self, arm: str, tool: str) -> None:
        r = self.robot.suction_on() if tool == "suction" else self.robot.close_gripper()
        self.tool(r, f"{tool} grasp")
        self.held.add(arm)
        if self.on_hold is not None:
            self.on_hold(arm, True)

    def release(self, arm: str, tool: str) -> None:
        r = self.robot.suction_off() if tool == "suction" else self.robot.open_gripper()
        self.held.discard(arm)
        if self.on_hold is not None:
            self.on_hold(arm, False)
        self.tool(r, f"{tool} release")


def _tool_of(robot: Robot, arm: str) -> str:
    from ..robot.arms import SuctionTool

    return "suction" if isinstance(robot.model.specs[arm].tool, SuctionTool) else "gripper"


def let_go(robot: Robot, arm: str) -> ActionResult:
    """Open the gripper or stop the suction, whichever tool ``arm`` carries."""
    return robot.suction_off() if _tool_of(robot, arm) == "suction" else robot.open_gripper()


def execute_plan(
    robot: Robot,
    plan: TaskPlan,
    on_frame: FrameCallback | None = None,
    fps: float = DEFAULT_FPS,
    on_hold: HoldCallback | None = None,
) -> ExecutionResult:
    """Follow a plan's actions on a robot.

    Parameters
    ----------
    robot : Robot
        Any back end of the robot interface.
    plan : TaskPlan
    on_frame : callable, optional
        ``on_frame(frame, state)`` for every frame captured along the way while
        a tool holds the object (from its grasp to its release); with empty
        hands no frame is captured.
    fps : float
        Frames per second of robot time.
    on_hold : callable, optional
        ``on_hold(arm, holding)`` when a tool takes the object (after its grasp
        held) or lets it go (after its release): the pipeline tracks the object
        with that arm's end-effector motion in between.

    Returns
    -------
    ExecutionResult
    """
    if not plan.success:
        return ExecutionResult(False, f"no plan: {plan.reason}")
    run = _Runner(robot, on_frame, fps, on_hold)
    first = plan.actions[0] if plan.actions else None
    if isinstance(first, Handoff):
        run.held.add(first.giver)  # a plan that starts from the hand
    elif first is not None and not isinstance(first, Pick):
        run.held.add(first.arm)
    done: list[str] = []
    try:
        for action in plan.actions:
            if isinstance(action, Pick):
                run.move(action.arm, action.approach, "approach")
                stopped = run.move(action.arm, action.descend, "descent", contact_ok=True)
                try:
                    run.grab(action.arm, action.tool)
                except _Failed as failure:
                    raise _Failed(f"{failure} (descent: {stopped or 'reached'})") from None
                run.move(action.arm, action.lift, "lift")
            elif isinstance(action, ActivePerception):
                run.move(action.arm, action.to_view, "to the camera")
                run.move(action.arm, action.turn, "turn in front of the camera")
            elif isinstance(action, Handoff):
                run.move(action.giver, action.giver_path, "to the handoff zone")
                run.move(action.taker, action.taker_approach, "taker's approach")
                # A guarded move, as at a pick: the fingers may meet the object a
                # little early; the gripper then says whether it holds.
                stopped = run.move(action.taker, action.taker_descend, "taker's grasp", True)
                try:
                    run.grab(action.taker, _tool_of(robot, action.taker))
                except _Failed as failure:
                    raise _Failed(f"{failure} (taker's grasp: {stopped or 'reached'})") from None
                run.release(action.giver, _tool_of(robot, action.giver))
                run.move(action.giver, action.giver_retreat, "giver's retreat")
                run.move(action.taker, action.taker_retreat, "taker's retreat")
            elif isinstance(action, PutDown):
                run.move(action.arm, action.path, "putting it down")
                run.release(action.arm, action.tool)
                run.move(action.arm, action.retreat, "retreat from the put-down")
            elif isinstance(action, Place):
                run.move(action.arm, action.to_above, "over the region")
                descend = np.asarray(action.descend, dtype=np.float64).reshape(-1, 7)
                run.move(action.arm, descend[:-1], "descent into the region")
                # The last step and on down until the object rests on the floor
                # (its bottom may be higher or lower than the estimate's), then
                # let go: where it meets the floor first, it is let go there.
                guarded = np.vstack([descend[-1:], np.reshape(action.guard, (-1, 7))])
                stopped = run.move(action.arm, guarded, "guarded descent", True, True)
                logger.info(
                    "guarded descent (%d waypoints): %s", len(guarded), stopped or "reached its end"
                )
                run.release(action.arm, _tool_of(robot, action.arm))
                run.move(action.arm, action.retreat, "retreat")
            else:
                raise TypeError(f"unknown action {action!r}")
            done.append(action.kind)
    except _Failed as failure:
        logger.info("execution failed: %s", failure)
        return ExecutionResult(False, str(failure), done, run.frames)
    return ExecutionResult(True, "", done, run.frames)
