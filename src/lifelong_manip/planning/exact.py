"""An exact collision peer of the sphere checker: coal distances between meshes.

For tests and benchmarks: coal (the successor of FCL) measures the exact
distance between the links' collision meshes and the cell's boxes, the other
arm's meshes at home, and the arm's own link pairs that
:class:`~lifelong_manip.planning.collision.CollisionModel` covers, over the same
pairs the sphere check tests. coal comes with the ``test`` extra.
"""

from __future__ import annotations

import numpy as np

from ..robot.model import RobotModel
from .collision import CollisionModel

__all__ = ["ExactCollisionPeer"]


class ExactCollisionPeer:
    """coal distances over the pairs the sphere check covers.

    Parameters
    ----------
    model : RobotModel
    cm : CollisionModel
        The checker whose pairs (cell boxes, other arm, own link pairs) are measured.

    Raises
    ------
    ImportError
        If coal is not installed (``pip install '.[test]'`` brings it).
    """

    def __init__(self, model: RobotModel, cm: CollisionModel) -> None:
        try:
            import coal
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError("the exact collision peer needs coal: pip install coal") from exc

        self.coal = coal
        self.model, self.cm = model, cm
        self.meshes = {}
        for arm, chain in model.chains.items():
            self.meshes[arm] = {}
            for i, g in enumerate(chain.geometry):
                if len(g.faces):
                    bvh = coal.BVHModelOBBRSS()
                    bvh.beginModel(len(g.faces), len(g.vertices))
                    bvh.addVertices(np.ascontiguousarray(g.vertices, dtype=np.float64))
                    bvh.addTriangles(np.ascontiguousarray(g.faces, dtype=np.int64))
                    bvh.endModel()
                    centre = (g.vertices.min(axis=0) + g.vertices.max(axis=0)) / 2
                    radius = np.linalg.norm(g.vertices - centre, axis=1).max()
                    self.meshes[arm][i] = (bvh, centre, radius)
        self.boxes = []
        for R, t, h in zip(cm.box_R, cm.box_t, cm.box_h, strict=True):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            self.boxes.append((coal.Box(*(2 * h)), self._tf(T), R, t, h))
        self.req = coal.DistanceRequest()

    def _tf(self, T):
        return self.coal.Transform3s(
            np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3])
        )

    def distance(self, arm: str, q: np.ndarray, opening: float, cutoff: float) -> float:
        """Smallest exact distance (m) of ``arm`` at ``q (7,)``, fingers ``opening`` apart.

        Pairs whose bounding spheres are farther than the best distance so far
        (at first ``cutoff``) are skipped; ``cutoff`` is returned if every pair is.
        """
        chain = self.model.chains[arm]
        s = self.cm.spheres[arm]
        group = dict(zip(s.owner.tolist(), s.group.tolist(), strict=True))
        moving = dict(zip(s.owner.tolist(), s.moving.tolist(), strict=True))
        P = chain.fk(q, np.full(chain.n_movable - chain.n_arm, opening / 2))
        other = self.cm.other_arm(arm)
        oc = self.model.chains[other]
        Po = oc.fk(np.asarray(self.model.specs[other].home), np.full(oc.n_movable - 7, 0.04))
        best = cutoff
        res = self.coal.DistanceResult()
        for i, (mesh, ci, ri) in self.meshes[arm].items():
            if not moving[i]:
                continue
            Ti, wi = self._tf(P[i]), P[i, :3, :3] @ ci + P[i, :3, 3]
            targets = []
            for shape, Tb, R, t, h in self.boxes:
                gap = np.linalg.norm(np.maximum(np.abs(R.T @ (wi - t)) - h, 0.0)) - ri
                if gap < best:
                    targets.append((shape, Tb))
            others = [(Po[j], m) for j, m in self.meshes[other].items()]
            others += [
                (P[j], m)
                for j, m in self.meshes[arm].items()
                if j > i and s.self_pairs[group[i], group[j]]
            ]
            for Pj, (mj, cj, rj) in others:
                wj = Pj[:3, :3] @ cj + Pj[:3, 3]
                if np.linalg.norm(wi - wj) - ri - rj < best:
                    targets.append((mj, self._tf(Pj)))
            for shape, T in targets:
                res.clear()
                best = min(best, self.coal.distance(mesh, Ti, shape, T, self.req, res))
        return best
