"""The simulated back end of the robot interface (:class:`lifelong_manip.robot.Robot`).

:class:`SimRobot` drives a :class:`~lifelong_manip.sim.world.SimWorld`:

- **Motion by physics.** A joint path is timed at a joint speed limit, and each
  physics step (1/240 s) sets the arm's position-control targets along it; the
  motors, not a teleport, move the arm, so a held object moves as physics
  moves it. An arm that falls far behind its path (it is blocked) stops there,
  and the result says so.
- **Frames along the way.** Every ``1 / fps`` seconds of simulated time a noisy
  frame is captured and handed to the callback with the joint states of that
  instant.
- **Suction.** The cup seals only when its whole lip (its centre and eight
  points on its rim) lies within :attr:`SimRobot.seal_gap` of the object's
  surface, with the surface normal within the tool's tilt limit of the cup's
  axis, and the cup itself within the tilt limit of straight down. A seal is a
  fixed constraint of limited force (the vacuum's pull): a knock or a heavy
  swing can tear the object off.
- **Gripper.** The fingers close by their motors; the gripper holds only when
  both fingers touch the same object, and then the grasp is a constraint of
  limited force (the fingers' friction), in addition to the contact forces.
- **Slips.** While a tool holds the object, a drift of the object relative to
  the tool beyond :attr:`SimRobot.slip_distance` or :attr:`SimRobot.slip_angle`
  breaks the hold: the object falls as physics lets it, and the judge records
  a drop.

The object's true pose and mesh are read here only to simulate the seal (what
a real vacuum sensor would report); nothing of it reaches the caller but
success or failure.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pybullet as p
import trimesh
from scipy.spatial import cKDTree

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..geometry.se3 import invert_transform, rotation_angle
from ..robot.arms import ParallelGripper, RobotState, SuctionTool
from ..robot.cell import StaticCell
from ..robot.interface import DEFAULT_FPS, ActionResult, FrameCallback, MotionResult
from ..robot.model import RobotModel
from .objects import get_object_pose
from .world import SimWorld

__all__ = ["SimRobot"]

logger = logging.getLogger(__name__)


@dataclass
class _Hold:
    constraint: int
    body: int
    T_tool_obj: np.ndarray


class SimRobot:
    """The robot interface over a simulated world.

    Parameters
    ----------
    world : SimWorld
        A world built with its robot.
    rng : numpy.random.Generator
        Randomness of the camera noise.
    model : RobotModel, optional
        The robot's own model (default: built from the world's arm specs).
    max_speed : float
        Joint speed (rad/s) at which paths are timed.
    """

    #: Largest distance (m) between a lip point and the surface for a seal.
    seal_gap: float = 0.004
    #: Pull of the vacuum (N): the most force the seal constraint applies.
    suction_force: float = 150.0
    #: Most force (N) the fingers' friction holds with.
    grasp_force: float = 150.0
    #: Finger closing force (N per finger).
    finger_force: float = 40.0
    #: Drift of a held object beyond which the hold breaks (m, rad).
    slip_distance: float = 0.02
    slip_angle: float = float(np.deg2rad(20.0))
    #: Joint error (rad) beyond which an arm is taken as blocked.
    block_error: float = 0.2
    #: Joint error (rad) within which the end of a path is reached.
    reach_tolerance: float = 0.01
    #: External force on the held object (N, the mean of the last few steps) that a
    #: guarded motion takes as contact (a wrist force sensor with the payload's
    #: weight and inertia compensated).
    contact_force: float = 1.5
    #: A guarded motion moves at this fraction of ``max_speed`` (slow enough to
    #: stop within a millimetre or two), and takes the arm as blocked (a finger
    #: on the floor, felt in the joint torques) at this joint error (rad) for
    #: ``guard_block_time`` (s).
    guard_speed: float = 0.1
    guard_block_error: float = 0.02
    guard_block_time: float = 0.1

    def __init__(
        self,
        world: SimWorld,
        rng: np.random.Generator,
        model: RobotModel | None = None,
        max_speed: float = 1.0,
    ) -> None:
        if world.robot is None:
            raise ValueError("the world was built without its robot (with_robot=False)")
        if max_speed <= 0:
            raise ValueError(f"max_speed must be positive, got {max_speed}")
        self.world = world
        self.rng = rng
        self.model = model or RobotModel(world.robot.specs)
        self.cell: StaticCell = world.cell
        self.max_speed = float(max_speed)
        self._bodies = world.robot
        self._holds: dict[str, _Hold] = {}
        self._surfaces: dict[int, tuple[cKDTree, np.ndarray]] = {}
        self.suction_arm = self._bodies.tool_arm(SuctionTool)
        self.gripper_arm = self._bodies.tool_arm(ParallelGripper)

    def reset(self) -> None:
        """Let go of everything and put both arms at home, gripper open (between tasks).

        A set-up step of the simulation, not a motion: the arms are placed, not moved.
        """
        for arm in list(self._holds):
            self._drop(arm)
            self.world.judge.set_held(arm, False)
        for arm, spec in self._bodies.specs.items():
            self._bodies.reset_joint_positions(arm, spec.home)
        self._bodies.reset_gripper_opening(self._bodies.specs[self.gripper_arm].tool.max_opening)

    # ---------------------------------------------------------------- sensing
    @property
    def camera(self) -> CameraModel:
        """The torso camera's model."""
        return self.world.camera

    def capture(self) -> RGBDFrame:
        """A noisy RGB-D frame now."""
        return self.world.capture(self.rng)

    def joint_states(self) -> RobotState:
        """Joint positions of both arms and the gripper opening now."""
        return self.world.robot_state()

    def holding(self, arm: str) -> bool:
        """Whether ``arm``'s tool holds something (the vacuum sensor, the finger gap)."""
        self._bodies.check_arm(arm)
        return arm in self._holds

    # ----------------------------------------------------------------- motion
    def _step(self) -> None:
        self.world.step(1)
        for arm in list(self._holds):
            hold = self._holds[arm]
            T_tool = self._bodies.link_pose(arm, self._bodies.specs[arm].tool.link)
            T_obj = get_object_pose(hold.body, self.world.client.id)
            drift = invert_transform(T_tool) @ T_obj
            dist = np.linalg.norm(drift[:3, 3] - hold.T_tool_obj[:3, 3])
            angle = rotation_angle(drift[:3, :3], hold.T_tool_obj[:3, :3])
            if dist > self.slip_distance or angle > self.slip_angle:
                self._drop(arm)
                why = f"slipped {100 * dist:.1f} cm, {np.rad2deg(angle):.0f} deg"
                self.world.judge.note_lost(arm, why)
                logger.info("%s arm lost its object: %s", arm, why)

    def _external_force(self, body: int) -> np.ndarray:
        """Force (N, world) on ``body`` from everything but the robot.

        What a wrist force sensor feels of the held object's contacts, its weight
        and inertia compensated.
        """
        cid = self.world.client.id
        robot_bodies = set(self._bodies.bodies.values())
        total = np.zeros(3)
        for c in p.getContactPoints(bodyA=body, physicsClientId=cid):
            if c[2] in robot_bodies:
                continue
            # On A (the object): the normal force along B's normal, and friction.
            total += c[9] * np.asarray(c[7]) + c[10] * np.asarray(c[11]) + c[12] * np.asarray(c[13])
        return total

    def _drop(self, arm: str) -> None:
        hold = self._holds.pop(arm, None)
        if hold is not None:
            p.removeConstraint(hold.constraint, physicsClientId=self.world.client.id)

    def follow_path(
        self,
        arm: str,
        path: np.ndarray,
        on_frame: FrameCallback | None = None,
        fps: float = DEFAULT_FPS,
        stop_at_contact: bool = False,
    ) -> MotionResult:
        """Move ``arm`` through ``path (n, 7)`` by position control, capturing frames.

        Parameters
        ----------
        arm : str
            ``"left"`` or ``"right"``.
        path : (n, 7) float
            Waypoints (rad) inside the joint limits; the motion starts from the
            arm's current joint positions.
        on_frame : callable, optional
            ``on_frame(frame, state)`` for every captured frame; returning
            ``False`` stops the arm where it is.
        fps : float
            Frames per second of simulated time (0 captures none).
        stop_at_contact : bool
            A guarded motion: the arm stops where the object it holds meets
            something with more than :attr:`contact_force` (e.g. it rests on the
            floor); the result then has ``contact`` set and ``success`` True. It
            moves at ``guard_speed`` of the speed, and the arm is taken as
            blocked sooner (``guard_block_error``). Without a held object only
            the arm's own blocking stops it.

        Returns
        -------
        MotionResult
        """
        path = self.model.check_path(arm, path)
        if not np.isfinite(fps) or fps < 0:
            raise ValueError(f"fps must be a non-negative number, got {fps}")
        robot = self._bodies
        dt = 1.0 / 240.0
        wps = np.vstack([robot.joint_positions(arm), path])
        speed = self.max_speed * (self.guard_speed if stop_at_contact else 1.0)
        seg = np.abs(np.diff(wps, axis=0)).max(axis=1) / speed
        times = np.concatenate([[0.0], np.cumsum(np.maximum(seg, 1e-6))])
        t_end = float(times[-1])
        period = 1.0 / fps if fps > 0 else np.inf
        next_frame = 0.0
        frames, max_error, t = 0, 0.0, 0.0
        blocked_for = 0.0
        settle_limit = t_end + 1.0
        reason = ""
        guard = self._holds.get(arm) if stop_at_contact else None
        block_error, block_time = (
            (self.guard_block_error, self.guard_block_time)
            if stop_at_contact
            else (self.block_error, 0.25)
        )
        recent: list[np.ndarray] = []
        contact = False
        while True:
            if on_frame is not None and t >= next_frame - 1e-9:
                frame = self.capture()
                frames += 1
                next_frame += period
                if on_frame(frame, self.joint_states()) is False:
                    reason = "stopped by the frame callback"
                    break
            tc = min(t, t_end)
            k = int(np.clip(np.searchsorted(times, tc, side="right") - 1, 0, len(seg) - 1))
            s = (tc - times[k]) / max(times[k + 1] - times[k], 1e-9)
            q_des = wps[k] + np.clip(s, 0.0, 1.0) * (wps[k + 1] - wps[k])
            qd_des = (
                (wps[k + 1] - wps[k]) / max(times[k + 1] - times[k], 1e-9)
                if t < t_end
                else 0 * q_des
            )
            robot.command(arm, q_des, qd_des)
            self._step()
            t += dt
            q = robot.joint_positions(arm)
            err = float(np.abs(q - q_des).max())
            max_error = max(max_error, err)
            blocked_for = blocked_for + dt if err > block_error else 0.0
            if guard is not None and arm in self._holds:
                recent = [*recent[-2:], self._external_force(guard.body)]
                force = float(np.linalg.norm(np.mean(recent, axis=0)))
                if force > self.contact_force:
                    contact = True
                    logger.info(
                        "follow_path: contact (%.1f N on the held object) at %.0f %% of the path",
                        force,
                        100 * min(t / max(t_end, 1e-9), 1.0),
                    )
                    break
            if blocked_for > block_time:
                reason = (
                    f"the {arm} arm is blocked: {err:.2f} rad behind its path at "
                    f"{100 * min(t / max(t_end, 1e-9), 1.0):.0f} % of it"
                )
                break
            if t >= t_end and np.abs(q - wps[-1]).max() < self.reach_tolerance:
                break
            if t >= settle_limit:
                reason = (
                    f"the {arm} arm did not reach the end of its path "
                    f"({np.abs(q - wps[-1]).max():.3f} rad away)"
                )
                break
        if reason or contact:
            robot.command(arm, robot.joint_positions(arm))  # hold where it stopped
        if reason:
            logger.info("follow_path: %s", reason)
        return MotionResult(
            success=not reason,
            reason=reason or ("stopped at contact" if contact else ""),
            contact=contact,
            frames=frames,
            duration=t,
            max_error=max_error,
            holding={a: a in self._holds for a in robot.arm_names},
            state=self.joint_states(),
        )

    def wait(
        self, seconds: float, on_frame: FrameCallback | None = None, fps: float = DEFAULT_FPS
    ) -> int:
        """Let ``seconds`` of simulated time pass with the arms holding still; returns frames."""
        steps = int(round(seconds * 240))
        period = int(round(240 / fps)) if fps > 0 else 0
        frames = 0
        for k in range(steps):
            if on_frame is not None and period and k % period == 0:
                frames += 1
                if on_frame(self.capture(), self.joint_states()) is False:
                    break
            self._step()
        return frames

    # ------------------------------------------------------------------ tools
    def _attach(self, arm: str, body: int, max_force: float) -> None:
        """Hold ``body`` on ``arm``'s tool where it is, with a fixed constraint of limited force."""
        robot, cid = self._bodies, self.world.client.id
        tool = robot.specs[arm].tool.link
        link = robot.link_index(arm, tool)
        T_tool_obj = invert_transform(robot.link_pose(arm, tool)) @ get_object_pose(body, cid)
        # Constraint frames are given relative to the centres of mass of link and body.
        state = p.getLinkState(robot.bodies[arm], link, physicsClientId=cid)
        com_pos, com_quat = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        rel_pos, rel_quat = p.multiplyTransforms(
            *p.invertTransform(state[0], state[1]), com_pos, com_quat
        )
        c = p.createConstraint(
            robot.bodies[arm],
            link,
            body,
            -1,
            p.JOINT_FIXED,
            [0, 0, 0],
            parentFramePosition=rel_pos,
            childFramePosition=[0, 0, 0],
            parentFrameOrientation=rel_quat,
            childFrameOrientation=[0, 0, 0, 1],
            physicsClientId=cid,
        )
        p.changeConstraint(c, maxForce=max_force, physicsClientId=cid)
        self._holds[arm] = _Hold(c, body, T_tool_obj)
        self.world.judge.set_held(arm, True)

    def _surface(self, asset) -> tuple[cKDTree, np.ndarray]:
        """A dense sample of an object's true surface (a KD-tree, the face of each sample)."""
        key = id(asset)
        if key not in self._surfaces:
            n = int(np.clip(asset.mesh.area / 1e-6, 5_000, 60_000))  # about one per mm^2
            points, faces = trimesh.sample.sample_surface_even(asset.mesh, n, seed=0)
            self._surfaces[key] = (cKDTree(points), np.asarray(faces))
        return self._surfaces[key]

    def _seal(self) -> tuple[int | None, str]:
        """The task object the cup's lip seals on, or None and why not."""
        arm = self.suction_arm
        tool: SuctionTool = self._bodies.specs[arm].tool
        T_tip = self._bodies.link_pose(arm, tool.link)
        tilt = tool.approach_tilt(T_tip)
        if tilt > tool.tilt_limit + 1e-9:
            return None, (
                f"the cup is tilted {np.rad2deg(tilt):.0f} deg from straight down, beyond its "
                f"limit of {np.rad2deg(tool.tilt_limit):.0f} deg"
            )
        angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        ring = np.stack([np.cos(angles), np.sin(angles), np.zeros(8)], axis=1) * tool.radius * 0.9
        lip = np.vstack([np.zeros(3), ring]) @ T_tip[:3, :3].T + T_tip[:3, 3]
        best = (0, None)
        for body, asset in self.world.objects.items():
            T_obj = get_object_pose(body, self.world.client.id)
            local = (lip - T_obj[:3, 3]) @ T_obj[:3, :3]
            tree, faces = self._surface(asset)
            dist, nearest = tree.query(local)
            tri = faces[nearest]
            on = dist <= self.seal_gap
            if on.sum() > best[0]:
                best = (int(on.sum()), body)
            if on.all():
                normals = asset.mesh.face_normals[tri] @ T_obj[:3, :3].T
                cos = normals @ (-T_tip[:3, 2])
                worst = float(np.rad2deg(np.arccos(np.clip(cos.min(), -1, 1))))
                if worst > np.rad2deg(tool.tilt_limit):
                    return None, (
                        f"the surface under the cup is at {worst:.0f} deg to its axis "
                        f"(limit {np.rad2deg(tool.tilt_limit):.0f} deg): no seal"
                    )
                return body, ""
        if best[1] is None:
            return None, "the cup's lip touches no surface: suction on nothing"
        return None, f"only {best[0]} of 9 points of the cup's lip touch the surface: no seal"

    def suction_on(self) -> ActionResult:
        """Switch the suction on; success only if the cup seals on the object."""
        arm = self.suction_arm
        if arm in self._holds:
            return ActionResult(True, "already holding", True, self.joint_states())
        body, why = self._seal()
        if body is None:
            logger.info("suction_on failed: %s", why)
            return ActionResult(False, why, False, self.joint_states())
        self._attach(arm, body, self.suction_force)
        return ActionResult(True, "", True, self.joint_states())

    def suction_off(self) -> ActionResult:
        """Switch the suction off; the object falls free of the cup."""
        arm = self.suction_arm
        held = arm in self._holds
        self._drop(arm)
        if held:
            self.world.judge.note_release(arm)
        return ActionResult(True, "" if held else "nothing was held", False, self.joint_states())

    def _finger_contacts(self) -> dict[int, set[str]]:
        robot, cid = self._bodies, self.world.client.id
        arm = self.gripper_arm
        fingers = robot.specs[arm].tool.finger_links
        touched: dict[int, set[str]] = {}
        for name in fingers:
            for c in p.getContactPoints(
                bodyA=robot.bodies[arm], linkIndexA=robot.link_index(arm, name), physicsClientId=cid
            ):
                if c[2] in self.world.objects:
                    touched.setdefault(c[2], set()).add(name)
        return touched

    def close_gripper(self) -> ActionResult:
        """Close the fingers; success only if both touch the same object."""
        arm = self.gripper_arm
        robot = self._bodies
        if arm in self._holds:
            return ActionResult(True, "already holding", True, self.joint_states())
        robot.command_gripper(0.0, self.finger_force)
        last = robot.gripper_opening()
        for k in range(240):  # at most 1 s
            self._step()
            if k % 12 == 11:
                now = robot.gripper_opening()
                if abs(now - last) < 2e-4:
                    break
                last = now
        fingers = set(robot.specs[arm].tool.finger_links)
        for body, names in self._finger_contacts().items():
            if names == fingers:
                self._attach(arm, body, self.grasp_force)
                return ActionResult(True, "", True, self.joint_states())
        opening = robot.gripper_opening()
        touched = self._finger_contacts()
        why = (
            f"only one finger touches an object (opening {1000 * opening:.1f} mm)"
            if touched
            else f"the fingers closed on nothing (opening {1000 * opening:.1f} mm)"
        )
        logger.info("close_gripper: %s", why)
        return ActionResult(False, why, False, self.joint_states())

    def open_gripper(self) -> ActionResult:
        """Open the fingers fully, releasing what they hold."""
        arm = self.gripper_arm
        held = arm in self._holds
        self._drop(arm)
        if held:
            self.world.judge.note_release(arm)
        robot = self._bodies
        robot.command_gripper(robot.specs[arm].tool.max_opening, self.finger_force)
        for _ in range(120):
            self._step()
        return ActionResult(True, "" if held else "nothing was held", False, self.joint_states())
