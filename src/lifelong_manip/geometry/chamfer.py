"""Chamfer distances between point clouds.

All distances are **unsquared** Euclidean distances; metres in, metres out.
Nearest neighbours come from ``scipy.spatial.cKDTree``.

Conventions
-----------
``nearest_distances(P, Q)``
    For every ``p`` in ``P``, the distance to its nearest neighbour in ``Q``:
    ``d(p, Q) = min_q |p - q|``. Shape ``(len(P),)``.
``chamfer_one_sided(P_gt, P_rec)``
    The paper's ``D(P_gt, P_rec) = mean_{p in P_gt} d(p, P_rec)``: how far the
    ground-truth surface is from the reconstruction. It penalises missing parts of
    the reconstruction (completeness) but not spurious extra points; it is **not**
    symmetric.
``chamfer_symmetric(P, Q)``
    ``0.5 * (mean_{p in P} d(p, Q) + mean_{q in Q} d(q, P))``, the average of both
    one-sided distances, as BundleSDF reports it. Note that some other papers sum
    the two directions (no 0.5) or average squared distances; those values are not
    comparable with these.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .validation import check_points

__all__ = ["chamfer_one_sided", "chamfer_symmetric", "nearest_distances"]


def nearest_distances(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Distance from every point of ``P`` to its nearest neighbour in ``Q``.

    Parameters
    ----------
    P : (n, 3) float64
        Query points, metres.
    Q : (m, 3) float64
        Reference points, metres, same frame as ``P``.

    Returns
    -------
    (n,) float64
        ``min_q |p - q|`` for each ``p``, metres (unsquared).

    Raises
    ------
    ValueError
        If a cloud is empty, has the wrong shape, or holds NaN/inf.

    """
    P = check_points(P, "P", non_empty=True)
    Q = check_points(Q, "Q", non_empty=True)
    distances, _ = cKDTree(Q).query(P, k=1)
    return np.asarray(distances, dtype=np.float64)


def chamfer_one_sided(P_gt: np.ndarray, P_rec: np.ndarray) -> float:
    """One-sided Chamfer distance ``D(P_gt, P_rec)``.

    Parameters
    ----------
    P_gt : (n, 3) float64
        Ground-truth surface samples, metres.
    P_rec : (m, 3) float64
        Reconstructed surface samples, metres, same frame.

    Returns
    -------
    float
        Mean over ``P_gt`` of the distance to the nearest point of ``P_rec``, metres.

    """
    return float(nearest_distances(P_gt, P_rec).mean())


def chamfer_symmetric(P: np.ndarray, Q: np.ndarray) -> float:
    """Symmetric Chamfer distance, the mean of the two one-sided distances.

    Parameters
    ----------
    P : (n, 3) float64
        First cloud, metres.
    Q : (m, 3) float64
        Second cloud, metres, same frame.

    Returns
    -------
    float
        ``0.5 * (D(P, Q) + D(Q, P))``, metres.

    """
    return 0.5 * (chamfer_one_sided(P, Q) + chamfer_one_sided(Q, P))
