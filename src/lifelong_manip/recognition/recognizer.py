"""Recognising a remembered object from one view: 8 rotations, nearest cluster centre."""

from __future__ import annotations

import logging
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np

from .crop import crop_object, crop_scale, rotations
from .features import (
    ColorTextureExtractor,
    FeatureExtractor,
    LabHistogramExtractor,
    l2_normalize,
)
from .shape_color import ColorShapeSizeExtractor

__all__ = [
    "COLOR_TEXTURE_DELTA",
    "DEFAULT_DELTA",
    "LAB_HISTOGRAM_DELTA",
    "MIN_MASK_PIXELS",
    "SHAPE_SIZE_DELTA",
    "RESNET_DELTA",
    "N_ROTATIONS",
    "RecognitionResult",
    "Recognizer",
    "default_delta",
]

logger = logging.getLogger(__name__)

#: Rotations of the query crop (45 degree steps), as in the paper.
N_ROTATIONS = 8
#: The paper's threshold on the cosine distance of ResNet50 (ImageNet) features.
RESNET_DELTA = 0.15
#: Threshold for :class:`~.features.LabHistogramExtractor` features (the previous default).
#: Calibrated with :func:`~.ablation.calibrate_delta` (``criterion="precision"``:
#: the delta of largest mean recall whose mean precision is >= 0.98; K = 64,
#: 30 shuffles, deltas 0.050 .. 0.120 by 0.005) on a recording of the paper's
#: 55-task protocol with seed 1000, *not* the benchmark's seed 0, so that the
#: benchmark's figures are not fitted to its own data. There: precision 0.990,
#: recall 0.962 at 0.08; at 0.09 precision falls to 0.976 (a cracker box
#: query showing its cream back and blue side matched to the sugar box's
#: record, or a bleach bottle query to the sugar box's: blue and white
#: prints, which then merge).
#: ``benchmarks/bench_recognition.py --calibrate`` reruns it.
LAB_HISTOGRAM_DELTA = 0.08
#: Threshold for the default :class:`~.shape_color.ColorShapeSizeExtractor` features
#: (its default parameters). Calibrated with :func:`~.ablation.calibrate_delta`
#: (``criterion="precision"``: the delta of largest mean recall whose mean precision
#: is >= 0.98 on every calibration recording; K = 64, 30 shuffles, deltas 0.02 ..
#: 0.12 by 0.01) on two recordings: the built-in objects' 55 tasks of seed 1000 and
#: the calibrating half of the real objects of ``../shared/ycb-dev`` (by sorted
#: name, even positions; 3 tasks each, seed 0), not on the objects or the seed the
#: benchmark reports. ``benchmarks/bench_recognition.py --objects DIR --calibrate``
#: reruns it.
SHAPE_SIZE_DELTA = 0.07
#: Threshold of the default extractor.
DEFAULT_DELTA = SHAPE_SIZE_DELTA
#: Threshold of the earlier :class:`~.features.ColorTextureExtractor`
#: (calibrated on a recording whose crops had texture mix-ups, see
#: :mod:`lifelong_manip.experiments.recognition`).
COLOR_TEXTURE_DELTA = 0.03


#: Fewest pixels an object mask must have to be recognised (a smaller blob, cropped and
#: resized to the crop's side, holds nothing to recognise).
MIN_MASK_PIXELS = 50


def default_delta(extractor: FeatureExtractor) -> float:
    """The calibrated novelty threshold for an extractor (the paper's 0.15 for ResNet50)."""
    if isinstance(extractor, ColorShapeSizeExtractor):
        return SHAPE_SIZE_DELTA
    if isinstance(extractor, LabHistogramExtractor):
        return LAB_HISTOGRAM_DELTA
    if isinstance(extractor, ColorTextureExtractor):
        return COLOR_TEXTURE_DELTA
    return RESNET_DELTA


