"""The two arms as the robot's configuration knows them: URDFs, base poses, tools, home poses.

The left arm carries a suction cup, the right arm the Panda parallel gripper
(as the paper's Motoman carries a suction gripper and a Robotiq two-finger
gripper). Tool frames follow one convention: the tool's +z axis is the
approach axis, pointing out of the tool towards the object, and the frame's
origin is the contact point (the cup's lip, the point between the fingertips).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .layout import SceneLayout
from .urdf import SUCTION_CUP_LENGTH, SUCTION_CUP_RADIUS, gripper_arm_urdf, suction_arm_urdf

__all__ = [
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "ArmSpec",
    "ParallelGripper",
    "RobotState",
    "SuctionTool",
    "default_arm_specs",
]

#: Names of the seven revolute joints of a Panda, base to flange.
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
#: The parallel gripper's two prismatic finger joints (each opens by half the opening).
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")


@dataclass(frozen=True)
class SuctionTool:
    """A suction cup at the flange of the left arm.

    Attributes
    ----------
    link : str
        URDF link whose frame is the contact point; +z is the approach axis.
    length, radius : float
        Flange-to-lip distance and the cup's lip radius (m).
    tilt_limit : float
        Largest angle (rad) between the approach axis and straight down (world -z)
        the tool can hold: like the paper's suction gripper, it only picks from
        above, so only faces whose normal is near vertical can be sucked.
    links : tuple of str
        The links that may touch a held object.
    """

    link: str = "suction_tip"
    length: float = SUCTION_CUP_LENGTH
    radius: float = SUCTION_CUP_RADIUS
    tilt_limit: float = float(np.deg2rad(30.0))
    links: tuple[str, ...] = ("suction_cup", "suction_tip")

    def approach_tilt(self, T_world_tool: np.ndarray) -> float:
        """Angle (rad) between the tool's approach axis and world -z."""
        z = np.asarray(T_world_tool, dtype=np.float64)[:3, 2]
        return float(np.arccos(np.clip(-z[2] / np.linalg.norm(z), -1.0, 1.0)))

    def orientation_feasible(self, T_world_tool: np.ndarray) -> bool:
        """Whether the tool can hold the orientation of ``T_world_tool (4, 4)``."""
        return self.approach_tilt(T_world_tool) <= self.tilt_limit + 1e-9

    def solid_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Where the cup's body is, so no held object can be: ``[(T_tool_box (4, 4), half (3,))]``.

        Tool frame; the body starts 3 mm behind the lip (a pressed bellows).
        """
        return [
            _box_at((0.0, 0.0, -(self.length / 2 + 0.003)), (self.radius,) * 2 + (self.length / 2,))
        ]


@dataclass(frozen=True)
class ParallelGripper:
    """The Panda parallel gripper of the right arm.

    Attributes
    ----------
    link : str
        Link whose frame lies between the fingertips; +z is the approach axis,
        the fingers close along its y axis.
    max_opening : float
        Largest distance between the fingers (m).
    finger_depth : float
        Length of the finger pads along the approach axis (m).
    finger_links : tuple of str
        The two finger links; the gripper holds something when both touch it.
    links : tuple of str
        The links that may touch a held object.
    """

    link: str = "panda_grasptarget"
    max_opening: float = 0.08
    finger_depth: float = 0.02
    finger_links: tuple[str, str] = ("panda_leftfinger", "panda_rightfinger")
    links: tuple[str, ...] = ("panda_hand", "panda_leftfinger", "panda_rightfinger")

    def solid_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Where the hand's palm is, so no held object can be: ``[(T_tool_box (4, 4), half (3,))]``.

        Tool frame: the Panda hand behind the finger roots (the fingers, which
        touch the object, are left out).
        """
        return [_box_at((0.0, 0.0, -0.085), (0.03, 0.10, 0.04))]


def _box_at(centre, half) -> tuple[np.ndarray, np.ndarray]:
    T = np.eye(4)
    T[:3, 3] = centre
    return T, np.asarray(half, dtype=np.float64)


@dataclass(frozen=True)
class ArmSpec:
    """One arm: which URDF, where its base stands, its tool and its home pose."""

    name: str
    urdf: str
    base_position: tuple[float, float, float]
    base_yaw: float
    tool: SuctionTool | ParallelGripper
    home: tuple[float, ...]

    @property
    def T_world_base(self) -> np.ndarray:
        """Pose of the arm's base (``panda_link0``) in the world (4, 4)."""
        c, s = np.cos(self.base_yaw), np.sin(self.base_yaw)
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = self.base_position
        return T


def default_arm_specs(layout: SceneLayout | None = None) -> dict[str, ArmSpec]:
    """The two arms of the default robot, keyed ``"left"`` (suction) and ``"right"`` (gripper).

    The home poses hold each arm up and out to its own side, clear of the
    camera's view of the pick area.
    """
    layout = layout or SceneLayout()
    home_left = (1.35, -0.3, 0.0, -2.35, 0.0, 1.85, 0.785)
    home_right = (-1.35, -0.3, 0.0, -2.35, 0.0, 1.85, 0.785)
    return {
        "left": ArmSpec(
            "left", str(suction_arm_urdf()), layout.arm_base_left, 0.0, SuctionTool(), home_left
        ),
        "right": ArmSpec(
            "right",
            str(gripper_arm_urdf()),
            layout.arm_base_right,
            0.0,
            ParallelGripper(),
            home_right,
        ),
    }


@dataclass
class RobotState:
    """What the robot knows about itself: its joint positions.

    Attributes
    ----------
    joints : dict[str, (7,) float64]
        Arm joint positions (rad) keyed by arm name.
    gripper_opening : float
        Distance between the parallel gripper's fingers (m).
    time : float
        Time (s) at which the state was read (simulated time in simulation).
    """

    joints: dict[str, np.ndarray] = field(default_factory=dict)
    gripper_opening: float = 0.08
    time: float = 0.0

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "joints": {k: np.asarray(v).tolist() for k, v in self.joints.items()},
            "gripper_opening": self.gripper_opening,
            "time": self.time,
        }

    def copy(self) -> RobotState:
        """A deep copy (the joint arrays are copied)."""
        return RobotState(
            {k: np.array(v, dtype=np.float64) for k, v in self.joints.items()},
            float(self.gripper_opening),
            float(self.time),
        )
