"""The object estimate the planner works on: Ô = S ∪ U and the object's pose.

:class:`ObjectEstimate` is what every object representation hands the planner,
whether a TSDF model (the proposed system), an occupancy grid (the baseline)
or, as an upper bound, the true mesh:

- ``surface`` and ``normals``: the observed surface S, where grasps and suction
  points may lie;
- ``shell``: points on the boundary of the conservative volume U (which holds
  S), no farther apart than ``spacing``, for collision checks;
- ``box``: the minimum oriented box enclosing Ô, for placement.

Everything is in the object frame; ``T_world_obj`` places it in the world.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import trimesh

from ..geometry.obb import OrientedBox
from ..geometry.se3 import transform_points, transform_vectors
from ..tsdf.volume import TSDFVolume

__all__ = ["ObjectEstimate", "grid_subsample", "placement_box"]


def placement_box(points_obj: np.ndarray, T_world_obj: np.ndarray) -> OrientedBox:
    """B_O for placement: the box of Ô's points ``(n, 3)`` (object frame).

    The smaller of two boxes that keep a meaningful vertical: the one upright in
    the world now, and the one aligned with the object frame (the model's frame
    is the first view's box, upright on the table, so its axes follow the faces
    of a box-like object however the hand tilts it); the minimum-volume box only
    if it is over 10 % smaller than both. The placements turn B_O by axis-aligned
    rotations; a minimum-volume box of a fused, noisy U tilts by a few degrees,
    and a 21 cm box tilted 3.6 degrees stands 1.3 cm taller than it is.
    """
    up = np.asarray(T_world_obj, dtype=np.float64)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    tight = OrientedBox.from_points(points_obj)
    upright = OrientedBox.upright(points_obj, up)
    aligned = OrientedBox.axis_aligned(points_obj)
    best = upright if upright.volume <= aligned.volume else aligned
    return best if best.volume <= 1.1 * tight.volume else tight


def grid_subsample(points: np.ndarray, spacing: float) -> np.ndarray:
    """One point per occupied cell of a ``spacing`` grid (the first), ``(k, 3)``."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return points.reshape(0, 3)
    keys = np.floor(points / spacing).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


