"""The dual-arm robot: two 7-DoF Franka Pandas on a torso, a suction arm and a gripper arm.

The left arm carries a suction cup, the right arm the Panda parallel gripper
(as the paper's Motoman carries a suction gripper and a Robotiq two-finger
gripper). Tool frames follow one convention: the tool's +z axis is the
approach axis, pointing out of the tool towards the object, and the frame's
origin is the contact point (the cup's lip, the point between the fingertips).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from .layout import SceneLayout
from .urdf import SUCTION_CUP_LENGTH, SUCTION_CUP_RADIUS, gripper_arm_urdf, suction_arm_urdf

__all__ = [
    "ARM_JOINTS",
    "ArmSpec",
    "DualArmRobot",
    "ParallelGripper",
    "RobotState",
    "SuctionTool",
    "default_arm_specs",
]

logger = logging.getLogger(__name__)

#: Names of the seven revolute joints of a Panda, base to flange.
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")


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
    """

    link: str = "suction_tip"
    length: float = SUCTION_CUP_LENGTH
    radius: float = SUCTION_CUP_RADIUS
    tilt_limit: float = float(np.deg2rad(30.0))

    def approach_tilt(self, T_world_tool: np.ndarray) -> float:
        """Angle (rad) between the tool's approach axis and world -z."""
        z = np.asarray(T_world_tool, dtype=np.float64)[:3, 2]
        return float(np.arccos(np.clip(-z[2] / np.linalg.norm(z), -1.0, 1.0)))

    def orientation_feasible(self, T_world_tool: np.ndarray) -> bool:
        """Whether the tool can hold the orientation of ``T_world_tool (4, 4)``."""
        return self.approach_tilt(T_world_tool) <= self.tilt_limit + 1e-9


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
    """

    link: str = "panda_grasptarget"
    max_opening: float = 0.08
    finger_depth: float = 0.02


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
    home_left = (1.35, -0.55, 0.0, -2.35, 0.0, 1.85, 0.785)
    home_right = (-1.35, -0.55, 0.0, -2.35, 0.0, 1.85, 0.785)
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
        Simulation time (s) at which the state was read.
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


def joint_index_map(body: int, client: int) -> dict[str, int]:
    """Map joint names to pybullet joint indices for one body."""
    return {
        p.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
        for j in range(p.getNumJoints(body, physicsClientId=client))
    }


def link_index_map(body: int, client: int) -> dict[str, int]:
    """Map link names to pybullet link indices (the base link is -1)."""
    names = {p.getBodyInfo(body, physicsClientId=client)[0].decode(): -1}
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        names[p.getJointInfo(body, j, physicsClientId=client)[12].decode()] = j
    return names


def load_arm(spec: ArmSpec, client: int) -> int:
    """Load one arm's URDF at its base pose into a client; returns the body id."""
    T = spec.T_world_base
    quat = [0.0, 0.0, np.sin(spec.base_yaw / 2), np.cos(spec.base_yaw / 2)]
    body = p.loadURDF(
        spec.urdf,
        basePosition=T[:3, 3].tolist(),
        baseOrientation=quat,
        useFixedBase=True,
        flags=p.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT | p.URDF_ENABLE_CACHED_GRAPHICS_SHAPES,
        physicsClientId=client,
    )
    return body


