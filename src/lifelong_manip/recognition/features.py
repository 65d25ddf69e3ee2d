"""Feature extractors: the protocol and the default, weight-free colour-texture descriptor."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from .crop import object_pixels

__all__ = ["ColorTextureExtractor", "FeatureExtractor", "check_images", "l2_normalize"]


@runtime_checkable
class FeatureExtractor(Protocol):
    """Maps object crops to unit feature vectors compared by cosine distance.

    Attributes
    ----------
    input_size : int
        Side of the square crops it works best with (crops of other sizes are
        resized).
    name : str
        Short identifier (stored with recordings so features are not mixed up).
    """

    input_size: int
    name: str

    def extract(self, images: np.ndarray) -> np.ndarray:
        """Features of a batch of crops.

        Parameters
        ----------
        images : (N, H, W, 3) uint8
            RGB crops, black background (see :func:`~.crop.crop_object`).

        Returns
        -------
        (N, D) float32
            L2-normalised rows.
        """
        ...


def l2_normalize(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """``x`` divided by its L2 norm along ``axis`` (zero vectors stay zero), float32."""
    x = np.asarray(x, dtype=np.float32)
    n = np.linalg.norm(x, axis=axis, keepdims=True)
    return (x / np.maximum(n, 1e-12)).astype(np.float32, copy=False)


def check_images(images: np.ndarray) -> np.ndarray:
    """Validate a batch ``(N, H, W, 3) uint8`` of crops (a single ``(H, W, 3)`` is promoted)."""
    images = np.asarray(images)
    if images.ndim == 3:
        images = images[None]
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"images must have shape (N, H, W, 3), got {images.shape}")
    if images.dtype != np.uint8:
        raise ValueError(f"images must be uint8, got {images.dtype}")
    if images.shape[0] == 0 or images.shape[1] == 0 or images.shape[2] == 0:
        raise ValueError(f"images is empty: shape {images.shape}")
    return images


#: The 8 neighbours of a pixel on a ring (unit steps, scaled by the radius), in order.
_RING = ((0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1), (1, 0), (1, 1))


def _riu2_table() -> np.ndarray:
    """Rotation-invariant uniform LBP label of each 8-bit code (0..8, 9 = non-uniform)."""
    codes = np.arange(256)
    bits = (codes[:, None] >> np.arange(8)) & 1
    transitions = np.sum(bits != np.roll(bits, 1, axis=1), axis=1)
    return np.where(transitions <= 2, bits.sum(axis=1), 9).astype(np.int64)


_RIU2 = _riu2_table()


def _hellinger_block(hist: np.ndarray) -> np.ndarray:
    """L1-normalise a non-negative block, take the square root: a unit-L2 block."""
    hist = np.asarray(hist, dtype=np.float64).ravel()
    total = hist.sum()
    if total <= 0:
        return np.zeros_like(hist)
    return np.sqrt(hist / total)


class ColorTextureExtractor:
    """Weight-free instance descriptor: colour histogram, colour layout and texture.

    Made for recognising the same object *instance* again from another
    viewpoint or rotation, without learned weights. Three blocks, computed on
    the object's pixels only (the black background of :func:`~.crop.crop_object`
    is ignored):

    1. **HSV colour histogram** (``hue_bins x sat_bins`` for chromatic pixels,
       plus ``value_bins`` for grey / white / black ones): what colours the
       object has, whatever its pose; the most viewpoint-robust cue.
    2. **Colour layout**: mean RGB and object coverage on a ``grid x grid``
       grid: where the colours are (which 8-rotation query augmentation and the
       many stored views make usable despite its pose dependence).
    3. **LBP texture**: rotation-invariant uniform local binary pattern
       histograms (8 neighbours, radii 1 and 2, computed with numpy shifts) on
       the grey image, inside the object: print and edge density.

    A HOG block was tried and left out: it depends on the viewpoint too much
    and lowered recall at high precision on the simulated objects.

    Every block is L1-normalised and square-rooted (the Hellinger mapping,
    which makes the dot product of two blocks their Bhattacharyya coefficient
    so that cosine distance compares histograms sensibly and no single large
    bin dominates), weighted, concatenated and L2-normalised. About 3 ms per
    128 x 128 crop.

    Parameters
    ----------
    input_size : int
        Crops are resized to this side first.
    hue_bins, sat_bins, value_bins : int
        Histogram bins.
    grid : int
        Colour layout grid side.
    weights : (3,) float
        Block weights (colour histogram, layout, LBP), tuned by hand on the
        simulated crops of the built-in objects of the benchmark's recording
        (seed 0; leave-one-task-out nearest-neighbour recall at high precision).
        Its novelty threshold is :data:`~.recognizer.DEFAULT_DELTA` (0.03), far
        below ResNet50's 0.15.
    """

    name = "color_texture_v1"

    def __init__(
        self,
        input_size: int = 128,
        hue_bins: int = 16,
        sat_bins: int = 3,
        value_bins: int = 6,
        grid: int = 4,
        weights: tuple[float, float, float] = (1.0, 0.3, 0.4),
    ) -> None:
        self.input_size = int(input_size)
        self.hue_bins, self.sat_bins, self.value_bins = (
            int(hue_bins),
            int(sat_bins),
            int(value_bins),
        )
        self.grid = int(grid)
        self.weights = np.asarray(weights, dtype=np.float64)
        if self.weights.shape != (3,) or np.any(self.weights < 0):
            raise ValueError(f"weights must be 3 non-negative numbers, got {weights}")
        if self.input_size < 16:
            raise ValueError(f"input_size must be >= 16, got {input_size}")

    @property
    def dim(self) -> int:
        """Feature dimension D."""
        hsv = self.hue_bins * self.sat_bins + self.value_bins
        return hsv + 4 * self.grid**2 + 20

    def extract(self, images: np.ndarray) -> np.ndarray:
        """Features ``(N, D) float32`` of crops ``(N, H, W, 3) uint8`` (rows of unit norm).

        Raises
        ------
        ValueError
            If the batch has the wrong shape or dtype, or a crop is all black.
        """
        images = check_images(images)
        out = np.empty((len(images), self.dim), np.float32)
        for i, img in enumerate(images):
            out[i] = self._one(img, i)
        return out

    # ------------------------------------------------------------ internals
    def _one(self, img: np.ndarray, i: int) -> np.ndarray:
        s = self.input_size
        if img.shape[:2] != (s, s):
            img = cv2.resize(img, (s, s), interpolation=cv2.INTER_AREA)
        fg = object_pixels(img)
        if not fg.any():
            raise ValueError(f"crop {i} is all black: there is no object in it")
        blocks = [
            self._color_hist(img, fg),
            self._layout(img, fg),
            self._lbp(img, fg),
        ]
        feat = np.concatenate([w * b for w, b in zip(self.weights, blocks, strict=True)])
        return l2_normalize(feat)

    def _color_hist(self, img: np.ndarray, fg: np.ndarray) -> np.ndarray:
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)[fg].astype(np.int32)  # H in [0, 180)
        h, s, v = hsv[:, 0], hsv[:, 1], hsv[:, 2]
        chromatic = (s >= 48) & (v >= 40)
        hb = np.minimum(h * self.hue_bins // 180, self.hue_bins - 1)
        sb = np.minimum((s - 48) * self.sat_bins // (256 - 48), self.sat_bins - 1)
        joint = np.bincount(
            (hb * self.sat_bins + sb)[chromatic], minlength=self.hue_bins * self.sat_bins
        )
        vb = np.minimum(v * self.value_bins // 256, self.value_bins - 1)
        grey = np.bincount(vb[~chromatic], minlength=self.value_bins)
        return _hellinger_block(np.concatenate([joint, grey]))

    def _layout(self, img: np.ndarray, fg: np.ndarray) -> np.ndarray:
        g = self.grid
        cover = cv2.resize(fg.astype(np.float32), (g, g), interpolation=cv2.INTER_AREA)
        mean = cv2.resize(img.astype(np.float32) / 255.0, (g, g), interpolation=cv2.INTER_AREA)
        # mean is the cell's summed colour over its area: mean colour x coverage
        return _hellinger_block(np.concatenate([mean.ravel(), cover.ravel()]))

    def _lbp(self, img: np.ndarray, fg: np.ndarray) -> np.ndarray:
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.int16)
        inner = cv2.erode(fg.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        if not inner.any():
            inner = fg
        s = self.input_size
        hists = []
        for r in (1, 2):
            padded = np.pad(grey, r, mode="edge")
            centre = padded[r : r + s, r : r + s]
            code = np.zeros((s, s), np.int32)
            for bit, (dy, dx) in enumerate(_RING):
                nb = padded[r + r * dy : r + r * dy + s, r + r * dx : r + r * dx + s]
                code |= (nb >= centre + 3).astype(np.int32) << bit
            hists.append(_hellinger_block(np.bincount(_RIU2[code[inner]], minlength=10)))
        return np.concatenate(hists) / np.sqrt(2.0)
