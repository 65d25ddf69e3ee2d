"""Uniform (Haar) random rotations.

Rotations are drawn by normalising 4D standard Gaussian vectors to unit
quaternions: the Gaussian is isotropic, so the normalised vector is uniform on
the 3-sphere, and the double cover S^3 -> SO(3) pushes that uniform measure
forward to the Haar measure on SO(3). The rotation angle of a Haar rotation has
density ``(1 - cos(theta)) / pi`` on ``[0, pi]``.

Beware: drawing three Euler angles uniformly (e.g. each in ``[-pi, pi)``) does **not**
give uniform rotations: it over-samples rotations near the gimbal poles and its
angle distribution differs from ``(1 - cos(theta)) / pi``. Use the functions here.

All randomness comes from an explicit ``numpy.random.Generator``; the global
numpy random state is never used.
"""

from __future__ import annotations

import numpy as np

from .se3 import rotation_from_quaternion

__all__ = ["random_rotation", "random_rotations"]


def _check_rng(rng: object) -> np.random.Generator:
    """Raise ``TypeError`` unless ``rng`` is a ``numpy.random.Generator``."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), "
            f"got {type(rng).__name__}"
        )
    return rng


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``n`` rotations uniformly (Haar measure) from SO(3).

    Parameters
    ----------
    n : int
        Number of rotations, ``n >= 0``.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    (n, 3, 3) float64
        Rotation matrices.

    Raises
    ------
    ValueError
        If ``n`` is negative or not an integer.
    TypeError
        If ``rng`` is not a ``numpy.random.Generator``.

    """
    rng = _check_rng(rng)
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    if n == 0:
        return np.zeros((0, 3, 3))
    q = rng.standard_normal((int(n), 4))
    # The chance of a (near) zero 4D Gaussian is negligible; redraw just in case.
    tiny = np.linalg.norm(q, axis=1) < 1e-9
    while np.any(tiny):
        q[tiny] = rng.standard_normal((int(tiny.sum()), 4))
        tiny = np.linalg.norm(q, axis=1) < 1e-9
    return rotation_from_quaternion(q)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Draw one rotation uniformly (Haar measure) from SO(3).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    (3, 3) float64
        Rotation matrix.

    """
    return random_rotations(1, rng)[0]
