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
   ``n_restarts`` times (an addition to the paper: a single search lands in a
   wrong local optimum for about one box pose in eight);
5. the particles, best first, are tested against the two rejection criteria:
   ``beta_free``, the fraction of the rendered points that lie in observed free
   space, and ``beta_collide``, the fraction below the table; the first one under
   both thresholds is the answer. If none passes, there is no registration and
   the caller treats the object as novel.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..geometry.plane import Plane
from ..geometry.se3 import make_transform, se3_exp
from ..geometry.so3 import random_rotations
from ..tsdf.render import SplatModel, render_depth, render_inliers
from ..tsdf.scene import SceneTSDF
from ..tsdf.volume import TSDFVolume
from .config import ParticleFilterConfig
from .scoring import roi_of_mask, systematic_resample

__all__ = ["ParticleFilter", "PoseResult", "as_splat_model", "rendered_points"]

logger = logging.getLogger(__name__)

_MIN_PIXELS = 50  # fewer observed object pixels than this cannot support a registration
_REJECTION_BATCH = 32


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

    def _search(self, splats, T_centre_obj, centroid, radius, camera, roi, observed, rng):
        """One run of Algorithm 1's loop: start, then K rounds of diffuse-weigh-resample.

        Returns the best weight ever seen, its particle, and the final particles
        ``(M, 4, 4)`` (poses ``T_cam_centre`` of the model's centroid frame) with
        their weights ``(M,)``.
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
        weights = np.zeros(M, dtype=np.int64)
        for k in range(cfg.n_iterations):
            sigma_t, sigma_r = cfg.sigmas(k)
            xi = np.concatenate(
                [rng.normal(0.0, sigma_t, (M, 3)), rng.normal(0.0, sigma_r, (M, 3))], axis=1
            )
            xi[keep] = 0.0
            particles = particles @ se3_exp(xi)
            weights, _ = render_inliers(
                splats, particles @ T_centre_obj, camera, roi, observed, cfg.inlier_threshold
            )
            i = int(np.argmax(weights))
            if weights[i] > best_w:
                best_w, best_T = int(weights[i]), particles[i].copy()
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

        def reject(reason: str, roi=(0, 0, 0, 0), weight=0, ratio=0.0, bf=0.0, bc=0.0):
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
        n_roi = int(np.count_nonzero(observed))
        points_cam = camera.depth_to_points(frame.depth, mask=observed_px, frame="camera")
        centroid = points_cam.mean(axis=0)

        # Particles are poses of the model's centroid frame, so that rotations turn
        # the model about its centre; T_cam_obj = T_cam_centre @ T_centre_obj.
        model_centre = splats.points.mean(axis=0).astype(np.float64)
        T_centre_obj = make_transform(np.eye(3), -model_centre)
        radius = float(np.max(np.linalg.norm(splats.points - model_centre, axis=1)))
        # Restarts: a search whose best hypothesis explains too few of the observed
        # pixels is run again from a new start; all searches' hypotheses go on to
        # the rejection tests, best first.
        for _ in range(cfg.n_restarts + 1):
            searches.append(
                self._search(splats, T_centre_obj, centroid, radius, camera, roi, observed, rng)
            )
            if searches[-1][0] >= cfg.restart_below * n_roi:
                break
        best_w, best_T = max(((w, T) for w, T, _, _ in searches), key=lambda wt: wt[0])
        particles = np.concatenate([p for _, _, p, _ in searches])
        weights = np.concatenate([w for _, _, _, w in searches])
        order = np.argsort(-weights, kind="stable")
        candidates = np.concatenate([best_T[None], particles[order]])
        cand_w = np.concatenate([[best_w], weights[order]])
        if best_w <= 0:
            return reject("no hypothesis explains any observed pixel", roi)
        if scene is None:
            c_world = camera.cam_to_world(centroid[None])[0]
            bounds = np.stack([c_world - radius - 0.05, c_world + radius + 0.05])
            scene = SceneTSDF.from_frame(frame, bounds_world=bounds, voxel_size=cfg.scene_voxel)
        first = None
        for start in range(0, len(candidates), _REJECTION_BATCH):
            batch = candidates[start : start + _REJECTION_BATCH]
            bw = cand_w[start : start + _REJECTION_BATCH]
            if bw[0] <= 0:
                break
            rendered = render_depth(splats, batch @ T_centre_obj, camera, roi)
            for j in range(len(batch)):
                if bw[j] <= 0:
                    break
                b_free, b_collide = self._ratios(rendered[j], camera, roi, scene, table)
                if first is None:
                    first = (int(bw[j]), b_free, b_collide)
                if b_free < cfg.beta_free and b_collide < cfg.beta_collide:
                    T_cam_obj = batch[j] @ T_centre_obj
                    return PoseResult(
                        True,
                        T_cam_obj,
                        camera.T_world_cam @ T_cam_obj,
                        int(bw[j]),
                        float(bw[j]) / max(n_roi, 1),
                        b_free,
                        b_collide,
                        time.perf_counter() - t_start,
                        "",
                        roi,
                        len(searches),
                    )
        weight, b_free, b_collide = first if first else (best_w, 0.0, 0.0)
        return reject(
            f"every hypothesis failed the rejection tests (best: {b_free:.2f} of its points in "
            f"free space, {b_collide:.2f} below the table; limits {cfg.beta_free}, "
            f"{cfg.beta_collide})",
            roi,
            weight,
            weight / max(n_roi, 1),
            b_free,
            b_collide,
        )
