"""Particle weights: pixel inliers between rendered and observed depth (numba)."""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["count_inliers", "roi_of_mask", "roi_of_pixels", "systematic_resample"]


@nb.njit(parallel=True, fastmath=True, cache=True)
def _count_inliers(rendered, observed, threshold):
    n = rendered.shape[0]
    inliers = np.zeros(n, dtype=np.int64)
    drawn = np.zeros(n, dtype=np.int64)
    for p in nb.prange(n):
        count = 0
        seen = 0
        for r in range(rendered.shape[1]):
            for c in range(rendered.shape[2]):
                d = rendered[p, r, c]
                if d > 0:
                    seen += 1
                    o = observed[r, c]
                    if o > 0 and abs(d - o) < threshold:
                        count += 1
        inliers[p] = count
        drawn[p] = seen
    return inliers, drawn


def count_inliers(
    rendered: np.ndarray, observed: np.ndarray, threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel inliers of each rendering (numba, parallel over particles).

    Parameters
    ----------
    rendered : (P, h, w) float32
        Rendered depths, 0 = nothing rendered.
    observed : (h, w) float32
        Observed depth of the object's pixels in the same RoI, 0 elsewhere.
    threshold : float
        d_thres (m).

    Returns
    -------
    inliers : (P,) int64
        Pixels where both exist and differ by less than ``threshold``.
    drawn : (P,) int64
        Pixels rendered.
    """
    rendered = np.ascontiguousarray(rendered, dtype=np.float32)
    observed = np.ascontiguousarray(observed, dtype=np.float32)
    if rendered.ndim != 3 or rendered.shape[1:] != observed.shape:
        raise ValueError(
            f"rendered must have shape (P, {observed.shape[0]}, {observed.shape[1]}), "
            f"got {rendered.shape}"
        )
    return _count_inliers(rendered, observed, np.float32(threshold))


def systematic_resample(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` draws in proportion to ``weights`` (systematic resampling).

    All-zero weights draw uniformly.
    """
    w = np.asarray(weights, dtype=np.float64)
    total = w.sum()
    if not total > 0:
        return rng.integers(0, len(w), size=n)
    cdf = np.cumsum(w / total)
    cdf[-1] = 1.0
    positions = (rng.random() + np.arange(n)) / n
    return np.searchsorted(cdf, positions, side="right").clip(0, len(w) - 1)


def roi_of_mask(
    mask: np.ndarray, margin: float, shape: tuple[int, int]
) -> tuple[int, int, int, int]:
    """Smallest box ``(x0, y0, w, h)`` of a mask grown by ``margin`` of its size, in the image."""
    v, u = np.nonzero(mask)
    if len(u) == 0:
        raise ValueError("the mask is empty: no region of interest")
    return roi_of_pixels(u, v, margin, shape)


def roi_of_pixels(
    u: np.ndarray, v: np.ndarray, margin: float, shape: tuple[int, int]
) -> tuple[int, int, int, int]:
    """Box ``(x0, y0, w, h)`` of the pixels ``(u, v)`` (n,) grown by ``margin``, in the image.

    Integer ``u, v`` are pixel indices; fractional ones (projections) are rounded
    to the pixel that holds them. The box is clipped to ``shape = (H, W)``.
    """
    u = np.floor(np.asarray(u, dtype=np.float64) + 0.5)
    v = np.floor(np.asarray(v, dtype=np.float64) + 0.5)
    if len(u) == 0:
        raise ValueError("no pixels: no region of interest")
    u0, u1, v0, v1 = u.min(), u.max() + 1, v.min(), v.max() + 1
    du, dv = margin * (u1 - u0), margin * (v1 - v0)
    x0 = int(max(np.floor(u0 - du), 0))
    y0 = int(max(np.floor(v0 - dv), 0))
    x1 = int(min(np.ceil(u1 + du), shape[1]))
    y1 = int(min(np.ceil(v1 + dv), shape[0]))
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"the pixels lie outside the {shape[1]} x {shape[0]} image")
    return x0, y0, x1 - x0, y1 - y0
