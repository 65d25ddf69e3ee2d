"""The ground-truth judge: the only reader of the simulator's truth.

Object poses, ground-truth meshes, containment in the target region, and
contacts between bodies. Metrics and experiment scoring use it; perception,
pose estimation, recognition, memory and planning must not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p
import trimesh

from .objects import ObjectAsset, get_object_pose
from .region import TargetRegion

__all__ = ["Contact", "GroundTruthJudge"]


@dataclass(frozen=True)
class Contact:
    """One contact point between two bodies (world frame, metres).

    ``distance`` is negative when the bodies penetrate.
    """

    body_a: int
    body_b: int
    link_a: int
    link_b: int
    position_a: tuple[float, float, float]
    position_b: tuple[float, float, float]
    normal: tuple[float, float, float]
    distance: float


def _contacts(points) -> list[Contact]:
    return [
        Contact(c[1], c[2], c[3], c[4], tuple(c[5]), tuple(c[6]), tuple(c[7]), float(c[8]))
        for c in points
    ]


class GroundTruthJudge:
    """Reads the truth of a simulated world.

    Parameters
    ----------
    client : int
        PyBullet client id.
    objects : dict[int, ObjectAsset]
        Task objects by body id (the world keeps this up to date).
    """

    def __init__(self, client: int, objects: dict[int, ObjectAsset]) -> None:
        self.client = client
        self._objects = objects

    def _asset(self, body: int) -> ObjectAsset:
        if body not in self._objects:
            raise ValueError(f"body {body} is not a task object; known: {sorted(self._objects)}")
        return self._objects[body]

    def object_pose(self, body: int) -> np.ndarray:
        """True pose ``T_world_obj (4, 4)`` of a task object."""
        self._asset(body)
        return get_object_pose(body, self.client)

    def object_mesh(self, body: int, frame: str = "world") -> trimesh.Trimesh:
        """Ground-truth mesh of a task object, in the ``"world"`` or ``"object"`` frame."""
        mesh = self._asset(body).mesh.copy()
        if frame == "object":
            return mesh
        if frame != "world":
            raise ValueError(f"frame must be 'world' or 'object', got {frame!r}")
        mesh.apply_transform(self.object_pose(body))
        return mesh

    def inside_region(self, body: int, region: TargetRegion, tol: float = 0.0) -> bool:
        """Whether the whole object (every vertex of its true mesh) is inside the region."""
        return bool(np.all(region.contains(self.object_mesh(body).vertices, tol)))

    def contacts(self, body_a: int, body_b: int | None = None) -> list[Contact]:
        """Contact points of ``body_a`` (with ``body_b`` only, if given) after the last step."""
        kwargs = {} if body_b is None else {"bodyB": body_b}
        return _contacts(p.getContactPoints(bodyA=body_a, physicsClientId=self.client, **kwargs))

    def in_collision(self, body_a: int, body_b: int, margin: float = 0.0) -> bool:
        """Whether two bodies are closer than ``margin`` (penetrating if margin is 0)."""
        points = p.getClosestPoints(
            body_a, body_b, distance=max(margin, 0.0), physicsClientId=self.client
        )
        return (
            any(c[8] < margin - 1e-4 for c in points)
            if margin > 0
            else any(c[8] < -1e-4 for c in points)
        )

    def colliding_bodies(self, body: int, candidates: list[int], margin: float = 0.0) -> list[int]:
        """Which of ``candidates`` ``body`` is in collision with."""
        return [b for b in candidates if b != body and self.in_collision(body, b, margin)]
