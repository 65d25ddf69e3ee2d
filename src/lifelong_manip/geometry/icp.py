"""Point-to-plane ICP of a depth frame's object points to a model's surface (numpy + scipy).

Three users: the baseline tracks its occupancy grid with it alone; the proposed
system's tracker refines each frame's particle-filter pose with it before fusing
the frame; and the pipeline refines an accepted registration with it. The
observed object points of a frame (the robot masked out) are registered to
a model's surface (points and normals in the object frame: the grid's occupied
cells, or the TSDF model's surface), starting from a predicted pose (the end
effector's motion, or the particle filter's estimate). Each
iteration finds every source point's nearest target point (``cKDTree``), drops
pairs farther apart than a correspondence distance that shrinks with the fit
(from ``max_distance`` down to ``min_distance``, three times the last RMSE) and,
when the source has normals (from the depth image), pairs whose normals differ
by more than ``max_normal_angle``; it weights the rest with Tukey's biweight of
the point-to-plane residual times the cosine of the source point's incidence
angle (squared), and solves the linearised 6 x 6 normal equations for the
increment (Gauss-Newton on SE(3), applied on the object side), with the hand's
prediction as a Gaussian prior on the correction. Only target points whose
normal faces the camera take part, so that a point on the front of the object
is never matched to the back of a thin one.

The prior and the incidence weights are what keep the fit from sliding: a face
seen edge-on is a thin band of pixels that the camera blurs with the background
at its edges, and it is often the only thing that constrains one direction of
the motion (e.g. along the long side of a box turning in front of the camera).

Why this ICP: point-to-plane converges in a few iterations on the piecewise
planar surfaces of household objects where point-to-point slides. Open3D's
``registration_icp`` (point-to-plane with a ``TukeyLoss``) does the core of it,
but it is not in the main install, and it has no motion prior, no incidence
weights and no visibility test of the target; numpy and scipy are installed,
and the problem is small (at most ``max_source`` points per frame).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .se3 import invert_transform, make_transform, so3_exp, so3_log

__all__ = ["ICPConfig", "ICPResult", "depth_points_and_normals", "icp_point_to_plane"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ICPConfig:
    """Parameters of the point-to-plane ICP.

    Attributes
    ----------
    max_iterations : int
        Gauss-Newton iterations at most.
    max_distance, min_distance : float
        Bounds (m) of the correspondence distance; it starts at ``max_distance``
        and follows three times the RMSE of the last iteration.
    tolerance_m, tolerance_rad : float
        Converged when an increment moves less than both, or (as Open3D's
        criteria) when the inlier count stays and the RMSE changes by less than
        ``relative_rmse`` of itself: correspondences between discrete cells can
        otherwise cycle by hundredths of a millimetre.
    relative_rmse : float
    min_points : int
        Fewer source points than this: a clean failure ("no object points").
    min_fitness : float
        Fewer inlier pairs than this fraction of the source: a failure.
    max_correction_m, max_correction_rad : float
        A result farther than this from the initial pose is refused (the fit ran off).
    max_source : int
        The source is thinned to at most this many points (seeded).
    prior_sigma_m, prior_sigma_rad : float
        The initial pose (the hand's prediction) as a Gaussian prior of these
        standard deviations on the correction; ``0`` turns it off. In directions
        the visible surface constrains, thousands of residuals outweigh it; in
        the directions it leaves free (a face seen edge-on, a turning box whose
        visible faces are all parallel to the motion) the fit keeps to the hand's
        motion instead of sliding.
    residual_sigma : float
        Standard deviation (m) of a point-to-plane residual, which scales the
        prior against the data.
    max_normal_angle : float
        Largest angle (rad) between paired normals, when the source has normals.
    degeneracy_ratio : float
        Directions of the data's information matrix (rotations scaled by the
        model's RMS radius) with an eigenvalue under this fraction of the largest are left at the
        hand's prediction: no increment along them (the degeneracy handling of
        Zhang et al. 2016). ``0`` (the default) turns it off: on clean views it
        throws information away, and the incidence weights below deal with the
        biased edge-on faces that made it look useful.
    incidence_power : float
        With source normals and the camera's position, a pair is weighted by the
        cosine of the source point's incidence angle to this power: a face seen
        edge-on, whose pixels a depth camera blurs with its neighbours', pulls
        little, and the directions only it constrains keep to the hand's
        prediction through the prior. ``0`` turns it off.
    """

    max_iterations: int = 30
    max_distance: float = 0.02
    min_distance: float = 0.004
    tolerance_m: float = 1e-4
    tolerance_rad: float = 1e-3
    relative_rmse: float = 1e-3
    min_points: int = 50
    min_fitness: float = 0.3
    max_correction_m: float = 0.03
    max_correction_rad: float = float(np.deg2rad(15.0))
    max_source: int = 3000
    prior_sigma_m: float = 0.002
    prior_sigma_rad: float = float(np.deg2rad(1.0))
    residual_sigma: float = 0.0015
    max_normal_angle: float = float(np.deg2rad(60.0))
    degeneracy_ratio: float = 0.0
    incidence_power: float = 2.0

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if not 0 < self.min_distance <= self.max_distance:
            raise ValueError(
                f"need 0 < min_distance <= max_distance, got {self.min_distance} "
                f"and {self.max_distance}"
            )
        if not 0.0 <= self.min_fitness <= 1.0:
            raise ValueError(f"min_fitness must be in [0, 1], got {self.min_fitness}")


@dataclass(frozen=True)
class ICPResult:
    """The outcome of one registration.

    Attributes
    ----------
    T_world_obj : (4, 4) float64
        The registered pose (the initial pose when ``ok`` is False).
    fitness : float
        Inlier pairs over source points.
    rmse : float
        Root mean square point-to-plane residual of the inliers (m).
    converged : bool
        The increments fell under the tolerances within ``max_iterations``.
    iterations : int
    n_source, n_inliers : int
    ok : bool
        The pose can be used (converged, fit enough, not run off).
    reason : str
        Why not ("" when ``ok``).
    """

    T_world_obj: np.ndarray
    fitness: float
    rmse: float
    converged: bool
    iterations: int
    n_source: int
    n_inliers: int
    ok: bool
    reason: str = ""


def depth_points_and_normals(
    depth: np.ndarray,
    camera,
    mask: np.ndarray,
    max_jump: float = 0.02,
    step: int = 3,
    drop_edges: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points and unit normals of a depth image's masked pixels.

    Normals come from central differences ``step`` pixels wide of the
    back-projected depth image, turned towards the camera. A pixel whose four
    neighbours are not all valid and within ``max_jump`` of its depth is an edge:
    a depth camera blurs its edges (near a silhouette a pixel may carry its
    neighbour's depth, and a face seen edge-on is all edge). Edges are left out
    with ``drop_edges``, or get the viewing direction as their normal.

    Parameters
    ----------
    depth : (H, W) float
        Metres, 0 = invalid.
    camera : CameraModel
        Its pinhole intrinsics (``fx, fy, cx, cy``).
    mask : (H, W) bool
        The pixels wanted (valid depth).
    max_jump : float
        Largest depth step (m) to a neighbour for a pixel not to be an edge.
    step : int
        Half-width (pixels) of the central differences.
    drop_edges : bool

    Returns
    -------
    points, normals : (n, 3) float64
        Camera frame; normals unit length, facing the camera. ``(0, 3)`` for an
        empty mask.
    """
    v, u = np.nonzero(mask)
    if len(v) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    s = int(step)
    # The mask's box grown by the differences' reach; zeros only beyond the image.
    v0, v1 = max(v.min() - s, 0), min(v.max() + s + 1, depth.shape[0])
    u0, u1 = max(u.min() - s, 0), min(u.max() + s + 1, depth.shape[1])
    z = np.zeros((v1 - v0 + 2 * s, u1 - u0 + 2 * s))
    z[s:-s, s:-s] = depth[v0:v1, u0:u1]
    vv, uu = np.mgrid[v0 - s : v1 + s, u0 - s : u1 + s]
    P = np.stack([(uu - camera.cx) / camera.fx * z, (vv - camera.cy) / camera.fy * z, z], -1)
    a, b = v - v0 + s, u - u0 + s
    pts = P[a, b]
    dx = P[a, b + s] - P[a, b - s]
    dy = P[a + s, b] - P[a - s, b]
    n = np.cross(dx, dy)
    zc = z[a, b]
    good = np.ones(len(a), bool)
    for da, db in ((0, s), (0, -s), (s, 0), (-s, 0)):
        zn = z[a + da, b + db]
        good &= (zn > 0) & (np.abs(zn - zc) < max_jump)
    norm = np.linalg.norm(n, axis=1)
    good &= norm > 0
    view = -pts / np.linalg.norm(pts, axis=1, keepdims=True)
    n = np.where(good[:, None], n / np.where(norm > 0, norm, 1.0)[:, None], view)
    n[np.einsum("ij,ij->i", n, view) < 0] *= -1
    if drop_edges:
        return pts[good], n[good]
    return pts, n


