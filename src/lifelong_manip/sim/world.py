"""The simulated work cell: table, dual-arm robot, camera, target bin and task objects.

>>> with SimWorld() as world:                         # doctest: +SKIP
...     body = world.setup_task(paper_protocol(seed=0)[0])
...     frame = world.capture(np.random.default_rng(0))
...     state = world.robot_state()

The cell's static bodies come from the robot's description of its cell
(:class:`~lifelong_manip.robot.cell.StaticCell`). What the robot may use goes
through :class:`~lifelong_manip.sim.backend.SimRobot`, the simulated back end
of the robot interface: noisy RGB-D with the camera model, joint encoders,
motion by physics, suction and gripper. Everything else, such as object poses
and meshes, goes through :attr:`SimWorld.judge`.
"""

from __future__ import annotations

import logging
import time as _time

import numpy as np
import pybullet as p

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..geometry.se3 import look_at
from ..robot.arms import RobotState, default_arm_specs
from ..robot.camera import default_camera
from ..robot.cell import StaticCell
from ..robot.layout import SceneLayout
from .cell import build_cell
from .judge import REST_WINDOW, GroundTruthJudge
from .noise import DepthNoiseModel
from .objects import ObjectAsset, builtin_object, create_object_body, set_object_pose
from .rendering import BulletClient, connect, render
from .robot import DualArmRobot
from .sensor import RGBDSensor
from .tasks import Task

__all__ = ["VERDICT_MIN_STEPS", "VERDICT_SETTLE_STEPS", "SimWorld"]

#: Physics steps (at most; 10 s of simulated time) the evaluation lets a released
#: object come to rest before the judge's verdict.
VERDICT_SETTLE_STEPS = 2400
#: Physics steps the evaluation always takes before the verdict: the judge's rest window.
VERDICT_MIN_STEPS = int(round(REST_WINDOW / (1.0 / 240.0)))

logger = logging.getLogger(__name__)

_TIME_STEP = 1.0 / 240.0


