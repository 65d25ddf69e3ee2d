"""Suction points on the observed surface S.

As in the paper, a suction point is a point of S (never of U alone) whose unit
normal is near the global z axis, ``|N_z| > 0.8``; as the cup comes from above
(its tilt limit), only upward normals (``N_z > 0.8``) can be reached. A point
is kept when the cup can seal there: the surface points within the cup's radius
lie within ``flatness`` of the plane through the point whose normal is their
least-squares normal (the suction normal), and the disc is covered out to its
rim (a surface point on that plane within ``rim_gap`` of each of eight rim
points).
The cup's axis is the disc's least-squares normal (a per-point normal of a
fused surface tilts with its noise). Points are ranked by how flat the surface
under the cup is (the largest distance of a disc point from the disc's plane
through the point), plus ``centre_weight`` times their distance from
the centre of their surface patch (the candidates at the same height,
grouped), so that the first points are the flattest, most central ones: a cup
on a face's centre rather than on a bottle's curved shoulder, where the lip
would stand off the surface by a few millimetres once the arm's and the
object's small errors add. Patches of fewer than ``min_patch`` candidates are
dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..robot.arms import SuctionTool
from .estimate import ObjectEstimate

__all__ = ["SuctionConfig", "SuctionPoint", "suction_points"]


@dataclass(frozen=True)
class SuctionConfig:
    """Parameters of the suction point search (metres).

    Attributes
    ----------
    min_nz : float
        Smallest world-z component of the normal (the paper's 0.8).
    flatness : float
        Largest distance of a disc point from the disc's plane through the point.
    rim_gap : float
        Largest distance from a rim point of the disc to the nearest surface point.
    max_candidates : int
        At most this many candidates are tested (evenly spread).
    min_patch : int
        Patches with fewer sealable candidates are noise and dropped.
    centre_weight : float
        Metres of unflatness one metre of distance from the patch centre costs
        in the ranking.
    rim_margin : float
        The disc must be covered this much beyond the cup's radius (m): room for
        the errors of an estimated pose on a face barely wider than the cup.
    flat_quantile : float
        The disc's unflatness is this quantile of its points' distances from
        the plane (1: the largest; below 1 ignores a fused surface's stray points).
    """

    min_nz: float = 0.8
    flatness: float = 0.0035
    rim_gap: float = 0.004
    max_candidates: int = 600
    min_patch: int = 5
    centre_weight: float = 0.03
    flat_quantile: float = 1.0
    rim_margin: float = 0.0


@dataclass(frozen=True)
class SuctionPoint:
    """A point where the cup seals, in the object frame.

    Attributes
    ----------
    point : (3,) float64
    normal : (3,) float64
        Unit outward normal of the disc under the cup (its least-squares plane).
    distance : float
        Distance from the centre of its surface patch (m).
    unflatness : float
        Largest distance of a surface point under the cup from the cup's plane (m).
    """

    point: np.ndarray
    normal: np.ndarray
    distance: float
    unflatness: float = 0.0

    def T_obj_tool(self, yaw: float = 0.0) -> np.ndarray:
        """Cup pose in the object frame: lip at the point, +z into the surface, turned ``yaw``."""
        z = -self.normal
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = helper - (helper @ z) * z
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        c, s = np.cos(yaw), np.sin(yaw)
        x, y = c * x + s * y, -s * x + c * y
        T = np.eye(4)
        T[:3, :3] = np.stack([x, y, z], axis=1)
        T[:3, 3] = self.point
        return T

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "point": self.point.tolist(),
            "normal": self.normal.tolist(),
            "distance": self.distance,
            "unflatness": self.unflatness,
        }


def suction_points(
    estimate: ObjectEstimate,
    tool: SuctionTool | None = None,
    config: SuctionConfig | None = None,
) -> list[SuctionPoint]:
    """Sealable suction points of S at the estimate's pose, best first (object frame)."""
    tool = tool or SuctionTool()
    cfg = config or SuctionConfig()
    S, N = estimate.surface, estimate.normals
    if len(S) == 0:
        return []
    R = estimate.T_world_obj[:3, :3]
    nz = (N @ R.T)[:, 2]
    cand = np.flatnonzero(nz > cfg.min_nz)
    if len(cand) == 0:
        return []
    if len(cand) > cfg.max_candidates:
        cand = cand[np.linspace(0, len(cand) - 1, cfg.max_candidates).astype(int)]
    tree = cKDTree(S)
    r = tool.radius
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    kept, unflat, axis = [], {}, {}
    for i in cand:
        p = S[i]
        near = np.asarray(tree.query_ball_point(p, r))
        if len(near) < 8:
            continue
        # The disc's own plane (least squares), robust to the surface's noise.
        Q = S[near]
        c = Q.mean(axis=0)
        n = np.linalg.svd(Q - c, full_matrices=False)[2][2]
        n = n if n @ N[i] >= 0 else -n
        if (n @ R.T)[2] <= cfg.min_nz:
            continue
        # The lip must lie on the surface around p itself, as the cup meets it.
        off = float(np.quantile(np.abs((Q - p) @ n), cfg.flat_quantile))
        if off > cfg.flatness:
            continue
        a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        rim = p + (r + cfg.rim_margin) * (np.cos(angles)[:, None] * a + np.sin(angles)[:, None] * b)
        gap, nearest = tree.query(rim)
        on_plane = np.abs((S[nearest] - p) @ n) <= cfg.flatness
        if np.all(gap <= cfg.rim_gap) and np.all(on_plane):
            kept.append(i)
            # The cup's axis is the disc's normal, not the point's own (a TSDF
            # surface's per-point normals tilt by several degrees with the noise).
            axis[i] = n
            unflat[i] = off
    if not kept:
        return []
    kept = np.asarray(kept)
    # Patches: candidates at the same height (world z, 5 mm) with the same facing.
    world = S[kept] @ R.T
    keys = np.round(world[:, 2] / 0.005).astype(int)
    patches = []
    for key in np.unique(keys):
        members = kept[keys == key]
        if len(members) < cfg.min_patch:
            continue  # a speck of noise, not a face
        centre = S[members].mean(axis=0)
        pts = [
            SuctionPoint(
                S[i].copy(), axis[i].copy(), float(np.linalg.norm(S[i] - centre)), unflat[i]
            )
            for i in members
        ]
        patches.extend(pts)
    # The flattest, most central points first.
    patches.sort(key=lambda s: s.unflatness + cfg.centre_weight * s.distance)
    return patches