@dataclass(frozen=True)
class ObjectEstimate:
    """Ô = S ∪ U of one object in its object frame, and where it is.

    Attributes
    ----------
    surface : (n, 3) float64
        Observed surface points S (object frame, m).
    normals : (n, 3) float64
        Unit outward normals of S (object frame).
    shell : (m, 3) float64
        Points on the boundary of Ô (U's boundary and S), at most ``spacing`` apart.
    box : OrientedBox
        Minimum oriented box of Ô (``box.T_world_box`` is the box in the object frame).
    T_world_obj : (4, 4) float64
        The object's estimated pose.
    volume : float
        Volume of U (m^3).
    spacing : float
        Grid spacing of ``shell`` (m).
    complete : bool
        Nothing of the object is unseen (U = the object): looking closer cannot help.
    """

    surface: np.ndarray
    normals: np.ndarray
    shell: np.ndarray
    box: OrientedBox
    T_world_obj: np.ndarray
    volume: float
    spacing: float = 0.005
    complete: bool = False

    def __post_init__(self) -> None:
        for name, n in (("surface", None), ("normals", len(self.surface)), ("shell", None)):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.ndim != 2 or a.shape[1] != 3 or (n is not None and len(a) != n):
                want = "(n, 3)" if n is None else f"({n}, 3)"
                raise ValueError(f"{name} must have shape {want}, got {a.shape}")
            object.__setattr__(self, name, a)
        T = np.asarray(self.T_world_obj, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_obj must have shape (4, 4), got {T.shape}")
        object.__setattr__(self, "T_world_obj", T)

    # ------------------------------------------------------------ builders
    @classmethod
    def from_tsdf(
        cls,
        volume: TSDFVolume,
        T_world_obj: np.ndarray,
        spacing: float = 0.005,
        min_weight_fraction: float = 0.0,
    ) -> ObjectEstimate:
        """The estimate of a TSDF model: S its zero crossings, U its conservative volume.

        ``shell`` and ``box`` bound S as well as U. With ``min_weight_fraction``
        above 0, zero crossings whose fused weight is below that fraction of the
        median weight of S are left out of S: a view fused at a pose a few
        millimetres off leaves a faint second layer (inside a face, or stray
        points beside it) that makes a face look uneven to a suction cup and an
        object thicker to the fingers. It also drops real surface seen in few
        frames, and the pipeline does not use it (the default 0 keeps every
        crossing). A model of one view (all weights 1) keeps all of S.

        Raises ``ValueError`` when U is empty (nothing to plan with), or for a
        negative ``min_weight_fraction``.
        """
        if not min_weight_fraction >= 0:
            raise ValueError(f"min_weight_fraction must be >= 0, got {min_weight_fraction}")
        points, normals, _ = volume.surface_points()
        if min_weight_fraction > 0 and len(points):
            w = volume.surface_weights(points)
            keep = w >= min_weight_fraction * float(np.median(w))
            points, normals = points[keep], normals[keep]
        hull = volume.conservative_hull()
        # Ô is S ∪ U: a thin part seen as free from one view and as surface from
        # another (the carved flag wins in U) still bounds the object.
        seen = grid_subsample(points, spacing)
        shell = grid_subsample(volume.conservative_boundary_points(), spacing)
        return cls(
            surface=points,
            normals=normals,
            shell=np.vstack([shell, seen, hull.vertices]),
            box=placement_box(np.vstack([hull.vertices, seen]), T_world_obj),
            T_world_obj=T_world_obj,
            volume=volume.conservative_volume(),
            spacing=spacing,
        )

    @classmethod
    def from_mesh(
        cls,
        mesh: trimesh.Trimesh,
        T_world_obj: np.ndarray,
        spacing: float = 0.005,
        n_surface: int = 6000,
    ) -> ObjectEstimate:
        """A complete, exact estimate from a mesh in the object frame (an upper bound).

        S is ``n_surface`` points sampled evenly on the mesh (seeded), U its inside.
        """
        if len(mesh.faces) == 0:
            raise ValueError("the mesh has no faces")
        points, faces = trimesh.sample.sample_surface_even(mesh, n_surface, seed=0)
        normals = np.asarray(mesh.face_normals)[faces]
        shell_src, _ = trimesh.sample.sample_surface_even(
            mesh, max(int(mesh.area / spacing**2) * 2, 200), seed=1
        )
        volume = float(abs(mesh.volume)) if mesh.is_volume else float(mesh.convex_hull.volume)
        return cls(
            surface=points,
            normals=normals,
            shell=np.vstack([grid_subsample(shell_src, spacing), mesh.convex_hull.vertices]),
            box=OrientedBox.from_points(mesh.vertices),
            T_world_obj=T_world_obj,
            volume=volume,
            spacing=spacing,
            complete=True,
        )

    # ------------------------------------------------------------ queries
    def moved(self, T_world_obj: np.ndarray) -> ObjectEstimate:
        """The same estimate at another pose."""
        return replace(self, T_world_obj=np.asarray(T_world_obj, dtype=np.float64))

    def world_surface(self) -> tuple[np.ndarray, np.ndarray]:
        """S and its normals in the world frame, ``(n, 3), (n, 3)``."""
        return (
            transform_points(self.T_world_obj, self.surface),
            transform_vectors(self.T_world_obj, self.normals),
        )

    def world_shell(self) -> np.ndarray:
        """The boundary points of U in the world frame, ``(m, 3)``."""
        return transform_points(self.T_world_obj, self.shell)

    @property
    def empty(self) -> bool:
        """Whether the estimate has no surface to grasp or no volume."""
        return len(self.surface) == 0 or len(self.shell) < 4
