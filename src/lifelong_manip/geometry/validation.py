"""Shape checks at the public boundary of the geometry functions."""

from __future__ import annotations

import numpy as np

__all__ = ["check_points"]


def check_points(
    points: object, name: str = "points", finite: bool = True, non_empty: bool = False
) -> np.ndarray:
    """Return ``points`` as an ``(n, 3)`` float64 array or raise ``ValueError``.

    Parameters
    ----------
    points : array_like
        The points to check.
    name : str
        Name used in the error message.
    finite : bool
        Reject NaN and inf.
    non_empty : bool
        Reject ``n == 0``.

    Raises
    ------
    ValueError
        Naming the expected and the received shape.
    """
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if non_empty and len(arr) == 0:
        raise ValueError(f"{name} must not be empty, got shape {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr
