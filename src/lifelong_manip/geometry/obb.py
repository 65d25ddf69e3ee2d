"""Oriented bounding boxes.

An :class:`OrientedBox` is a pose ``T_world_box`` (box centre and axes in the world
frame) plus full side lengths ``extents`` along the box x, y and z axes, in metres.

Degenerate input to :meth:`OrientedBox.from_points`
---------------------------------------------------
* Fewer than 4 points, or any NaN/inf coordinate: ``ValueError``.
* Coplanar points (the cloud's thickness is below ``1e-6`` of its largest spread):
  no convex hull is attempted; the box is the minimum-area rectangle of the points
  in their best-fit plane, with the measured (about zero) thickness along the plane
  normal.
* Collinear or coincident points: the box axes are the cloud's principal axes,
  giving a box with (about) zero extent across the line / in every direction.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from trimesh.bounds import oriented_bounds, oriented_bounds_2D

from .se3 import invert_transform, make_transform, transform_points
from .validation import check_points

__all__ = ["OrientedBox"]

logger = logging.getLogger(__name__)

# Relative singular value below which the cloud is treated as lower dimensional.
_FLAT_TOLERANCE = 1e-6

# Slack (metres) always added in ``contains`` so that rounding never puts the points a
# box was fitted to outside it; far below any sensor resolution.
_CONTAINS_SLACK = 1e-9

# Corner i of the box has coordinate sign (-1 if bit k of i is 0 else +1) along axis k.
_CORNER_SIGNS = np.array([[1.0 if (i >> k) & 1 else -1.0 for k in range(3)] for i in range(8)])


def _right_handed(R: np.ndarray) -> np.ndarray:
    """Flip the last column of ``R`` if needed so that ``det(R) = +1``."""
    R = np.array(R, dtype=np.float64)
    if np.linalg.det(R) < 0:
        R[:, 2] *= -1.0
    return R


def _sort_axes(R: np.ndarray, extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Permute the box axes so the extents ascend, keeping the frame right-handed."""
    order = np.argsort(extents, kind="stable")
    return _right_handed(R[:, order]), extents[order]


def _fit_in_frame(R_world_box: np.ndarray, points: np.ndarray) -> OrientedBox:
    """Tightest box with axes ``R_world_box`` (columns) around ``points``."""
    local = points @ R_world_box
    lo, hi = local.min(axis=0), local.max(axis=0)
    R, extents = _sort_axes(R_world_box, hi - lo)
    centre = R_world_box @ ((lo + hi) / 2.0)
    return OrientedBox(make_transform(R, centre), extents)


