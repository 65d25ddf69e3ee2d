"""Pick-and-place tasks: which object, where, on which face, turned how.

A :class:`Task` says how one object starts on the table. The paper's protocol
(:func:`paper_protocol`) is 55 tasks in random order: 15 cracker box, 15 sugar
box, 15 mustard bottle and 10 bleach cleanser (the bleach only stands or lies
flat, which its resting rotations already encode).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from ..robot.layout import SceneLayout
from .objects import BUILTIN_OBJECTS, ObjectAsset, builtin_object

__all__ = ["PAPER_COUNTS", "Task", "generate_tasks", "paper_protocol", "task_by_index"]

#: Number of tasks per object in the paper's sequence of 55.
PAPER_COUNTS = {"cracker_box": 15, "sugar_box": 15, "mustard_bottle": 15, "bleach_cleanser": 10}


@dataclass(frozen=True)
class Task:
    """The initial placement of one object.

    Attributes
    ----------
    index : int
        Position of the task in its sequence.
    object_name : str
        Name of the object (a built-in name or a user object's name).
    face : int
        Index into the object's ``resting_rotations``.
    yaw : float
        Rotation about the world z axis (rad), applied after the resting rotation.
    xy : tuple[float, float]
        Position of the object's frame on the table (m).
    """

    index: int
    object_name: str
    face: int
    yaw: float
    xy: tuple[float, float]

    def pose(self, asset: ObjectAsset, table_z: float = 0.0) -> np.ndarray:
        """Initial ``T_world_obj (4, 4)`` of the object, resting on the table."""
        if asset.name != self.object_name:
            raise ValueError(
                f"task {self.index} is for {self.object_name!r}, got asset {asset.name!r}"
            )
        return asset.resting_pose(self.face, self.yaw, np.asarray(self.xy), table_z)

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        d = asdict(self)
        d["xy"] = list(self.xy)
        return d

    @classmethod
    def from_dict(cls, data: Mapping) -> Task:
        """Inverse of :meth:`to_dict`."""
        return cls(
            int(data["index"]),
            str(data["object_name"]),
            int(data["face"]),
            float(data["yaw"]),
            (float(data["xy"][0]), float(data["xy"][1])),
        )


def _resolve(objects: Sequence[str] | Mapping[str, ObjectAsset]) -> dict[str, ObjectAsset]:
    if isinstance(objects, Mapping):
        return dict(objects)
    return {name: builtin_object(name) for name in objects}


def generate_tasks(
    counts: Mapping[str, int],
    rng: np.random.Generator,
    layout: SceneLayout | None = None,
    assets: Mapping[str, ObjectAsset] | None = None,
    shuffle: bool = True,
) -> list[Task]:
    """Generate a sequence of tasks.

    Parameters
    ----------
    counts : mapping of object name to number of tasks
    rng : numpy.random.Generator
        The only source of randomness: the same seed gives the same tasks.
    layout : SceneLayout, optional
        Its ``pick_area`` bounds the positions (default layout if omitted).
    assets : mapping of name to ObjectAsset, optional
        Objects that are not built-in (user meshes); built-ins are looked up.
    shuffle : bool
        Put the tasks in random order (else grouped by object).

    Returns
    -------
    list of Task
        Each object on a random resting face with a uniform random yaw, at a
        uniform random position in the pick area such that its footprint stays
        within ``layout.object_margin`` of the pick area (clear of the bin).
    """
    layout = layout or SceneLayout()
    assets = dict(assets or {})
    for name in counts:
        if name not in assets:
            if name not in BUILTIN_OBJECTS:
                raise ValueError(
                    f"unknown object {name!r}: expected a built-in object "
                    f"({', '.join(BUILTIN_OBJECTS)}) or one passed in `assets`"
                )
            assets[name] = builtin_object(name)
        if int(counts[name]) < 0:
            raise ValueError(f"task count for {name!r} must be >= 0, got {counts[name]}")
    names = [name for name, n in counts.items() for _ in range(int(n))]
    if shuffle:
        names = [names[i] for i in rng.permutation(len(names))]
    tasks = []
    for i, name in enumerate(names):
        asset = assets[name]
        face = int(rng.integers(len(asset.resting_rotations)))
        yaw = float(rng.uniform(-np.pi, np.pi))
        xy = _sample_position(asset, face, yaw, layout, rng)
        tasks.append(Task(index=i, object_name=name, face=face, yaw=yaw, xy=xy))
    return tasks


def _sample_position(
    asset: ObjectAsset,
    face: int,
    yaw: float,
    layout: SceneLayout,
    rng: np.random.Generator,
    tries: int = 100,
) -> tuple[float, float]:
    """A uniform position in the pick area whose footprint stays in the objects' area."""
    area = layout.pick_area
    allowed = area.grown(layout.object_margin)
    T = asset.resting_pose(face, yaw, np.zeros(2))
    footprint = asset.mesh.vertices @ T[:2, :3].T  # xy of the vertices around the centre
    lo, hi = footprint.min(axis=0), footprint.max(axis=0)
    for _ in range(tries):
        xy = np.array([rng.uniform(area.x_min, area.x_max), rng.uniform(area.y_min, area.y_max)])
        if (
            xy[0] + lo[0] >= allowed.x_min
            and xy[0] + hi[0] <= allowed.x_max
            and xy[1] + lo[1] >= allowed.y_min
            and xy[1] + hi[1] <= allowed.y_max
        ):
            return float(xy[0]), float(xy[1])
    raise ValueError(
        f"{asset.name} on face {face} does not fit in the objects' area {allowed} of the layout"
    )


def paper_protocol(seed: int = 0, layout: SceneLayout | None = None) -> list[Task]:
    """The paper's 55 tasks (15 cracker, 15 sugar, 15 mustard, 10 bleach) in random order."""
    return generate_tasks(PAPER_COUNTS, np.random.default_rng(seed), layout)


def task_by_index(tasks: Sequence[Task], index: int) -> Task:
    """The task at ``index``, with an error that names the valid range."""
    if not 0 <= index < len(tasks):
        raise ValueError(f"unknown task index {index}: expected 0 <= index < {len(tasks)}")
    return tasks[index]
