"""Feature extractors: the protocol, the weight-free Lab chroma histogram, and more.

:class:`LabHistogramExtractor` was the default and is the colour block of the
default :class:`~.shape_color.ColorShapeSizeExtractor`; :class:`ColorTextureExtractor`
is the earlier colour-texture descriptor, kept for comparison.
"""

from __future__ import annotations

import functools
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from .crop import object_pixels

__all__ = [
    "ColorTextureExtractor",
    "ConcatExtractor",
    "FeatureExtractor",
    "HueHistogramExtractor",
    "LabHistogramExtractor",
    "check_images",
    "l2_normalize",
]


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
    """Earlier weight-free descriptor: colour histogram, colour layout and texture.

    No longer the default (:class:`LabHistogramExtractor` is): on recordings
    without texture mix-ups its HSV histogram separates the built-in objects
    less well than a CIELab one. Made for recognising the same object *instance* again from another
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
        Its novelty threshold is :data:`~.recognizer.COLOR_TEXTURE_DELTA` (0.03).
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


@functools.lru_cache(maxsize=8)
def _lab_lut(l_bins: int, ab_bins: int, ab_lo: int, ab_hi: int) -> tuple[np.ndarray, int]:
    """Histogram cell of every colour, by a table over 6-bit RGB.

    The 64^3 colours ``4 * (r, g, b) + 2`` (the centres of the 6-bit RGB cells;
    the 2 dropped bits are below the camera noise) are converted to OpenCV's
    8-bit CIELab and binned on the ``l_bins x ab_bins x ab_bins`` grid (a and
    b clipped to ``[ab_lo, ab_hi)``); cells no colour falls in are dropped,
    which shortens the feature (and the query's matrix product) without
    changing any cosine.

    Returns
    -------
    lut : (64 ** 3,) int64
        Compact cell of colour ``(r >> 2, g >> 2, b >> 2)`` at ``(r * 64 + g) * 64 + b``.
    dim : int
        Number of cells some colour reaches.
    """
    v = (np.arange(64) * 4 + 2).astype(np.uint8)
    rgb = np.stack(np.meshgrid(v, v, v, indexing="ij"), -1).reshape(-1, 1, 3)
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).reshape(-1, 3).astype(np.int64)
    lb = lab[:, 0] * l_bins // 256
    ab = np.clip((lab[:, 1:] - ab_lo) * ab_bins // (ab_hi - ab_lo), 0, ab_bins - 1)
    cells = (lb * ab_bins + ab[:, 0]) * ab_bins + ab[:, 1]
    used, lut = np.unique(cells, return_inverse=True)
    return lut.astype(np.int64), len(used)


class LabHistogramExtractor:
    """Weight-free instance descriptor: a CIELab chroma histogram of the object.

    What it is: the object's pixels (those not black in the crop of
    :func:`~.crop.crop_object`; the one-pixel rim, mixed with the black
    background by resizing, is left out) are converted to 8-bit CIELab
    (OpenCV, through a table over 6-bit RGB) and counted in a grid of
    ``l_bins`` lightness x ``ab_bins`` x ``ab_bins`` chroma cells (a and b
    clipped to ``ab_range``); cells no sRGB colour can reach are dropped. By
    default ``l_bins = 1``: a histogram of chroma (a, b) alone. The histogram
    is L1-normalised, each bin capped at ``cap`` (a colour covering more than
    that fraction of the object counts as much as one covering exactly that:
    it matters *which* colours an object has more than how much of each, which
    changes with the faces in view), raised to ``power`` (below the Hellinger
    mapping's 0.5, so that the colours an object shows in small amounts count
    nearly as much as its main ones) and L2-normalised.

    Why: recognising the same *instance* across viewpoints without learned
    weights. A colour histogram ignores the in-plane rotation and, mostly, the
    viewpoint; Lab's chroma plane separates print colours evenly (HSV hue is
    unstable for whites and dark colours). Lightness is left out: the faces of
    an object lit at different angles differ mostly in lightness, and a face
    never seen before (the commonest cause of a missed recognition) is
    recognised by the chroma it shares with the faces already seen. An odd
    ``ab_bins`` puts the neutral axis (a = b = 128: whites, greys, blacks) in
    the middle of a cell, so that the camera noise of neutral pixels does not
    scatter them over four cells, as an even count does.

    Figures (paper protocol, K = 64, 30 shuffles; delta calibrated on the
    seed-1000 recording, recall at precision >= 0.98); the parameters were
    chosen on that recording. There the chroma histogram (``l_bins = 1``,
    9 x 9 cells, power 0.35, D = 75) reaches recall 0.962 (precision 0.990)
    against 0.925 (precision 0.990) for the previous default (2 lightness x
    8 x 8 cells, power 0.5, D = 110). Screened there, mostly by replays on
    the raw view features (no clustering; the same figure for the kept
    setting), and left out:

    - even chroma counts (8 or 10 cells: recall 0.95 and 0.89); 2 or 3
      lightness bins with 7 or 9 chroma cells (0.91 to 0.94); a joint
      lightness-chroma block added with a weight (0.94 to 0.97, D = 122 to
      139);
    - powers 0.3 to 0.45 and caps 0.02 to 0.04 give 0.95 to 0.97, a plateau
      whose middle is kept; 7 x 7 cells (D = 46) gave 0.966 at precision
      0.987;
    - two or three 7-cell grids shifted by a fraction of a cell, concatenated
      (0.977 and 0.976, D = 89 and 128; on a 16-view recording of the same
      seed 0.984 and 0.979): within the protocol's noise of the kept
      setting, longer, and for two grids a calibrated delta that moved with
      the recording (0.07 and 0.05). On the benchmark's seed 0 they gave
      recall 0.924 (precision 0.942) and 0.975, so the seed-1000 ranking of
      variants this close says little;
    - added to the 2-lightness histogram: concentric rings around the
      object's centre (0.87 to 0.89), colour co-occurrence pairs (0.90 to
      0.92), an achromatic lightness block (0.90 to 0.92);
    - earlier: HSV histograms, colour layout grids, LBP and
      gradient-orientation texture, silhouette shape measures, soft binning
      and data-free colour vocabularies (colour layouts and textures depend
      on the viewpoint more than they tell objects apart at 128-pixel crops
      of objects that span 60-120 pixels).

    The query time over a large memory grows with D, so the grid is kept
    coarse. About 0.5 to 3 ms per 128 x 128 crop.

    Parameters
    ----------
    input_size : int
        Side of the crops it is made for (other sizes work as they are: a
        histogram does not depend on the crop's size).
    l_bins, ab_bins : int
        Grid of the histogram (lightness bins, chroma cells per axis).
    ab_range : (int, int)
        Range of OpenCV's 8-bit a and b (128 is neutral) spread over the
        ``ab_bins``; values outside go to the outer cells.
    cap : float
        Largest fraction a single bin counts for (1 disables the cap).
    power : float
        Exponent applied to the capped histogram (0.5 = Hellinger).

    Notes
    -----
    Its novelty threshold is :data:`~.recognizer.LAB_HISTOGRAM_DELTA`,
    calibrated on a different recording than the benchmark's (see there). On
    real scanned objects, whose colours repeat across objects (an orange and
    orange cups, an apple and a red bowl), it confuses objects: the default
    :class:`~.shape_color.ColorShapeSizeExtractor` adds the silhouette and
    the metric size to it.
    """

    def __init__(
        self,
        input_size: int = 128,
        l_bins: int = 1,
        ab_bins: int = 9,
        ab_range: tuple[int, int] = (64, 192),
        cap: float = 0.03,
        power: float = 0.35,
    ) -> None:
        self.input_size = int(input_size)
        self.l_bins, self.ab_bins = int(l_bins), int(ab_bins)
        self.ab_range = (int(ab_range[0]), int(ab_range[1]))
        self.cap, self.power = float(cap), float(power)
        if self.input_size < 16:
            raise ValueError(f"input_size must be >= 16, got {input_size}")
        if self.l_bins < 1 or self.ab_bins < 1:
            raise ValueError(f"l_bins and ab_bins must be >= 1, got {l_bins}, {ab_bins}")
        if not 0 <= self.ab_range[0] < self.ab_range[1] <= 256:
            raise ValueError(f"ab_range must satisfy 0 <= lo < hi <= 256, got {ab_range}")
        if not 0 < self.cap <= 1:
            raise ValueError(f"cap must be in (0, 1], got {cap}")
        if not self.power > 0:
            raise ValueError(f"power must be > 0, got {power}")
        self._lut, self._dim = _lab_lut(self.l_bins, self.ab_bins, *self.ab_range)
        lo, hi = self.ab_range
        self.name = (
            f"lab_hist_v1_{self.l_bins}x{self.ab_bins}_ab{lo}-{hi}_c{self.cap:g}_p{self.power:g}"
        )

    @property
    def dim(self) -> int:
        """Feature dimension D (reachable cells of the grid)."""
        return self._dim

    def extract(self, images: np.ndarray) -> np.ndarray:
        """Features ``(N, D) float32`` of crops ``(N, H, W, 3) uint8`` (rows of unit norm).

        Raises
        ------
        ValueError
            If the batch has the wrong shape or dtype, or a crop is all black
            (no object pixel).
        """
        images = check_images(images)
        out = np.empty((len(images), self._dim), np.float32)
        kernel = np.ones((3, 3), np.uint8)
        for i, img in enumerate(images):
            fg = object_pixels(img)
            if not fg.any():
                raise ValueError(f"crop {i} is all black: there is no object in it")
            inner = cv2.erode(fg.astype(np.uint8), kernel).astype(bool)
            if inner.sum() >= 16:
                fg = inner
            px = img[fg].astype(np.int64) >> 2
            cells = self._lut[(px[:, 0] * 64 + px[:, 1]) * 64 + px[:, 2]]
            h = np.bincount(cells, minlength=self._dim).astype(np.float64)
            h = np.minimum(h / h.sum(), self.cap) ** self.power
            out[i] = h / np.linalg.norm(h)
        return out


class HueHistogramExtractor:
    """Weight-free colour descriptor robust to shading: a histogram of CIELab hue angles.

    What it is: the object's pixels (as in :class:`LabHistogramExtractor`:
    not black in the crop, the one-pixel rim left out) are converted to 8-bit
    CIELab (OpenCV). A pixel whose chroma ``hypot(a - 128, b - 128)`` is at
    least ``min_chroma`` counts for its hue angle ``atan2(b - 128, a - 128)``,
    split linearly between the two nearest of ``hue_bins`` circular bins; a
    pixel of lower chroma (white, grey, black) counts in one of ``grey_bins``
    lightness bins. The histogram is L1-normalised, each bin capped at
    ``cap``, raised to ``power`` and L2-normalised, as in
    :class:`LabHistogramExtractor`.

    Why: the faces of a real object lit from different angles (the inside
    and outside of a bowl, the sides of a toy brick) differ in lightness and
    therefore in chroma, whose magnitude shrinks with lightness, while their
    hue stays: a histogram of (a, b) cells moves with the shading, a
    histogram of hue angles much less. Linear assignment to the bins keeps
    a hue near a bin border from jumping between bins with the camera noise.
    It is also short (``hue_bins + grey_bins`` dimensions), which keeps the
    query over a large memory fast.

    Parameters
    ----------
    input_size : int
        Side of the crops it is made for (a histogram does not depend on it).
    hue_bins, grey_bins : int
        Circular hue bins; lightness bins of the achromatic pixels.
    min_chroma : float
        Chroma (8-bit Lab units) from which a pixel counts for its hue.
    cap, power : float
        As in :class:`LabHistogramExtractor`.
    """

    def __init__(
        self,
        input_size: int = 128,
        hue_bins: int = 24,
        grey_bins: int = 3,
        min_chroma: float = 12.0,
        cap: float = 0.03,
        power: float = 0.35,
    ) -> None:
        self.input_size = int(input_size)
        self.hue_bins, self.grey_bins = int(hue_bins), int(grey_bins)
        self.min_chroma = float(min_chroma)
        self.cap, self.power = float(cap), float(power)
        if self.input_size < 16:
            raise ValueError(f"input_size must be >= 16, got {input_size}")
        if self.hue_bins < 2 or self.grey_bins < 1:
            raise ValueError(f"need hue_bins >= 2, grey_bins >= 1, got {hue_bins}, {grey_bins}")
        if not self.min_chroma >= 0:
            raise ValueError(f"min_chroma must be >= 0, got {min_chroma}")
        if not 0 < self.cap <= 1:
            raise ValueError(f"cap must be in (0, 1], got {cap}")
        if not self.power > 0:
            raise ValueError(f"power must be > 0, got {power}")
        self.name = (
            f"hue_hist_v1_{self.hue_bins}+{self.grey_bins}_c{self.min_chroma:g}"
            f"_cap{self.cap:g}_p{self.power:g}"
        )

    @property
    def dim(self) -> int:
        """Feature dimension D = ``hue_bins + grey_bins``."""
        return self.hue_bins + self.grey_bins

    def extract(self, images: np.ndarray) -> np.ndarray:
        """Features ``(N, D) float32`` of crops ``(N, H, W, 3) uint8`` (rows of unit norm).

        Vectorised numpy per crop (one Lab conversion, two ``bincount`` calls).

        Raises
        ------
        ValueError
            If the batch has the wrong shape or dtype, or a crop is all black
            (no object pixel).
        """
        images = check_images(images)
        nh, ng = self.hue_bins, self.grey_bins
        out = np.empty((len(images), nh + ng), np.float32)
        kernel = np.ones((3, 3), np.uint8)
        for i, img in enumerate(images):
            fg = object_pixels(img)
            if not fg.any():
                raise ValueError(f"crop {i} is all black: there is no object in it")
            inner = cv2.erode(fg.astype(np.uint8), kernel).astype(bool)
            if inner.sum() >= 16:
                fg = inner
            lab = cv2.cvtColor(img, cv2.COLOR_RGB2LAB)[fg].astype(np.float32)
            a, b = lab[:, 1] - 128.0, lab[:, 2] - 128.0
            chromatic = np.hypot(a, b) >= self.min_chroma
            pos = (np.arctan2(b[chromatic], a[chromatic]) + np.pi) / (2 * np.pi) * nh - 0.5
            lo = np.floor(pos)
            frac = pos - lo
            lo = lo.astype(np.int64) % nh
            h = np.bincount(lo, weights=1.0 - frac, minlength=nh)
            h += np.bincount((lo + 1) % nh, weights=frac, minlength=nh)
            grey = np.minimum((lab[~chromatic, 0] * ng / 256.0).astype(np.int64), ng - 1)
            h = np.concatenate([h, np.bincount(grey, minlength=ng).astype(np.float64)])
            h = np.minimum(h / h.sum(), self.cap) ** self.power
            out[i] = h / np.linalg.norm(h)
        return out


class ConcatExtractor:
    """Several extractors' unit features, weighted and concatenated (rows of unit norm).

    The cosine distance of two concatenated features is ``sum(w_i^2 d_i) /
    sum(w_i^2)`` over the parts' cosine distances ``d_i``.

    Parameters
    ----------
    parts : sequence of FeatureExtractor
        Each with a ``dim``; none may need the crops' scales.
    weights : sequence of float
        One non-negative weight per part, not all 0.
    """

    def __init__(self, parts, weights) -> None:
        self.parts = list(parts)
        self.weights = np.asarray(weights, dtype=np.float64)
        if not self.parts or self.weights.shape != (len(self.parts),):
            raise ValueError(f"need one weight per part, got {len(self.parts)} parts, {weights}")
        if np.any(self.weights < 0) or not self.weights.any():
            raise ValueError(f"weights must be non-negative, not all 0, got {weights}")
        self.input_size = int(self.parts[0].input_size)
        w = ",".join(f"{x:g}" for x in self.weights)
        self.name = f"concat_v1_w{w}_" + "+".join(p.name for p in self.parts)

    @property
    def dim(self) -> int:
        """Feature dimension D (the parts' dimensions summed)."""
        return int(sum(p.dim for p in self.parts))

    def extract(self, images: np.ndarray) -> np.ndarray:
        """Features ``(N, D) float32`` of crops ``(N, H, W, 3) uint8`` (rows of unit norm)."""
        f = np.concatenate(
            [w * p.extract(images) for w, p in zip(self.weights, self.parts, strict=True)], axis=1
        )
        return l2_normalize(f)
