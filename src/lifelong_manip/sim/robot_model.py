"""The robot's model of itself: kinematics and the pixels it covers, from joint states.

:class:`RobotModel` loads the arms' URDFs into a private pybullet client that
holds nothing but the robot (a kinematic twin). Given joint positions it
computes forward kinematics of every link and tool, inverse kinematics, and
renders the robot's own depth image through a camera model, so that
perception can mask the arm out of a frame. It reads no simulator state:
only the URDFs, the base poses and joint positions that a real robot's
encoders give, so it serves a real robot just as well.
"""

from __future__ import annotations

import logging

import numpy as np
import pybullet as p

from ..geometry.camera import CameraModel
from .rendering import BulletClient, connect, render
from .robot import (
    ARM_JOINTS,
    ArmSpec,
    RobotState,
    default_arm_specs,
    joint_index_map,
    link_index_map,
)
from .robot import load_arm as _load_arm

__all__ = ["RobotModel"]

#: The Panda's usual "ready" posture, the seed of inverse kinematics.
_READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)

logger = logging.getLogger(__name__)


def _pose_from_link_state(state) -> np.ndarray:
    pos, quat = state[4], state[5]
    T = np.eye(4)
    T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    T[:3, 3] = pos
    return T


class RobotModel:
    """Kinematic twin of the dual-arm robot.

    Parameters
    ----------
    specs : dict[str, ArmSpec], optional
        The arms (default: :func:`~lifelong_manip.sim.robot.default_arm_specs`).
    renderer : {"auto", "egl", "tiny"}
        Renderer for :meth:`render_depth`.
    """

    def __init__(self, specs: dict[str, ArmSpec] | None = None, renderer: str = "auto") -> None:
        self.specs = specs or default_arm_specs()
        self._client: BulletClient = connect(renderer)
        cid = self._client.id
        self.bodies = {name: _load_arm(spec, cid) for name, spec in self.specs.items()}
        self._joints = {}
        self._movable = {}
        self._links = {}
        self._limits = {}
        for name, body in self.bodies.items():
            jmap = joint_index_map(body, cid)
            self._joints[name] = [jmap[j] for j in ARM_JOINTS]
            self._links[name] = link_index_map(body, cid)
            self._movable[name] = [
                j
                for j in range(p.getNumJoints(body, physicsClientId=cid))
                if p.getJointInfo(body, j, physicsClientId=cid)[2] != p.JOINT_FIXED
            ]
            info = [p.getJointInfo(body, j, physicsClientId=cid) for j in self._joints[name]]
            self._limits[name] = (np.array([i[8] for i in info]), np.array([i[9] for i in info]))

    # ------------------------------------------------------------------ basics
    def close(self) -> None:
        """Release the private pybullet client."""
        self._client.close()

    def __enter__(self) -> RobotModel:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def joint_limits(self, arm: str) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint limits ``(7,), (7,)`` of an arm (rad)."""
        self._check_arm(arm)
        return self._limits[arm]

    def _check_arm(self, arm: str) -> None:
        if arm not in self.specs:
            raise ValueError(f"unknown arm {arm!r}; expected one of {sorted(self.specs)}")

    def _set(self, arm: str, q: np.ndarray) -> None:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (7,):
            raise ValueError(f"joint positions of arm {arm!r} must have shape (7,), got {q.shape}")
        for j, value in zip(self._joints[arm], q, strict=True):
            p.resetJointState(self.bodies[arm], j, float(value), physicsClientId=self._client.id)

    def set_state(self, state: RobotState) -> None:
        """Put the twin in the given joint state."""
        for arm, q in state.joints.items():
            self._check_arm(arm)
            self._set(arm, q)
        body = self.bodies.get("right")
        if body is not None:
            jmap = joint_index_map(body, self._client.id)
            for name in ("panda_finger_joint1", "panda_finger_joint2"):
                if name in jmap:
                    p.resetJointState(
                        body, jmap[name], state.gripper_opening / 2, physicsClientId=self._client.id
                    )

    # -------------------------------------------------------------- kinematics
    def link_pose(self, arm: str, link: str, q: np.ndarray | None = None) -> np.ndarray:
        """Pose ``T_world_link (4, 4)`` of a named link, at ``q (7,)`` if given."""
        self._check_arm(arm)
        if q is not None:
            self._set(arm, q)
        links = self._links[arm]
        if link not in links:
            raise ValueError(f"arm {arm!r} has no link {link!r}; links: {sorted(links)}")
        if links[link] == -1:
            pos, quat = p.getBasePositionAndOrientation(
                self.bodies[arm], physicsClientId=self._client.id
            )
            return _pose_from_link_state((None, None, None, None, pos, quat))
        state = p.getLinkState(
            self.bodies[arm],
            links[link],
            computeForwardKinematics=True,
            physicsClientId=self._client.id,
        )
        return _pose_from_link_state(state)

    def tool_pose(self, arm: str, q: np.ndarray | None = None) -> np.ndarray:
        """Pose ``T_world_tool (4, 4)`` of an arm's tool frame (contact point, +z approach)."""
        self._check_arm(arm)
        return self.link_pose(arm, self.specs[arm].tool.link, q)

    def link_poses(self, state: RobotState) -> dict[str, dict[str, np.ndarray]]:
        """Forward kinematics of every link: ``{arm: {link: T_world_link (4, 4)}}``."""
        self.set_state(state)
        return {
            arm: {link: self.link_pose(arm, link) for link in self._links[arm]}
            for arm in self.specs
        }

    def inverse_kinematics(
        self,
        arm: str,
        T_world_tool: np.ndarray,
        q_seed: np.ndarray | None = None,
        pos_tol: float = 1e-3,
        rot_tol: float = np.deg2rad(1.0),
        max_iters: int = 30,
    ) -> np.ndarray | None:
        """Joint positions that put the tool at ``T_world_tool (4, 4)``, or None.

        Iterates pybullet's damped-least-squares IK from ``q_seed (7,)``, then from
        a "ready" posture turned towards the target, until the tool is within
        ``pos_tol`` metres and ``rot_tol`` radians of the target with every joint
        inside its limits.
        """
        self._check_arm(arm)
        T = np.asarray(T_world_tool, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_tool must have shape (4, 4), got {T.shape}")
        spec = self.specs[arm]
        lower, upper = self._limits[arm]
        base = spec.T_world_base
        target_in_base = base[:3, :3].T @ (T[:3, 3] - base[:3, 3])
        ready = np.array(_READY)
        ready[0] = np.clip(np.arctan2(target_in_base[1], target_in_base[0]), lower[0], upper[0])
        seeds = [ready, np.asarray(spec.home, dtype=np.float64)]
        if q_seed is not None:
            seeds.insert(0, np.asarray(q_seed, dtype=np.float64))
        body, cid = self.bodies[arm], self._client.id
        tool_link = self._links[arm][spec.tool.link]
        arm_slots = [self._movable[arm].index(j) for j in self._joints[arm]]
        quat = _quat_from_matrix(T[:3, :3])
        for seed in seeds:
            self._set(arm, seed)
            for _ in range(max_iters):
                sol = p.calculateInverseKinematics(
                    body,
                    tool_link,
                    T[:3, 3].tolist(),
                    quat,
                    maxNumIterations=20,
                    residualThreshold=1e-6,
                    physicsClientId=cid,
                )
                q = np.asarray(sol)[arm_slots]
                # Wrap revolute joints with a range of 2 pi or more into their limits.
                q = np.where(q > upper, q - 2 * np.pi, q)
                q = np.where(q < lower, q + 2 * np.pi, q)
                self._set(arm, q)
                reached = self.tool_pose(arm)
                pos_err = np.linalg.norm(reached[:3, 3] - T[:3, 3])
                cos = (np.trace(reached[:3, :3].T @ T[:3, :3]) - 1) / 2
                rot_err = np.arccos(np.clip(cos, -1.0, 1.0))
                if pos_err <= pos_tol and rot_err <= rot_tol:
                    if np.all(q >= lower - 1e-6) and np.all(q <= upper + 1e-6):
                        return np.clip(q, lower, upper)
                    break
        return None

    # --------------------------------------------------------------- rendering
    def render_depth(self, camera: CameraModel, state: RobotState) -> np.ndarray:
        """The robot's own depth image through ``camera``.

        Returns
        -------
        (H, W) float32
            Depth of the robot's surface in metres along the optical axis, 0 where
            the robot is not in view. A pixel of a real frame belongs to the robot
            where its depth is not far behind this (nothing can be seen through
            the arm); see :meth:`pixel_mask`.
        """
        self.set_state(state)
        return render(self._client, camera, segmentation=False).depth

    def pixel_mask(
        self,
        camera: CameraModel,
        state: RobotState,
        observed_depth: np.ndarray | None = None,
        dilate_px: int = 2,
        tolerance: float = 0.01,
    ) -> np.ndarray:
        """Which pixels show the robot, ``(H, W) bool``.

        Parameters
        ----------
        camera : CameraModel
        state : RobotState
            Joint positions (from the encoders).
        observed_depth : (H, W) float, optional
            The frame's depth. If given, a robot pixel only counts where the
            observed surface is not nearer than the robot by more than
            ``tolerance`` (something in front of the arm, e.g. the held object,
            stays visible).
        dilate_px : int
            Grow the mask by this many pixels to cover calibration error and
            depth edges.
        """
        depth = self.render_depth(camera, state)
        mask = depth > 0
        if observed_depth is not None:
            observed = np.asarray(observed_depth, dtype=np.float32)
            if observed.shape != depth.shape:
                raise ValueError(
                    f"observed_depth must have shape {depth.shape}, got {observed.shape}"
                )
            in_front = (observed > 0) & (observed < depth - tolerance)
            mask &= ~in_front
        if dilate_px > 0:
            import cv2

            kernel = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8)
            mask = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
        return mask


def _quat_from_matrix(R: np.ndarray) -> list[float]:
    """(x, y, z, w) quaternion of a rotation matrix (Shepperd's method)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()
