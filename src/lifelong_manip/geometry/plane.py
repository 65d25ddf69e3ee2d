"""Planes and robust (RANSAC) plane fitting.

A :class:`Plane` is the set ``{p : normal . p + d = 0}`` with a unit ``normal``;
``signed_distance(p) = normal . p + d`` is positive on the side the normal points
to. Distances are in metres, in whatever frame the points are given.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .validation import check_points

__all__ = ["Plane", "fit_plane_ransac"]

logger = logging.getLogger(__name__)

# Upper bound on the number of (point, hypothesis) residuals held at once when scoring.
_SCORE_BLOCK = 1 << 22


def _check_vector(v: object, name: str) -> np.ndarray:
    """Return a finite ``(3,)`` float64 vector or raise ``ValueError``."""
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


@dataclass(frozen=True, eq=False)
class Plane:
    """The plane ``normal . p + d = 0``.

    Parameters
    ----------
    normal : (3,) float64
        Plane normal; normalised on construction (``d`` is rescaled with it).
    d : float
        Offset, metres: ``d`` is the signed distance of the coordinate origin from
        the plane, so the plane point closest to the origin is ``-d * normal``.

    """

    normal: np.ndarray
    d: float

    def __post_init__(self) -> None:
        normal = _check_vector(self.normal, "normal")
        norm = float(np.linalg.norm(normal))
        if norm < 1e-12:
            raise ValueError("normal must be non-zero")
        d = float(self.d)
        if not math.isfinite(d):
            raise ValueError(f"d must be finite, got {d}")
        object.__setattr__(self, "normal", normal / norm)
        object.__setattr__(self, "d", d / norm)

    @classmethod
    def from_point_normal(cls, point: np.ndarray, normal: np.ndarray) -> Plane:
        """Plane through ``point`` with the given ``normal``.

        Parameters
        ----------
        point : (3,) float64
            A point on the plane, metres.
        normal : (3,) float64
            Normal direction (any non-zero length).

        Returns
        -------
        Plane

        """
        point = _check_vector(point, "point")
        normal = _check_vector(normal, "normal")
        norm = float(np.linalg.norm(normal))
        if norm < 1e-12:
            raise ValueError("normal must be non-zero")
        unit = normal / norm
        return cls(unit, -float(unit @ point))

    @property
    def origin(self) -> np.ndarray:
        """(3,) float64: the point of the plane closest to the coordinate origin."""
        return -self.d * self.normal

    def flipped(self) -> Plane:
        """The same plane with the opposite normal."""
        return Plane(-self.normal, -self.d)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distances ``normal . p + d``.

        Parameters
        ----------
        points : (n, 3) float64
            Points, metres.

        Returns
        -------
        (n,) float64
            Positive on the side the normal points to, metres.

        """
        return check_points(points) @ self.normal + self.d

    def project(self, points: np.ndarray) -> np.ndarray:
        """Orthogonal projection of points onto the plane.

        Parameters
        ----------
        points : (n, 3) float64
            Points, metres.

        Returns
        -------
        (n, 3) float64
            ``p - signed_distance(p) * normal``.

        """
        points = check_points(points)
        return points - (points @ self.normal + self.d)[:, None] * self.normal


def _least_squares_plane(points: np.ndarray) -> Plane:
    """Total-least-squares plane through ``points`` (centroid + smallest SVD direction)."""
    centroid = points.mean(axis=0)
    _, _, vh = np.linalg.svd(points - centroid, full_matrices=False)
    return Plane.from_point_normal(centroid, vh[-1])


def _hypotheses(
    points: np.ndarray, rng: np.random.Generator, iterations: int
) -> tuple[np.ndarray, np.ndarray]:
    """Sample plane hypotheses from random point triples.

    Returns
    -------
    normals : (h, 3) float64
        Unit normals of the non-degenerate hypotheses (``h <= iterations``).
    offsets : (h,) float64
        Matching offsets ``d``.

    """
    idx = rng.integers(0, len(points), size=(iterations, 3))
    a, b, c = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    scale = np.ptp(points, axis=0).max()
    valid = norms > 1e-12 * max(scale, 1e-12) ** 2
    normals = normals[valid] / norms[valid, None]
    offsets = -np.einsum("ij,ij->i", normals, a[valid])
    return normals, offsets


