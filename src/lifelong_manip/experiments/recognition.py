"""Simulated recordings for the recognition ablation (evaluation code: it drives the simulator).

Lives in ``experiments/`` because it reads the simulator (task objects, and the
simulator's segmentation as a fallback); the recognition package itself only
sees crops.
"""

from __future__ import annotations

import logging

import numpy as np

from ..perception import find_table, segment_object
from ..recognition.crop import crop_object
from ..recognition.recording import Recording
from ..sim.objects import builtin_object
from ..sim.tasks import Task, paper_protocol
from ..sim.world import SimWorld

__all__ = ["render_recording"]

logger = logging.getLogger(__name__)


def render_recording(
    seed: int = 0,
    views: int = 8,
    size: int = 128,
    ground_truth_masks: bool = False,
    other_face_fraction: float = 0.25,
) -> Recording:
    """Render the paper's 55-task protocol for ``seed`` in the simulator.

    Per task: the object is set up at its initial pose and the torso camera's
    noisy frame is the query; its mask comes from
    :func:`lifelong_manip.perception.segment_object` (what the robot uses; the
    simulator's segmentation if that fails or ``ground_truth_masks``). Then
    ``views`` more frames stand in for the tracker's frames during manipulation:
    the object turned to yaws spread over the full circle, a fraction
    ``other_face_fraction`` of them on another resting face.

    Parameters
    ----------
    seed : int
        Task sequence seed and noise seed.
    views : int
        Manipulation views per task V.
    size : int
        Crop side S.
    ground_truth_masks : bool
        Use the simulator's segmentation instead of the depth segmentation.
    other_face_fraction : float
        Fraction of the views on a random other face.

    Returns
    -------
    Recording
        Without features.
    """
    tasks = paper_protocol(seed)
    names = tuple(sorted({t.object_name for t in tasks}))
    rng = np.random.default_rng(seed + 7919)
    world = SimWorld(with_robot=False)
    try:
        workspace = world.layout.workspace()
        table = None

        def shot(body: int) -> np.ndarray:
            nonlocal table
            frame = world.capture(rng)
            mask = None
            if not ground_truth_masks:
                try:
                    if table is None:
                        table = find_table(frame, rng)
                    mask = segment_object(frame, table, workspace=workspace)
                except ValueError as err:
                    logger.warning("depth segmentation failed (%s); using the simulator's", err)
            if mask is None:
                mask = world.sensor.render_perfect(world.client).segmentation == body
            return crop_object(frame.rgb, mask, size=size)

        q_crops, v_crops = [], []
        for task in tasks:
            asset = builtin_object(task.object_name)
            q_crops.append(shot(world.setup_task(task, asset)))
            crops = []
            n_faces = len(asset.resting_rotations)
            for j in range(views):
                face = task.face
                if n_faces > 1 and rng.random() < other_face_fraction:
                    face = int(rng.choice([f for f in range(n_faces) if f != task.face]))
                yaw = task.yaw + 2 * np.pi * (j + 1) / (views + 1) + rng.normal(0, 0.1)
                view = Task(task.index, task.object_name, face, float(yaw), task.xy)
                crops.append(shot(world.setup_task(view, asset, settle=False)))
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
