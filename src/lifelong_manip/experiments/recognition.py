"""Simulated recordings for the recognition ablation (evaluation code: it drives the simulator).

Lives in ``experiments/`` because it drives the simulator (it puts the task
objects in place and knows which object each task is, for scoring); the
recognition package itself only sees crops. Every crop's mask comes from the
depth segmentation the robot uses (:func:`lifelong_manip.perception.segment_object`);
the simulator's segmentation and poses are never read.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from ..perception import find_table, segment_object
from ..recognition.crop import crop_object
from ..recognition.recording import Recording
from ..sim.objects import builtin_object
from ..sim.objects.bullet import set_object_pose
from ..sim.tasks import Task, paper_protocol
from ..sim.world import SimWorld

__all__ = ["render_recording"]

logger = logging.getLogger(__name__)


def render_recording(
    seed: int = 0,
    views: int = 8,
    size: int = 128,
    other_face_fraction: float = 0.25,
    tasks: Sequence[Task] | None = None,
) -> Recording:
    """Render the paper's 55-task protocol for ``seed`` (or ``tasks``) in the simulator.

    Per task: the object is set up at its initial pose and the torso camera's
    noisy frame is the query; its mask comes from
    :func:`lifelong_manip.perception.segment_object` (depth only, what the
    robot uses). Then ``views`` more frames stand in for the tracker's frames
    during manipulation: the object turned to yaws spread over the full circle,
    a fraction ``other_face_fraction`` of them on another resting face, each
    segmented the same way.

    The world reuses each object's body between tasks
    (:meth:`lifelong_manip.sim.world.SimWorld.remove_object`): pybullet's EGL
    renderer draws a body created after a removal with the removed body's
    texture (bullet3 pull request 4805), which once made the crops of one object
    show another object's print.

    Parameters
    ----------
    seed : int
        Task sequence seed and noise seed.
    views : int
        Manipulation views per task V.
    size : int
        Crop side S.
    other_face_fraction : float
        Fraction of the views on a random other face.
    tasks : sequence of Task, optional
        The tasks to render instead of ``paper_protocol(seed)`` (tests).

    Returns
    -------
    Recording
        Without features.

    Raises
    ------
    RuntimeError
        If the depth segmentation finds no object in a frame (the recording
        would otherwise need the simulator's segmentation).
    """
    tasks = list(paper_protocol(seed) if tasks is None else tasks)
    if not tasks:
        raise ValueError("no task to render")
    names = tuple(sorted({t.object_name for t in tasks}))
    rng = np.random.default_rng(seed + 7919)
    world = SimWorld(with_robot=False)
    try:
        workspace = world.layout.workspace()
        table = None

        def shot(what: str) -> np.ndarray:
            nonlocal table
            frame = world.capture(rng)
            try:
                if table is None:
                    table = find_table(frame, rng)
                mask = segment_object(frame, table, workspace=workspace)
            except ValueError as err:
                raise RuntimeError(f"depth segmentation failed on {what}: {err}") from err
            return crop_object(frame.rgb, mask, size=size)

        assets = {name: builtin_object(name) for name in names}
        q_crops, v_crops = [], []
        for task in tasks:
            asset = assets[task.object_name]
            body = world.setup_task(task, asset)  # dropped from 1 mm and settled
            q_crops.append(shot(f"the query of task {task.index}"))
            crops = []
            n_faces = len(asset.resting_rotations)
            for j in range(views):
                face = task.face
                if n_faces > 1 and rng.random() < other_face_fraction:
                    face = int(rng.choice([f for f in range(n_faces) if f != task.face]))
                yaw = task.yaw + 2 * np.pi * (j + 1) / (views + 1) + rng.normal(0, 0.1)
                view = Task(task.index, task.object_name, face, float(yaw), task.xy)
                set_object_pose(body, view.pose(asset, table_z=0.0), world.client.id)
                crops.append(shot(f"view {j} of task {task.index}"))
            v_crops.append(np.stack(crops))
            logger.info("rendered task %d (%s)", task.index, task.object_name)
    finally:
        world.close()
    return Recording(
        query_crops=np.stack(q_crops),
        view_crops=np.stack(v_crops),
        labels=np.array([names.index(t.object_name) for t in tasks], np.int64),
        object_names=names,
        task_index=np.arange(len(tasks), dtype=np.int64),
        seed=int(seed),
    )
