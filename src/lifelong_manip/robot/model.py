"""The robot's model of itself: kinematics and the pixels it covers, from joint states.

:class:`RobotModel` reads the arms' URDFs (:mod:`lifelong_manip.robot.urdf`)
into :class:`~lifelong_manip.robot.kinematics.KinematicChain` objects. Given
joint positions it computes forward kinematics of every link and tool, inverse
kinematics, and rasterises the robot's own depth image through a camera model
(:mod:`lifelong_manip.robot.mask`), so that perception can mask the arm out of a
frame. It reads no simulator state, only the URDFs, base poses and joint
positions that a real robot's encoders give, so it serves a real robot as well.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from ..geometry.camera import CameraModel
from .arms import ARM_JOINTS, FINGER_JOINTS, ArmSpec, ParallelGripper, RobotState, default_arm_specs
from .kinematics import KinematicChain
from .mask import rasterize_depth

__all__ = ["RobotModel"]

logger = logging.getLogger(__name__)

#: The Panda's usual "ready" posture and one with the elbow forward, seeds of IK.
_READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
_FORWARD = (0.0, 0.35, 0.0, -1.9, 0.0, 2.2, 0.785)
_N_RANDOM_SEEDS = 6


class RobotModel:
    """Kinematic twin of the dual-arm robot.

    Parameters
    ----------
    specs : dict[str, ArmSpec], optional
        The arms (default: :func:`~lifelong_manip.robot.arms.default_arm_specs`).

    Notes
    -----
    The model keeps a current joint state (:meth:`set_state`); ``q=None`` in the
    kinematic queries means that state. Nothing here is shared with any
    simulator: a real robot back end can use the same model.
    """

    def __init__(self, specs: dict[str, ArmSpec] | None = None) -> None:
        self.specs = specs or default_arm_specs()
        self.chains: dict[str, KinematicChain] = {}
        self._q: dict[str, np.ndarray] = {}
        self._extra: dict[str, np.ndarray] = {}
        self._mesh: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for name, spec in self.specs.items():
            extra = FINGER_JOINTS if isinstance(spec.tool, ParallelGripper) else ()
            chain = KinematicChain(spec.urdf, spec.T_world_base, ARM_JOINTS, extra)
            self.chains[name] = chain
            self._q[name] = np.asarray(spec.home, dtype=np.float64).copy()
            self._extra[name] = np.full(len(extra), ParallelGripper().max_opening / 2)
            verts, faces, owner = [], [], []
            offset = 0
            for i, g in enumerate(chain.geometry):
                if len(g.faces) == 0:
                    continue
                verts.append(g.vertices)
                faces.append(g.faces + offset)
                owner.append(np.full(len(g.vertices), i))
                offset += len(g.vertices)
            self._mesh[name] = (
                np.concatenate(verts),
                np.concatenate(faces).astype(np.int64),
                np.concatenate(owner),
            )

    # ------------------------------------------------------------------ basics
    def close(self) -> None:
        """Nothing to release (kept so that ``with RobotModel() as m`` reads naturally)."""

    def __enter__(self) -> RobotModel:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def arm_names(self) -> tuple[str, ...]:
        """Names of the arms, e.g. ``("left", "right")``."""
        return tuple(self.specs)

    def _check_arm(self, arm: str) -> None:
        if arm not in self.specs:
            raise ValueError(f"unknown arm {arm!r}; expected one of {sorted(self.specs)}")

    def joint_limits(self, arm: str) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint limits ``(7,), (7,)`` of an arm (rad)."""
        self._check_arm(arm)
        c = self.chains[arm]
        return c.lower.copy(), c.upper.copy()

    def check_path(self, arm: str, path: np.ndarray, tol: float = 1e-6) -> np.ndarray:
        """A joint path as float64 ``(n, 7)``, or a ValueError saying what is wrong with it.

        Parameters
        ----------
        arm : str
        path : (n, 7) array_like
            Waypoints (rad), ``n >= 1``, every one inside the joint limits.
        tol : float
            Slack on the limits (rad).
        """
        self._check_arm(arm)
        path = np.asarray(path, dtype=np.float64)
        if path.ndim == 1:
            path = path[None]
        if path.ndim != 2 or path.shape[1] != len(ARM_JOINTS) or len(path) == 0:
            raise ValueError(
                f"a path of arm {arm!r} must have shape (n, {len(ARM_JOINTS)}) with n >= 1, "
                f"got {path.shape}"
            )
        if not np.all(np.isfinite(path)):
            raise ValueError(f"the path of arm {arm!r} holds non-finite joint positions")
        lower, upper = self.joint_limits(arm)
        bad = (path < lower - tol) | (path > upper + tol)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ValueError(
                f"waypoint {i} of arm {arm!r}: joint {j + 1} at {path[i, j]:.4f} rad is outside "
                f"its limits [{lower[j]:.4f}, {upper[j]:.4f}]"
            )
        return path

    def set_state(self, state: RobotState) -> None:
        """Put the twin in the given joint state."""
        for arm, q in state.joints.items():
            self._check_arm(arm)
            self._q[arm] = self.chains[arm].check_q(q).copy()
        for extra in self._extra.values():
            if len(extra):
                extra[:] = float(state.gripper_opening) / 2

    # -------------------------------------------------------------- kinematics
    def link_poses_of(self, arm: str, q: np.ndarray | None = None) -> np.ndarray:
        """World poses ``(n_links, 4, 4)`` of an arm's links, in its chain's ``link_names``."""
        self._check_arm(arm)
        q = self._q[arm] if q is None else q
        return self.chains[arm].fk(q, self._extra[arm])

    def link_pose(self, arm: str, link: str, q: np.ndarray | None = None) -> np.ndarray:
        """Pose ``T_world_link (4, 4)`` of a named link, at ``q (7,)`` or the current state."""
        self._check_arm(arm)
        chain = self.chains[arm]
        if link not in chain.link_index:
            raise ValueError(f"arm {arm!r} has no link {link!r}; links: {sorted(chain.link_index)}")
        return self.link_poses_of(arm, q)[chain.link_index[link]]

    def tool_pose(self, arm: str, q: np.ndarray | None = None) -> np.ndarray:
        """Pose ``T_world_tool (4, 4)`` of an arm's tool frame (contact point, +z approach)."""
        self._check_arm(arm)
        return self.link_pose(arm, self.specs[arm].tool.link, q)

    def link_poses(self, state: RobotState) -> dict[str, dict[str, np.ndarray]]:
        """Forward kinematics of every link: ``{arm: {link: T_world_link (4, 4)}}``."""
        self.set_state(state)
        out = {}
        for arm, chain in self.chains.items():
            poses = self.link_poses_of(arm)
            out[arm] = {name: poses[i] for i, name in enumerate(chain.link_names)}
        return out

    def inverse_kinematics(
        self,
        arm: str,
        T_world_tool: np.ndarray,
        q_seed: np.ndarray | None = None,
        pos_tol: float = 1e-3,
        rot_tol: float = np.deg2rad(1.0),
        max_iters: int = 150,
    ) -> np.ndarray | None:
        """Joint positions that put the tool at ``T_world_tool (4, 4)``, or None.

        Damped least squares from ``q_seed (7,)``, then from an elbow-forward and
        a "ready" posture turned towards the target, the home pose and a few fixed pseudo-random
        seeds, until the tool is within ``pos_tol`` metres and ``rot_tol``
        radians of the target with every joint inside its limits.
        """
        self._check_arm(arm)
        T = np.asarray(T_world_tool, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_tool must have shape (4, 4), got {T.shape}")
        spec, chain = self.specs[arm], self.chains[arm]
        lower, upper = chain.lower, chain.upper
        base = spec.T_world_base
        target_in_base = base[:3, :3].T @ (T[:3, 3] - base[:3, 3])
        if np.linalg.norm(target_in_base) > 1.3:  # beyond any Panda's reach: no search
            return None
        heading = np.clip(np.arctan2(target_in_base[1], target_in_base[0]), lower[0], upper[0])
        ready, forward = np.array(_READY), np.array(_FORWARD)
        ready[0] = forward[0] = heading
        seeds = [forward, ready, np.asarray(spec.home, dtype=np.float64)]
        if q_seed is not None:
            seeds.insert(0, chain.check_q(q_seed))
        rng = np.random.default_rng(0)  # fixed: the same query gives the same answer
        seeds += list(rng.uniform(lower, upper, size=(_N_RANDOM_SEEDS, len(lower))))
        return chain.inverse_kinematics(
            spec.tool.link, T, seeds, pos_tol=pos_tol, rot_tol=rot_tol, max_iters=max_iters
        )

    # --------------------------------------------------------------- rendering
    def render_depth(self, camera: CameraModel, state: RobotState) -> np.ndarray:
        """The robot's own depth image through ``camera``.

        Returns
        -------
        (H, W) float32
            Depth of the robot's collision shells in metres along the optical axis,
            0 where the robot is not in view. A pixel of a real frame belongs to the
            robot where its depth is not far in front of this; see :meth:`pixel_mask`.
        """
        self.set_state(state)
        depth = np.zeros(camera.shape, dtype=np.float32)
        T_cam_world = camera.T_cam_world
        for arm in self.chains:
            verts, faces, owner = self._mesh[arm]
            poses = T_cam_world @ self.link_poses_of(arm)  # (L, 4, 4) link -> camera
            R, t = poses[owner, :3, :3], poses[owner, :3, 3]
            v_cam = np.einsum("nij,nj->ni", R, verts) + t
            rasterize_depth(v_cam, faces, camera.K, camera.shape, out=depth)
        return depth

    def hidden_fraction(
        self,
        camera: CameraModel,
        state: RobotState,
        points_world: np.ndarray,
        tolerance: float = 0.01,
    ) -> float:
        """Fraction of points that the robot at ``state`` hides from the camera.

        Parameters
        ----------
        camera : CameraModel
        state : RobotState
        points_world : (n, 3) float
            World points (e.g. the held object's conservative volume).
        tolerance : float
            A point is hidden where the robot's surface lies more than this (m)
            in front of it along its pixel's ray.

        Returns
        -------
        float
            In [0, 1]; points outside the image count as hidden (the camera
            cannot see them either). 0 for no points.
        """
        points = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        if len(points) == 0:
            return 0.0
        depth = self.render_depth(camera, state)
        T = camera.T_cam_world
        p_cam = points @ T[:3, :3].T + T[:3, 3]
        uv, z = camera.project(p_cam)
        inside = (z > 0) & camera.in_image(uv)
        hidden = ~inside
        uv = np.where(inside[:, None], uv, 0.0)
        u = np.clip(uv[:, 0].astype(np.int64), 0, camera.shape[1] - 1)
        v = np.clip(uv[:, 1].astype(np.int64), 0, camera.shape[0] - 1)
        robot = depth[v, u]
        hidden |= inside & (robot > 0) & (robot < z - tolerance)
        return float(hidden.mean())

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
        tolerance : float
            Metres.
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
            kernel = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8)
            mask = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
        return mask