def _check(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {a.shape}")
    return a


def icp_point_to_plane(
    source_world: np.ndarray,
    target_points: np.ndarray,
    target_normals: np.ndarray,
    T_world_obj_init: np.ndarray,
    camera_position: np.ndarray | None = None,
    config: ICPConfig | None = None,
    rng: np.random.Generator | None = None,
    tree: cKDTree | None = None,
    source_normals: np.ndarray | None = None,
) -> ICPResult:
    """Register observed points to a model's surface, point to plane.

    Parameters
    ----------
    source_world : (n, 3) float
        Observed object points, world frame (m).
    target_points, target_normals : (m, 3) float
        The model's surface and unit outward normals, object frame.
    T_world_obj_init : (4, 4) float
        The initial pose (the end effector's prediction).
    camera_position : (3,) float, optional
        World position of the camera; when given, only target points whose normal
        faces it (at the initial pose) are matched.
    config : ICPConfig, optional
    rng : numpy.random.Generator, optional
        Thins a large source; ``None``: every ``k``-th point.
    tree : scipy.spatial.cKDTree, optional
        A tree of ``target_points`` built by the caller (only used without
        ``camera_position``, which selects a subset).
    source_normals : (n, 3) float, optional
        Unit normals of the source (world frame, e.g. from the depth image); pairs
        whose normals differ by more than ``config.max_normal_angle`` are dropped
        (a face turning into view is then not pulled onto the edge of another).

    Returns
    -------
    ICPResult
        ``ok`` False with a reason for too few source or target points, a fit
        under ``min_fitness``, no convergence, or a run-off; never raises for them.

    Raises
    ------
    ValueError
        On wrong shapes.
    """
    cfg = config or ICPConfig()
    src = _check(source_world, "source_world")
    tgt = _check(target_points, "target_points")
    nrm = _check(target_normals, "target_normals")
    if len(nrm) != len(tgt):
        raise ValueError(
            f"target_normals must have shape ({len(tgt)}, 3) like target_points, got {nrm.shape}"
        )
    T0 = np.asarray(T_world_obj_init, dtype=np.float64)
    if T0.shape != (4, 4) or not np.all(np.isfinite(T0)):
        raise ValueError(f"T_world_obj_init must be a finite (4, 4) matrix, got {T0.shape}")

    def fail(reason, fitness=0.0, rmse=float("inf"), converged=False, it=0, n_in=0):
        logger.debug("icp failed: %s", reason)
        return ICPResult(T0.copy(), fitness, rmse, converged, it, len(src), n_in, False, reason)

    if len(src) < cfg.min_points:
        return fail(f"no object points: {len(src)} observed, need {cfg.min_points}")
    src_n = None
    if source_normals is not None:
        src_n = _check(source_normals, "source_normals")
        if len(src_n) != len(src):
            raise ValueError(
                f"source_normals must have shape ({len(src)}, 3) like source_world, "
                f"got {src_n.shape}"
            )
    if len(src) > cfg.max_source:
        if rng is not None:
            pick = rng.choice(len(src), cfg.max_source, replace=False)
        else:
            pick = np.arange(0, len(src), int(np.ceil(len(src) / cfg.max_source)))
        src = src[pick]
        src_n = None if src_n is None else src_n[pick]
    cos_max = float(np.cos(cfg.max_normal_angle))
    incidence = None
    if src_n is not None and cfg.incidence_power > 0 and camera_position is not None:
        view = np.asarray(camera_position, float) - src
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        incidence = np.clip(np.einsum("ij,ij->i", src_n, view), 0.0, 1.0) ** cfg.incidence_power
    if camera_position is not None:
        c_obj = (
            invert_transform(T0)[:3, :3] @ np.asarray(camera_position, float)
            + (invert_transform(T0)[:3, 3])
        )
        facing = np.einsum("ij,ij->i", nrm, c_obj - tgt) > 0
        tgt, nrm = tgt[facing], nrm[facing]
        tree = None
    if len(tgt) < 10:
        return fail(f"the model has {len(tgt)} surface points facing the camera, need 10")
    tree = tree if tree is not None else cKDTree(tgt)
    # The model's size, which makes rotations and translations comparable.
    length = float(np.sqrt(np.mean(np.sum((tgt - tgt.mean(axis=0)) ** 2, axis=1))))
    length = max(length, 1e-3)

    T_obj_world = invert_transform(T0)
    prior = None
    if cfg.prior_sigma_m > 0 and cfg.prior_sigma_rad > 0:
        s2 = cfg.residual_sigma**2
        prior = np.array(
            [s2 / cfg.prior_sigma_rad**2] * 3 + [s2 / cfg.prior_sigma_m**2] * 3, dtype=np.float64
        )

    def pairs(T_obj_world, threshold):
        """The source in the object frame, its nearest targets, and the pairs kept."""
        q = src @ T_obj_world[:3, :3].T + T_obj_world[:3, 3]
        dist, nn = tree.query(q, distance_upper_bound=threshold)
        keep = np.isfinite(dist)
        if src_n is not None:
            qn = src_n @ T_obj_world[:3, :3].T
            keep[keep] &= np.einsum("ij,ij->i", qn[keep], nrm[nn[keep]]) > cos_max
        return q, nn, keep

    threshold = cfg.max_distance
    converged = False
    rmse, n_in, it, n_prev = float("inf"), 0, 0, -1
    for it in range(1, cfg.max_iterations + 1):  # noqa: B007
        q, nn, keep = pairs(T_obj_world, threshold)
        n_in = int(keep.sum())
        if n_in < max(6, int(cfg.min_fitness * len(src))):
            return fail(
                f"the fit lost its correspondences: {n_in} of {len(src)} points within "
                f"{threshold * 1000:.1f} mm",
                n_in / len(src),
                rmse,
                False,
                it,
                n_in,
            )
        qk, p, n = q[keep], tgt[nn[keep]], nrm[nn[keep]]
        r = np.einsum("ij,ij->i", n, qk - p)
        scale = max(threshold, 1e-6)
        w = np.where(np.abs(r) < scale, (1.0 - (r / scale) ** 2) ** 2, 0.0)
        if incidence is not None:
            w = w * incidence[keep]
        J = np.concatenate([np.cross(qk, n), n], axis=1)  # d r / d (omega, v)
        Jw = J * w[:, None]
        H = Jw.T @ J + 1e-9 * np.eye(6)
        g = Jw.T @ r
        if prior is not None:
            D_acc = T_obj_world @ T0  # the correction so far, on the object side
            xi = np.concatenate([so3_log(D_acc[:3, :3]), D_acc[:3, 3]])
            H = H + np.diag(prior)
            g = g + prior * xi
        try:
            delta = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            return fail("the normal equations are singular", n_in / len(src), rmse, False, it, n_in)
        if cfg.degeneracy_ratio > 0:
            delta = _freeze_weak_directions(Jw.T @ J, delta, cfg.degeneracy_ratio, length)
        D = make_transform(so3_exp(delta[:3]), delta[3:])
        T_obj_world = D @ T_obj_world
        prev_rmse, prev_in = rmse, n_prev
        rmse = float(np.sqrt(np.sum(w * r**2) / max(np.sum(w), 1e-12)))
        n_prev = n_in
        threshold = float(np.clip(3.0 * rmse, cfg.min_distance, cfg.max_distance))
        small = np.linalg.norm(delta[3:]) < cfg.tolerance_m
        small &= np.linalg.norm(delta[:3]) < cfg.tolerance_rad
        steady = n_in == prev_in and abs(rmse - prev_rmse) < cfg.relative_rmse * rmse
        if small or steady:
            converged = True
            break
    T = invert_transform(T_obj_world)
    # The final fit, at the final correspondence distance.
    q, nn, keep = pairs(T_obj_world, threshold)
    n_in = int(keep.sum())
    if n_in:
        r = np.einsum("ij,ij->i", nrm[nn[keep]], q[keep] - tgt[nn[keep]])
        rmse = float(np.sqrt(np.mean(r**2)))
    fitness = n_in / len(src)
    dT = invert_transform(T0) @ T
    moved = float(np.linalg.norm(dT[:3, 3]))
    turned = float(np.arccos(np.clip((np.trace(dT[:3, :3]) - 1) / 2, -1.0, 1.0)))
    base = dict(fitness=fitness, rmse=rmse, converged=converged, it=it, n_in=n_in)
    if not converged:
        return fail(f"did not converge in {cfg.max_iterations} iterations", **base)
    if fitness < cfg.min_fitness:
        return fail(
            f"poor fit: {fitness:.2f} of the points matched (need {cfg.min_fitness})", **base
        )
    if moved > cfg.max_correction_m or turned > cfg.max_correction_rad:
        return fail(
            f"ran off: {moved * 1000:.0f} mm and {np.rad2deg(turned):.0f} deg from the "
            f"prediction (limits {cfg.max_correction_m * 1000:.0f} mm, "
            f"{np.rad2deg(cfg.max_correction_rad):.0f} deg)",
            **base,
        )
    return ICPResult(T, fitness, rmse, True, it, len(src), n_in, True, "")


def _freeze_weak_directions(
    H: np.ndarray, delta: np.ndarray, ratio: float, length: float
) -> np.ndarray:
    """``delta (6,)`` (omega, v) without its parts along the weak eigenvectors of ``H (6, 6)``.

    Rotations are scaled by ``length`` (m, the model's RMS radius) so that both
    halves compare.
    """
    S = np.diag([length, length, length, 1.0, 1.0, 1.0])
    Hs = np.linalg.inv(S) @ H @ np.linalg.inv(S)  # information of (omega * 0.1, v)
    w, V = np.linalg.eigh(0.5 * (Hs + Hs.T))
    # Only sliding (mostly translational) directions: a turn the data leaves free is
    # rarer, and the hand's rotation error accumulates faster than its translation's.
    weak = (w < ratio * max(w[-1], 1e-12)) & (np.sum(V[3:] ** 2, axis=0) > 0.5)
    if not weak.any():
        return delta
    ds = S @ delta
    ds = ds - V[:, weak] @ (V[:, weak].T @ ds)
    return np.linalg.solve(S, ds)
