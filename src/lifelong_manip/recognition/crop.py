"""Object crops from an RGB image and its mask, and their in-plane rotations.

The background outside the mask is set to black (0, 0, 0) and the object's own
pixels are clamped to at least 1 in every channel, so that "exactly zero" means
"not the object" in every crop (and in every rotated crop, whose uncovered
corners are black too). Keeping the background would let the table, the bin or
the robot leak into the features, and the background changes with the object's
position, whereas the object's appearance is what must be remembered.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["crop_object", "crop_scale", "object_pixels", "rotations"]


def _check_rgb(rgb: np.ndarray, name: str = "rgb") -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"{name} must have shape (H, W, 3), got {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"{name} must be uint8, got {rgb.dtype}")
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ValueError(f"{name} is empty: shape {rgb.shape}")
    return rgb


def object_pixels(crop: np.ndarray) -> np.ndarray:
    """The object's pixels of a crop, ``(H, W) bool``: those not exactly black."""
    return np.any(np.asarray(crop) > 0, axis=-1)


def crop_object(rgb: np.ndarray, mask: np.ndarray, size: int = 128, pad: float = 0.1) -> np.ndarray:
    """Crop the object in a square box around its mask.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
        Colour image.
    mask : (H, W) bool
        The object's pixels.
    size : int
        Side of the returned crop (pixels).
    pad : float
        Margin added on each side of the mask's box, as a fraction of its
        longer side (the box is square, centred on the mask's box; parts of it
        outside the image are black).

    Returns
    -------
    (size, size, 3) uint8
        The object on a black background; object pixels are at least 1 in every
        channel (see the module docstring).

    Raises
    ------
    ValueError
        If the shapes are wrong, the mask has no pixel, or the object's pixels
        are all black (an empty or unrendered image).
    """
    rgb = _check_rgb(rgb)
    mask = np.asarray(mask)
    if mask.shape != rgb.shape[:2]:
        raise ValueError(f"mask must have shape {rgb.shape[:2]}, got {mask.shape}")
    if size < 8:
        raise ValueError(f"size must be >= 8, got {size}")
    if pad < 0:
        raise ValueError(f"pad must be >= 0, got {pad}")
    mask = mask.astype(bool)
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        raise ValueError("the object mask has no pixel: nothing to crop")
    if not np.any(rgb[ys, xs]):
        raise ValueError("the object's pixels are all black: empty or unrendered image")
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    side = int(np.ceil(max(y1 - y0, x1 - x0) * (1.0 + 2.0 * pad)))
    top = (y0 + y1 - side) // 2
    left = (x0 + x1 - side) // 2
    canvas = np.zeros((side, side, 3), np.uint8)
    h, w = mask.shape
    sy0, sy1 = max(top, 0), min(top + side, h)
    sx0, sx1 = max(left, 0), min(left + side, w)
    patch = np.maximum(rgb[sy0:sy1, sx0:sx1], 1)
    patch[~mask[sy0:sy1, sx0:sx1]] = 0
    canvas[sy0 - top : sy1 - top, sx0 - left : sx1 - left] = patch
    interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    return cv2.resize(canvas, (size, size), interpolation=interp)


def crop_scale(
    mask: np.ndarray, depth: np.ndarray, fx: float, size: int = 128, pad: float = 0.1
) -> float:
    """Metres per pixel of the crop :func:`crop_object` makes of ``mask`` (same ``size``, ``pad``).

    What a robot knows from its depth camera: the crop's side in image pixels
    times the median depth of the object's pixels over the focal length, per
    crop pixel. It lets a descriptor use the object's metric size, which the
    crop's normalisation to ``size`` pixels removes.

    Parameters
    ----------
    mask : (H, W) bool
        The object's pixels.
    depth : (H, W) float32
        Depth in metres along the optical axis, 0 or NaN = invalid.
    fx : float
        Focal length in pixels (``K[0, 0]``).
    size, pad
        As in :func:`crop_object`.

    Returns
    -------
    float
        Metres per crop pixel at the object's median depth.

    Raises
    ------
    ValueError
        If the shapes differ, the mask is empty, ``fx`` is not positive, or no
        pixel of the mask has a valid depth.
    """
    mask = np.asarray(mask).astype(bool)
    depth = np.asarray(depth, dtype=np.float32)
    if mask.ndim != 2 or depth.shape != mask.shape:
        raise ValueError(
            f"mask and depth must both have shape (H, W), got {mask.shape} and {depth.shape}"
        )
    if not fx > 0:
        raise ValueError(f"fx must be > 0, got {fx}")
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        raise ValueError("the object mask has no pixel: no scale")
    z = depth[ys, xs]
    z = z[np.isfinite(z) & (z > 0)]
    if len(z) == 0:
        raise ValueError("no pixel of the object mask has a valid depth: no scale")
    side = int(np.ceil(max(ys.max() + 1 - ys.min(), xs.max() + 1 - xs.min()) * (1.0 + 2.0 * pad)))
    return float(side * np.median(z) / fx / size)


def rotations(crop: np.ndarray, n: int = 8) -> np.ndarray:
    """The crop rotated about its centre by ``360 / n`` degree steps.

    Parameters
    ----------
    crop : (S, S, 3) uint8
        A square crop (see :func:`crop_object`).
    n : int
        Number of rotations; rotation ``i`` turns the crop by ``i * 360 / n``
        degrees counter-clockwise (``i = 0`` is the crop itself).

    Returns
    -------
    (n, S, S, 3) uint8
        Uncovered corners are black.

    Raises
    ------
    ValueError
        If the crop is not square ``(S, S, 3) uint8``, is all black, or ``n < 1``.
    """
    crop = _check_rgb(crop, "crop")
    if crop.shape[0] != crop.shape[1]:
        raise ValueError(f"crop must be square, got shape {crop.shape}")
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not np.any(crop):
        raise ValueError("the crop is all black: there is no object in it")
    s = crop.shape[0]
    centre = ((s - 1) / 2.0, (s - 1) / 2.0)
    out = np.empty((n, s, s, 3), np.uint8)
    for i in range(n):
        angle = 360.0 * i / n
        if i == 0:
            out[i] = crop
        elif angle % 90 == 0:
            out[i] = np.rot90(crop, k=int(angle // 90))  # exact, counter-clockwise
        else:
            M = cv2.getRotationMatrix2D(centre, angle, 1.0)
            out[i] = cv2.warpAffine(
                crop, M, (s, s), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
            )
    return out
