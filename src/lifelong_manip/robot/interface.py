"""The robot interface: what the pipeline may ask of a robot, simulated or real.

A back end implements :class:`Robot`: capture an RGB-D frame, read the joint
states, follow a joint path on one arm while frames are captured at a given
rate and handed to a callback, switch suction on and off, close and open the
gripper. Every action reports whether it worked (:class:`ActionResult`,
:class:`MotionResult`): the suction sealed, the gripper holds something, the
arm reached the end of its path. A failure is a result with its reason, never
an exception; wrong input (an unknown arm, a path of the wrong shape or outside
the joint limits) is a ``ValueError``.

The simulated back end is :class:`lifelong_manip.sim.backend.SimRobot`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from .arms import RobotState
from .cell import StaticCell
from .model import RobotModel

__all__ = ["DEFAULT_FPS", "ActionResult", "FrameCallback", "MotionResult", "Robot"]

#: Frames per second of robot (simulated) time captured along a path by default.
DEFAULT_FPS = 10.0

#: Called with each frame captured along a path and the joint states of its instant.
#: Returning ``False`` stops the motion (the result then says so); anything else goes on.
FrameCallback = Callable[[RGBDFrame, RobotState], "bool | None"]


@dataclass
class ActionResult:
    """Outcome of a tool action.

    Attributes
    ----------
    success : bool
        For suction on: the cup sealed on a surface. For gripper close: both
        fingers touch something. For release actions: the tool let go.
    reason : str
        Why it failed, or what happened (``""`` when nothing to add).
    holding : bool
        Whether the tool holds something afterwards.
    state : RobotState or None
        Joint states when the action ended.
    """

    success: bool
    reason: str = ""
    holding: bool = False
    state: RobotState | None = None

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "success": self.success,
            "reason": self.reason,
            "holding": self.holding,
            "state": None if self.state is None else self.state.to_dict(),
        }


@dataclass
class MotionResult:
    """Outcome of following a joint path.

    Attributes
    ----------
    success : bool
        The arm reached the end of the path (within the back end's tolerance).
    reason : str
        Why not, e.g. blocked, stopped by the callback, the held object lost.
    frames : int
        Frames handed to the callback.
    duration : float
        Robot time spent (s).
    max_error : float
        Largest joint tracking error along the path (rad).
    holding : dict[str, bool]
        Whether each tool still holds the object at the end.
    state : RobotState or None
        Joint states at the end.
    contact : bool
        A guarded motion (``stop_at_contact``) stopped because the held object
        met something; ``success`` is then True.
    """

    success: bool
    reason: str = ""
    frames: int = 0
    duration: float = 0.0
    max_error: float = 0.0
    holding: dict[str, bool] = field(default_factory=dict)
    state: RobotState | None = None
    contact: bool = False

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "success": self.success,
            "reason": self.reason,
            "frames": self.frames,
            "duration": self.duration,
            "max_error": self.max_error,
            "holding": dict(self.holding),
            "state": None if self.state is None else self.state.to_dict(),
            "contact": self.contact,
        }


@runtime_checkable
class Robot(Protocol):
    """A dual-arm robot with a suction arm, a gripper arm and a static RGB-D camera.

    Attributes
    ----------
    model : RobotModel
        The robot's own kinematic model (FK, IK, pixel masks).
    cell : StaticCell
        The cell's static geometry and target region, from the robot's configuration.
    camera : CameraModel
        The camera's intrinsics and extrinsics.
    """

    model: RobotModel
    cell: StaticCell

    @property
    def camera(self) -> CameraModel:
        """The camera's model."""
        ...

    def capture(self) -> RGBDFrame:
        """One RGB-D frame now."""
        ...

    def joint_states(self) -> RobotState:
        """The joint encoders now."""
        ...

    def follow_path(
        self,
        arm: str,
        path: np.ndarray,
        on_frame: FrameCallback | None = None,
        fps: float = DEFAULT_FPS,
        stop_at_contact: bool = False,
    ) -> MotionResult:
        """Move ``arm`` through the waypoints ``path (n, 7)`` (rad), capturing ``fps`` frames/s.

        With ``stop_at_contact`` the motion is guarded: it stops, successfully and
        with ``contact`` set in the result, where the object the arm holds meets
        something (a wrist force sensor's reading changes).
        """
        ...

    def suction_on(self) -> ActionResult:
        """Switch the suction on; success when the cup seals on a surface."""
        ...

    def suction_off(self) -> ActionResult:
        """Switch the suction off, releasing what it holds."""
        ...

    def close_gripper(self) -> ActionResult:
        """Close the parallel gripper; success when both fingers touch something."""
        ...

    def open_gripper(self) -> ActionResult:
        """Open the parallel gripper, releasing what it holds."""
        ...
