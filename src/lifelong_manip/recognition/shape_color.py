"""A weight-free descriptor of colour, silhouette and metric size, for real objects.

:class:`ColorShapeSizeExtractor` concatenates weighted unit blocks, so that
the cosine distance of two features is the weighted mean of the blocks'
cosine distances (weights squared, normalised):

1. **colour**: which colours the object has, by default (:func:`default_color`)
   the hue histogram of :class:`~.features.HueHistogramExtractor` (robust to
   the shading of faces lit from different angles) beside a coarse chroma
   histogram of :class:`~.features.LabHistogramExtractor` (saturation);
2. **silhouette**: rotation-invariant measures of the object's mask in the
   crop (by default elongation, solidity and the circularity of its convex
   hull; rectangularity can be added), each encoded by cosines and sines of
   the measure at a few length scales (:func:`_fourier`: the dot product of
   two encodings falls like a Gaussian of the measures' difference) or, with
   ``shape_scales=None``, as a soft one-hot vector over ``[0, 1]``;
3. **size** (from the crops' scales, see :func:`~.crop.crop_scale`, which
   come from the depth image): the logarithm of the object's metric square
   root of area in the view (length and width can be added), encoded the
   same way;
4. **texture** (weight 0 by default): rotation-invariant uniform LBP
   histograms of the grey image inside the object.

All blocks are invariant to the in-plane rotation of the crop, so the
protocol's 8 rotations cost extraction time but do not change what is
recognised; they are kept for the protocol's sake and for extractors that do
depend on the rotation.

Why these blocks: real objects share colours (an orange and orange stacking
cups, an apple and a red bowl, a lemon, a banana and a tennis ball), and what
tells them apart without learned weights is their outline and their size,
which a robot knows from its depth camera. Keypoints (SIFT, ORB) are few on
crops of small, smooth fruit and toys at the camera's distance and match
poorly across viewpoints, and a bag of visual words would need a vocabulary
learned offline and shipped; the blocks here need no data. The silhouette and the size change
with the resting face (a box lying flat or on its side), so they are weighted
below the colour. The candidates' figures are printed by
``benchmarks/bench_recognition.py --objects DIR --compare``.
"""

from __future__ import annotations

import cv2
import numpy as np

from .crop import object_pixels
from .features import (
    _RING,
    _RIU2,
    ConcatExtractor,
    FeatureExtractor,
    HueHistogramExtractor,
    LabHistogramExtractor,
    check_images,
)

__all__ = [
    "EXTENTS",
    "MIN_OBJECT_PIXELS",
    "SILHOUETTE_MEASURES",
    "ColorShapeSizeExtractor",
    "default_color",
]

#: Names of the silhouette measures of :func:`silhouette_measures`, in order.
SILHOUETTE_MEASURES = ("elongation", "solidity", "circularity", "rectangularity")
#: Names of the metric extents of :func:`metric_extents`, in order.
EXTENTS = ("sqrt_area", "length", "width")

#: Fewest object pixels a crop must hold to be described (a smaller blob, resized up
#: to the crop, has no colour statistics, silhouette or texture worth comparing).
MIN_OBJECT_PIXELS = 64


def default_color(input_size: int = 128) -> ConcatExtractor:
    """The default colour block: hue histogram (weight 0.8) and a coarse 5 x 5 chroma one (0.6).

    The hue histogram (:class:`~.features.HueHistogramExtractor`) keeps the
    faces of an object lit differently together; the coarse chroma histogram
    (:class:`~.features.LabHistogramExtractor` with 5 x 5 cells) keeps apart
    objects of the same hues and different saturations (a white-and-blue box
    and a white-and-blue bottle).
    """
    return ConcatExtractor(
        [
            HueHistogramExtractor(input_size=input_size),
            LabHistogramExtractor(input_size, ab_bins=5),
        ],
        weights=(0.8, 0.6),
    )


def _soft(values: np.ndarray, lo: float, hi: float, bins: int, sigma: float) -> np.ndarray:
    """Soft one-hot encodings ``(n, bins)`` (unit rows) of ``values (n,)`` over ``[lo, hi]``."""
    centres = np.linspace(lo, hi, bins)
    e = np.exp(-0.5 * ((np.asarray(values, np.float64)[:, None] - centres) / sigma) ** 2)
    return e / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)


