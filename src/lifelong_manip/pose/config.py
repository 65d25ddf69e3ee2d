"""Parameters of the particle filter, with the paper's defaults in one place."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ParticleFilterConfig"]


@dataclass(frozen=True)
class ParticleFilterConfig:
    """Parameters of Algorithm 1 ("6DoF Pose Estimation").

    Attributes
    ----------
    n_particles : int
        M, the number of pose hypotheses (paper: 625).
    n_iterations : int
        K, the number of diffuse-render-weigh-resample rounds. With the restarts
        below, more iterations did not register more poses in
        ``benchmarks/bench_pose.py``: the failures are wrong local optima, which
        more iterations do not leave.
    inlier_threshold : float
        d_thres: a rendered pixel is an inlier when it is within this depth of the
        observed object pixel (paper: 1 cm).
    roi_margin : float
        Growth of the RoI box on every side, as a fraction of its size (paper: 30 %).
    beta_free, beta_collide : float
        Rejection ratios beta1, beta2 (paper: 0.95): a hypothesis is rejected when
        at least this fraction of its rendered points lies in observed free space,
        or below the table.
    elite_fraction : float
        The best particles kept as they are at each resampling (the authors' tool
        keeps 10 %); the rest are drawn in proportion to their weight.
    trans_sigma : (float, float)
        Standard deviation (m) of the translation diffusion at the first and the
        last iteration; it narrows geometrically in between. It starts at 4 cm, as
        the authors' tool does, which registered more noisy box poses than 2 cm.
    rot_sigma : (float, float)
        Same for the rotation (rad, per axis of the rotation vector).
    init_offset : float
        Standard deviation (m) of the initial translation around the RoI's centroid.
    init_depth : float
        The initial translations are also pushed back along the viewing ray through
        the centroid by a uniform ``[0, init_depth]`` times the model's radius: the
        centroid of the visible surface lies in front of the object's centre (by up
        to half its depth). 0 starts at the centroid as the paper writes.
    n_restarts : int
        Searches run again from a new start, at most this many times, while the best
        hypothesis explains fewer than ``restart_below`` of the observed pixels; the
        hypotheses of every search go to the rejection tests, best first. A single
        search lands in a wrong local optimum for some box poses, where the best
        hypothesis explains clearly fewer pixels than a correct full-model pose;
        a search that succeeds at once costs nothing more.
    restart_below : float
        Inlier ratio (inliers over observed RoI pixels) under which a search restarts.
    scene_voxel : float
        Voxel size (m) of the scene TSDF built for the rejection tests.
    free_margin : float
        A rendered point counts as "in free space" when the scene TSDF there is
        more than this (m) in front of the observed surface; a rendered pixel is
        "seen through" when the observed depth lies more than this beyond it.
    n_verify : int
        The best distinct hypotheses (none within 2 mm and 2 degrees of a better
        one) put to the rejection tests, best first; the first that passes them is
        the registration.
    min_explained : float
        A hypothesis of a complete model (a mesh or a splat model) is rejected when
        the model explains fewer than this fraction of the object's observed pixels
        (our addition to the paper's two tests; see
        :class:`~lifelong_manip.pose.particle_filter.HypothesisCheck`). Calibrated
        with the next three by ``benchmarks/bench_pose.py --calibrate`` on one seed.
    max_see_through : float
        A hypothesis of a complete model is rejected when at least this fraction
        of its rendered pixels lie in front of what the camera saw there (our
        addition).
    min_explained_partial, max_see_through_partial : float
        The same for a TSDF model, which may be partial and is calibrated apart:
        what it has not seen cannot explain observed pixels, so fewer need be
        explained; but it renders only surface it has seen, which the search
        (with ``see_through_weight``) lands where the camera saw it, so a right
        one leaves almost nothing seen through and the limit on that is tighter.
    partial_retries : int
        For a TSDF model, when every checked hypothesis fails the tests, the
        searches (with their restarts) run again from new starts at most this many
        times: a model seen from one side lands in a wrong optimum more often than
        a complete one. Off by default: on ``benchmarks/bench_pose.py`` one retry
        did not accept more right one-side models and doubled the time spent on
        wrong ones.
    unknown_tolerance : float
        For a TSDF model, an observed point within about this distance (m) of the
        model's unseen space counts as explained.
    see_through_weight : float
        The search's weight of a particle is its inlier count less this much per
        rendered pixel that lies more than ``free_margin`` in front of what the
        camera saw there (our addition: a pose that covers the object's pixels
        but also floats over the table scores no better than one that fits).
        0 gives the paper's inlier count, which renders only the object's box.
    """

    n_particles: int = 625
    n_iterations: int = 40
    inlier_threshold: float = 0.01
    roi_margin: float = 0.3
    beta_free: float = 0.95
    beta_collide: float = 0.95
    elite_fraction: float = 0.1
    trans_sigma: tuple[float, float] = (0.04, 0.002)
    rot_sigma: tuple[float, float] = (float(np.deg2rad(25.0)), float(np.deg2rad(1.5)))
    init_offset: float = 0.01
    init_depth: float = 1.0
    n_restarts: int = 2
    restart_below: float = 0.95
    scene_voxel: float = 0.005
    free_margin: float = 0.01
    n_verify: int = 8
    min_explained: float = 0.94
    max_see_through: float = 0.06
    min_explained_partial: float = 0.69
    max_see_through_partial: float = 0.03
    unknown_tolerance: float = 0.003
    partial_retries: int = 0
    see_through_weight: float = 0.5

    def __post_init__(self) -> None:
        if self.n_particles < 2:
            raise ValueError(f"n_particles must be >= 2, got {self.n_particles}")
        if self.n_iterations < 1:
            raise ValueError(f"n_iterations must be >= 1, got {self.n_iterations}")
        if self.n_restarts < 0:
            raise ValueError(f"n_restarts must be >= 0, got {self.n_restarts}")
        if self.partial_retries < 0:
            raise ValueError(f"partial_retries must be >= 0, got {self.partial_retries}")
        if not (np.isfinite(self.see_through_weight) and self.see_through_weight >= 0):
            raise ValueError(f"see_through_weight must be >= 0, got {self.see_through_weight}")
        if self.n_verify < 1:
            raise ValueError(f"n_verify must be >= 1, got {self.n_verify}")
        if self.init_depth < 0:
            raise ValueError(f"init_depth must be >= 0, got {self.init_depth}")
        if self.inlier_threshold <= 0:
            raise ValueError(f"inlier_threshold must be positive, got {self.inlier_threshold}")
        if not 0.0 <= self.elite_fraction < 1.0:
            raise ValueError(f"elite_fraction must be in [0, 1), got {self.elite_fraction}")
        for name in (
            "beta_free",
            "beta_collide",
            "restart_below",
            "max_see_through",
            "max_see_through_partial",
        ):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {value}")
        for name in ("min_explained", "min_explained_partial"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")

    def sigmas(self, iteration: int) -> tuple[float, float]:
        """Translation and rotation diffusion at ``iteration`` (0-based)."""
        f = iteration / max(self.n_iterations - 1, 1)
        t0, t1 = self.trans_sigma
        r0, r1 = self.rot_sigma
        return float(t0 * (t1 / t0) ** f), float(r0 * (r1 / r0) ** f)
