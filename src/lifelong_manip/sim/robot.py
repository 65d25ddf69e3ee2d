"""The dual-arm robot's bodies in the simulated world: two 7-DoF Pandas on a torso.

What the arms are (URDFs, bases, tools, home poses) is the robot's own
configuration, :mod:`lifelong_manip.robot.arms`; this module loads them into a
pybullet world and drives their joint motors.
"""

from __future__ import annotations

import logging

import numpy as np
import pybullet as p

from ..geometry.se3 import transform_from_quaternion
from ..robot.arms import (
    ARM_JOINTS,
    FINGER_JOINTS,
    ArmSpec,
    ParallelGripper,
    RobotState,
    default_arm_specs,
)

__all__ = ["DualArmRobot", "joint_index_map", "link_index_map", "load_arm"]

logger = logging.getLogger(__name__)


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
    """The two arms as bodies in a simulated world, driven by their joint motors.

    Parameters
    ----------
    client : int
        PyBullet client id of the world.
    specs : dict[str, ArmSpec], optional
        Arms to load (default: :func:`~lifelong_manip.robot.arms.default_arm_specs`).

    Notes
    -----
    :meth:`reset_joint_positions` places an arm instantly (world set-up only);
    during a task the arms move only through :meth:`command`, position control
    integrated by the physics steps.
    """

    def __init__(self, client: int, specs: dict[str, ArmSpec] | None = None) -> None:
        self.client = client
        self.specs = specs or default_arm_specs()
        self.bodies: dict[str, int] = {}
        self.joints: dict[str, list[int]] = {}
        self.links: dict[str, dict[str, int]] = {}
        self.efforts: dict[str, list[float]] = {}
        self._fingers: list[int] = []
        self._finger_target = ParallelGripper().max_opening
        for name, spec in self.specs.items():
            body = load_arm(spec, client)
            jmap = joint_index_map(body, client)
            self.bodies[name] = body
            self.joints[name] = [jmap[j] for j in ARM_JOINTS]
            self.links[name] = link_index_map(body, client)
            self.efforts[name] = [
                max(float(p.getJointInfo(body, j, physicsClientId=client)[10]), 12.0) * 2.0
                for j in self.joints[name]
            ]
            if isinstance(spec.tool, ParallelGripper):
                self._fingers = [jmap[j] for j in FINGER_JOINTS]
                for j in self._fingers:
                    p.changeDynamics(
                        body, j, lateralFriction=1.5, spinningFriction=0.01, physicsClientId=client
                    )
            self.reset_joint_positions(name, spec.home)
        self.reset_gripper_opening(ParallelGripper().max_opening)

    @property
    def arm_names(self) -> tuple[str, ...]:
        """Names of the arms, e.g. ``("left", "right")``."""
        return tuple(self.specs)

    def check_arm(self, arm: str) -> None:
        """Raise a ValueError naming the known arms if ``arm`` is not one of them."""
        if arm not in self.specs:
            raise ValueError(f"unknown arm {arm!r}; expected one of {sorted(self.specs)}")

    def tool_arm(self, kind: type) -> str:
        """The arm carrying a tool of type ``kind`` (SuctionTool or ParallelGripper)."""
        for name, spec in self.specs.items():
            if isinstance(spec.tool, kind):
                return name
        raise ValueError(f"this robot has no {kind.__name__}")

    # -------------------------------------------------------------- joints
    def reset_joint_positions(self, arm: str, q: np.ndarray) -> None:
        """Place an arm at joint positions ``q (7,)`` (rad) at once, motors holding there.

        For setting up a world only: motion during a task goes through :meth:`command`.
        """
        self.check_arm(arm)
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (7,):
            raise ValueError(f"q must have shape (7,), got {q.shape}")
        for j, value in zip(self.joints[arm], q, strict=True):
            p.resetJointState(self.bodies[arm], j, float(value), physicsClientId=self.client)
        self.command(arm, q)

    def command(self, arm: str, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """Set the position-control targets ``q (7,)`` (and velocities ``qd (7,)``) of an arm."""
        qd = np.zeros(7) if qd is None else qd
        p.setJointMotorControlArray(
            self.bodies[arm],
            self.joints[arm],
            p.POSITION_CONTROL,
            targetPositions=[float(v) for v in q],
            targetVelocities=[float(v) for v in qd],
            forces=self.efforts[arm],
            positionGains=[0.3] * 7,
            velocityGains=[1.0] * 7,
            physicsClientId=self.client,
        )

    def joint_positions(self, arm: str) -> np.ndarray:
        """Current joint positions of an arm ``(7,)`` (rad)."""
        self.check_arm(arm)
        states = p.getJointStates(self.bodies[arm], self.joints[arm], physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def joint_velocities(self, arm: str) -> np.ndarray:
        """Current joint velocities of an arm ``(7,)`` (rad/s)."""
        self.check_arm(arm)
        states = p.getJointStates(self.bodies[arm], self.joints[arm], physicsClientId=self.client)
        return np.array([s[1] for s in states])

    # -------------------------------------------------------------- gripper
    def reset_gripper_opening(self, opening: float) -> None:
        """Place the parallel gripper's fingers ``opening`` apart (m) at once (set-up only)."""
        if not self._fingers:
            return
        half = float(np.clip(opening, 0.0, ParallelGripper().max_opening)) / 2
        body = self.bodies[self.tool_arm(ParallelGripper)]
        for j in self._fingers:
            p.resetJointState(body, j, half, physicsClientId=self.client)
        self.command_gripper(opening)

    def command_gripper(self, opening: float, force: float = 40.0) -> None:
        """Drive the fingers towards ``opening`` (m), each with at most ``force`` (N)."""
        if not self._fingers:
            return
        self._finger_target = float(np.clip(opening, 0.0, ParallelGripper().max_opening))
        body = self.bodies[self.tool_arm(ParallelGripper)]
        p.setJointMotorControlArray(
            body,
            self._fingers,
            p.POSITION_CONTROL,
            targetPositions=[self._finger_target / 2] * 2,
            forces=[force] * 2,
            positionGains=[0.2] * 2,
            physicsClientId=self.client,
        )

    def gripper_opening(self) -> float:
        """Current distance between the gripper's fingers (m)."""
        if not self._fingers:
            return 0.0
        body = self.bodies[self.tool_arm(ParallelGripper)]
        states = p.getJointStates(body, self._fingers, physicsClientId=self.client)
        return float(sum(s[0] for s in states))

    def state(self, time: float = 0.0) -> RobotState:
        """Joint states of both arms and the gripper, as the robot's encoders give them."""
        return RobotState(
            joints={name: self.joint_positions(name) for name in self.specs},
            gripper_opening=self.gripper_opening(),
            time=time,
        )

    # ---------------------------------------------------------------- links
    def link_index(self, arm: str, link: str) -> int:
        """Pybullet link index of a named link of an arm."""
        self.check_arm(arm)
        if link not in self.links[arm]:
            raise ValueError(f"arm {arm!r} has no link {link!r}")
        return self.links[arm][link]

    def link_pose(self, arm: str, link: str) -> np.ndarray:
        """Simulated pose ``T_world_link (4, 4)`` of a link (the simulator's, not the model's)."""
        state = p.getLinkState(
            self.bodies[arm],
            self.link_index(arm, link),
            computeForwardKinematics=True,
            physicsClientId=self.client,
        )
        return transform_from_quaternion(np.asarray(state[5]), np.asarray(state[4]))

    def link_name(self, arm: str, index: int) -> str:
        """Name of an arm's link from its pybullet index."""
        for name, i in self.links[arm].items():
            if i == index:
                return name
        return f"link{index}"
