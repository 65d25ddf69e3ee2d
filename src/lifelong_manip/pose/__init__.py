"""Pose estimation of (partial) object models: the paper's particle filter (Algorithm 1)."""

from .config import ParticleFilterConfig
from .metrics import (
    add_distance,
    add_s_distance,
    pose_errors,
    pose_success,
    symmetric_pose_errors,
    symmetric_rotation_error,
)
from .particle_filter import (
    HypothesisCheck,
    ParticleFilter,
    PoseResult,
    as_splat_model,
    rendered_points,
)
from .scoring import count_inliers, roi_of_mask, roi_of_pixels, systematic_resample
from .tracker import (
    Tracker,
    TrackerConfig,
    TrackResult,
    pixel_points,
    pixels_in_box,
    pixels_in_volume,
)

__all__ = [
    "HypothesisCheck",
    "ParticleFilter",
    "add_distance",
    "add_s_distance",
    "pose_errors",
    "pose_success",
    "symmetric_pose_errors",
    "symmetric_rotation_error",
    "ParticleFilterConfig",
    "PoseResult",
    "TrackResult",
    "Tracker",
    "TrackerConfig",
    "as_splat_model",
    "count_inliers",
    "pixel_points",
    "pixels_in_box",
    "pixels_in_volume",
    "rendered_points",
    "roi_of_mask",
    "roi_of_pixels",
    "systematic_resample",
]
