"""Simultaneous tracking and reconstruction of an object in the gripper (paper, Sec. "Tracking").

The particle filter of Algorithm 1 with the paper's four changes:

1. the transition is the end effector's motion between frames, from forward
   kinematics: ``u_t = E_t E_{t-1}^-1`` applied to every particle (world frame),
   then a small diffusion;
2. one iteration per new frame;
3. the RoI is the box of the model rendered at the predicted pose
   ``u_t x_{t-1}``, grown by 30 %;
4. no rejection tests.

Our additions. Before a frame is fused, the filter's pose is refined by
point-to-plane ICP (:func:`lifelong_manip.geometry.icp_point_to_plane`) of the
frame's object points to the model's surface, with the filter's pose as prior
(``TrackerConfig.refine``). The filter alone is good to a few millimetres and
degrees in the hand; a view fused that far off lays a second surface a few
millimetres beside the first (the truncation band is 5 mm), which makes the
model thicker than the object. The ICP result is kept only when it converges
near the filter's pose; otherwise the filter's pose stands.

And the tracker notices when it has lost the object. After each step
the estimate is rendered once and compared with the frame: its *support* is the
fraction of the model's rendered pixels (with a valid observed depth) that the
observation confirms within ``d_thres``. When the support stays under
``min_support`` for ``lost_after`` frames in a row (the fit has collapsed: the
object slipped or was knocked out of the hand), or the predicted model leaves the
camera's view, the result says ``lost`` with the reason, nothing is fused, and
the tracker stays lost until :meth:`Tracker.reset` (after a new registration).

After each step the frame is integrated into the object's TSDF at the tracked
pose. Object pixels are those inside the model's volume at that pose; the
robot's pixels (from its own model) are excluded, and the other valid pixels
only carve free space.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..geometry.frame import RGBDFrame
from ..geometry.icp import ICPConfig, depth_points_and_normals, icp_point_to_plane
from ..geometry.se3 import invert_transform, make_transform, se3_exp
from ..tsdf.render import SplatModel, render_depth, render_inliers
from ..tsdf.volume import TSDFVolume
from .config import ParticleFilterConfig
from .scoring import roi_of_pixels, systematic_resample

__all__ = [
    "TrackResult",
    "Tracker",
    "TrackerConfig",
    "pixel_points",
    "pixels_in_box",
    "pixels_in_volume",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of the tracker.

    Attributes
    ----------
    n_particles : int
        Particles per frame (PoseRBPF tracks with 100; the paper uses Alg. 1's 625).
    trans_sigma, rot_sigma : float
        Diffusion per frame (m, rad) after the end-effector transition.
    inlier_threshold, roi_margin : float
        As in :class:`ParticleFilterConfig`.
    integrate : bool
        Fuse each frame into the model at the tracked pose.
    refresh_every : int
        Rebuild the splat model from the growing TSDF every this many fused
        frames. Rarely is better than often: surface fused at slightly wrong poses
        feeds back into the model less often.
    estimate_top : int
        The pose reported (and carried to the next frame) is the mean of this many
        best particles (translations averaged, rotations by their chordal mean),
        not the single best (1), whose weight is the maximum of noisy counts; a
        few is better than one on the in-hand turns of ``benchmarks/bench_pose.py``,
        while many lag behind a fast hand whose kinematics err
        (``tests/pose/test_tracker.py``).
    min_support : float
        A frame whose estimate is supported by fewer than this fraction of its
        rendered pixels is a bad fit (and is not fused).
    lost_after : int
        Bad fits in a row after which the object is reported lost.
    refine : ICPConfig or None
        The point-to-plane ICP that refines each well-supported frame's pose
        before it is fused (target: the model's surface facing the camera;
        source: the frame's object pixels with normals from the depth image;
        prior: the filter's pose). ``None`` fuses at the filter's pose (the
        paper's tracker). ``benchmarks/bench_pose.py`` compares the two.
    correction_margin : float or None
        The filter's estimate replaces the end effector's prediction
        ``u_t x_{t-1}`` only when its support exceeds the prediction's by this
        much, and the ICP's refinement is kept only when its support is no
        lower, both supports counted within ``correction_threshold``: an object
        held in the hand moves with it, and taking every frame's best fit walks
        the pose away from it by the fit's noise (centimetres over a lift, fused
        into the model). ``None`` always takes the filter's estimate (the
        paper's tracker).
    correction_threshold : float
        The depth agreement (m) of the supports that decide a correction: tighter
        than ``inlier_threshold``, which a few millimetres do not change.
    """

    n_particles: int = 200
    trans_sigma: float = 0.003
    rot_sigma: float = float(np.deg2rad(1.5))
    inlier_threshold: float = ParticleFilterConfig.inlier_threshold
    roi_margin: float = ParticleFilterConfig.roi_margin
    integrate: bool = True
    refresh_every: int = 20
    estimate_top: int = 3
    min_support: float = 0.4
    lost_after: int = 2
    refine: ICPConfig | None = ICPConfig(
        max_distance=0.01, prior_sigma_m=0.004, prior_sigma_rad=float(np.deg2rad(2.0))
    )
    correction_margin: float | None = 0.02
    correction_threshold: float = 0.003

    def __post_init__(self) -> None:
        if self.n_particles < 1:
            raise ValueError(f"n_particles must be >= 1, got {self.n_particles}")
        if not 1 <= self.estimate_top <= self.n_particles:
            raise ValueError(
                f"estimate_top must be in [1, n_particles={self.n_particles}], "
                f"got {self.estimate_top}"
            )
        if self.refresh_every < 1:
            raise ValueError(f"refresh_every must be >= 1, got {self.refresh_every}")
        if not 0.0 <= self.min_support <= 1.0:
            raise ValueError(f"min_support must be in [0, 1], got {self.min_support}")
        if self.lost_after < 1:
            raise ValueError(f"lost_after must be >= 1, got {self.lost_after}")
        if self.correction_threshold <= 0:
            raise ValueError(
                f"correction_threshold must be positive, got {self.correction_threshold}"
            )
        if self.correction_margin is not None and not 0.0 <= self.correction_margin <= 1.0:
            raise ValueError(
                f"correction_margin must be None or in [0, 1], got {self.correction_margin}"
            )