class SimWorld:
    """A headless PyBullet world of the paper's setup.

    Parameters
    ----------
    layout : SceneLayout, optional
        Positions of the table, robot, camera, pick area and bin.
    renderer : {"auto", "egl", "tiny"}
        ``"auto"`` uses the EGL plugin when it loads, else TinyRenderer.
    noise : DepthNoiseModel, optional
        Camera noise (default: the L515-like model).
    with_robot : bool
        Load the two arms (tests of objects alone can skip them).
    """

    def __init__(
        self,
        layout: SceneLayout | None = None,
        renderer: str = "auto",
        noise: DepthNoiseModel | None = None,
        with_robot: bool = True,
    ) -> None:
        self.layout = layout or SceneLayout()
        self.client: BulletClient = connect(renderer)
        cid = self.client.id
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setTimeStep(_TIME_STEP, physicsClientId=cid)
        self.time = 0.0
        self.render_s = 0.0  # wall seconds spent rendering frames
        self.sensor = RGBDSensor(
            camera=default_camera(self.layout), noise=noise or DepthNoiseModel()
        )
        self.cell = StaticCell.from_layout(self.layout)
        self.region = self.cell.region
        self.static_bodies: dict[str, int] = build_cell(self.cell, cid)
        self.robot: DualArmRobot | None = (
            DualArmRobot(cid, default_arm_specs(self.layout)) if with_robot else None
        )
        self.objects: dict[int, ObjectAsset] = {}
        self.judge = GroundTruthJudge(
            cid, self.objects, self.static_bodies, self.robot, self.region
        )
        # Bodies taken off the scene, kept (static, far away) for reuse: pybullet
        # reuses a removed body's id, and its EGL renderer then draws the new body
        # with the old one's texture (bullet3 pull request 4805).
        self._parked: dict[tuple, list[int]] = {}

    # ---------------------------------------------------------------- objects
    def add_object(self, asset: ObjectAsset | str, T_world_obj: np.ndarray) -> int:
        """Put a task object at ``T_world_obj (4, 4)``, at rest; returns its body id.

        A body of the same asset removed earlier is reused rather than a new one
        created (see :meth:`remove_object`).
        """
        if isinstance(asset, str):
            asset = builtin_object(asset)
        T = np.asarray(T_world_obj, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_obj must have shape (4, 4), got {T.shape}")
        pool = self._parked.get(_asset_key(asset))
        if pool:
            body = pool.pop()
            cid = self.client.id
            p.changeDynamics(
                body,
                -1,
                mass=asset.mass,
                localInertiaDiagonal=asset.inertia_diagonal.tolist(),
                physicsClientId=cid,
            )
            set_object_pose(body, T, cid)
            p.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        else:
            body = create_object_body(asset, T, self.client.id)
        self.objects[body] = asset
        return body

    def remove_object(self, body: int) -> None:
        """Take a task object off the scene.

        The body is not deleted: it is made static and parked far outside the cell,
        out of every camera's view, and reused by the next :meth:`add_object` of the
        same asset. Deleting it would let pybullet give its id to the next body,
        which its EGL renderer then draws with the deleted body's texture.
        """
        if body not in self.objects:
            raise ValueError(f"body {body} is not a task object; known: {sorted(self.objects)}")
        asset = self.objects.pop(body)
        cid = self.client.id
        n_parked = sum(len(v) for v in self._parked.values())
        park = np.eye(4)
        park[:3, 3] = (_PARK_X + 2.0 * n_parked, 0.0, -_PARK_DEPTH)
        p.changeDynamics(body, -1, mass=0.0, physicsClientId=cid)  # static while parked
        set_object_pose(body, park, cid)
        p.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        self._parked.setdefault(_asset_key(asset), []).append(body)

    def clear_objects(self) -> None:
        """Remove every task object."""
        for body in list(self.objects):
            self.remove_object(body)

    def setup_task(self, task: Task, asset: ObjectAsset | None = None, settle: bool = True) -> int:
        """Clear the table and put the task's object at its initial pose; returns its body id."""
        asset = asset or builtin_object(task.object_name)
        self.clear_objects()
        T = task.pose(asset, table_z=0.0)
        T[2, 3] += 0.001  # drop from 1 mm so the object settles onto the table
        body = self.add_object(asset, T)
        if settle:
            self.settle()
        return body

    # ---------------------------------------------------------------- physics
    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of 1/240 s; the judge watches every step."""
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=self.client.id)
            self.time += _TIME_STEP
            self.judge.observe(self.time)

    def settle(
        self, max_steps: int = 720, speed_tol: float = 1e-3, min_steps: int | None = None
    ) -> int:
        """Step until every task object is at rest (or ``max_steps``); returns steps taken.

        At least ``min_steps`` are taken (default :data:`VERDICT_MIN_STEPS`), so that the
        judge's rest test sees a whole window of poses after the last motion.
        """
        min_steps = VERDICT_MIN_STEPS if min_steps is None else int(min_steps)
        steps = 0
        while steps < max_steps:
            self.step(24)
            steps += 24
            if steps < min_steps:
                continue
            speeds = [
                np.linalg.norm(np.concatenate(p.getBaseVelocity(b, physicsClientId=self.client.id)))
                for b in self.objects
            ]
            if all(s < speed_tol for s in speeds):
                break
        return steps

    # ---------------------------------------------------------------- sensing
    @property
    def camera(self) -> CameraModel:
        """The torso camera's model (intrinsics and ``T_world_cam``)."""
        return self.sensor.camera

    def capture(self, rng: np.random.Generator) -> RGBDFrame:
        """A noisy RGB-D frame from the torso camera, as the real sensor gives it.

        The wall time of rendering and noise adds up in :attr:`render_s`.
        """
        t0 = _time.perf_counter()
        frame = self.sensor.capture(self.client, rng, time=self.time)
        self.render_s += _time.perf_counter() - t0
        return frame

    def robot_state(self) -> RobotState:
        """Joint positions of both arms and the gripper opening (the encoders)."""
        if self.robot is None:
            raise RuntimeError("this world was built without the robot")
        return self.robot.state(self.time)

    def overview(self, width: int = 960, height: int = 720) -> np.ndarray:
        """An RGB picture ``(height, width, 3) uint8`` of the whole cell from a viewer's corner."""
        f = 0.9 * width
        cam = CameraModel.from_intrinsics(
            f,
            f,
            width / 2,
            height / 2,
            width,
            height,
            T_world_cam=look_at(np.array([1.45, 0.95, 1.05]), np.array([0.25, -0.05, 0.12])),
        )
        return render(self.client, cam, segmentation=False, shadow=True).rgb

    # -------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Disconnect from pybullet (idempotent)."""
        self.client.close()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_PARK_X = 100.0  # parked task bodies lie 2 m apart from here along x (metres) ...
_PARK_DEPTH = 50.0  # ... this far below the table


def _asset_key(asset: ObjectAsset) -> tuple:
    """What makes two assets interchangeable bodies: their name and files."""
    return (asset.name, str(asset.visual_path), str(asset.urdf_path), float(asset.mass))
