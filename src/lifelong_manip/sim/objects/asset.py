"""`ObjectAsset`: the one description of an object used by the rest of the simulator."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh


@dataclass(frozen=True, eq=False)
class ObjectAsset:
    """Geometry, appearance, physics and stable poses of one rigid object.

    The object frame is the centre of the axis-aligned bounding box of the object in its
    canonical upright pose, z up, metres. ``mesh``, the visual OBJ and the collision
    pieces are all expressed in it. Instances are shared (built-ins are cached per
    process): treat them, and ``mesh`` in particular, as read-only.

    Attributes
    ----------
    name : str
        Object name, e.g. ``"mustard_bottle"``.
    mesh : trimesh.Trimesh
        Ground-truth geometry in the object frame, metres. Watertight for the built-ins;
        a user mesh is used as loaded (after centring and unit fixing).
    visual_path : pathlib.Path
        OBJ file (MTL and texture beside it) for the pybullet visual shape, object frame.
    texture_path : pathlib.Path or None
        Diffuse texture image of the visual mesh, if any.
    collision_paths : list of pathlib.Path
        Convex pieces (one OBJ each) of a convex decomposition, object frame.
    mass : float
        Mass, kg.
    resting_rotations : (k, 3, 3) float64 ndarray
        Rotations ``R_world_obj`` (before any yaw about the world z axis) under which the
        object rests stably on a horizontal table; index 0 is the most natural one
        (upright for the built-ins). Read-only.
    symmetric : bool
        Hint that the object has a rotational symmetry (pose ambiguity); True when
        ``symmetries`` holds more than the identity.
    source : str
        ``"builtin"`` or the folder a user object was loaded from.
    urdf_path : pathlib.Path or None
        For objects loaded from a URDF: a copy of it whose base link frame is the object
        frame; pybullet loads this file instead of building the body from the OBJ files.
    urdf_scaling : float
        ``globalScaling`` to pass to ``pybullet.loadURDF`` (0.001 for millimetre files).
    symmetries : (k, 3, 3) float64 ndarray
        The object's proper symmetries: rotations ``S`` of the object frame (about
        its origin) that map its shape onto itself, so that ``T_world_obj @ S`` is
        as right a pose as ``T_world_obj`` for a depth-based estimate; the identity
        first. Default (None on input): the identity only. Pose success is scored
        up to these (:func:`lifelong_manip.pose.metrics.pose_success`). Read-only.
    """

    name: str
    mesh: trimesh.Trimesh
    visual_path: Path
    texture_path: Path | None
    collision_paths: list[Path]
    mass: float
    resting_rotations: np.ndarray
    symmetric: bool = False
    source: str = "builtin"
    urdf_path: Path | None = None
    urdf_scaling: float = 1.0
    symmetries: np.ndarray | None = None

    def __post_init__(self) -> None:
        rotations = np.array(self.resting_rotations, dtype=np.float64).reshape(-1, 3, 3)
        if len(rotations) == 0:
            raise ValueError(f"{self.name}: at least one resting rotation is required")
        orthonormal = np.allclose(rotations @ rotations.transpose(0, 2, 1), np.eye(3), atol=1e-6)
        if not orthonormal or not np.allclose(np.linalg.det(rotations), 1.0, atol=1e-6):
            raise ValueError(f"{self.name}: resting_rotations must be proper rotations")
        if not self.mass > 0:
            raise ValueError(f"{self.name}: mass must be positive, got {self.mass}")
        rotations.flags.writeable = False
        object.__setattr__(self, "resting_rotations", rotations)
        symmetries = _check_symmetries(self.name, self.symmetries)
        object.__setattr__(self, "symmetries", symmetries)
        if len(symmetries) > 1:
            object.__setattr__(self, "symmetric", True)
        object.__setattr__(self, "collision_paths", [Path(p) for p in self.collision_paths])

    @property
    def extents(self) -> np.ndarray:
        """(3,) float64 ndarray: bounding-box size along the object axes, metres."""
        return np.asarray(self.mesh.extents, dtype=np.float64)

    @cached_property
    def _mass_properties(self) -> tuple[np.ndarray, np.ndarray]:
        return solid_mass_properties(self.mesh, self.mass)

    @property
    def center_of_mass(self) -> np.ndarray:
        """(3,) float64 ndarray: centre of mass at uniform density, object frame, metres.

        For information only: the pybullet body puts its centre of mass at the object
        frame origin (see :attr:`inertia`).
        """
        return self._mass_properties[0]

    @property
    def inertia(self) -> np.ndarray:
        """(3, 3) float64 ndarray: inertia tensor about the object frame origin, object axes.

        kg m^2, uniform density. The pybullet body uses the object frame as its inertial
        frame, so that pybullet's base pose is ``T_world_obj``; it takes the diagonal of
        this tensor (:attr:`inertia_diagonal`). For the built-ins, which are mirror
        symmetric about the x-z and y-z planes, the tensor is diagonal (up to ~1e-5
        relative, from the triangulation).
        """
        return self._mass_properties[1]

    @property
    def inertia_diagonal(self) -> np.ndarray:
        """(3,) float64 ndarray: diagonal of :attr:`inertia`, kg m^2 (what pybullet uses)."""
        return np.diag(self.inertia).copy()

    def resting_pose(
        self,
        index: int,
        yaw: float = 0.0,
        xy: tuple[float, float] | np.ndarray = (0.0, 0.0),
        table_z: float = 0.0,
    ) -> np.ndarray:
        """Pose of the object resting on a horizontal table.

        Parameters
        ----------
        index : int
            Which of :attr:`resting_rotations`.
        yaw : float
            Rotation about the world z axis applied after the resting rotation, radians.
        xy : (2,) float
            World x, y of the object frame origin, metres.
        table_z : float
            Height of the table plane, metres.

        Returns
        -------
        (4, 4) float64 ndarray
            ``T_world_obj``; the lowest point of the mesh lies on z = ``table_z``.
        """
        k = len(self.resting_rotations)
        if not -k <= index < k:
            raise IndexError(f"{self.name} has {k} resting rotations, got index {index}")
        c, s = np.cos(yaw), np.sin(yaw)
        yaw_rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        rotation = yaw_rotation @ self.resting_rotations[index]
        lowest = float(np.min(self.mesh.vertices @ rotation[2]))
        pose = np.eye(4)
        pose[:3, :3] = rotation
        pose[:3, 3] = (float(xy[0]), float(xy[1]), table_z - lowest)
        return pose


def _check_symmetries(name: str, symmetries: np.ndarray | None) -> np.ndarray:
    """``(k, 3, 3)`` read-only proper rotations, the identity first (added if missing)."""
    if symmetries is None:
        out = np.eye(3)[None].copy()
    else:
        given = np.array(symmetries, dtype=np.float64)
        out = given[None] if given.shape == (3, 3) else given
        if out.ndim != 3 or out.shape[1:] != (3, 3) or len(out) == 0:
            raise ValueError(f"{name}: symmetries must have shape (k, 3, 3), got {given.shape}")
        orthonormal = np.allclose(out @ out.transpose(0, 2, 1), np.eye(3), atol=1e-6)
        if not orthonormal or not np.allclose(np.linalg.det(out), 1.0, atol=1e-6):
            raise ValueError(f"{name}: symmetries must be proper rotations (determinant +1)")
        identity = np.all(np.abs(out - np.eye(3)) < 1e-9, axis=(1, 2))
        out = np.concatenate([np.eye(3)[None], out[~identity]])
    out.flags.writeable = False
    return out


def solid_mass_properties(mesh: trimesh.Trimesh, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass and inertia about the frame origin of a solid of uniform density.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Surface of the solid; if it does not enclose a volume its convex hull is used.
    mass : float
        Total mass, kg.

    Returns
    -------
    center_of_mass : (3,) float64 ndarray
        In the mesh frame, metres.
    inertia : (3, 3) float64 ndarray
        Inertia tensor about the mesh frame origin (not the centre of mass), mesh axes,
        kg m^2.
    """
    solid = mesh if mesh.is_volume else mesh.convex_hull
    com = np.array(solid.center_mass, dtype=np.float64)
    about_com = np.asarray(solid.moment_inertia, dtype=np.float64) * (mass / solid.mass)
    inertia = about_com + mass * (float(com @ com) * np.eye(3) - np.outer(com, com))
    com.flags.writeable = False
    inertia.flags.writeable = False
    return com, inertia


def rotation_x(angle: float) -> np.ndarray:
    """(3, 3) rotation about the x axis by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_z(angle: float) -> np.ndarray:
    """(3, 3) rotation about the z axis by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_y(angle: float) -> np.ndarray:
    """(3, 3) rotation about the y axis by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