def _count_inliers(
    points: np.ndarray, normals: np.ndarray, offsets: np.ndarray, threshold: float
) -> np.ndarray:
    """Number of points within ``threshold`` of each hypothesis, scored in blocks."""
    counts = np.empty(len(normals), dtype=np.int64)
    block = max(1, _SCORE_BLOCK // len(points))
    for start in range(0, len(normals), block):
        stop = start + block
        residuals = np.abs(points @ normals[start:stop].T + offsets[start:stop])
        counts[start:stop] = np.count_nonzero(residuals <= threshold, axis=0)
    return counts


def fit_plane_ransac(
    points: np.ndarray,
    rng: np.random.Generator,
    threshold: float = 0.005,
    iterations: int = 200,
    min_inliers: int | None = None,
    up_hint: np.ndarray | None = None,
    refinements: int = 2,
) -> tuple[Plane, np.ndarray]:
    """Fit the dominant plane of a point cloud with RANSAC and a least-squares refit.

    ``iterations`` hypotheses are drawn from random point triples and all are
    scored at once (vectorised, in blocks) by their inlier count. The best one's
    inliers are refit by total least squares (SVD); the inlier set is then
    recomputed from the refit plane and refit again, ``refinements`` times.

    Parameters
    ----------
    points : (n, 3) float64
        Points, metres, ``n >= 3``.
    rng : numpy.random.Generator
        Source of randomness for the triples.
    threshold : float, optional
        Inlier distance to the plane, metres (default 5 mm).
    iterations : int, optional
        Number of hypotheses.
    min_inliers : int, optional
        Minimum size of the final inlier set; default ``max(3, ceil(0.1 * n))``.
    up_hint : (3,) float64, optional
        If given, the returned normal has a positive dot product with it (e.g. the
        world up for a table). Otherwise the normal's sign is arbitrary.
    refinements : int, optional
        Number of refit / re-threshold rounds after RANSAC (``>= 1``).

    Returns
    -------
    plane : Plane
        The refit plane.
    inliers : (n,) bool
        Points within ``threshold`` of ``plane``.

    Raises
    ------
    ValueError
        For a wrong shape, NaN/inf, fewer than 3 points, bad parameters, or when no
        plane with at least ``min_inliers`` inliers is found.

    """
    points = check_points(points)
    n = len(points)
    if n < 3:
        raise ValueError(f"fit_plane_ransac needs at least 3 points, got {n}")
    if not threshold > 0:
        raise ValueError(f"threshold must be positive, got {threshold}")
    if iterations < 1 or refinements < 1:
        raise ValueError(
            f"iterations and refinements must be >= 1, got {iterations} and {refinements}"
        )
    if min_inliers is None:
        min_inliers = max(3, math.ceil(0.1 * n))
    if up_hint is not None:
        up_hint = _check_vector(up_hint, "up_hint")

    normals, offsets = _hypotheses(points, rng, iterations)
    if len(normals) == 0:
        raise ValueError("no plane found: every sampled point triple was degenerate")
    counts = _count_inliers(points, normals, offsets, threshold)
    best = int(np.argmax(counts))
    inliers = np.abs(points @ normals[best] + offsets[best]) <= threshold
    plane = Plane(normals[best], offsets[best])
    for _ in range(refinements):
        if np.count_nonzero(inliers) < 3:
            break
        plane = _least_squares_plane(points[inliers])
        inliers = np.abs(plane.signed_distance(points)) <= threshold

    n_inliers = int(np.count_nonzero(inliers))
    if n_inliers < min_inliers:
        raise ValueError(
            f"no plane found: best plane has {n_inliers} inliers within {threshold} m, "
            f"fewer than min_inliers={min_inliers} (of {n} points)"
        )
    if up_hint is not None and plane.normal @ up_hint < 0:
        plane = plane.flipped()
    logger.debug("fit_plane_ransac: %d / %d inliers", n_inliers, n)
    return plane, inliers
