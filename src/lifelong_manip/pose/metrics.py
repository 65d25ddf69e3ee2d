"""Pose error metrics: ADD, ADD-S, translation and rotation errors (also up to symmetry).

ADD and ADD-S are Hinterstoisser et al.'s; :func:`pose_success` is the benchmarks'
test (1 cm, 10 degrees up to the object's proper symmetries).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.se3 import rotation_angle, transform_points
from ..geometry.validation import check_points

__all__ = [
    "add_distance",
    "add_s_distance",
    "pose_errors",
    "pose_success",
    "symmetric_pose_errors",
    "symmetric_rotation_error",
]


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


def _symmetries(symmetries: np.ndarray | None) -> np.ndarray:
    """The symmetry rotations as ``(k, 3, 3)`` float64, identity included."""
    if symmetries is None:
        return np.eye(3)[None]
    S = np.asarray(symmetries, dtype=np.float64)
    if S.ndim == 2:
        S = S[None]
    if S.ndim != 3 or S.shape[1:] != (3, 3) or len(S) == 0:
        raise ValueError(f"symmetries must have shape (k, 3, 3) with k >= 1, got {S.shape}")
    proper = np.allclose(S @ S.transpose(0, 2, 1), np.eye(3), atol=1e-6)
    if not proper or not np.allclose(np.linalg.det(S), 1.0, atol=1e-6):
        raise ValueError("symmetries must be proper rotations (orthonormal, determinant +1)")
    return np.concatenate([np.eye(3)[None], S])


def symmetric_rotation_error(
    R_est: np.ndarray, R_true: np.ndarray, symmetries: np.ndarray | None = None
) -> float:
    """Rotation error (degrees) up to an object's proper symmetries.

    Parameters
    ----------
    R_est, R_true : (3, 3) float
        Estimated and true rotations ``R_world_obj`` (or 4 x 4 poses; their rotation
        blocks are used).
    symmetries : (k, 3, 3) float, optional
        Rotations ``S`` of the object frame that map the object onto itself
        (``T_true @ S`` is as true as ``T_true``); the identity is always included.

    Returns
    -------
    float
        ``min over S of angle(R_est, R_true S)``, degrees in [0, 180].

    Raises
    ------
    ValueError
        If a matrix has the wrong shape or a symmetry is not a proper rotation.
    """
    R_est, R_true = (np.asarray(R, dtype=np.float64) for R in (R_est, R_true))
    for name, R in (("R_est", R_est), ("R_true", R_true)):
        if R.shape not in ((3, 3), (4, 4)):
            raise ValueError(f"{name} must have shape (3, 3) or (4, 4), got {R.shape}")
    S = _symmetries(symmetries)
    candidates = R_true[:3, :3] @ S
    angles = rotation_angle(np.broadcast_to(R_est[:3, :3], candidates.shape), candidates)
    return float(np.degrees(np.min(angles)))


def symmetric_pose_errors(
    T_est: np.ndarray, T_true: np.ndarray, symmetries: np.ndarray | None = None
) -> tuple[float, float]:
    """Translation error (m) and rotation error up to symmetry (degrees) of two poses.

    The symmetries turn the object about its frame's origin, so the translation
    error is that of :func:`pose_errors`.
    """
    T_est, T_true = np.asarray(T_est, float), np.asarray(T_true, float)
    if T_est.shape != (4, 4) or T_true.shape != (4, 4):
        raise ValueError(f"poses must have shape (4, 4), got {T_est.shape} and {T_true.shape}")
    return (
        float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])),
        symmetric_rotation_error(T_est, T_true, symmetries),
    )


def pose_success(
    T_est: np.ndarray,
    T_true: np.ndarray,
    symmetries: np.ndarray | None = None,
    max_translation: float = 0.01,
    max_rotation_deg: float = 10.0,
) -> bool:
    """Whether a pose is right: translation within 1 cm and rotation, up to symmetry,
    within 10 degrees (the benchmarks' success).

    Parameters
    ----------
    T_est, T_true : (4, 4) float
        Estimated and true ``T_world_obj``.
    symmetries : (k, 3, 3) float, optional
        The object's proper symmetries (see :func:`symmetric_rotation_error`).
    max_translation : float
        Metres.
    max_rotation_deg : float
        Degrees.
    """
    t_err, r_err = symmetric_pose_errors(T_est, T_true, symmetries)
    return t_err < max_translation and r_err < max_rotation_deg
