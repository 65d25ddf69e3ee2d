"""Fast collision checking of the arms against the cell, each other, and the object estimate.

Each arm's collision meshes (``RobotModel.chains[arm].geometry``, link frames)
are covered by spheres once, when a :class:`CollisionModel` is built (and
cached on disk by mesh content):

- a link mesh's triangles are split to edges of at most ``_MAX_EDGE``; candidate
  centres are grid points inside the mesh's convex hull, each with the radius
  of its largest ball inside the hull plus a common bloat; a greedy set cover
  picks centres until every triangle lies inside one sphere, with the smallest
  bloat (bisection) for which about one sphere per ``_SPHERE_STEP`` of the
  link's extent suffices; each radius is then shrunk to the farthest vertex of
  its triangles. The union of a link's spheres contains the link's surface;
- the parallel gripper's fingers are covered in the hand's frame over their
  whole stroke (each triangle at both ends of the prismatic joint is one
  element), so the spheres hold the fingers at any opening.

A state is in collision when a sphere comes within ``margin`` of a static box
(the table, torso, camera mast and housing, the bin's floor and walls, and the
floor), of a sphere of the other arm, of a sphere of a link of the same arm
three or more joints away, or of an obstacle point; or when a point of the held
object's estimate (moving with the tool) comes within its margin of a static
box, of the other arm's spheres or of the holding arm's links below the wrist.
The arm's base link is checked against the other arm only (it stands on the
table).

Criterion against an exact check: because the spheres contain the meshes,
every state whose exact mesh distance (triangle meshes, any finger opening)
to the cell's boxes, the other arm's meshes or the covered link pairs is
below ``margin`` is flagged. The check never misses a collision; it may flag
states with a little more clearance (false alarms).

Forward kinematics and all the tests run in one numba kernel per state
(:func:`_state_code`); a joint-space segment is checked at a fixed resolution
in bisection order (:func:`_segment_code`).
"""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass

import numba as nb
import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from ..cache import cache_dir, content_hash
from ..fileio import atomic_write_bytes
from ..robot.cell import StaticCell
from ..robot.kinematics import _fk_kernel
from ..robot.model import RobotModel

__all__ = ["AttachedObject", "ArmSpheres", "CollisionModel", "fit_spheres"]

logger = logging.getLogger(__name__)

#: Kinds of collision encoded in a state code: kind * _KIND + a * _IDX + b.
_SELF, _STATIC, _OTHER, _OBSTACLE, _ATT_STATIC, _ATT_OTHER, _ATT_SELF = 1, 2, 3, 4, 5, 6, 7
_KIND = 10_000_000
_IDX = 1000
#: Target sphere size: a link is split into about extent / this many spheres.
_SPHERE_STEP = 0.02
#: Candidate centres along a link's largest extent.
_GRID = 14
#: Longest triangle edge before clustering (m).
_MAX_EDGE = 0.025
#: Links this many joints apart or more are checked against each other (self collision).
_SELF_HOPS = 3
#: Version of the sphere fitting (part of the cache key of fitted spheres).
_FIT_VERSION = 1
#: Spheres already fitted in this process (and cached on disk), by mesh content.
_FITTED: dict[str, np.ndarray] = {}
#: Extent of the floor box below the table (m).
_FLOOR_HALF = 5.0