@dataclass(frozen=True)
class RecognitionResult:
    """The answer to one query.

    Attributes
    ----------
    object_id : hashable or None
        The nearest remembered object, or None if the object is novel (nearest
        distance >= delta, or nothing remembered).
    distance : float
        Cosine distance of the nearest centre over all rotations (inf if
        nothing is remembered).
    rotation_index : int
        Which rotation of the query gave it (``i * 45`` degrees; -1 if none).
    second_best_distance : float
        Nearest distance to any *other* object (inf if there is none).
    nearest_id : hashable or None
        The nearest object whatever the threshold.
    """

    object_id: Hashable | None
    distance: float
    rotation_index: int
    second_best_distance: float
    nearest_id: Hashable | None = None

    @property
    def is_novel(self) -> bool:
        """True if no remembered object is near enough."""
        return self.object_id is None


class Recognizer:
    """Remembered objects' cluster centres and the nearest-neighbour query.

    All centres are kept in one stacked, C-contiguous ``(M, D) float32`` array,
    each object's rows contiguous (object ``o`` owns rows ``starts[o] ..
    starts[o] + counts[o] - 1``). A query is exhaustive and exact: one BLAS
    product ``(R, D) x (D, m)`` per block of ``m`` centres (blocks keep the
    ``(R, m)`` similarities in cache), the maximum over the R rotations per
    centre, then the maximum per object with one ``np.maximum.reduceat`` over
    the contiguous rows; no Python loop over objects. Its cost is reading the
    ``M x D x 4`` bytes of centres once (10,000 objects x 64 centres x D
    floats), so it grows with the extractor's dimension D.

    Parameters
    ----------
    extractor : FeatureExtractor, optional
        Default :class:`~.shape_color.ColorShapeSizeExtractor` (which needs
        the depth image at :meth:`query`).
    delta : float, optional
        Novelty threshold on the cosine distance; default
        :func:`default_delta` of the extractor.
    crop_size : int, optional
        Side of the query crops (default the extractor's ``input_size``).
    """

    #: Centres per block of the query's matrix product.
    block = 32768

    def __init__(
        self,
        extractor: FeatureExtractor | None = None,
        delta: float | None = None,
        crop_size: int | None = None,
    ) -> None:
        self.extractor = extractor if extractor is not None else ColorShapeSizeExtractor()
        self.delta = float(default_delta(self.extractor) if delta is None else delta)
        if not self.delta > 0:
            raise ValueError(f"delta must be > 0, got {self.delta}")
        self.crop_size = int(crop_size or self.extractor.input_size)
        self._ids: list[Hashable] = []
        self._index: dict[Hashable, int] = {}
        self._centers = np.zeros((0, 0), np.float32)
        self._counts = np.zeros(0, np.int64)
        self._starts = np.zeros(0, np.int64)

    # ------------------------------------------------------------ building
    @classmethod
    def from_arrays(
        cls,
        ids: Sequence[Hashable],
        centers: np.ndarray,
        owner: np.ndarray,
        **kwargs,
    ) -> Recognizer:
        """Build from stacked centres.

        Parameters
        ----------
        ids : sequence of hashable, length O
            The objects' ids.
        centers : (M, D) float
            All centres (re-normalised here; rows are regrouped by owner).
        owner : (M,) int
            Index into ``ids`` of each centre's object.
        **kwargs
            Passed to the constructor.

        Raises
        ------
        ValueError
            If the shapes disagree, ids repeat, ``owner`` does not index
            ``ids``, an id owns no centre, or a centre is not finite.
        """
        rec = cls(**kwargs)
        centers = np.asarray(centers, dtype=np.float32)
        owner = np.asarray(owner, dtype=np.int64)
        if centers.ndim != 2 or owner.shape != (len(centers),):
            raise ValueError(
                f"need centers (M, D) and owner (M,), got {centers.shape}, {owner.shape}"
            )
        ids = list(ids)
        if len(set(ids)) != len(ids):
            raise ValueError("ids must be unique")
        if len(owner) and (owner.min() < 0 or owner.max() >= len(ids)):
            raise ValueError(f"owner must index ids (0 <= owner < {len(ids)})")
        counts = np.bincount(owner, minlength=len(ids)).astype(np.int64)
        if len(ids) and np.any(counts == 0):
            raise ValueError("every id must own at least one centre")
        if not np.all(np.isfinite(centers)):
            raise ValueError("centers must be finite")
        if len(owner) > 1 and np.any(np.diff(owner) < 0):
            order = np.argsort(owner, kind="stable")
            centers = centers[order]
        rec._ids = ids
        rec._index = {i: n for n, i in enumerate(ids)}
        rec._centers = np.ascontiguousarray(l2_normalize(centers))
        rec._set_counts(counts)
        return rec

    @classmethod
    def from_memory(cls, memory, **kwargs) -> Recognizer:
        """Build from every object of an object memory (its ids and cluster centres).

        Parameters
        ----------
        memory : lifelong_manip.memory.ObjectMemory
            Opened with ``descriptor`` (and ``feature_dim``) of this
            recognizer's extractor, or holding a descriptor record.
        **kwargs
            Passed to the constructor (``extractor``, ``delta``, ...).

        Raises
        ------
        ValueError
            If the memory records another descriptor or none while it holds
            objects, or its centres have another dimension than the
            extractor's features (the memory is not read further).
        """
        rec = cls(**kwargs)
        stored = memory.descriptor
        if len(memory) and stored != rec.descriptor:
            raise ValueError(
                f"the memory's features come from descriptor {stored!r}, expected "
                f"{rec.descriptor!r}: refused, they would be misread"
            )
        ids, centers, owner = memory.all_centers()
        dim = getattr(rec.extractor, "dim", None)
        if len(ids) and dim is not None and centers.shape[1] != dim:
            raise ValueError(
                f"the memory's centres have D={centers.shape[1]}, expected D={dim} "
                f"(descriptor {rec.descriptor!r})"
            )
        if not len(ids):
            return rec
        return cls.from_arrays(ids, centers, owner, **kwargs)

    def _set_counts(self, counts: np.ndarray) -> None:
        self._counts = np.asarray(counts, np.int64)
        self._starts = np.concatenate([[0], np.cumsum(self._counts)[:-1]]).astype(np.int64)

    def set_object(self, object_id: Hashable, centers: np.ndarray) -> None:
        """Add an object, or replace its centres ``(k, D) float``.

        Raises
        ------
        ValueError
            If ``centers`` is not ``(k >= 1, D)``, ``D`` differs from the stored
            centres', or it is not finite.
        """
        c = np.asarray(centers, dtype=np.float32)
        if c.ndim != 2 or len(c) == 0:
            raise ValueError(f"centers must have shape (k >= 1, D), got {c.shape}")
        if len(self._centers) and c.shape[1] != self._centers.shape[1]:
            raise ValueError(f"centers have D={c.shape[1]}, expected {self._centers.shape[1]}")
        if not np.all(np.isfinite(c)):
            raise ValueError("centers must be finite")
        c = l2_normalize(c)
        if object_id in self._index:
            self.remove(object_id)
        self._index[object_id] = len(self._ids)
        self._ids.append(object_id)
        base = self._centers if len(self._centers) else np.zeros((0, c.shape[1]), np.float32)
        self._centers = np.ascontiguousarray(np.concatenate([base, c]))
        self._set_counts(np.append(self._counts, len(c)))

    def remove(self, object_id: Hashable) -> None:
        """Forget an object.

        Raises
        ------
        KeyError
            If the object is unknown.
        """
        n = self._position(object_id)
        del self._index[object_id]
        s, c = int(self._starts[n]), int(self._counts[n])
        self._centers = np.ascontiguousarray(
            np.concatenate([self._centers[:s], self._centers[s + c :]])
        )
        self._set_counts(np.delete(self._counts, n))
        del self._ids[n]
        self._index = {i: j for j, i in enumerate(self._ids)}

    def _position(self, object_id: Hashable) -> int:
        """Row of ``object_id`` in the stacked centres' index; ``KeyError`` if unknown."""
        if object_id not in self._index:
            raise KeyError(f"unknown object {object_id!r}")
        return self._index[object_id]

    @property
    def object_ids(self) -> list[Hashable]:
        """The remembered objects."""
        return list(self._ids)

    @property
    def n_centers(self) -> int:
        """Number of stacked centres M."""
        return len(self._centers)

    def centers_of(self, object_id: Hashable) -> np.ndarray:
        """The stored (unit) centres ``(k, D) float32`` of an object (a copy).

        Raises
        ------
        KeyError
            If the object is unknown.
        """
        n = self._position(object_id)
        s = int(self._starts[n])
        return self._centers[s : s + int(self._counts[n])].copy()

    @property
    def nbytes(self) -> int:
        """Memory of the stacked centres and the per-object arrays (bytes)."""
        return int(self._centers.nbytes + self._counts.nbytes + self._starts.nbytes)

    def __len__(self) -> int:
        return len(self._ids)

    def __contains__(self, object_id: Hashable) -> bool:
        return object_id in self._index

    # ------------------------------------------------------------ queries
    def _similarities(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Checked query features ``(R, D)`` and the best similarity per centre ``(m,)``.

        None when nothing is remembered.
        """
        f = np.asarray(features, dtype=np.float32)
        if f.ndim != 2 or len(f) == 0:
            raise ValueError(f"features must have shape (R >= 1, D), got {f.shape}")
        if not np.all(np.isfinite(f)):
            raise ValueError("features must be finite")
        if not self._ids:
            return None
        if f.shape[1] != self._centers.shape[1]:
            raise ValueError(f"features have D={f.shape[1]}, expected {self._centers.shape[1]}")
        f = np.ascontiguousarray(f)
        m_total, b = len(self._centers), self.block
        best = np.empty(m_total, np.float32)  # best similarity over the rotations per centre
        for s in range(0, m_total, b):
            sim = f @ self._centers[s : s + b].T  # (R, m), one BLAS call
            np.max(sim, axis=0, out=best[s : s + b])
        return f, best

    def query_features(self, features: np.ndarray) -> RecognitionResult:
        """Recognise from the rotations' features (extraction excluded).

        Parameters
        ----------
        features : (R, D) float
            One feature per rotation of the query crop (R = 8), unit rows.

        Returns
        -------
        RecognitionResult

        Raises
        ------
        ValueError
            If ``features`` is not ``(R >= 1, D)`` with the stored ``D``, or
            not finite.
        """
        checked = self._similarities(features)
        if checked is None:
            return RecognitionResult(None, float("inf"), -1, float("inf"))
        f, best = checked
        per_object = np.maximum.reduceat(best, self._starts)  # (O,)
        owner = int(np.argmax(per_object))
        sim_best = float(per_object[owner])
        if len(per_object) > 1:
            per_object[owner] = -np.inf
            second = float(1.0 - per_object.max())
        else:
            second = float("inf")
        start = int(self._starts[owner])
        m = start + int(np.argmax(best[start : start + int(self._counts[owner])]))
        rot = int(np.argmax(f @ self._centers[m]))
        dist = float(1.0 - sim_best)
        nearest = self._ids[owner]
        found = nearest if dist < self.delta else None
        logger.debug(
            "query: nearest %r at %.4f (rotation %d), next %.4f", nearest, dist, rot, second
        )
        return RecognitionResult(found, dist, rot, second, nearest)

    def nearest_objects(self, features: np.ndarray, k: int = 2) -> list[tuple[Hashable, float]]:
        """The ``k`` remembered objects nearest to a query, nearest first, whatever ``delta``.

        Parameters
        ----------
        features : (R, D) float
            As for :meth:`query_features`.
        k : int
            How many objects (fewer when fewer are remembered).

        Returns
        -------
        list of (object_id, distance)
            The cosine distance of each object's nearest centre over all rotations.

        Raises
        ------
        ValueError
            As :meth:`query_features`, or for ``k < 1``.
        """
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        checked = self._similarities(features)
        if checked is None:
            return []
        per_object = np.maximum.reduceat(checked[1], self._starts)  # (O,)
        order = np.argsort(-per_object, kind="stable")[:k]
        return [(self._ids[i], float(1.0 - per_object[i])) for i in order]

    @property
    def descriptor(self) -> str:
        """Name of the extractor (what an :class:`~lifelong_manip.memory.ObjectMemory` records)."""
        return str(self.extractor.name)

    def features_of(self, crops: np.ndarray, scales: np.ndarray | None = None) -> np.ndarray:
        """Features ``(N, D) float32`` of crops ``(N, S, S, 3) uint8`` (``scales (N,)`` if needed).

        Raises
        ------
        ValueError
            If the extractor needs the crops' scales and none are given, or a
            crop is empty or too small (see the extractor).
        """
        if getattr(self.extractor, "needs_scale", False):
            if scales is None:
                raise ValueError(
                    f"descriptor {self.descriptor} needs the crops' scales (metres per pixel, "
                    "from the depth image: see crop_scale), got none"
                )
            return self.extractor.extract(crops, scales)
        return self.extractor.extract(crops)

    def query_crop(self, crop: np.ndarray, scale: float | None = None) -> RecognitionResult:
        """Recognise from an object crop ``(S, S, 3) uint8`` (8 rotations, extraction).

        ``scale`` (metres per crop pixel, :func:`~.crop.crop_scale`) is
        required by extractors that use the object's size.
        """
        views = rotations(crop, N_ROTATIONS)
        scales = None if scale is None else np.full(N_ROTATIONS, float(scale))
        return self.query_features(self.features_of(views, scales))

    def query(
        self,
        rgb: np.ndarray,
        mask: np.ndarray,
        depth: np.ndarray | None = None,
        fx: float | None = None,
    ) -> RecognitionResult:
        """Recognise the object in ``rgb (H, W, 3) uint8`` under ``mask (H, W) bool``.

        Parameters
        ----------
        rgb : (H, W, 3) uint8
            Colour image.
        mask : (H, W) bool
            The object's pixels (the depth segmentation's).
        depth : (H, W) float32, optional
            Depth in metres (0 = invalid); with ``fx``, required by extractors
            that use the object's metric size.
        fx : float, optional
            Focal length in pixels.

        Raises
        ------
        ValueError
            If the mask is empty or has fewer than :data:`MIN_MASK_PIXELS`
            pixels, the crop is all black, the shapes are wrong, or the
            extractor needs depth and ``depth`` / ``fx`` are missing.
        """
        m = np.asarray(mask)
        count = int(np.count_nonzero(m)) if m.ndim == 2 else -1
        if 0 < count < MIN_MASK_PIXELS:
            raise ValueError(
                f"the object mask has {count} pixels, expected at least {MIN_MASK_PIXELS}: "
                "too small to recognise"
            )
        crop = crop_object(rgb, mask, size=self.crop_size)
        scale = None
        if getattr(self.extractor, "needs_scale", False):
            if depth is None or fx is None:
                raise ValueError(
                    f"descriptor {self.descriptor} uses the object's metric size: pass the "
                    "depth image and the focal length fx, got "
                    f"depth={'given' if depth is not None else None}, fx={fx}"
                )
            scale = crop_scale(mask, depth, fx, size=self.crop_size)
        return self.query_crop(crop, scale)
