"""Algorithm 1 of the paper: 6-DoF pose estimation of a (partial) model by a particle filter.

Given a frame, the object's pixels (from segmentation) and the table plane:

1. build a coarse scene TSDF of the frame around the object (for the rejection tests);
2. the RoI is the object's pixel box grown by 30 %; the observed depth in it is
   kept on the object's pixels only (the table is filtered out);
3. ``M`` particles start at the 3-D centroid of the RoI's points (pushed back
   along the viewing ray by up to the model's radius, ``init_depth``) with
   rotations uniform on SO(3);
4. ``K`` times: diffuse every particle on SE(3) (Gaussian in the tangent space,
   about the model's centroid, narrowing over the iterations), render the model
   in the RoI for all particles (:func:`lifelong_manip.tsdf.render.render_inliers`),
   weigh each by its count of pixel inliers (``|rendered - observed| < d_thres``),
   then resample in proportion to the weights (systematic resampling, the best
   ``elite_fraction`` kept as they are); the best particle ever seen is kept, so
   the answer never gets worse; while the best explains fewer than
   ``restart_below`` of the observed pixels, steps 3 and 4 run again, at most
   ``n_restarts`` times (an addition to the paper: a single search sometimes
   lands in a wrong local optimum);
5. the best distinct hypotheses (``n_verify`` of them, best first) are rendered
   in a window that holds the object's pixels and the whole model, and tested
   (:class:`HypothesisCheck`): the paper's two criteria, ``beta_free`` (the
   fraction of the rendered points in the scene TSDF's observed free space) and
   ``beta_collide`` (below the table), under beta1 and beta2; and our two, which
   do the work of telling a wrong model from a right one: the model must explain
   at least ``min_explained`` of the object's observed pixels (by depth, or for a
   TSDF model by its unseen space, where a partial model cannot rule a point out)
   and fewer than ``max_see_through`` of its rendered pixels may lie in front of
   what the camera saw (in any observed pixel, the table included). A TSDF model,
   perhaps partial, is held to the looser ``_partial`` limits. The first
   hypothesis that passes is the answer; if none does, there is no registration
   and the caller treats the object as novel. The thresholds are calibrated by
   ``benchmarks/bench_pose.py --calibrate`` on one seed and reported on another.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..geometry.plane import Plane
from ..geometry.se3 import invert_transform, make_transform, se3_exp
from ..geometry.so3 import random_rotations
from ..tsdf.render import SplatModel, render_depth, render_inliers, render_scores
from ..tsdf.scene import SceneTSDF
from ..tsdf.volume import TSDFVolume
from .config import ParticleFilterConfig
from .scoring import roi_of_mask, roi_of_pixels, systematic_resample

__all__ = [
    "HypothesisCheck",
    "ParticleFilter",
    "PoseResult",
    "as_splat_model",
    "rendered_points",
]

logger = logging.getLogger(__name__)

_MIN_PIXELS = 50  # fewer observed object pixels than this cannot support a registration


@dataclass(frozen=True)
class HypothesisCheck:
    """The rejection tests of one pose hypothesis (see :meth:`ParticleFilter.check`).

    Attributes
    ----------
    T_cam_obj : (4, 4) float64
        The hypothesis, camera frame.
    weight : int
        Its pixel inlier count in the RoI (the particle filter's weight).
    explained : float
        Fraction of the object's observed pixels (mask and valid depth) that the
        model explains at this pose: its rendered depth lies within ``d_thres`` of
        the observed one, or (for a TSDF model) the observed point falls in the
        model's unseen space, where a partial model cannot rule it out.
    see_through : float
        Fraction of the model's rendered pixels with a valid observed depth where
        the camera saw more than ``free_margin`` beyond the model's surface: the
        model would stand in space the camera looked through (any observed pixel,
        table included, not only the object's).
    residual : float
        Mean absolute depth difference (m) between the model and the observation
        over the object's pixels it explains by depth (the inliers).
    explained_tight : float
        ``explained`` with half the inlier threshold.
    beta_free : float
        The paper's test: fraction of the rendered points in the scene TSDF's
        observed free space.
    beta_collide : float
        The paper's test: fraction of the rendered points below the table.
    passed : bool
        ``explained >= min_explained``, ``see_through < max_see_through`` (the
        ``_partial`` limits for a TSDF model), ``beta_free < beta1`` and
        ``beta_collide < beta2``.
    """

    T_cam_obj: np.ndarray
    weight: int
    explained: float
    see_through: float
    residual: float
    explained_tight: float
    beta_free: float
    beta_collide: float
    passed: bool


@dataclass(frozen=True)
class PoseResult:
    """The outcome of one registration.

    Attributes
    ----------
    accepted : bool
        Whether a hypothesis passed the rejection tests ("registered").
    T_cam_obj, T_world_obj : (4, 4) float64 or None
        The accepted pose (None without a registration).
    weight : int
        Its pixel inlier count.
    inlier_ratio : float
        Inliers over the observed object pixels in the RoI.
    beta_free, beta_collide : float
        Its rendered points' fractions in observed free space and below the table
        (for a rejected registration: those of the best hypothesis).
    seconds : float
        Wall time of the estimate.
    reason : str
        Why there is no registration ("" when accepted).
    roi : (int, int, int, int)
        The RoI ``(x0, y0, w, h)`` used.
    searches : int
        Runs of the particle filter's loop (1 + the restarts taken; 0 when it did
        not run).
    explained, see_through : float
        The accepted hypothesis' :class:`HypothesisCheck` figures (for a rejected
        registration: those of the best hypothesis; 0.0 when none was checked).
    checks : tuple of HypothesisCheck
        The rejection tests of the hypotheses checked, best first.
    """

    accepted: bool
    T_cam_obj: np.ndarray | None
    T_world_obj: np.ndarray | None
    weight: int
    inlier_ratio: float
    beta_free: float
    beta_collide: float
    seconds: float
    reason: str = ""
    roi: tuple[int, int, int, int] = (0, 0, 0, 0)
    searches: int = 0
    explained: float = 0.0
    see_through: float = 0.0
    checks: tuple[HypothesisCheck, ...] = ()


def as_splat_model(model) -> SplatModel:
    """A :class:`SplatModel` from a TSDF volume, a trimesh mesh or a splat model."""
    if isinstance(model, SplatModel):
        return model
    if isinstance(model, TSDFVolume):
        return SplatModel.from_volume(model)
    if hasattr(model, "vertices") and hasattr(model, "faces"):
        return SplatModel.from_mesh(model)
    raise ValueError(
        f"model must be a TSDFVolume, a trimesh.Trimesh or a SplatModel, got {type(model)}"
    )


def rendered_points(depth: np.ndarray, camera: CameraModel, roi) -> np.ndarray:
    """World points ``(n, 3)`` of a rendered RoI depth image ``(h, w)``."""
    x0, y0, _, _ = roi
    v, u = np.nonzero(depth > 0)
    z = depth[v, u].astype(np.float64)
    cam = np.stack(
        [(u + x0 - camera.cx) / camera.fx * z, (v + y0 - camera.cy) / camera.fy * z, z], 1
    )
    return camera.cam_to_world(cam)


class ParticleFilter:
    """Pose estimation of an object model in one frame (the paper's Algorithm 1).

    Examples
    --------
    >>> pf = ParticleFilter()                                          # doctest: +SKIP
    >>> result = pf.estimate(model, frame, mask, table, np.random.default_rng(0))
    >>> result.accepted, result.T_world_obj, result.inlier_ratio

    Parameters
    ----------
    config : ParticleFilterConfig, optional
        M, K, d_thres, RoI margin, beta1, beta2 and the diffusion schedule.
    """

    def __init__(self, config: ParticleFilterConfig | None = None) -> None:
        self.config = config or ParticleFilterConfig()

    def rejection_ratios(
        self,
        model,
        T_cam_obj: np.ndarray,
        frame: RGBDFrame,
        table: Plane,
        scene: SceneTSDF,
        roi: tuple[int, int, int, int] | None = None,
    ) -> tuple[float, float]:
        """``(beta_free, beta_collide)`` of the model rendered at one pose.

        The fractions of its rendered points (in ``roi``, default the whole image)
        that lie in the scene's observed free space and below the table.
        """
        splats = as_splat_model(model)
        roi = roi or (0, 0, frame.camera.width, frame.camera.height)
        rendered = render_depth(splats, np.asarray(T_cam_obj, float), frame.camera, roi)[0]
        return self._ratios(rendered, frame.camera, roi, scene, table)

    def _ratios(self, rendered, camera, roi, scene, table) -> tuple[float, float]:
        pts = rendered_points(rendered, camera, roi)
        return (
            scene.free_space_ratio(pts, margin=self.config.free_margin),
            scene.below_table_ratio(pts, table),
        )

    def check(
        self,
        model,
        Ts_cam_obj: np.ndarray,
        frame: RGBDFrame,
        mask: np.ndarray,
        table: Plane,
        scene: SceneTSDF | None = None,
    ) -> list[HypothesisCheck]:
        """The rejection tests of the model at given poses (what :meth:`estimate` runs).

        Parameters
        ----------
        model : TSDFVolume, trimesh.Trimesh or SplatModel
            The object model in its own frame.
        Ts_cam_obj : (P, 4, 4) or (4, 4) float
            Poses of the model in the camera frame.
        frame : RGBDFrame
            Depth (metres) and camera.
        mask : (H, W) bool
            The object's pixels.
        table : Plane
            The support plane, world frame.
        scene : SceneTSDF, optional
            The frame's scene TSDF (for ``beta_free``); built around the object's
            pixels if not given.

        Returns
        -------
        list of HypothesisCheck
            One per pose; ``weight`` is the inlier count in the whole image.

        Raises
        ------
        ValueError
            If the mask's shape differs from the frame's or it has no valid pixel.
        """
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != frame.depth.shape:
            raise ValueError(f"mask must have shape {frame.depth.shape}, got {mask.shape}")
        observed_px = mask & frame.valid
        if not observed_px.any():
            raise ValueError("the mask covers no pixel with valid depth")
        Ts = np.asarray(Ts_cam_obj, dtype=np.float64).reshape(-1, 4, 4)
        splats = as_splat_model(model)
        if scene is None:
            points = frame.points(mask=observed_px)
            c, r = points.mean(axis=0), float(np.max(np.linalg.norm(splats.points, axis=1)))
            bounds = np.stack([c - r - 0.1, c + r + 0.1])
            scene = SceneTSDF.from_frame(
                frame, bounds_world=bounds, voxel_size=self.config.scene_voxel
            )
        unknown = _unknown_space(model, self.config.unknown_tolerance)
        return self._verify(splats, Ts, None, frame, observed_px, table, scene, unknown)

    def _verify(self, splats, Ts_cam_obj, weights, frame, observed_px, table, scene, unknown):
        """:class:`HypothesisCheck` of each pose ``(P, 4, 4)``, rendered in one window.

        The window is the object's pixel box grown by the RoI margin, joined with
        the box of the model's points projected at every pose, so that a model
        larger than the object is judged on all of its pixels (numpy, one
        :func:`render_depth` call).
        """
        cfg = self.config
        camera = frame.camera
        roi = _check_window(splats.points, Ts_cam_obj, observed_px, cfg.roi_margin, camera)
        x0, y0, w, h = roi
        obs = frame.depth[y0 : y0 + h, x0 : x0 + w]
        obj = observed_px[y0 : y0 + h, x0 : x0 + w]
        n_obj = max(int(obj.sum()), 1)
        rendered = render_depth(splats, Ts_cam_obj, camera, roi)
        v_obj, u_obj = np.nonzero(obj)
        z_obj = obs[v_obj, u_obj].astype(np.float64)
        cam_obj = np.stack(
            [
                (u_obj + x0 - camera.cx) / camera.fx * z_obj,
                (v_obj + y0 - camera.cy) / camera.fy * z_obj,
                z_obj,
            ],
            axis=1,
        )
        if unknown is None:  # a complete model
            min_explained, max_see_through = cfg.min_explained, cfg.max_see_through
        else:
            min_explained = cfg.min_explained_partial
            max_see_through = cfg.max_see_through_partial
        checks = []
        for j, r in enumerate(rendered):
            both = (r > 0) & (obs > 0)
            n_both = int(both.sum())
            see_through = float(np.sum(both & (r < obs - cfg.free_margin))) / max(n_both, 1)
            diff = np.abs(r - obs)
            inlier = both & (diff < cfg.inlier_threshold)
            hit = inlier[v_obj, u_obj]
            residual = float(diff[v_obj, u_obj][hit].mean()) if hit.any() else 0.0
            tight = both[v_obj, u_obj] & (diff[v_obj, u_obj] < 0.5 * cfg.inlier_threshold)
            if unknown is not None and not hit.all():
                T_obj_cam = invert_transform(Ts_cam_obj[j])
                outside = ~hit
                rest = cam_obj[outside] @ T_obj_cam[:3, :3].T + T_obj_cam[:3, 3]
                in_unknown = unknown(rest)
                hit[outside] = in_unknown
                tight[outside] |= in_unknown
            explained = float(hit.sum()) / n_obj
            explained_tight = float(tight.sum()) / n_obj
            b_free, b_collide = self._ratios(r, camera, roi, scene, table)
            weight = int(np.sum(inlier & obj)) if weights is None else int(weights[j])
            passed = (
                explained >= min_explained
                and see_through < max_see_through
                and b_free < cfg.beta_free
                and b_collide < cfg.beta_collide
            )
            checks.append(
                HypothesisCheck(
                    Ts_cam_obj[j].copy(),
                    weight,
                    explained,
                    see_through,
                    residual,
                    explained_tight,
                    b_free,
                    b_collide,
                    bool(passed),
                )
            )
        return checks

    def _weights(self, splats, Ts_cam_obj, camera, roi, observed, scene) -> np.ndarray:
        """Particle weights ``(P,)``: inliers, less ``see_through_weight`` per see-through pixel."""
        cfg = self.config
        if cfg.see_through_weight == 0:
            inliers, _ = render_inliers(
                splats, Ts_cam_obj, camera, roi, observed, cfg.inlier_threshold
            )
            return inliers.astype(np.float64)
        inliers, through = render_scores(
            splats, Ts_cam_obj, camera, roi, observed, scene, cfg.inlier_threshold, cfg.free_margin
        )
        return np.maximum(inliers - cfg.see_through_weight * through, 0.0)

    def _search(self, splats, T_centre_obj, centroid, radius, camera, roi, observed, scene, rng):
        """One run of Algorithm 1's loop: start, then K rounds of diffuse-weigh-resample.

        ``observed`` is the object's depth in the RoI, ``scene`` all of the RoI's
        observed depth. Returns the best weight ever seen, its particle, and the
        final particles ``(M, 4, 4)`` (poses ``T_cam_centre`` of the model's
        centroid frame) with their weights ``(M,)``.
        """
        cfg = self.config
        M = cfg.n_particles
        n_elite = int(round(cfg.elite_fraction * M))
        # The visible surface lies in front of the object's centre: the start is
        # pushed back along the viewing ray by up to init_depth of the model's radius.
        ray = centroid / max(float(np.linalg.norm(centroid)), 1e-9)
        back = rng.uniform(0.0, cfg.init_depth * radius, size=(M, 1))
        t0 = centroid + back * ray + rng.normal(0.0, cfg.init_offset, size=(M, 3))
        particles = make_transform(random_rotations(M, rng), t0)
        keep = np.zeros(M, dtype=bool)  # elites skip the next diffusion
        best_T, best_w = particles[0], -1
        weights = np.zeros(M, dtype=np.float64)
        for k in range(cfg.n_iterations):
            sigma_t, sigma_r = cfg.sigmas(k)
            xi = np.concatenate(
                [rng.normal(0.0, sigma_t, (M, 3)), rng.normal(0.0, sigma_r, (M, 3))], axis=1
            )
            xi[keep] = 0.0
            particles = particles @ se3_exp(xi)
            weights = self._weights(splats, particles @ T_centre_obj, camera, roi, observed, scene)
            i = int(np.argmax(weights))
            if weights[i] > best_w:
                best_w, best_T = float(weights[i]), particles[i].copy()
            if k == cfg.n_iterations - 1:
                break
            order = np.argsort(-weights, kind="stable")
            draws = systematic_resample(weights, M - n_elite, rng)
            index = np.concatenate([order[:n_elite], draws])
            particles, weights = particles[index], weights[index]
            keep = np.zeros(M, dtype=bool)
            keep[:n_elite] = True
        return best_w, best_T, particles, weights

    def estimate(
        self,
        model,
        frame: RGBDFrame,
        mask: np.ndarray,
        table: Plane,
        rng: np.random.Generator,
        scene: SceneTSDF | None = None,
    ) -> PoseResult:
        """Register ``model`` to the object's pixels in ``frame``.

        Parameters
        ----------
        model : TSDFVolume, trimesh.Trimesh or SplatModel
            The object model in its own frame (perhaps partial).
        frame : RGBDFrame
            Depth in metres and the camera (intrinsics and ``T_world_cam``).
        mask : (H, W) bool
            The object's pixels, from segmentation.
        table : Plane
            The support plane, world frame, normal up.
        rng : numpy.random.Generator
            The only randomness: the same seed gives the same result.
        scene : SceneTSDF, optional
            A scene TSDF of ``frame``; built around the object if not given.

        Returns
        -------
        PoseResult
            ``accepted`` False, with the ``reason``, when the mask has too few valid
            depth pixels, the model has no surface, no hypothesis explains any
            pixel, or every hypothesis fails the rejection tests.

        Raises
        ------
        ValueError
            If the mask's shape differs from the frame's.
        """
        t_start = time.perf_counter()
        cfg = self.config
        mask = np.asarray(mask)
        if mask.shape != frame.depth.shape:
            raise ValueError(f"mask must have shape {frame.depth.shape}, got {mask.shape}")
        observed_px = mask.astype(bool) & frame.valid

        searches = []

        def reject(reason, roi=(0, 0, 0, 0), weight=0, ratio=0.0, bf=0.0, bc=0.0, *more):
            ex, st, c = more if more else (0.0, 0.0, ())
            logger.info("no registration: %s", reason)
            return PoseResult(
                False,
                None,
                None,
                int(weight),
                float(ratio),
                float(bf),
                float(bc),
                time.perf_counter() - t_start,
                reason,
                roi,
                len(searches),
                float(ex),
                float(st),
                c,
            )

        n_observed = int(observed_px.sum())
        if n_observed < _MIN_PIXELS:
            return reject(
                f"the mask has {n_observed} pixels with valid depth, need at least {_MIN_PIXELS}"
            )
        try:
            splats = as_splat_model(model)
        except ValueError as err:
            if "no surface" in str(err) or "empty" in str(err):
                return reject(f"the model has no surface points ({err})")
            raise
        if splats.n_points == 0:
            return reject("the model has no surface points")

        camera = frame.camera
        roi = roi_of_mask(observed_px, cfg.roi_margin, camera.shape)
        x0, y0, w, h = roi
        observed = np.where(observed_px, frame.depth, 0.0)[y0 : y0 + h, x0 : x0 + w]
        observed = np.ascontiguousarray(observed, dtype=np.float32)
        depth_roi = np.where(frame.valid, frame.depth, 0.0)[y0 : y0 + h, x0 : x0 + w]
        depth_roi = np.ascontiguousarray(depth_roi, dtype=np.float32)
        n_roi = int(np.count_nonzero(observed))
        points_cam = camera.depth_to_points(frame.depth, mask=observed_px, frame="camera")
        centroid = points_cam.mean(axis=0)

        # Particles are poses of the model's centroid frame, so that rotations turn
        # the model about its centre; T_cam_obj = T_cam_centre @ T_centre_obj.
        model_centre = splats.points.mean(axis=0).astype(np.float64)
        T_centre_obj = make_transform(np.eye(3), -model_centre)
        radius = float(np.max(np.linalg.norm(splats.points - model_centre, axis=1)))
        unknown = _unknown_space(model, cfg.unknown_tolerance)
        # A TSDF model, perhaps seen from one side, lands in a wrong optimum more
        # often: when every hypothesis it reached fails the tests, search again.
        attempts = 1 + (cfg.partial_retries if unknown is not None else 0)
        all_checks: list[HypothesisCheck] = []
        for attempt in range(attempts):
            # Restarts: a search whose best hypothesis explains too few of the
            # observed pixels is run again from a new start; all searches'
            # hypotheses go on to the rejection tests, best first.
            found = []
            for _ in range(cfg.n_restarts + 1):
                found.append(
                    self._search(
                        splats,
                        T_centre_obj,
                        centroid,
                        radius,
                        camera,
                        roi,
                        observed,
                        depth_roi,
                        rng,
                    )
                )
                if found[-1][0] >= cfg.restart_below * n_roi:
                    break
            searches.extend(found)
            # Candidates, best first: the best hypothesis of every search, then the
            # final particles of all of them.
            bests = sorted(((w, T) for w, T, _, _ in found), key=lambda wt: -wt[0])
            particles = np.concatenate([p for _, _, p, _ in found])
            weights = np.concatenate([w for _, _, _, w in found])
            order = np.argsort(-weights, kind="stable")
            candidates = np.concatenate([np.stack([T for _, T in bests]), particles[order]])
            cand_w = np.concatenate([[w for w, _ in bests], weights[order]])
            if bests[0][0] <= 0:
                if attempt == 0:
                    return reject("no hypothesis explains any observed pixel", roi)
                break
            if scene is None:
                c_world = camera.cam_to_world(centroid[None])[0]
                bounds = np.stack([c_world - radius - 0.05, c_world + radius + 0.05])
                scene = SceneTSDF.from_frame(frame, bounds_world=bounds, voxel_size=cfg.scene_voxel)
            chosen = _distinct_best(candidates, cand_w, cfg.n_verify)
            checks = self._verify(
                splats,
                candidates[chosen] @ T_centre_obj,
                cand_w[chosen],
                frame,
                observed_px,
                table,
                scene,
                unknown,
            )
            all_checks.extend(checks)
            passed = [j for j, check in zip(chosen, checks, strict=True) if check.passed]
            if passed:
                break
        for j, check in zip(chosen, checks, strict=True):
            if check.passed:
                T_cam_obj = candidates[j] @ T_centre_obj
                return PoseResult(
                    True,
                    T_cam_obj,
                    camera.T_world_cam @ T_cam_obj,
                    check.weight,
                    check.weight / max(n_roi, 1),
                    check.beta_free,
                    check.beta_collide,
                    time.perf_counter() - t_start,
                    "",
                    roi,
                    len(searches),
                    check.explained,
                    check.see_through,
                    tuple(all_checks),
                )
        best = all_checks[0]
        partial = isinstance(model, TSDFVolume)
        need = cfg.min_explained_partial if partial else cfg.min_explained
        limit = cfg.max_see_through_partial if partial else cfg.max_see_through
        return reject(
            f"every hypothesis failed the rejection tests (best: explains {best.explained:.2f} "
            f"of the object's pixels, need {need}; {best.see_through:.2f} of its "
            f"visible pixels seen through, limit {limit}; {best.beta_free:.2f} "
            f"of its points in free space, {best.beta_collide:.2f} below the table, limits "
            f"{cfg.beta_free}, {cfg.beta_collide})",
            roi,
            best.weight,
            best.weight / max(n_roi, 1),
            best.beta_free,
            best.beta_collide,
            best.explained,
            best.see_through,
            tuple(all_checks),
        )


def _distinct_best(Ts: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """Indices of up to ``n`` hypotheses, best first, none within 2 mm and 2 degrees of another.

    ``Ts (P, 4, 4)`` sorted by ``weights (P,)`` descending; hypotheses of weight 0
    are never chosen (numpy).
    """
    chosen: list[int] = []
    cos_limit = np.cos(np.deg2rad(2.0))
    for i in range(len(Ts)):
        if len(chosen) == n or weights[i] <= 0:
            break
        if chosen:
            d_t = np.linalg.norm(Ts[chosen, :3, 3] - Ts[i, :3, 3], axis=1)
            trace = np.einsum("kij,ij->k", Ts[chosen, :3, :3], Ts[i, :3, :3])
            if np.any((d_t < 0.002) & ((trace - 1.0) / 2.0 > cos_limit)):
                continue
        chosen.append(i)
    return np.asarray(chosen, dtype=np.int64)


def _check_window(points, Ts_cam_obj, observed_px, margin, camera) -> tuple[int, int, int, int]:
    """RoI ``(x0, y0, w, h)`` holding the grown object box and the model at every pose."""
    v, u = np.nonzero(observed_px)
    us, vs = [u.astype(np.float64)], [v.astype(np.float64)]
    for T in Ts_cam_obj:
        cam = points @ T[:3, :3].T + T[:3, 3]
        front = cam[:, 2] > 1e-3
        if front.any():
            us.append(camera.fx * cam[front, 0] / cam[front, 2] + camera.cx)
            vs.append(camera.fy * cam[front, 1] / cam[front, 2] + camera.cy)
    u_all = np.clip(np.concatenate(us), -1.0, camera.width)
    v_all = np.clip(np.concatenate(vs), -1.0, camera.height)
    return roi_of_pixels(u_all, v_all, margin, camera.shape)


def _unknown_space(model, tolerance: float):
    """A test ``f(points (n, 3) object frame) -> (n,) bool`` of a TSDF model's unseen space.

    True where the point lies within about ``tolerance`` of the model's conservative
    volume U: unseen, or behind the observed surface and never carved. None for a
    mesh or splat model (complete by assumption: every part of the object is on its
    surface). The voxels of U are pooled into blocks of about ``tolerance`` and
    grown by one block (numpy / scipy).
    """
    if not isinstance(model, TSDFVolume):
        return None
    from scipy.ndimage import binary_dilation

    u = model.conservative_mask()
    b = max(1, int(round(tolerance / model.voxel_size)))
    pad = [(0, (-n) % b) for n in u.shape]
    u = np.pad(u, pad)
    nb = [n // b for n in u.shape]
    blocks = u.reshape(nb[0], b, nb[1], b, nb[2], b).any(axis=(1, 3, 5))
    blocks = binary_dilation(blocks, iterations=1)
    origin, size = model.origin - 0.5 * model.voxel_size, b * model.voxel_size

    def inside(points: np.ndarray) -> np.ndarray:
        idx = np.floor((points - origin) / size).astype(np.int64)
        ok = np.all((idx >= 0) & (idx < np.array(nb)), axis=1)
        out = np.zeros(len(points), dtype=bool)
        out[ok] = blocks[idx[ok, 0], idx[ok, 1], idx[ok, 2]]
        return out

    return inside
