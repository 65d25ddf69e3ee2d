"""Antipodal grasps of the parallel gripper on the observed surface S.

A grasp is a pair of surface points whose normals oppose each other within the
friction cone (half-angle ``atan(friction)``, with ``friction = 0.5``), no
farther apart than the gripper opens (less a clearance), and a closing axis
through both. For each pair, approach directions are tried every 30 degrees
around the closing axis; a grasp is kept when the open fingers and the palm,
modelled as three boxes in the tool frame, hold none of U's boundary points
(points between the finger pads are the object being grasped).

Quality (in [0, 1], higher is better, the ranking): the mean alignment of the
two normals with the closing axis, mapped from the cone's edge (0) to perfect
(1), times ``1 - d / r``, where ``d`` is the distance of the grasp centre from
the centre of U's box and ``r`` half the box's diagonal (grasps near the centre
of mass twist less). All numpy, vectorised over candidates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from ..robot.arms import ParallelGripper
from .estimate import ObjectEstimate

__all__ = ["GraspConfig", "ParallelGrasp", "antipodal_grasps", "gripper_boxes"]


@dataclass(frozen=True)
class GraspConfig:
    """Parameters of antipodal grasp search.

    Attributes
    ----------
    friction : float
        Coefficient of friction; the cone's half-angle is ``atan(friction)``.
    clearance : float
        Opening kept free beyond the grasp width (m).
    min_width : float
        Narrowest grasp (m).
    n_samples : int
        Surface points tried as the first contact.
    n_approaches : int
        Approach directions tried around each closing axis.
    pad_offset : float
        How far the fingertips go past the contact points along the approach (m).
    """

    friction: float = 0.5
    clearance: float = 0.006
    min_width: float = 0.01
    n_samples: int = 600
    n_approaches: int = 12
    pad_offset: float = 0.012


@dataclass(frozen=True)
class ParallelGrasp:
    """A parallel-gripper grasp in the object frame.

    Attributes
    ----------
    T_obj_tool : (4, 4) float64
        Tool pose in the object frame (+z approach, fingers close along y).
    width : float
        Distance between the two contacts (m).
    quality : float
        See the module docstring.
    """

    T_obj_tool: np.ndarray
    width: float
    quality: float

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "T_obj_tool": self.T_obj_tool.tolist(),
            "width": self.width,
            "quality": self.quality,
        }


def gripper_boxes(gripper: ParallelGripper, opening: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The open fingers and the palm as boxes ``(lo (3,), hi (3,))`` in the tool frame (m).

    The tool frame's origin lies between the finger pads, 6.5 mm short of the
    fingertips; the fingers reach back along -z to the palm, 4.5 cm behind the
    origin (the Panda hand's geometry, with a few millimetres to spare).
    """
    half = opening / 2
    finger = 0.012  # thickness along y
    boxes = [
        (np.array([-0.011, half, -0.049]), np.array([0.011, half + finger, 0.009])),
        (np.array([-0.011, -half - finger, -0.049]), np.array([0.011, -half, 0.009])),
        (np.array([-0.035, -0.105, -0.125]), np.array([0.035, 0.105, -0.043])),
    ]
    return boxes