def _planar_axes(points: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Axes of the minimum-area rectangle of ``points`` in the plane ``basis[:2]``.

    ``basis`` holds the principal directions as rows; ``basis[2]`` is the normal.
    """
    coords = (points - points.mean(axis=0)) @ basis[:2].T
    to_origin_2d, _ = oriented_bounds_2D(coords)
    # to_origin_2d maps plane coordinates into the rectangle frame: its rows are the
    # rectangle axes expressed in plane coordinates.
    axes_2d = to_origin_2d[:2, :2]
    axes_world = axes_2d @ basis[:2]
    return _right_handed(np.stack([axes_world[0], axes_world[1], basis[2]], axis=1))


@dataclass(frozen=True, eq=False)
class OrientedBox:
    """A box with arbitrary orientation.

    Parameters
    ----------
    T_world_box : (4, 4) float64
        Pose of the box frame in the world: origin at the box centre, axes along the
        box edges.
    extents : (3,) float64
        Full side lengths along the box x, y, z axes, metres, ``>= 0``.

    """

    T_world_box: np.ndarray
    extents: np.ndarray

    def __post_init__(self) -> None:
        T = np.asarray(self.T_world_box, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_box must have shape (4, 4), got {T.shape}")
        extents = np.asarray(self.extents, dtype=np.float64)
        if extents.shape != (3,):
            raise ValueError(f"extents must have shape (3,), got {extents.shape}")
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(extents))):
            raise ValueError("T_world_box and extents must be finite")
        if np.any(extents < 0):
            raise ValueError(f"extents must be non-negative, got {extents.tolist()}")
        object.__setattr__(self, "T_world_box", T.copy())
        object.__setattr__(self, "extents", extents.copy())

    # ------------------------------------------------------------------ properties

    @property
    def half_extents(self) -> np.ndarray:
        """(3,) float64: half side lengths, metres."""
        return self.extents / 2.0

    @property
    def volume(self) -> float:
        """Box volume, cubic metres."""
        return float(np.prod(self.extents))

    @property
    def center(self) -> np.ndarray:
        """(3,) float64: box centre in the world frame, metres."""
        return self.T_world_box[:3, 3].copy()

    # ------------------------------------------------------------------ queries

    def corners(self) -> np.ndarray:
        """Box corners in the world frame.

        Returns
        -------
        (8, 3) float64
            Corner ``i`` is ``T_world_box @ (s0 hx, s1 hy, s2 hz)`` where ``sk`` is
            ``+1`` if bit ``k`` of ``i`` is set and ``-1`` otherwise; i.e. the
            order is (---), (+--), (-+-), (++-), (--+), (+-+), (-++), (+++) in
            box coordinates (x varies fastest).

        """
        return transform_points(self.T_world_box, _CORNER_SIGNS * self.half_extents)

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Test which points lie inside the box (boundary included).

        Parameters
        ----------
        points : (n, 3) float64
            Points in the world frame, metres.
        tol : float, optional
            Margin in metres added to every half extent (negative shrinks the box).
            A further numerical slack of 1e-9 m is always added, so the points a box
            was built from test as inside despite rounding.

        Returns
        -------
        (n,) bool
            ``True`` where ``|p_box| <= half_extents + tol`` on all three axes.

        """
        points = check_points(points)
        local = transform_points(invert_transform(self.T_world_box), points)
        limit = self.half_extents + (tol + _CONTAINS_SLACK)
        return np.all(np.abs(local) <= limit, axis=1)

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_points(cls, points: np.ndarray, angle_digits: int = 3) -> OrientedBox:
        """Minimum-volume oriented box around a point cloud.

        Uses ``trimesh.bounds.oriented_bounds`` for the box orientation, then fits
        the centre and extents to the points in that orientation. See the module
        docstring for coplanar, collinear and other degenerate clouds.

        Parameters
        ----------
        points : (n, 3) float64
            Points in the world frame, metres, ``n >= 4``.
        angle_digits : int, optional
            Precision of trimesh's search over candidate directions. trimesh's own
            default (1) can miss the optimum by millimetres; 3 is accurate and only
            slightly slower.

        Returns
        -------
        OrientedBox
            Box with extents sorted ascending and a right-handed ``T_world_box``.

        Raises
        ------
        ValueError
            For fewer than 4 points, a wrong shape, or non-finite coordinates.

        """
        points = check_points(points)
        if len(points) < 4:
            raise ValueError(f"from_points needs at least 4 points, got {len(points)}")
        _, sv, basis = np.linalg.svd(points - points.mean(axis=0), full_matrices=False)
        scale = sv[0]
        if scale == 0.0 or sv[1] <= _FLAT_TOLERANCE * scale:
            logger.debug("from_points: collinear/coincident cloud, using principal axes")
            return _fit_in_frame(_right_handed(basis.T), points)
        if sv[2] <= _FLAT_TOLERANCE * scale:
            logger.debug("from_points: coplanar cloud, using a minimum-area rectangle")
            return _fit_in_frame(_planar_axes(points, basis), points)
        try:
            to_origin, _ = oriented_bounds(points, angle_digits=angle_digits)
        except Exception as exc:  # qhull failures on nearly degenerate clouds
            logger.warning("oriented_bounds failed (%s); using a planar box", exc)
            return _fit_in_frame(_planar_axes(points, basis), points)
        # to_origin maps world points INTO the box frame: T_world_box = inv(to_origin).
        R_world_box = _right_handed(invert_transform(to_origin)[:3, :3])
        return _fit_in_frame(R_world_box, points)

    @classmethod
    def upright(cls, points: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> OrientedBox:
        """The smallest box around a point cloud with one axis along ``up``.

        The other two axes are those of the minimum-area rectangle of the points
        seen along ``up``. For an object standing on a support (or hanging from a
        tool), this box keeps the vertical: a minimum-volume box of a noisy cloud
        may tilt by a few degrees, which makes a long object look centimetres taller.

        Parameters
        ----------
        points : (n, 3) float64
            Points, metres, ``n >= 3``.
        up : (3,) float
            The direction kept as an axis (need not be unit length).

        Returns
        -------
        OrientedBox
            Extents sorted ascending, right-handed ``T_world_box``.

        Raises
        ------
        ValueError
            For fewer than 3 points, a wrong shape, non-finite coordinates or a
            zero ``up``.
        """
        points = check_points(points)
        if len(points) < 3:
            raise ValueError(f"upright needs at least 3 points, got {len(points)}")
        up = np.asarray(up, dtype=np.float64)
        norm = np.linalg.norm(up)
        if up.shape != (3,) or not norm > 0:
            raise ValueError(f"up must be a non-zero (3,) vector, got {up}")
        up = up / norm
        a = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        basis = np.stack([a, np.cross(up, a), up])
        return _fit_in_frame(_planar_axes(points, basis), points)

    @classmethod
    def axis_aligned(cls, points: np.ndarray) -> OrientedBox:
        """Axis-aligned bounding box of a point cloud.

        Parameters
        ----------
        points : (n, 3) float64
            Points in the world frame, metres, ``n >= 1``.

        Returns
        -------
        OrientedBox
            Box with identity rotation; extents are in world x, y, z order.

        """
        points = check_points(points)
        if len(points) == 0:
            raise ValueError("axis_aligned needs at least 1 point, got 0")
        lo, hi = points.min(axis=0), points.max(axis=0)
        return cls(make_transform(np.eye(3), (lo + hi) / 2.0), hi - lo)