def _fourier(values: np.ndarray, scales: tuple[float, ...]) -> np.ndarray:
    """Unit encodings ``(n, 2 len(scales))`` of ``values (n,)``: ``cos`` and ``sin`` of ``x / s``.

    The dot product of the encodings of ``x`` and ``y`` is the mean over the
    scales ``s`` of ``cos((x - y) / s)``: 1 for equal values, falling like a
    Gaussian of width ``s`` for small differences; the larger scales keep it
    low for large differences, where a single cosine would come back up.
    """
    x = np.asarray(values, np.float64)[:, None] / np.asarray(scales, np.float64)
    return np.concatenate([np.cos(x), np.sin(x)], axis=1) / np.sqrt(len(scales))


def silhouette_measures(fg: np.ndarray) -> np.ndarray:
    """Rotation-invariant measures of a mask, each in ``[0, 1]``.

    Parameters
    ----------
    fg : (H, W) bool
        The object's pixels (at least one).

    Returns
    -------
    (4,) float64
        Elongation (square root of the ratio of the second moments' eigenvalues),
        solidity (area over the convex hull's), circularity of the convex hull
        (``4 pi A / P^2``) and rectangularity (area over the minimum-area
        rectangle's).
    """
    m = fg.astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    points = np.concatenate(contours)
    area = float(m.sum())
    hull = cv2.convexHull(points)
    hull_area = max(cv2.contourArea(hull), 1.0)
    mo = cv2.moments(m, binaryImage=True)
    mu20, mu02, mu11 = (mo[k] / mo["m00"] for k in ("mu20", "mu02", "mu11"))
    half = np.hypot((mu20 - mu02) / 2.0, mu11)
    l1 = (mu20 + mu02) / 2.0 + half
    l2 = max((mu20 + mu02) / 2.0 - half, 0.0)
    elongation = np.sqrt(l2 / l1) if l1 > 0 else 1.0
    perimeter = cv2.arcLength(hull, True)
    circularity = 4.0 * np.pi * hull_area / max(perimeter**2, 1e-9)
    w, h = cv2.minAreaRect(points)[1]
    rectangularity = area / max(w * h, 1.0)
    return np.clip([elongation, area / hull_area, circularity, rectangularity], 0.0, 1.0)


def metric_extents(fg: np.ndarray, scale: float) -> np.ndarray:
    """The object's size in the view: ``(sqrt(area), length, width)`` in metres, ``(3,)``.

    Length and width are four standard deviations of the mask's pixels along
    its principal axes (the full extent of a uniform rectangle or disc is
    about 3.5 to 4 of them), times ``scale`` (metres per crop pixel).
    """
    m = fg.astype(np.uint8)
    mo = cv2.moments(m, binaryImage=True)
    mu20, mu02, mu11 = (mo[k] / mo["m00"] for k in ("mu20", "mu02", "mu11"))
    half = np.hypot((mu20 - mu02) / 2.0, mu11)
    l1 = (mu20 + mu02) / 2.0 + half
    l2 = max((mu20 + mu02) / 2.0 - half, 0.25)
    return scale * np.array([np.sqrt(mo["m00"]), 4.0 * np.sqrt(l1), 4.0 * np.sqrt(l2)])