@dataclass(frozen=True)
class TrackResult:
    """One tracking step: the pose estimate and how well it explains the frame.

    Attributes
    ----------
    T_world_obj : (4, 4) float64
        Tracked pose of the model's frame in the world frame.
    weight : int
        Pixel inliers of the best particle.
    inlier_ratio : float
        ``weight`` over the valid pixels of the RoI.
    roi : (x0, y0, w, h) int
        The scored window, image pixels.
    seconds : float
        Time of the step (tracking and fusion).
    support : float
        Fraction of the estimate's rendered pixels with a valid observed depth
        that agree with it within ``d_thres`` (0 when none is rendered).
    lost : bool
        The tracker has lost the object (see the module docstring); the pose is
        then the prediction from the end effector's motion, and nothing was fused.
    reason : str
        Why the object is lost ("" while tracked).
    refined : bool
        The pose is the ICP refinement of the filter's (``TrackerConfig.refine``).
    """

    T_world_obj: np.ndarray
    weight: int
    inlier_ratio: float
    roi: tuple[int, int, int, int]
    seconds: float
    support: float = 1.0
    lost: bool = False
    reason: str = ""
    refined: bool = False


class Tracker:
    """Tracks an object model through frames while fusing them into it.

    Parameters
    ----------
    volume : TSDFVolume
        The object's model (updated in place when ``config.integrate``).
    T_world_obj : (4, 4) float
        The object's pose at the first frame (e.g. from registration).
    rng : numpy.random.Generator
    config : TrackerConfig, optional
    """

    def __init__(
        self,
        volume: TSDFVolume,
        T_world_obj: np.ndarray,
        rng: np.random.Generator,
        config: TrackerConfig | None = None,
    ) -> None:
        T = np.asarray(T_world_obj, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_obj must have shape (4, 4), got {T.shape}")
        self.volume = volume
        self.config = config or TrackerConfig()
        self.rng = rng
        self.T_world_obj = T.copy()
        self.particles = np.repeat(T[None], self.config.n_particles, axis=0)
        self._frames = 0
        self._model = SplatModel.from_volume(volume)
        self._bad = 0
        self._lost = ""

    @property
    def lost(self) -> bool:
        """Whether the object has been lost (until :meth:`reset`)."""
        return bool(self._lost)

    def move(self, u: np.ndarray) -> None:
        """Move the pose and every particle by a known motion ``u (4, 4)`` (world frame).

        For a hand that moved between frames: ``u = E_now E_last^-1`` applied now
        keeps the pose current for whoever reads it before the next frame. The
        next :meth:`step` must then be given ``E_now`` as its previous pose.
        """
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (4, 4) or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be a finite (4, 4) matrix, got shape {u.shape}")
        self.T_world_obj = u @ self.T_world_obj
        self.particles = u @ self.particles

    def reset(self, T_world_obj: np.ndarray) -> None:
        """Start again from a new pose ``(4, 4)`` (e.g. a new registration), not lost."""
        T = np.asarray(T_world_obj, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_obj must have shape (4, 4), got {T.shape}")
        self.T_world_obj = T.copy()
        self.particles = np.repeat(T[None], self.config.n_particles, axis=0)
        self._bad = 0
        self._lost = ""

    def step(
        self,
        frame: RGBDFrame,
        T_world_ee_prev: np.ndarray,
        T_world_ee: np.ndarray,
        exclude: np.ndarray | None = None,
        not_object: np.ndarray | None = None,
    ) -> TrackResult:
        """Track one frame and fuse it into the model.

        Parameters
        ----------
        frame : RGBDFrame
        T_world_ee_prev, T_world_ee : (4, 4) float
            End-effector poses at the previous and this frame (forward kinematics
            of the joint states).
        exclude : (H, W) bool, optional
            The robot's pixels (arm and gripper, from its own model): not scored,
            not fused, and they carve nothing (the arm may hide the object).
        not_object : (H, W) bool, optional
            Pixels known not to be the object (the static cell's, e.g. the table
            under an object being lifted): scored and carving free space like any
            other, but neither fused as the object's surface nor matched by the ICP.

        Returns
        -------
        TrackResult
            With ``lost`` True (and the reason) once the fit has collapsed for
            ``lost_after`` frames or the predicted model has left the camera's
            view; the pose is then the end effector's prediction and the frame is
            not fused.

        Raises
        ------
        ValueError
            If ``exclude`` or ``not_object`` has the wrong shape.
        """
        t0 = time.perf_counter()
        cfg = self.config
        camera = frame.camera
        u = np.asarray(T_world_ee, float) @ invert_transform(np.asarray(T_world_ee_prev, float))
        predicted = u @ self.T_world_obj
        n = len(self.particles)
        xi = np.concatenate(
            [
                self.rng.normal(0, cfg.trans_sigma, (n, 3)),
                self.rng.normal(0, cfg.rot_sigma, (n, 3)),
            ],
            axis=1,
        )
        xi[0] = 0.0  # keep the plain prediction among the hypotheses
        # Move with the hand, then diffuse about the model's centre in the object frame.
        centre = make_transform(np.eye(3), self._model.points.mean(axis=0).astype(np.float64))
        particles = u @ self.particles @ centre @ se3_exp(xi) @ invert_transform(centre)

        T_cam_world = camera.T_cam_world
        # The RoI: the box of the model's points projected at the predicted pose (the
        # silhouette's box, as every point projects inside the silhouette), grown.
        T_cam_pred = T_cam_world @ predicted
        uv, z = camera.project(self._model.points @ T_cam_pred[:3, :3].T + T_cam_pred[:3, 3])
        seen = (z > 0) & (uv[:, 0] > -0.5) & (uv[:, 0] < camera.width - 0.5)
        seen &= (uv[:, 1] > -0.5) & (uv[:, 1] < camera.height - 0.5)
        exclude = _check_pixels(exclude, frame.depth.shape, "exclude")
        not_object = _check_pixels(not_object, frame.depth.shape, "not_object")
        if self._lost or seen.mean() < 0.5:
            # Lost before, or most of the model leaves the view: follow the hand only.
            self._lost = self._lost or "the object left the camera's view"
            self.T_world_obj = predicted
            self.particles = u @ self.particles
            return TrackResult(
                predicted.copy(),
                0,
                0.0,
                (0, 0, 0, 0),
                time.perf_counter() - t0,
                0.0,
                True,
                self._lost,
            )
        roi = roi_of_pixels(uv[seen, 0], uv[seen, 1], cfg.roi_margin, camera.shape)
        x0, y0, w, h = roi
        observed = frame.depth.copy()
        if exclude is not None:
            observed[exclude] = 0.0
        observed = np.ascontiguousarray(observed[y0 : y0 + h, x0 : x0 + w], dtype=np.float32)
        weights, _ = render_inliers(
            self._model, T_cam_world @ particles, camera, roi, observed, cfg.inlier_threshold
        )
        best = int(np.argmax(weights))
        if cfg.estimate_top > 1:
            self.T_world_obj = _mean_pose(particles, weights, cfg.estimate_top, centre)
        else:
            self.T_world_obj = particles[best].copy()
        self.particles = particles[systematic_resample(weights, n, self.rng)]

        margin = cfg.correction_margin
        thresholds = (cfg.inlier_threshold, cfg.correction_threshold)

        def supports_at(T_world_obj: np.ndarray) -> tuple[float, ...]:
            # (support, fit): one rendering, counted within both thresholds.
            T_cam_obj = T_cam_world @ T_world_obj
            return _supports(self._model, T_cam_obj, camera, roi, observed, thresholds)

        support, fit = supports_at(self.T_world_obj)
        if margin is not None:
            # The object moves with the hand: the fit must earn a correction.
            support_predicted, fit_predicted = supports_at(predicted)
            if fit < fit_predicted + margin:
                self.T_world_obj = predicted.copy()
                support, fit = support_predicted, fit_predicted
        good = support >= cfg.min_support
        refined = False
        if good and cfg.refine is not None:
            before = self.T_world_obj
            refined = self._refine(frame, exclude, not_object)
            if refined and margin is not None and supports_at(self.T_world_obj)[1] < fit:
                self.T_world_obj, refined = before, False
        self.particles[0] = self.T_world_obj
        self._bad = 0 if good else self._bad + 1
        if self._bad >= cfg.lost_after:
            self._lost = (
                f"the fit collapsed: {support:.2f} of the model's pixels supported "
                f"for {self._bad} frames (need {cfg.min_support})"
            )
            logger.info("tracking lost: %s", self._lost)
        if cfg.integrate and good:
            self._integrate(frame, exclude, not_object)
            self._frames += 1
            if self._frames % cfg.refresh_every == 0:
                self._model = SplatModel.from_volume(self.volume)
        n_obs = max(int(np.count_nonzero(observed)), 1)
        return TrackResult(
            self.T_world_obj.copy(),
            int(weights[best]),
            float(weights[best]) / n_obs,
            roi,
            time.perf_counter() - t0,
            support,
            bool(self._lost),
            self._lost,
            refined,
        )

    def _refine(self, frame: RGBDFrame, exclude, not_object) -> bool:
        """Refine ``T_world_obj`` by ICP of the frame's object points; True if it did."""
        camera = frame.camera
        depth = np.ascontiguousarray(frame.depth, dtype=np.float32)
        if exclude is not None:
            depth = np.where(exclude, np.float32(0.0), depth)
        mask = pixels_in_volume(depth, camera, camera.T_cam_world @ self.T_world_obj, self.volume)
        if not_object is not None:
            mask &= ~not_object
        if len(self._model.points) == 0 or not mask.any():
            return False
        points, normals = depth_points_and_normals(depth, camera, mask)
        R, t = camera.T_world_cam[:3, :3], camera.T_world_cam[:3, 3]
        result = icp_point_to_plane(
            points @ R.T + t,
            self._model.points,
            self._model.normals,
            self.T_world_obj,
            camera_position=camera.position,
            config=self.config.refine,
            rng=self.rng,
            source_normals=normals @ R.T,
        )
        if not result.ok:
            logger.debug("tracking kept the filter's pose: %s", result.reason)
            return False
        self.T_world_obj = result.T_world_obj
        return True

    def _integrate(self, frame: RGBDFrame, exclude, not_object) -> None:
        """Fuse the frame at the tracked pose (object pixels: :func:`pixels_in_volume`).

        ``exclude`` pixels neither fuse nor carve; ``not_object`` pixels only carve.
        """
        camera = frame.camera
        T_cam_obj = camera.T_cam_world @ self.T_world_obj
        depth = np.ascontiguousarray(frame.depth, dtype=np.float32)
        mask = pixels_in_volume(depth, camera, T_cam_obj, self.volume)
        if exclude is not None:
            depth = np.where(exclude, 0.0, depth).astype(np.float32)
            mask &= ~exclude
        if not_object is not None:
            mask &= ~not_object
        self.volume.integrate(depth, camera, T_cam_obj, mask=mask, rgb=frame.rgb, skip_carved=True)


def _check_pixels(mask, shape, name: str) -> np.ndarray | None:
    """``mask`` as an ``(H, W) bool`` array of the frame's ``shape`` (None stays None)."""
    if mask is None:
        return None
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {mask.shape}")
    return mask


def _supports(model, T_cam_obj, camera, roi, observed, thresholds) -> tuple[float, ...]:
    """Fractions of the model's rendered pixels (observed valid) that agree within each threshold.

    ``observed (h, w)`` is the RoI's depth (0 = none); one :func:`render_depth` call.
    """
    rendered = render_depth(model, T_cam_obj, camera, roi)[0]
    both = (rendered > 0) & (observed > 0)
    n = int(np.count_nonzero(both))
    if n == 0:
        return tuple(0.0 for _ in thresholds)
    error = np.abs(rendered - observed)[both]
    return tuple(float(np.count_nonzero(error < t)) / n for t in thresholds)


def pixels_in_box(
    depth: np.ndarray, camera, T_cam_obj: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Valid pixels whose back-projected points lie in a box of an object frame.

    Parameters
    ----------
    depth : (H, W) float32
        Metres, 0 = invalid (never inside).
    camera : CameraModel
    T_cam_obj : (4, 4) float64
        The object frame in the camera frame.
    lo, hi : (3,) float
        The box's corners in the object frame (m).

    Returns
    -------
    (H, W) bool
        Only the window of the box's image is tested (numba, parallel over rows).
    """
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    T_cam_obj = np.asarray(T_cam_obj, np.float64)
    return _pixels_in_box(
        np.ascontiguousarray(depth, dtype=np.float32),
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        invert_transform(T_cam_obj),
        lo,
        hi,
        np.asarray(_box_window(camera, T_cam_obj, lo, hi), np.int64),
    )


def pixel_points(
    depth: np.ndarray, camera, T_cam_obj: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The masked pixels ``(v, u)`` and their back-projected points ``(n, 3)`` in the object frame.

    ``depth (H, W)`` metres, ``T_cam_obj (4, 4)`` the object frame in the camera
    frame, ``mask (H, W) bool`` (its pixels should have a valid depth).
    """
    v, u = np.nonzero(mask)
    z = np.asarray(depth, dtype=np.float64)[v, u]
    p_cam = np.stack([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z], 1)
    T = invert_transform(np.asarray(T_cam_obj, np.float64))
    return v, u, p_cam @ T[:3, :3].T + T[:3, 3]


def pixels_in_volume(depth: np.ndarray, camera, T_cam_obj: np.ndarray, volume) -> np.ndarray:
    """Valid pixels whose points lie in a TSDF model's grid, outside its known free space.

    A point in a voxel that views have carved (or seen in front of the surface by
    more than the truncation) is something else near the object, such as the
    table under it, a bin wall or the other arm, and must not be fused as the
    object's surface; unseen voxels and the surface band count as the object.

    Parameters
    ----------
    depth : (H, W) float32
        Metres, 0 = invalid (never inside).
    camera : CameraModel
    T_cam_obj : (4, 4) float64
        The model's frame in the camera frame.
    volume : TSDFVolume

    Returns
    -------
    (H, W) bool
    """
    lo, hi = volume.bounds
    mask = pixels_in_box(depth, camera, T_cam_obj, lo, hi)
    if mask.any():
        v, u, points = pixel_points(depth, camera, T_cam_obj, mask)
        index = np.floor((points - volume.origin) / volume.voxel_size + 0.5).astype(np.int64)
        i, j, k = np.clip(index, 0, np.array(volume.shape) - 1).T
        free = (volume.weight[i, j, k] > 0) & (volume.tsdf[i, j, k] >= 0.999 * volume.truncation)
        mask[v[free], u[free]] = False
    return mask


def _box_window(camera, T_cam_obj, lo, hi) -> tuple[int, int, int, int]:
    """Pixel window ``(u0, u1, v0, v1)`` (half-open) that holds the image of the box ``[lo, hi]``.

    The whole image if the box reaches behind the camera.
    """
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    pts = corners @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    if np.any(pts[:, 2] <= 1e-6):
        return 0, camera.width, 0, camera.height
    u = camera.fx * pts[:, 0] / pts[:, 2] + camera.cx
    v = camera.fy * pts[:, 1] / pts[:, 2] + camera.cy
    u0 = int(np.clip(np.floor(u.min()), 0, camera.width))
    u1 = int(np.clip(np.ceil(u.max()) + 1, 0, camera.width))
    v0 = int(np.clip(np.floor(v.min()), 0, camera.height))
    v1 = int(np.clip(np.ceil(v.max()) + 1, 0, camera.height))
    return u0, u1, v0, v1


@nb.njit(parallel=True, cache=True)
def _pixels_in_box(depth, fx, fy, cx, cy, T_obj_cam, lo, hi, window):
    """Pixels whose back-projected point lies in the box ``[lo, hi]`` of the object frame.

    ``depth (H, W) float32`` metres (0 = invalid, never inside); ``T_obj_cam (4, 4)``;
    only the pixels of ``window = (u0, u1, v0, v1)`` (half-open, from
    :func:`_box_window`) are tested, the others are outside. Returns ``(H, W) bool``.
    """
    height, width = depth.shape
    mask = np.zeros((height, width), dtype=np.bool_)
    R, t = T_obj_cam[:3, :3], T_obj_cam[:3, 3]
    for v in nb.prange(window[2], window[3]):
        for u in range(window[0], window[1]):
            z = depth[v, u]
            if not z > 0:
                continue
            x = (u - cx) / fx * z
            y = (v - cy) / fy * z
            inside = True
            for a in range(3):
                p = R[a, 0] * x + R[a, 1] * y + R[a, 2] * z + t[a]
                inside = inside and lo[a] <= p <= hi[a]
            mask[v, u] = inside
    return mask


def _mean_pose(particles, weights, k, centre):
    """Mean pose ``(4, 4)`` of the ``k`` best of ``particles (n, 4, 4)`` (numpy).

    The mean is taken of the poses of the model's centre (``particles @ centre``):
    translations averaged, rotations by their chordal mean (the rotation nearest,
    in Frobenius norm, to the sum of the matrices).
    """
    top = np.argsort(-weights, kind="stable")[:k]
    T_c = particles[top] @ centre  # poses of the model centre
    t = T_c[:, :3, 3].mean(axis=0)
    u, _, vt = np.linalg.svd(T_c[:, :3, :3].sum(axis=0))
    R = u @ vt
    if np.linalg.det(R) < 0:
        u[:, -1] *= -1
        R = u @ vt
    return make_transform(R, t) @ invert_transform(centre)
