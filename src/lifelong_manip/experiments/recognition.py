"""Simulated recordings for the recognition ablation (evaluation code: it drives the simulator).

Lives in ``experiments/`` because it drives the simulator (it puts the task
objects in place and knows which object each task is, for scoring); the
recognition package itself only sees crops. Every crop's mask comes from the
depth segmentation the robot uses (:func:`lifelong_manip.perception.segment_object`);
the simulator's segmentation and poses are never read.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..perception import find_table, segment_object
from ..recognition.crop import crop_object, crop_scale
from ..recognition.recording import Recording
from ..sim.objects import ObjectAsset, builtin_object, load_user_object
from ..sim.objects.bullet import set_object_pose
from ..sim.tasks import Task, generate_tasks, paper_protocol
from ..sim.world import SimWorld

__all__ = ["object_folders", "render_object_recording", "render_recording"]

logger = logging.getLogger(__name__)


def render_recording(
    seed: int = 0,
    views: int = 8,
    size: int = 128,
    other_face_fraction: float = 0.25,
    tasks: Sequence[Task] | None = None,
    assets: Mapping[str, ObjectAsset] | None = None,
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
        The tasks to render instead of ``paper_protocol(seed)``.
    assets : mapping of str to ObjectAsset, optional
        The objects of ``tasks`` by name (user meshes); names not in it are
        built-in objects.

    Returns
    -------
    Recording
        Without features; with every crop's scale (metres per crop pixel,
        :func:`lifelong_manip.recognition.crop_scale` of the mask and the
        frame's depth, what the robot's camera gives).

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

        def shot(what: str) -> tuple[np.ndarray, float]:
            nonlocal table
            frame = world.capture(rng)
            try:
                if table is None:
                    table = find_table(frame, rng)
                mask = segment_object(frame, table, workspace=workspace)
            except ValueError as err:
                raise RuntimeError(f"depth segmentation failed on {what}: {err}") from err
            crop = crop_object(frame.rgb, mask, size=size)
            return crop, crop_scale(mask, frame.depth, frame.camera.fx, size=size)

        known = dict(assets or {})
        assets = {name: known.get(name) or builtin_object(name) for name in names}
        q_crops, v_crops, q_scales, v_scales = [], [], [], []
        for task in tasks:
            asset = assets[task.object_name]
            body = world.setup_task(task, asset)  # dropped from 1 mm and settled
            crop, scale = shot(f"the query of task {task.index}")
            q_crops.append(crop)
            q_scales.append(scale)
            crops, scales = [], []
            n_faces = len(asset.resting_rotations)
            for j in range(views):
                face = task.face
                if n_faces > 1 and rng.random() < other_face_fraction:
                    face = int(rng.choice([f for f in range(n_faces) if f != task.face]))
                yaw = task.yaw + 2 * np.pi * (j + 1) / (views + 1) + rng.normal(0, 0.1)
                view = Task(task.index, task.object_name, face, float(yaw), task.xy)
                set_object_pose(body, view.pose(asset, table_z=0.0), world.client.id)
                crop, scale = shot(f"view {j} of task {task.index}")
                crops.append(crop)
                scales.append(scale)
            v_crops.append(np.stack(crops))
            v_scales.append(scales)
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
        query_scales=np.asarray(q_scales, np.float32),
        view_scales=np.asarray(v_scales, np.float32),
    )


def object_folders(root: str | Path) -> list[Path]:
    """The object folders under ``root`` (each subfolder holding a mesh), sorted by name.

    Raises
    ------
    ValueError
        If ``root`` is not a folder or holds no subfolder.
    """
    root = Path(root).expanduser()
    if not root.is_dir():
        raise ValueError(f"{root} is not a folder of object folders")
    folders = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not folders:
        raise ValueError(f"{root} holds no object folder")
    return folders


def render_object_recording(
    folders: Sequence[str | Path],
    tasks_per_object: int = 3,
    seed: int = 0,
    views: int = 8,
    size: int = 128,
    other_face_fraction: float = 0.25,
) -> Recording:
    """Render ``tasks_per_object`` tasks of every user object (the benchmark's protocol).

    The objects are loaded with :func:`lifelong_manip.sim.objects.load_user_object`
    (any number of them; YCB ``google_16k`` folders work), the tasks drawn by
    :func:`lifelong_manip.sim.tasks.generate_tasks` (random face, yaw and
    position, shuffled, seeded by ``seed``) and rendered by
    :func:`render_recording`.

    Parameters
    ----------
    folders : sequence of str or Path
        One folder per object.
    tasks_per_object : int
        Tasks per object.
    seed, views, size, other_face_fraction
        As in :func:`render_recording`.

    Returns
    -------
    Recording
        Without features; ``object_names`` are the objects' names.
    """
    if tasks_per_object < 1:
        raise ValueError(f"tasks_per_object must be >= 1, got {tasks_per_object}")
    loaded = [load_user_object(f) for f in folders]
    if not loaded:
        raise ValueError("no object folder given")
    assets = {a.name: a for a in loaded}
    if len(assets) != len(loaded):
        raise ValueError(f"object names repeat: {[a.name for a in loaded]}")
    tasks = generate_tasks(
        {name: tasks_per_object for name in assets}, np.random.default_rng(seed), assets=assets
    )
    return render_recording(
        seed,
        views=views,
        size=size,
        other_face_fraction=other_face_fraction,
        tasks=tasks,
        assets=assets,
    )
