"""Pose error metrics: ADD and ADD-S (Hinterstoisser et al.), translation and rotation errors."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.se3 import rotation_angle, transform_points
from ..geometry.validation import check_points

__all__ = ["add_distance", "add_s_distance", "pose_errors"]


def add_distance(points: np.ndarray, T_est: np.ndarray, T_true: np.ndarray) -> float:
    """ADD: mean distance (m) between model points ``(n, 3)`` under the two poses."""
    points = check_points(points, non_empty=True)
    return float(
        np.mean(
            np.linalg.norm(
                transform_points(T_est, points) - transform_points(T_true, points), axis=1
            )
        )
    )


def add_s_distance(points: np.ndarray, T_est: np.ndarray, T_true: np.ndarray) -> float:
    """ADD-S: mean distance (m) from each truly posed point to the nearest estimated one.

    The metric for symmetric objects: a pose that maps the shape onto itself scores 0.
    """
    points = check_points(points, non_empty=True)
    est = transform_points(T_est, points)
    true = transform_points(T_true, points)
    distances, _ = cKDTree(est).query(true)
    return float(np.mean(distances))


def pose_errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Translation error (m) and rotation error (degrees) between two poses."""
    T_est, T_true = np.asarray(T_est, float), np.asarray(T_true, float)
    return (
        float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])),
        float(np.degrees(rotation_angle(T_est[:3, :3], T_true[:3, :3]))),
    )