class DualArmRobot:
    """The two arms as bodies in a simulated world.

    Parameters
    ----------
    client : int
        PyBullet client id of the world.
    specs : dict[str, ArmSpec], optional
        Arms to load (default: :func:`default_arm_specs`).

    Notes
    -----
    Joint motion here is kinematic (``resetJointState``) plus position control
    for the fingers; trajectories and grasping are the executor's business.
    """

    def __init__(self, client: int, specs: dict[str, ArmSpec] | None = None) -> None:
        self.client = client
        self.specs = specs or default_arm_specs()
        self.bodies: dict[str, int] = {}
        self._joints: dict[str, list[int]] = {}
        self._links: dict[str, dict[str, int]] = {}
        self._fingers: list[int] = []
        self._suction: int | None = None
        for name, spec in self.specs.items():
            body = load_arm(spec, client)
            jmap = joint_index_map(body, client)
            self.bodies[name] = body
            self._joints[name] = [jmap[j] for j in ARM_JOINTS]
            self._links[name] = link_index_map(body, client)
            if isinstance(spec.tool, ParallelGripper):
                self._fingers = [jmap[j] for j in _FINGER_JOINTS]
            self.set_joint_positions(name, spec.home)
        self.set_gripper_opening(ParallelGripper().max_opening)

    @property
    def arm_names(self) -> tuple[str, ...]:
        """Names of the arms, e.g. ``("left", "right")``."""
        return tuple(self.specs)

    def _check_arm(self, arm: str) -> None:
        if arm not in self.specs:
            raise ValueError(f"unknown arm {arm!r}; expected one of {sorted(self.specs)}")

    def set_joint_positions(self, arm: str, q: np.ndarray) -> None:
        """Teleport an arm to joint positions ``q (7,)`` (rad)."""
        self._check_arm(arm)
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (7,):
            raise ValueError(f"q must have shape (7,), got {q.shape}")
        for j, value in zip(self._joints[arm], q, strict=True):
            p.resetJointState(self.bodies[arm], j, float(value), physicsClientId=self.client)
            p.setJointMotorControl2(
                self.bodies[arm],
                j,
                p.POSITION_CONTROL,
                targetPosition=float(value),
                force=500.0,
                physicsClientId=self.client,
            )

    def joint_positions(self, arm: str) -> np.ndarray:
        """Current joint positions of an arm ``(7,)`` (rad)."""
        self._check_arm(arm)
        states = p.getJointStates(self.bodies[arm], self._joints[arm], physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def set_gripper_opening(self, opening: float) -> None:
        """Set the distance between the parallel gripper's fingers (m), clipped to its range."""
        if not self._fingers:
            return
        half = float(np.clip(opening, 0.0, ParallelGripper().max_opening)) / 2
        body = self.bodies[self._gripper_arm()]
        for j in self._fingers:
            p.resetJointState(body, j, half, physicsClientId=self.client)
            p.setJointMotorControl2(
                body,
                j,
                p.POSITION_CONTROL,
                targetPosition=half,
                force=40.0,
                physicsClientId=self.client,
            )

    def gripper_opening(self) -> float:
        """Current distance between the gripper's fingers (m)."""
        if not self._fingers:
            return 0.0
        body = self.bodies[self._gripper_arm()]
        states = p.getJointStates(body, self._fingers, physicsClientId=self.client)
        return float(sum(s[0] for s in states))

    def _gripper_arm(self) -> str:
        return next(n for n, s in self.specs.items() if isinstance(s.tool, ParallelGripper))

    def state(self, time: float = 0.0) -> RobotState:
        """Joint states of both arms and the gripper, as the robot's encoders give them."""
        return RobotState(
            joints={name: self.joint_positions(name) for name in self.specs},
            gripper_opening=self.gripper_opening(),
            time=time,
        )

    def attach_suction(self, body: int) -> int:
        """Hold ``body`` on the suction cup with a fixed constraint at its current pose."""
        self.release_suction()
        arm = next(n for n, s in self.specs.items() if isinstance(s.tool, SuctionTool))
        link = self._links[arm][self.specs[arm].tool.link]
        tip = p.getLinkState(
            self.bodies[arm], link, computeForwardKinematics=True, physicsClientId=self.client
        )
        obj_pos, obj_quat = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        inv_pos, inv_quat = p.invertTransform(tip[4], tip[5])
        rel_pos, rel_quat = p.multiplyTransforms(inv_pos, inv_quat, obj_pos, obj_quat)
        self._suction = p.createConstraint(
            self.bodies[arm],
            link,
            body,
            -1,
            p.JOINT_FIXED,
            [0, 0, 0],
            parentFramePosition=rel_pos,
            childFramePosition=[0, 0, 0],
            parentFrameOrientation=rel_quat,
            physicsClientId=self.client,
        )
        return self._suction

    def release_suction(self) -> None:
        """Release whatever the suction cup holds."""
        if self._suction is not None:
            p.removeConstraint(self._suction, physicsClientId=self.client)
            self._suction = None
