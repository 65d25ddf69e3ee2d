"""Geometry shared by every module: SE(3), SO(3) sampling, cameras, boxes, Chamfer, planes, ICP.

Poses are ``(4, 4)`` float64 matrices ``T_a_b`` (``p_a = T_a_b @ p_b``), quaternions
are ``(x, y, z, w)`` scalar last, and twists are ``(v, omega)`` translation first; see
:mod:`lifelong_manip.geometry.se3` for the full conventions.
"""

from .chamfer import chamfer_one_sided, chamfer_symmetric, nearest_distances
from .icp import ICPConfig, ICPResult, depth_points_and_normals, icp_point_to_plane
from .obb import OrientedBox
from .plane import Plane, fit_plane_ransac
from .se3 import (
    compose,
    invert_transform,
    look_at,
    make_transform,
    quaternion_from_rotation,
    rotation_about_axis,
    rotation_angle,
    rotation_from_quaternion,
    se3_exp,
    se3_log,
    skew,
    so3_exp,
    so3_log,
    transform_from_quaternion,
    transform_from_rotvec,
    transform_points,
    transform_to_quaternion,
    transform_to_rotvec,
    transform_vectors,
    translation_distance,
)
from .so3 import random_rotation, random_rotations

# isort: split
from .camera import CameraModel

__all__ = [
    "CameraModel",
    "ICPConfig",
    "ICPResult",
    "OrientedBox",
    "Plane",
    "chamfer_one_sided",
    "chamfer_symmetric",
    "compose",
    "depth_points_and_normals",
    "fit_plane_ransac",
    "icp_point_to_plane",
    "invert_transform",
    "look_at",
    "make_transform",
    "nearest_distances",
    "quaternion_from_rotation",
    "random_rotation",
    "random_rotations",
    "rotation_about_axis",
    "rotation_angle",
    "rotation_from_quaternion",
    "se3_exp",
    "se3_log",
    "skew",
    "so3_exp",
    "so3_log",
    "transform_from_quaternion",
    "transform_from_rotvec",
    "transform_points",
    "transform_to_quaternion",
    "transform_to_rotvec",
    "transform_vectors",
    "translation_distance",
]