class ColorShapeSizeExtractor:
    """Colour, silhouette and metric-size descriptor (see the module docstring).

    Parameters
    ----------
    weights : (4,) float
        Weights of the colour, silhouette, size and texture blocks; the cosine
        distance of two features is ``sum(w_i^2 d_i) / sum(w_i^2)`` over the
        blocks' cosine distances ``d_i``.
    color : FeatureExtractor, optional
        The colour block: any extractor with a ``dim`` (default
        :func:`default_color`).
    shape_bins, shape_sigma : int, float
        Soft bins of each silhouette measure over ``[0, 1]`` and their width.
    size_range : (float, float)
        Range in metres of the size block's bins (log-spaced).
    size_bins, size_sigma : int, float
        Soft bins of each log extent and their width (in natural log units:
        0.2 is about 20 %).
    shape_scales, size_scales : tuple of float, optional
        When given, the measures (resp. log extents) are encoded by cosines and
        sines at these length scales instead of soft bins (2 dimensions per
        scale instead of ``shape_bins`` / ``size_bins``; see :func:`_fourier`).
    input_size : int
        Side of the crops it is made for.
    needs_scale : bool
        Require the crops' scales (metres per pixel) at extraction; set
        automatically to ``weights[2] > 0``.

    Notes
    -----
    Its novelty threshold is :data:`~.recognizer.SHAPE_SIZE_DELTA` for the
    default parameters (calibrated, see there). The default feature has
    D = 67 (colour 27 + 24, silhouette 12, size 4).
    """

    def __init__(
        self,
        weights: tuple[float, float, float, float] = (1.0, 0.6, 0.8, 0.0),
        color: FeatureExtractor | None = None,
        shape_bins: int = 10,
        shape_sigma: float = 0.07,
        size_range: tuple[float, float] = (0.01, 0.5),
        size_bins: int = 24,
        size_sigma: float = 0.2,
        input_size: int = 128,
        silhouette: tuple[str, ...] = ("elongation", "solidity", "circularity"),
        extents: tuple[str, ...] = ("sqrt_area",),
        shape_scales: tuple[float, ...] | None = (0.08, 0.3),
        size_scales: tuple[float, ...] | None = (0.2, 1.0),
    ) -> None:
        self.weights = np.asarray(weights, dtype=np.float64)
        if self.weights.shape != (4,) or np.any(self.weights < 0) or not self.weights.any():
            raise ValueError(f"weights must be 4 non-negative numbers, not all 0, got {weights}")
        self.color = color if color is not None else default_color(input_size)
        self.shape_bins, self.shape_sigma = int(shape_bins), float(shape_sigma)
        self.size_range = (float(size_range[0]), float(size_range[1]))
        self.size_bins, self.size_sigma = int(size_bins), float(size_sigma)
        if not 0 < self.size_range[0] < self.size_range[1]:
            raise ValueError(f"size_range must satisfy 0 < lo < hi, got {size_range}")
        if self.shape_bins < 2 or self.size_bins < 2:
            raise ValueError("shape_bins and size_bins must be >= 2")
        if not (self.shape_sigma > 0 and self.size_sigma > 0):
            raise ValueError("shape_sigma and size_sigma must be > 0")
        self.input_size = int(input_size)
        bad = [m for m in silhouette if m not in SILHOUETTE_MEASURES] + [
            e for e in extents if e not in EXTENTS
        ]
        if bad or not silhouette or not extents:
            raise ValueError(
                f"silhouette must name some of {SILHOUETTE_MEASURES} and extents some of "
                f"{EXTENTS}, got {silhouette} and {extents}"
            )
        for scales in (shape_scales, size_scales):
            if scales is not None and (not scales or any(not x > 0 for x in scales)):
                raise ValueError(f"scales must be positive numbers, got {scales}")
        self.shape_scales = None if shape_scales is None else tuple(map(float, shape_scales))
        self.size_scales = None if size_scales is None else tuple(map(float, size_scales))
        self._measures = [SILHOUETTE_MEASURES.index(m) for m in silhouette]
        self._extents = [EXTENTS.index(e) for e in extents]
        self.needs_scale = bool(self.weights[2] > 0)
        w = ",".join(f"{x:g}" for x in self.weights)
        sil = "".join(m[0] for m in silhouette)
        ext = "".join(e[0] for e in extents)
        if self.shape_scales is None:
            shape_code = f"{self.shape_bins}x{self.shape_sigma:g}"
            shape_dim = self.shape_bins
        else:
            shape_code = "f" + ",".join(f"{x:g}" for x in self.shape_scales)
            shape_dim = 2 * len(self.shape_scales)
        if self.size_scales is None:
            lo, hi = self.size_range
            size_code = f"{lo:g}-{hi:g}x{self.size_bins}x{self.size_sigma:g}"
            size_dim = self.size_bins
        else:
            size_code = "f" + ",".join(f"{x:g}" for x in self.size_scales)
            size_dim = 2 * len(self.size_scales)
        self.name = (
            f"color_shape_size_v1_w{w}_{self.color.name}_s{sil}{shape_code}_z{ext}{size_code}"
        )
        self._dims = (
            self.color.dim,
            len(self._measures) * shape_dim,
            len(self._extents) * size_dim,
            20,
        )

    @property
    def dim(self) -> int:
        """Feature dimension D (blocks of weight 0 are left out)."""
        return int(sum(d for d, w in zip(self._dims, self.weights, strict=True) if w > 0))

    def blocks(self, images: np.ndarray, scales: np.ndarray | None = None) -> list[np.ndarray]:
        """The four unit blocks ``[(N, D_i) float32]`` before weighting.

        The size block is all zeros without ``scales``, the texture block when
        its weight is 0 (not computed).

        Raises
        ------
        ValueError
            As :meth:`extract`.
        """
        images = check_images(images)
        n = len(images)
        if scales is not None:
            scales = np.asarray(scales, dtype=np.float64).reshape(-1)
            if scales.shape != (n,):
                raise ValueError(f"scales must have shape ({n},), got {scales.shape}")
            if not np.all(np.isfinite(scales) & (scales > 0)):
                raise ValueError("scales must be finite and > 0 (metres per crop pixel)")
        elif self.needs_scale:
            raise ValueError(
                f"extractor {self.name} needs the crops' scales (metres per pixel, from the "
                "depth image: see crop_scale), got none"
            )
        fgs = [object_pixels(img) for img in images]
        for i, fg in enumerate(fgs):
            count = int(fg.sum())
            if count == 0:
                raise ValueError(f"crop {i} is all black: there is no object in it")
            if count < MIN_OBJECT_PIXELS:
                raise ValueError(
                    f"crop {i} holds {count} object pixels, expected at least "
                    f"{MIN_OBJECT_PIXELS}: too small to describe"
                )
        color = self.color.extract(images)
        shape = np.stack([silhouette_measures(fg) for fg in fgs])
        sb, ss = self.shape_bins, self.shape_sigma
        shape_block = np.concatenate(
            [
                _soft(shape[:, j], 0.0, 1.0, sb, ss)
                if self.shape_scales is None
                else _fourier(shape[:, j], self.shape_scales)
                for j in self._measures
            ],
            axis=1,
        ) / np.sqrt(len(self._measures))
        size_block = np.zeros((n, self._dims[2]))
        if scales is not None:
            ext = np.log(
                np.stack([metric_extents(fg, s) for fg, s in zip(fgs, scales, strict=True)])
            )
            lo, hi = np.log(self.size_range[0]), np.log(self.size_range[1])
            size_block = np.concatenate(
                [
                    _soft(ext[:, j], lo, hi, self.size_bins, self.size_sigma)
                    if self.size_scales is None
                    else _fourier(ext[:, j], self.size_scales)
                    for j in self._extents
                ],
                axis=1,
            ) / np.sqrt(len(self._extents))
        texture = np.zeros((n, self._dims[3]))
        if self.weights[3] > 0:
            texture = np.stack([_lbp(img, fg) for img, fg in zip(images, fgs, strict=True)])
        return [b.astype(np.float32) for b in (color, shape_block, size_block, texture)]

    def combine(self, blocks: list[np.ndarray]) -> np.ndarray:
        """Weighted concatenation ``(N, D) float32`` of :meth:`blocks`, rows of unit norm."""
        parts = [w * b for w, b in zip(self.weights, blocks, strict=True) if w > 0]
        f = np.concatenate(parts, axis=1)
        return (f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)).astype(np.float32)

    def extract(self, images: np.ndarray, scales: np.ndarray | None = None) -> np.ndarray:
        """Features ``(N, D) float32`` (rows of unit norm) of crops ``(N, H, W, 3) uint8``.

        Parameters
        ----------
        images : (N, H, W, 3) uint8
            Crops of :func:`~.crop.crop_object` (black background).
        scales : (N,) float, optional
            Metres per crop pixel of each crop (:func:`~.crop.crop_scale`);
            required when the size block's weight is not 0.

        Raises
        ------
        ValueError
            If the batch has the wrong shape or dtype, a crop is all black or
            holds fewer than :data:`MIN_OBJECT_PIXELS` object pixels, or the
            scales are missing (size weight > 0), of the wrong shape or not
            positive.
        """
        return self.combine(self.blocks(images, scales))


def _lbp(img: np.ndarray, fg: np.ndarray) -> np.ndarray:
    """Hellinger-mapped riu2 LBP histograms (radii 1 and 2) inside the object, ``(20,)``."""
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.int16)
    inner = cv2.erode(fg.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    if inner.sum() < 16:
        inner = fg
    h, w = grey.shape
    hists = []
    for r in (1, 2):
        padded = np.pad(grey, r, mode="edge")
        centre = padded[r : r + h, r : r + w]
        code = np.zeros((h, w), np.int32)
        for bit, (dy, dx) in enumerate(_RING):
            nb = padded[r + r * dy : r + r * dy + h, r + r * dx : r + r * dx + w]
            code |= (nb >= centre + 3).astype(np.int32) << bit
        hist = np.bincount(_RIU2[code[inner]], minlength=10).astype(np.float64)
        hists.append(np.sqrt(hist / hist.sum()))
    return np.concatenate(hists) / np.sqrt(2.0)