def _frames(y: np.ndarray, n: int, toward: np.ndarray | None = None) -> np.ndarray:
    """Rotations ``(len(y), n, 3, 3)``: y the closing axis, z turned ``n`` times around it.

    With ``toward`` (3,), the first approach is the direction nearest to it.
    """
    if toward is not None:
        t = np.asarray(toward, dtype=np.float64)
        b = t[None] - (y @ t)[:, None] * y
        small = np.linalg.norm(b, axis=1) < 1e-6
        b[small] = np.cross(y[small], [1.0, 0.0, 0.0])
        b /= np.linalg.norm(b, axis=1, keepdims=True)
        a = np.cross(b, y)
        theta = np.linspace(0, 2 * np.pi, n, endpoint=False) + np.pi / 2  # first: along b
    else:
        helper = np.where(np.abs(y[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
        a = np.cross(y, helper)
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        b = np.cross(y, a)
        theta = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.cos(theta)[None, :, None] * a[:, None] + np.sin(theta)[None, :, None] * b[:, None]
    yy = np.broadcast_to(y[:, None], z.shape)
    x = np.cross(yy, z)
    return np.stack([x, yy, z], axis=-1)


@nb.njit(cache=True)
def _clear(shell, origins, rotations, lo, hi):
    """For each candidate tool frame, whether no shell point lies in any of the boxes."""
    n = origins.shape[0]
    ok = np.ones(n, dtype=np.bool_)
    for c in range(n):
        R = rotations[c]
        o = origins[c]
        for i in range(shell.shape[0]):
            dx = shell[i, 0] - o[0]
            dy = shell[i, 1] - o[1]
            dz = shell[i, 2] - o[2]
            x = dx * R[0, 0] + dy * R[1, 0] + dz * R[2, 0]
            y = dx * R[0, 1] + dy * R[1, 1] + dz * R[2, 1]
            z = dx * R[0, 2] + dy * R[1, 2] + dz * R[2, 2]
            hit = False
            for b in range(lo.shape[0]):
                if (
                    lo[b, 0] <= x <= hi[b, 0]
                    and lo[b, 1] <= y <= hi[b, 1]
                    and lo[b, 2] <= z <= hi[b, 2]
                ):
                    hit = True
                    break
            if hit:
                ok[c] = False
                break
    return ok


def antipodal_grasps(
    estimate: ObjectEstimate,
    gripper: ParallelGripper | None = None,
    config: GraspConfig | None = None,
    rng: np.random.Generator | None = None,
    toward: np.ndarray | None = None,
) -> list[ParallelGrasp]:
    """Collision-free antipodal grasps on S, best first (object frame).

    Parameters
    ----------
    estimate : ObjectEstimate
    gripper : ParallelGripper, optional
    config : GraspConfig, optional
    rng : numpy.random.Generator, optional
        Which surface points are tried (default: seeded 0).
    toward : (3,) float, optional
        A preferred approach direction (object frame, e.g. world down): the
        approach nearest to it is among those tried for every pair.

    Returns
    -------
    list of ParallelGrasp
        Empty when S is empty or holds no antipodal pair.
    """
    gripper = gripper or ParallelGripper()
    cfg = config or GraspConfig()
    rng = rng or np.random.default_rng(0)
    S, N = estimate.surface, estimate.normals
    if len(S) < 2:
        return []
    max_width = gripper.max_opening - cfg.clearance
    cos_cone = np.cos(np.arctan(cfg.friction))
    tree = cKDTree(S)
    first = rng.choice(len(S), size=min(cfg.n_samples, len(S)), replace=False)
    pairs = []
    for i in first:
        near = tree.query_ball_point(S[i], max_width)
        if len(near) < 2:
            continue
        near = np.asarray(near)
        d = S[near] - S[i]
        dist = np.linalg.norm(d, axis=1)
        ok = dist >= cfg.min_width
        if not ok.any():
            continue
        near, d, dist = near[ok], d[ok], dist[ok]
        axis = d / dist[:, None]
        # The closing axis runs into the surface at i (against its outward normal)
        # and out at j (along j's normal).
        a_i = -(axis @ N[i])
        a_j = np.einsum("ij,ij->i", axis, N[near])
        good = (a_i >= cos_cone) & (a_j >= cos_cone)
        if not good.any():
            continue
        k = np.argmax(np.where(good, a_i + a_j, -np.inf))
        pairs.append((i, near[k], a_i[k], a_j[k], dist[k]))
    if not pairs:
        return []
    p_i = S[[p[0] for p in pairs]]
    p_j = S[[p[1] for p in pairs]]
    align = np.array([(p[2] + p[3]) / 2 for p in pairs])
    width = np.array([p[4] for p in pairs])
    y = (p_j - p_i) / width[:, None]
    centre = (p_i + p_j) / 2
    R = _frames(y, cfg.n_approaches, toward)  # (P, A, 3, 3)
    origin = centre[:, None] + cfg.pad_offset * R[..., 2]
    box_centre = estimate.box.T_world_box[:3, 3]
    radius = np.linalg.norm(estimate.box.extents) / 2
    off = np.clip(1 - np.linalg.norm(centre - box_centre, axis=1) / max(radius, 1e-9), 0, 1)
    quality = (align - cos_cone) / (1 - cos_cone) * off
    boxes = gripper_boxes(gripper, gripper.max_opening)
    lo = np.array([b[0] for b in boxes])
    hi = np.array([b[1] for b in boxes])
    order = np.argsort(-quality)
    P, A = R.shape[:2]
    rot = np.ascontiguousarray(R[order].reshape(P * A, 3, 3))
    org = np.ascontiguousarray(origin[order].reshape(P * A, 3))
    ok = _clear(np.ascontiguousarray(estimate.shell), org, rot, lo, hi)
    out = []
    for c in np.flatnonzero(ok):
        pi = order[c // A]
        T = np.eye(4)
        T[:3, :3] = rot[c]
        T[:3, 3] = org[c]
        out.append(ParallelGrasp(T, float(width[pi]), float(quality[pi])))
    return out