@dataclass
class AttachedObject:
    """The held object's estimate, moving rigidly with an arm's tool.

    Attributes
    ----------
    arm : str
        The arm that holds it.
    points_tool : (n, 3) float64
        Points of the conservative volume U in the TOOL frame (m), dense enough
        that no part of U is farther than the collision margin from one of them
        (spacing <= 1 cm; surface points suffice).
    margin : float, optional
        Clearance (m) of these points from the cell and the arms; default the
        collision model's margin. A smaller one lets a tight placement into the
        bin be checked (at 0 only penetration counts).
    """

    arm: str
    points_tool: np.ndarray
    margin: float | None = None

    def __post_init__(self) -> None:
        if self.margin is not None and (not np.isfinite(self.margin) or self.margin < 0):
            raise ValueError(f"margin must be None or a non-negative number, got {self.margin}")
        pts = np.ascontiguousarray(self.points_tool, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points_tool must have shape (n, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points_tool holds non-finite values")
        self.points_tool = pts


@dataclass
class ArmSpheres:
    """The spheres covering one arm, in the frames of its links.

    Attributes
    ----------
    link : (s,) int64
        Index (in the chain's ``link_names``) of the link frame each centre is in.
    centres : (s, 3) float64
        Centres in that link frame (m).
    radii : (s,) float64
        Radii (m).
    owner : (s,) int64
        The link each sphere covers (a finger's spheres sit in the hand's frame
        but are owned by the finger), for messages.
    group : (s,) int64
        Rigid group of the link: links joined by fixed joints, and the fingers
        with their hand, share a group; groups are numbered from the base.
    moving : (s,) bool
        Whether the sphere moves with the arm's joints (False for the base).
    tool : (s,) bool
        Whether the sphere belongs to the tool's links (those that may touch a
        held object).
    attach_check : (s,) bool
        Whether a held object is checked against it (the links below the wrist).
    self_pairs : (g, g) bool
        Pairs of groups checked against each other.
    """

    link: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    owner: np.ndarray
    group: np.ndarray
    moving: np.ndarray
    tool: np.ndarray
    attach_check: np.ndarray
    self_pairs: np.ndarray


def _cover(points: np.ndarray, elements: np.ndarray, k: int) -> np.ndarray:
    """At most about ``k`` spheres ``(k', 4)`` (centre, radius), every element inside one.

    Parameters
    ----------
    points : (n, 3) float64
        Vertices.
    elements : (e, m) int64
        Each row indexes the vertices of one element (a triangle, a swept
        triangle) whose convex hull must lie inside a single sphere.
    k : int
        Target number of spheres.

    Notes
    -----
    Candidate centres are grid points inside the convex hull ``H`` of the
    vertices, each with the radius of its largest ball inside ``H`` plus a
    bloat ``delta``: such a sphere lies within ``delta`` of ``H``. A greedy set
    cover picks the candidate covering most uncovered elements until all are
    covered; ``delta`` is the smallest (bisection) for which at most ``k``
    spheres do. Each sphere then shrinks to the elements assigned to it. The
    cover holds by construction (every element's vertices are inside its
    sphere); the bloat bound holds for convex meshes.
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    extent = float(np.max(hi - lo))
    flat = np.linalg.matrix_rank(points - points.mean(axis=0), tol=1e-6) < 3
    if flat:
        cand = np.stack(
            np.meshgrid(
                *[np.linspace(a, b, _GRID) for a, b in zip(lo, hi, strict=True)], indexing="ij"
            ),
            -1,
        ).reshape(-1, 3)
        inner = np.zeros(len(cand))
    else:
        hull = ConvexHull(points)
        step = max(extent / _GRID, 1e-3)
        axes = [
            np.arange(a + step / 2, b, step) if b - a > step else np.array([(a + b) / 2])
            for a, b in zip(lo, hi, strict=True)
        ]
        cand = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        sd = cand @ hull.equations[:, :3].T + hull.equations[:, 3]  # (c, f), <= 0 inside
        inner = -sd.max(axis=1)
        keep = inner > 0
        if keep.sum() == 0:
            cand, inner = points.mean(axis=0)[None], np.zeros(1)
        else:
            cand, inner = cand[keep], inner[keep]
    D = np.linalg.norm(points[:, None] - cand[None], axis=2).astype(np.float32)  # (n, c)
    far = D[elements[:, 0]]
    for col in range(1, elements.shape[1]):
        np.maximum(far, D[elements[:, col]], out=far)  # (e, c)
    excess = far - inner[None].astype(np.float32)  # bloat a candidate needs for an element

    def greedy(delta: float) -> list[int] | None:
        cov = excess <= delta
        gain = cov.sum(axis=0, dtype=np.int64)
        left = np.ones(len(far), dtype=bool)
        chosen: list[int] = []
        while left.any():
            j = int(gain.argmax())
            if gain[j] == 0 or len(chosen) == k:
                return None
            chosen.append(j)
            newly = left & cov[:, j]
            left &= ~newly
            gain -= cov[newly].sum(axis=0, dtype=np.int64)
        return chosen

    one = int(far.max(axis=0).argmin())
    d_lo, d_hi, best = 0.0, float(excess[:, one].max()), [one]
    for _ in range(14):
        delta = (d_lo + d_hi) / 2
        found = greedy(delta)
        if found is None:
            d_lo = delta
        else:
            d_hi, best = delta, found
    sub = excess[:, best]
    lab = sub.argmin(axis=1)
    centres = cand[best]
    radii = np.full(len(best), -1.0)
    for j in range(len(best)):
        idx = np.unique(elements[lab == j])
        if len(idx):
            radii[j] = np.linalg.norm(points[idx] - centres[j], axis=1).max()
    keep = radii >= 0
    # Round up so floating point never puts a vertex outside.
    return np.column_stack([centres[keep], radii[keep] * (1 + 1e-9) + 1e-6])


def fit_spheres(vertices: np.ndarray, faces: np.ndarray, k: int | None = None) -> np.ndarray:
    """Spheres whose union contains a triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
        Mesh vertices in some frame (m).
    faces : (m, 3) int64
        Triangles (none: the vertices are covered as points).
    k : int, optional
        Most spheres (default: one per ``_SPHERE_STEP`` of the mesh's largest
        extent, at least one).

    Returns
    -------
    (k', 4) float64
        Centres (same frame) and radii, ``k' <= k``. Every triangle (after
        splitting long edges) lies inside one sphere, so the union holds the
        whole surface.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise ValueError(f"vertices must have shape (n, 3) with n >= 1, got {V.shape}")
    extent = float(np.max(V.max(axis=0) - V.min(axis=0)))
    if k is None:
        k = max(1, int(np.ceil(extent / _SPHERE_STEP)))
    key = content_hash(_FIT_VERSION, V, F, k, _GRID, _MAX_EDGE)
    if key in _FITTED:
        return _FITTED[key].copy()
    path = cache_dir() / "spheres" / f"{key}.npy"
    if path.exists():
        try:
            out = np.load(path)
            if out.ndim == 2 and out.shape[1] == 4:
                _FITTED[key] = out
                return out.copy()
        except (OSError, ValueError):
            logger.warning("refitting spheres: %s unreadable", path)
    if len(F):
        # Split long triangles so that small spheres can hold them.
        Vs, Fs = trimesh.remesh.subdivide_to_size(V, F, max_edge=_MAX_EDGE, max_iter=20)
        out = _cover(np.asarray(Vs, dtype=np.float64), np.asarray(Fs, dtype=np.int64), k)
    else:
        out = _cover(V, np.arange(len(V))[:, None], k)
    _FITTED[key] = out.copy()
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.save(buf, out)
    atomic_write_bytes(path, buf.getvalue())
    return out


def _slide(origin: np.ndarray, axis: np.ndarray, s: float) -> np.ndarray:
    """Pose of a prismatic joint's child in its parent frame at position ``s``."""
    T = origin.copy()
    T[:3, 3] += T[:3, :3] @ (axis * s)
    return T


def _arm_spheres(model: RobotModel, arm: str, margin: float) -> ArmSpheres:
    chain = model.chains[arm]
    spec = model.specs[arm]
    n_links = len(chain.link_names)
    # Rigid groups: a link joins its parent's group through a fixed joint, and a
    # prismatic finger joins its hand (its spheres cover the whole stroke).
    group = np.zeros(n_links, dtype=np.int64)
    frame = np.arange(n_links)  # the link frame a link's spheres are expressed in
    next_group = 1
    for j in range(len(chain._origins)):
        child, parent = j + 1, chain._parents[j]
        kind = chain._types[j]
        if kind == 1:
            group[child] = next_group
            next_group += 1
        else:
            group[child] = group[parent]
            if kind == 2:
                frame[child] = frame[parent]
    tool_links = set(spec.tool.links)
    wrist = group[chain.link_index["panda_link6"]]
    link, centres, radii, owner, grp, moving, tool, attach = [], [], [], [], [], [], [], []
    for i, g in enumerate(chain.geometry):
        if len(g.vertices) == 0:
            continue
        V = g.vertices
        if frame[i] != i:
            # A prismatic finger: each (split) triangle at both ends of the stroke
            # makes one element, the hull of the swept triangle, in the parent frame.
            j = i - 1
            slot = chain._qslot[j] - chain.n_arm
            Vs, Fs = trimesh.remesh.subdivide_to_size(V, g.faces, max_edge=_MAX_EDGE, max_iter=20)
            Vs = np.asarray(Vs)
            ends = [
                Vs @ T[:3, :3].T + T[:3, 3]
                for T in (
                    _slide(chain._origins[j], chain._axes[j], s)
                    for s in (chain.extra_lower[slot], chain.extra_upper[slot])
                )
            ]
            Fs = np.asarray(Fs, dtype=np.int64)
            elements = np.concatenate([Fs, Fs + len(Vs)], axis=1)
            pts = np.concatenate(ends)
            k = max(1, int(np.ceil(np.ptp(pts, axis=0).max() / _SPHERE_STEP)))
            sph = _cover(pts, elements, k)
        else:
            sph = fit_spheres(V, g.faces)
        n = len(sph)
        link.append(np.full(n, frame[i]))
        centres.append(sph[:, :3])
        radii.append(sph[:, 3])
        owner.append(np.full(n, i))
        grp.append(np.full(n, group[i]))
        moving.append(np.full(n, group[i] > 0))
        tool.append(np.full(n, chain.link_names[i] in tool_links))
        attach.append(np.full(n, group[i] < wrist))
    spheres = ArmSpheres(
        np.concatenate(link).astype(np.int64),
        np.concatenate(centres),
        np.concatenate(radii),
        np.concatenate(owner).astype(np.int64),
        np.concatenate(grp).astype(np.int64),
        np.concatenate(moving),
        np.concatenate(tool),
        np.concatenate(attach),
        np.zeros((next_group, next_group), dtype=np.bool_),
    )
    spheres.self_pairs = _self_pairs(model, arm, spheres, next_group, margin)
    return spheres


def _self_pairs(
    model: RobotModel, arm: str, s: ArmSpheres, n_groups: int, margin: float
) -> np.ndarray:
    """Group pairs ``_SELF_HOPS`` or more joints apart whose spheres do not meet at reference poses.

    Pairs that touch at the home or the zero pose are structural (the spheres
    are conservative near the joints) and are left out, as are adjacent groups.
    """
    pairs = np.zeros((n_groups, n_groups), dtype=np.bool_)
    for a in range(n_groups):
        for b in range(a + _SELF_HOPS, n_groups):
            pairs[a, b] = pairs[b, a] = True
    chain = model.chains[arm]
    for q in (np.asarray(model.specs[arm].home, dtype=np.float64), np.zeros(chain.n_arm)):
        poses = chain.fk(q)
        c = np.einsum("sij,sj->si", poses[s.link, :3, :3], s.centres) + poses[s.link, :3, 3]
        d = np.linalg.norm(c[:, None] - c[None], axis=2) - s.radii[:, None] - s.radii[None]
        for i, j in np.argwhere(d < margin):
            pairs[s.group[i], s.group[j]] = False
    return pairs


# ---------------------------------------------------------------- numba kernels
@nb.njit(cache=True, inline="always")
def _sphere_box(cx, cy, cz, r, R, t, h):
    """Whether a point comes within ``r`` of a box (centre-to-box distance < r)."""
    dx, dy, dz = cx - t[0], cy - t[1], cz - t[2]
    lx = abs(dx * R[0, 0] + dy * R[1, 0] + dz * R[2, 0]) - h[0]
    ly = abs(dx * R[0, 1] + dy * R[1, 1] + dz * R[2, 1]) - h[1]
    lz = abs(dx * R[0, 2] + dy * R[1, 2] + dz * R[2, 2]) - h[2]
    s = 0.0
    if lx > 0:
        s += lx * lx
    if ly > 0:
        s += ly * ly
    if lz > 0:
        s += lz * lz
    return s < r * r


@nb.njit(cache=True, inline="always")
def _near(a, b, r):
    """Whether points ``a (3,)`` and ``b (3,)`` are closer than ``r``."""
    dx = a[0] - b[0]
    dy = a[1] - b[1]
    dz = a[2] - b[2]
    return dx * dx + dy * dy + dz * dz < r * r


@nb.njit(cache=True)
def _transform_into(P, c, out):
    for r in range(3):
        out[r] = P[r, 0] * c[0] + P[r, 1] * c[1] + P[r, 2] * c[2] + P[r, 3]


@nb.njit(cache=True)
def _pose_spheres(q, A, poses, wc, gw):
    """FK of the arm, then world centres of its spheres ``wc (s, 3)`` and groups ``gw (g, 3)``."""
    T_base, origins, axes, types, parents, qslot, n_movable = (
        A[0],
        A[1],
        A[2],
        A[3],
        A[4],
        A[5],
        A[6],
    )
    s_link, s_c, g_link, g_c = A[7], A[8], A[17], A[18]
    qq = np.zeros(n_movable)
    qq[: q.shape[0]] = q
    _fk_kernel(qq, T_base, origins, axes, types, parents, qslot, poses)
    for i in range(s_link.shape[0]):
        _transform_into(poses[s_link[i]], s_c[i], wc[i])
    for g in range(g_link.shape[0]):
        _transform_into(poses[g_link[g]], g_c[g], gw[g])


@nb.njit(cache=True)
def _state_code(q, A, E, margin, ignore_tool_obstacles, poses, wc, gw):
    """0 if the state is free, else kind * _KIND + a * _IDX + b naming the first collision.

    ``A`` holds the arm (kinematics, spheres, groups), ``E`` the environment
    (boxes, the other arm's world spheres and groups, obstacle points, the
    held object's points in the tool frame).
    """
    _pose_spheres(q, A, poses, wc, gw)
    s_r, s_tool, s_attach, self_pairs, tool_link = A[9], A[12], A[13], A[14], A[15]
    g_start, g_r, g_moving, g_attach = A[16], A[19], A[20], A[21]
    box_R, box_t, box_h = E[0], E[1], E[2]
    o_c, o_r, o_start, o_gc, o_gr = E[3], E[4], E[5], E[6], E[7]
    obstacles, obs_lo, obs_hi = E[8], E[9], E[10]
    att_pts, att_centre, att_radius, att_margin = E[11], E[12], E[13], E[14]
    G = g_r.shape[0]
    OG = o_gr.shape[0]
    NB = box_t.shape[0]
    # Self collision between the allowed pairs of groups.
    for ga in range(G):
        for gb in range(ga + 1, G):
            if not self_pairs[ga, gb]:
                continue
            if not _near(gw[ga], gw[gb], g_r[ga] + g_r[gb] + margin):
                continue
            for i in range(g_start[ga], g_start[ga + 1]):
                for j in range(g_start[gb], g_start[gb + 1]):
                    if _near(wc[i], wc[j], s_r[i] + s_r[j] + margin):
                        return _SELF * _KIND + i * _IDX + j
    # Static boxes.
    for g in range(G):
        if not g_moving[g]:
            continue
        for b in range(NB):
            if not _sphere_box(
                gw[g, 0], gw[g, 1], gw[g, 2], g_r[g] + margin, box_R[b], box_t[b], box_h[b]
            ):
                continue
            for i in range(g_start[g], g_start[g + 1]):
                if _sphere_box(
                    wc[i, 0], wc[i, 1], wc[i, 2], s_r[i] + margin, box_R[b], box_t[b], box_h[b]
                ):
                    return _STATIC * _KIND + i * _IDX + b
    # The other arm.
    for g in range(G):
        if not g_moving[g]:
            continue
        for h in range(OG):
            if not _near(gw[g], o_gc[h], g_r[g] + o_gr[h] + margin):
                continue
            for i in range(g_start[g], g_start[g + 1]):
                for j in range(o_start[h], o_start[h + 1]):
                    if _near(wc[i], o_c[j], s_r[i] + o_r[j] + margin):
                        return _OTHER * _KIND + i * _IDX + j
    # Obstacle points (the object on the table), culled by their bounding box.
    m = obstacles.shape[0]
    if m > 0:
        for g in range(G):
            if not g_moving[g]:
                continue
            rr = g_r[g] + margin
            if (
                gw[g, 0] < obs_lo[0] - rr
                or gw[g, 1] < obs_lo[1] - rr
                or gw[g, 2] < obs_lo[2] - rr
                or gw[g, 0] > obs_hi[0] + rr
                or gw[g, 1] > obs_hi[1] + rr
                or gw[g, 2] > obs_hi[2] + rr
            ):
                continue
            for i in range(g_start[g], g_start[g + 1]):
                if ignore_tool_obstacles and s_tool[i]:
                    continue
                rr = s_r[i] + margin
                if (
                    wc[i, 0] < obs_lo[0] - rr
                    or wc[i, 1] < obs_lo[1] - rr
                    or wc[i, 2] < obs_lo[2] - rr
                    or wc[i, 0] > obs_hi[0] + rr
                    or wc[i, 1] > obs_hi[1] + rr
                    or wc[i, 2] > obs_hi[2] + rr
                ):
                    continue
                for p in range(m):
                    if _near(wc[i], obstacles[p], rr):
                        return _OBSTACLE * _KIND + i * _IDX + min(p, _IDX - 1)
    # The held object, moving with the tool, with its own margin.
    margin = att_margin
    na = att_pts.shape[0]
    if na == 0:
        return 0
    P = poses[tool_link]
    ac = np.empty(3)
    _transform_into(P, att_centre, ac)
    aw = np.empty((na, 3))
    for p in range(na):
        _transform_into(P, att_pts[p], aw[p])
    for b in range(NB):
        if not _sphere_box(ac[0], ac[1], ac[2], att_radius + margin, box_R[b], box_t[b], box_h[b]):
            continue
        for p in range(na):
            if _sphere_box(aw[p, 0], aw[p, 1], aw[p, 2], margin, box_R[b], box_t[b], box_h[b]):
                return _ATT_STATIC * _KIND + b * _IDX + min(p, _IDX - 1)
    for h in range(OG):
        if not _near(ac, o_gc[h], att_radius + o_gr[h] + margin):
            continue
        for j in range(o_start[h], o_start[h + 1]):
            rr = o_r[j] + margin
            if not _near(ac, o_c[j], att_radius + rr):
                continue
            for p in range(na):
                if _near(aw[p], o_c[j], rr):
                    return _ATT_OTHER * _KIND + j * _IDX + min(p, _IDX - 1)
    for g in range(G):
        if not (g_attach[g] and g_moving[g]):
            continue
        if not _near(ac, gw[g], att_radius + g_r[g] + margin):
            continue
        for i in range(g_start[g], g_start[g + 1]):
            rr = s_r[i] + margin
            if not (s_attach[i] and _near(ac, wc[i], att_radius + rr)):
                continue
            for p in range(na):
                if _near(aw[p], wc[i], rr):
                    return _ATT_SELF * _KIND + i * _IDX + min(p, _IDX - 1)
    return 0


@nb.njit(cache=True)
def _segment_code(q_a, q_b, resolution, A, E, margin, ignore_tool_obstacles, poses, wc, gw):
    """First collision code along the straight joint segment, checked in bisection order.

    The segment is cut into a power-of-two number of steps no longer than
    ``resolution`` (joint-space Euclidean); both ends are checked first, then
    the midpoints of ever finer halvings.
    """
    dist = 0.0
    for k in range(q_a.shape[0]):
        dist += (q_b[k] - q_a[k]) ** 2
    n = max(1, int(np.ceil(np.sqrt(dist) / resolution)))
    n2 = 1
    while n2 < n:
        n2 *= 2
    q = np.empty(q_a.shape[0])
    step = n2
    while True:
        i = 0 if step == n2 else step
        inc = step if step == n2 else 2 * step
        while i <= n2:
            t = i / n2
            for k in range(q_a.shape[0]):
                q[k] = q_a[k] + t * (q_b[k] - q_a[k])
            code = _state_code(q, A, E, margin, ignore_tool_obstacles, poses, wc, gw)
            if code != 0:
                return code
            i += inc
        if step == 1:
            break
        step //= 2
    return 0


@nb.njit(cache=True)
def _segments_free(pairs, nodes, resolution, A, E, margin, poses, wc, gw):
    """Whether each edge ``pairs (e, 2)`` between ``nodes (n, 7)`` is free: ``(e,) bool``."""
    out = np.empty(pairs.shape[0], dtype=np.bool_)
    for e in range(pairs.shape[0]):
        code = _segment_code(
            nodes[pairs[e, 0]], nodes[pairs[e, 1]], resolution, A, E, margin, False, poses, wc, gw
        )
        out[e] = code == 0
    return out


@nb.njit(cache=True)
def _states_free(qs, A, E, margin, poses, wc, gw):
    """Whether each state ``qs (n, 7)`` is free: ``(n,) bool``."""
    out = np.empty(qs.shape[0], dtype=np.bool_)
    for i in range(qs.shape[0]):
        out[i] = _state_code(qs[i], A, E, margin, False, poses, wc, gw) == 0
    return out


def _groups(model: RobotModel, arm: str, s: ArmSpheres) -> tuple:
    """Per group: first sphere index ``(g + 1,)``, frame link, bounding sphere, flags."""
    G = int(s.group.max()) + 1
    if np.any(np.diff(s.group) < 0):
        raise RuntimeError("spheres must be ordered by group")
    start = np.searchsorted(s.group, np.arange(G + 1)).astype(np.int64)
    poses = model.chains[arm].fk(np.zeros(7))
    g_link = np.zeros(G, dtype=np.int64)
    g_c = np.zeros((G, 3))
    g_r = np.zeros(G)
    g_moving = np.zeros(G, dtype=np.bool_)
    g_attach = np.zeros(G, dtype=np.bool_)
    for g in range(G):
        idx = np.arange(start[g], start[g + 1])
        if len(idx) == 0:
            g_r[g] = -1.0  # no spheres: never near anything
            continue
        lk = int(s.link[idx[0]])
        Pinv = np.linalg.inv(poses[lk])
        P = Pinv @ poses[s.link[idx]]  # (k, 4, 4): sphere frames in the group frame
        c = np.einsum("kij,kj->ki", P[:, :3, :3], s.centres[idx]) + P[:, :3, 3]
        lo = (c - s.radii[idx, None]).min(axis=0)
        hi = (c + s.radii[idx, None]).max(axis=0)
        centre = (lo + hi) / 2
        g_link[g] = lk
        g_c[g] = centre
        g_r[g] = float((np.linalg.norm(c - centre, axis=1) + s.radii[idx]).max()) * (1 + 1e-9)
        g_moving[g] = bool(s.moving[idx].any())
        g_attach[g] = bool(s.attach_check[idx].any())
    return start, g_link, g_c, g_r, g_moving, g_attach


# ------------------------------------------------------------------ the model
class CollisionModel:
    """Sphere-based collision checks of one arm at a time.

    Parameters
    ----------
    model : RobotModel
        The robot's own model (URDF geometry, bases, home poses).
    cell : StaticCell
        The cell's static boxes (world frame); the floor below the table is added.
    margin : float
        Clearance (m): a sphere or a held-object point closer than this to
        anything counts as a collision.

    Notes
    -----
    The arm's base link (which stands on the table) is not checked against the
    static cell; it is checked against the other arm. The spheres of each arm
    are in :attr:`spheres`.
    """

    def __init__(self, model: RobotModel, cell: StaticCell, margin: float = 0.01) -> None:
        if not np.isfinite(margin) or margin < 0:
            raise ValueError(f"margin must be a non-negative number, got {margin}")
        self.model = model
        self.cell = cell
        self.margin = float(margin)
        boxes = list(cell.boxes)
        names = [b.name for b in boxes]
        R = [b.T_world_box[:3, :3] for b in boxes]
        t = [b.T_world_box[:3, 3] for b in boxes]
        h = [b.half_extents for b in boxes]
        names.append("floor")
        R.append(np.eye(3))
        t.append(np.array([0.0, 0.0, cell.floor_z - _FLOOR_HALF]))
        h.append(np.full(3, _FLOOR_HALF))
        self.box_names: list[str] = names
        self.box_R = np.ascontiguousarray(R, dtype=np.float64)
        self.box_t = np.ascontiguousarray(t, dtype=np.float64)
        self.box_h = np.ascontiguousarray(h, dtype=np.float64)
        self.spheres: dict[str, ArmSpheres] = {
            a: _arm_spheres(model, a, self.margin) for a in model.arm_names
        }
        self._args: dict[str, tuple] = {}
        self._home: dict[str, np.ndarray] = {}
        for arm in model.arm_names:
            c, s = model.chains[arm], self.spheres[arm]
            tool = c.link_index[model.specs[arm].tool.link]
            self._args[arm] = (
                np.ascontiguousarray(c.T_world_base),
                np.ascontiguousarray(c._origins),
                np.ascontiguousarray(c._axes),
                np.ascontiguousarray(c._types),
                np.ascontiguousarray(c._parents),
                np.ascontiguousarray(c._qslot),
                int(c.n_movable),
                s.link,
                np.ascontiguousarray(s.centres),
                np.ascontiguousarray(s.radii),
                s.group,
                s.moving,
                s.tool,
                s.attach_check,
                s.self_pairs,
                int(tool),
                *_groups(model, arm, s),
            )
            self._home[arm] = np.asarray(model.specs[arm].home, dtype=np.float64)
        self._scratch = {a: self._new_scratch(a) for a in self.spheres}
        self._other_cache: dict[str, tuple] = {}
        self._default_env: dict[str, tuple] = {}
        self._empty = np.zeros((0, 3))
        logger.debug(
            "collision model: %s spheres",
            {a: len(s.radii) for a, s in self.spheres.items()},
        )

    # ----------------------------------------------------------- helpers
    def _check_arm(self, arm: str) -> None:
        if arm not in self.spheres:
            raise ValueError(f"unknown arm {arm!r}; expected one of {sorted(self.spheres)}")

    def _q(self, q, name: str = "q") -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (7,):
            raise ValueError(f"{name} must have shape (7,), got {q.shape}")
        return q

    def other_arm(self, arm: str) -> str | None:
        """The other arm's name (None for a one-armed model)."""
        others = [a for a in self.spheres if a != arm]
        return others[0] if others else None

    def _new_scratch(self, arm: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = self._args[arm]
        n_links = len(self.model.chains[arm].link_names)
        return np.empty((n_links, 4, 4)), np.empty((len(a[9]), 3)), np.empty((len(a[19]), 3))

    def _posed(self, arm: str, q: np.ndarray) -> tuple:
        """World spheres and group spheres of an arm at ``q``: (c, r, start, gc, gr)."""
        a = self._args[arm]
        poses, wc, gw = self._new_scratch(arm)
        _pose_spheres(self._q(q), a, poses, wc, gw)
        return wc, a[9], a[16], gw, a[19]

    def sphere_world(self, arm: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World centres ``(s, 3)`` and radii ``(s,)`` of an arm's spheres at ``q (7,)``."""
        self._check_arm(arm)
        wc, r, _, _, _ = self._posed(arm, q)
        return wc, r.copy()

    def _env(
        self,
        arm: str,
        other_q: np.ndarray | None,
        attached: AttachedObject | None,
        obstacles: np.ndarray | None,
    ) -> tuple:
        if other_q is None and attached is None and obstacles is None:
            if arm in self._default_env:
                return self._default_env[arm]
        other = self.other_arm(arm)
        if other is None:
            o = (self._empty, np.zeros(0), np.zeros(1, np.int64), self._empty, np.zeros(0))
        elif other_q is None:
            if other not in self._other_cache:
                self._other_cache[other] = self._posed(other, self._home[other])
            o = self._other_cache[other]
        else:
            o = self._posed(other, self._q(other_q, "other_q"))
        if obstacles is None:
            obs = self._empty
        else:
            obs = np.ascontiguousarray(obstacles, dtype=np.float64)
            if obs.ndim != 2 or obs.shape[1] != 3:
                raise ValueError(f"obstacles must have shape (m, 3), got {obs.shape}")
        if len(obs):
            lo, hi = obs.min(axis=0), obs.max(axis=0)
        else:
            lo, hi = np.zeros(3), np.zeros(3)
        att_margin = self.margin
        if attached is None:
            att, ac, ar = self._empty, np.zeros(3), 0.0
        else:
            if not isinstance(attached, AttachedObject):
                raise ValueError(
                    f"attached must be an AttachedObject, got {type(attached).__name__}"
                )
            if attached.arm != arm:
                raise ValueError(f"the object is held by arm {attached.arm!r}, not by {arm!r}")
            att = attached.points_tool
            if attached.margin is not None:
                att_margin = float(attached.margin)
            if len(att):
                ac = (att.min(axis=0) + att.max(axis=0)) / 2
                ar = float(np.linalg.norm(att - ac, axis=1).max())
            else:
                ac, ar = np.zeros(3), 0.0
        env = (self.box_R, self.box_t, self.box_h, *o, obs, lo, hi, att, ac, float(ar), att_margin)
        if other_q is None and attached is None and obstacles is None:
            self._default_env[arm] = env
        return env

    def _code(self, arm, q, env, ignore_tool_obstacles) -> int:
        poses, wc, gw = self._scratch[arm]
        return int(
            _state_code(
                q, self._args[arm], env, self.margin, bool(ignore_tool_obstacles), poses, wc, gw
            )
        )

    def _describe(self, arm: str, code: int) -> str:
        kind, rest = divmod(code, _KIND)
        a, b = divmod(rest, _IDX)
        chain = self.model.chains[arm]
        s = self.spheres[arm]
        other = self.other_arm(arm)

        def own(i: int) -> str:
            return chain.link_names[s.owner[i]]

        def oth(j: int) -> str:
            return (
                f"{other} arm {self.model.chains[other].link_names[self.spheres[other].owner[j]]}"
            )

        if kind == _SELF:
            return f"{arm} arm {own(a)} vs {own(b)} (self)"
        if kind == _STATIC:
            return f"{arm} arm {own(a)} vs {self.box_names[b]}"
        if kind == _OTHER:
            return f"{arm} arm {own(a)} vs {oth(b)}"
        if kind == _OBSTACLE:
            return f"{arm} arm {own(a)} vs obstacle point {b}"
        if kind == _ATT_STATIC:
            return f"held object (point {b}) vs {self.box_names[a]}"
        if kind == _ATT_OTHER:
            return f"held object (point {b}) vs {oth(a)}"
        if kind == _ATT_SELF:
            return f"held object (point {b}) vs {arm} arm {own(a)}"
        return f"collision code {code}"

    # -------------------------------------------------------------- API
    def in_collision(
        self,
        arm: str,
        q: np.ndarray,
        other_q: np.ndarray | None = None,
        attached: AttachedObject | None = None,
        obstacles: np.ndarray | None = None,
        ignore_tool_obstacles: bool = False,
    ) -> bool:
        """Whether ``arm`` at ``q`` collides with anything within the margin.

        Parameters
        ----------
        arm : str
            The moving arm.
        q : (7,) float
            Its joint positions (rad).
        other_q : (7,) float, optional
            The other arm's joint positions (default: its home pose).
        attached : AttachedObject, optional
            An object held by ``arm``: its points (tool frame) are checked against
            the static cell, the other arm and the holding arm's links below the wrist.
        obstacles : (m, 3) float, optional
            Obstacle points in the world frame (e.g. the object on the table).
        ignore_tool_obstacles : bool
            Let the tool's links touch the obstacle points (the last approach to a grasp).

        Returns
        -------
        bool
        """
        self._check_arm(arm)
        env = self._env(arm, other_q, attached, obstacles)
        return self._code(arm, self._q(q), env, ignore_tool_obstacles) != 0

    def why(
        self,
        arm: str,
        q: np.ndarray,
        other_q: np.ndarray | None = None,
        attached: AttachedObject | None = None,
        obstacles: np.ndarray | None = None,
        ignore_tool_obstacles: bool = False,
    ) -> str | None:
        """What ``arm`` at ``q`` hits first, e.g. ``"left arm panda_link6 vs bin_wall_y+"``.

        Same parameters as :meth:`in_collision`; None when the state is free.
        """
        self._check_arm(arm)
        env = self._env(arm, other_q, attached, obstacles)
        code = self._code(arm, self._q(q), env, ignore_tool_obstacles)
        return None if code == 0 else self._describe(arm, code)

    def segment_code(
        self,
        arm: str,
        q_a: np.ndarray,
        q_b: np.ndarray,
        resolution: float = 0.02,
        other_q: np.ndarray | None = None,
        attached: AttachedObject | None = None,
        obstacles: np.ndarray | None = None,
        ignore_tool_obstacles: bool = False,
        env: tuple | None = None,
    ) -> int:
        """Collision code of the first colliding state on a segment (0 if free); internal use."""
        if env is None:
            self._check_arm(arm)
            env = self._env(arm, other_q, attached, obstacles)
        if not np.isfinite(resolution) or resolution <= 0:
            raise ValueError(f"resolution must be a positive number, got {resolution}")
        poses, wc, gw = self._scratch[arm]
        return int(
            _segment_code(
                self._q(q_a, "q_a"),
                self._q(q_b, "q_b"),
                float(resolution),
                self._args[arm],
                env,
                self.margin,
                bool(ignore_tool_obstacles),
                poses,
                wc,
                gw,
            )
        )

    def segment_free(
        self,
        arm: str,
        q_a: np.ndarray,
        q_b: np.ndarray,
        resolution: float = 0.02,
        other_q: np.ndarray | None = None,
        attached: AttachedObject | None = None,
        obstacles: np.ndarray | None = None,
        ignore_tool_obstacles: bool = False,
    ) -> bool:
        """Whether the straight joint-space segment ``q_a -> q_b`` (both ``(7,)``) is free.

        States are checked every ``resolution`` radians of joint-space (Euclidean)
        distance, both ends included, in bisection order so that a collision is
        usually found early. Other parameters as in :meth:`in_collision`.
        """
        code = self.segment_code(
            arm, q_a, q_b, resolution, other_q, attached, obstacles, ignore_tool_obstacles
        )
        return code == 0

    def segment_why(self, arm: str, q_a, q_b, resolution: float = 0.02, **kwargs) -> str | None:
        """What the first colliding state of a segment hits, or None if it is free."""
        code = self.segment_code(arm, q_a, q_b, resolution, **kwargs)
        return None if code == 0 else self._describe(arm, code)

    def states_free(self, arm: str, qs: np.ndarray) -> np.ndarray:
        """Whether each of ``qs (n, 7)`` is free against the cell and the other arm at home."""
        self._check_arm(arm)
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        if qs.ndim != 2 or qs.shape[1] != 7:
            raise ValueError(f"qs must have shape (n, 7), got {qs.shape}")
        env = self._env(arm, None, None, None)
        poses, wc, gw = self._scratch[arm]
        return _states_free(qs, self._args[arm], env, self.margin, poses, wc, gw)

    def edges_free(
        self, arm: str, nodes: np.ndarray, pairs: np.ndarray, resolution: float = 0.02
    ) -> np.ndarray:
        """Whether each segment ``nodes[pairs[e, 0]] -> nodes[pairs[e, 1]]`` is free: ``(e,) bool``.

        Checked against the static cell and the other arm at home.
        """
        self._check_arm(arm)
        nodes = np.ascontiguousarray(nodes, dtype=np.float64)
        pairs = np.ascontiguousarray(pairs, dtype=np.int64).reshape(-1, 2)
        env = self._env(arm, None, None, None)
        poses, wc, gw = self._scratch[arm]
        return _segments_free(
            pairs, nodes, float(resolution), self._args[arm], env, self.margin, poses, wc, gw
        )
