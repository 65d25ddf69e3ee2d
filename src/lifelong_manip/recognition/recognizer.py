"""Recognising a remembered object from one view: 8 rotations, nearest cluster centre."""

from __future__ import annotations

import logging
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np

from .crop import crop_object, rotations
from .features import ColorTextureExtractor, FeatureExtractor, l2_normalize

__all__ = [
    "DEFAULT_DELTA",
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
#: Threshold for :class:`~.features.ColorTextureExtractor` features (whose
#: Hellinger-mapped histograms put views of one object much closer than
#: ResNet50 features do). Calibrated with :func:`~.ablation.calibrate_delta`
#: (``criterion="f1"``, K = 64, 10 shuffles) on a recording of the paper's
#: 55-task protocol with seed 1000 (the benchmark uses seed 0): the delta of
#: best F1 of mean precision and recall. Precision >= 0.98 is reached on that
#: data only at delta ~0.002 (recall ~0.19): the simulated cracker and sugar
#: boxes share blue/white and white panels that colour and texture statistics
#: cannot tell apart. ``benchmarks/bench_recognition.py --calibrate`` reruns it.
DEFAULT_DELTA = 0.03


def default_delta(extractor: FeatureExtractor) -> float:
    """The calibrated novelty threshold for an extractor (the paper's 0.15 for ResNet50)."""
    if isinstance(extractor, ColorTextureExtractor):
        return DEFAULT_DELTA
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

    All centres are kept in one stacked ``(M, D) float32`` array with the
    owner of each row, so a query is one ``(8, D) x (D, M)`` matrix product
    (10,000 objects x 64 centres is a few tens of ms).

    Parameters
    ----------
    extractor : FeatureExtractor, optional
        Default :class:`~.features.ColorTextureExtractor`.
    delta : float, optional
        Novelty threshold on the cosine distance; default
        :func:`default_delta` of the extractor.
    k : int
        Cluster centres per object (used by callers building
        :class:`~.clustering.ObjectFeatures`; kept here for reference).
    crop_size : int, optional
        Side of the query crops (default the extractor's ``input_size``).
    """

    def __init__(
        self,
        extractor: FeatureExtractor | None = None,
        delta: float | None = None,
        k: int = 64,
        crop_size: int | None = None,
    ) -> None:
        self.extractor = extractor if extractor is not None else ColorTextureExtractor()
        self.delta = float(default_delta(self.extractor) if delta is None else delta)
        if not self.delta > 0:
            raise ValueError(f"delta must be > 0, got {self.delta}")
        self.k = int(k)
        self.crop_size = int(crop_size or self.extractor.input_size)
        self._ids: list[Hashable] = []
        self._index: dict[Hashable, int] = {}
        self._centers = np.zeros((0, 0), np.float32)
        self._owner = np.zeros(0, np.int64)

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
            All centres (re-normalised here).
        owner : (M,) int
            Index into ``ids`` of each centre's object.
        **kwargs
            Passed to the constructor.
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
        if len(ids) and len(np.unique(owner)) != len(ids):
            raise ValueError("every id must own at least one centre")
        rec._ids = ids
        rec._index = {i: n for n, i in enumerate(ids)}
        rec._centers = l2_normalize(centers)
        rec._owner = owner
        return rec

    def set_object(self, object_id: Hashable, centers: np.ndarray) -> None:
        """Add an object, or replace its centres ``(k, D) float``."""
        c = l2_normalize(np.asarray(centers, dtype=np.float32))
        if c.ndim != 2 or len(c) == 0:
            raise ValueError(f"centers must have shape (k >= 1, D), got {c.shape}")
        if len(self._centers) and c.shape[1] != self._centers.shape[1]:
            raise ValueError(f"centers have D={c.shape[1]}, expected {self._centers.shape[1]}")
        if object_id in self._index:
            self.remove(object_id)
        self._index[object_id] = len(self._ids)
        self._ids.append(object_id)
        owner = np.full(len(c), self._index[object_id], np.int64)
        base = self._centers if len(self._centers) else np.zeros((0, c.shape[1]), np.float32)
        self._centers = np.concatenate([base, c])
        self._owner = np.concatenate([self._owner, owner])

    def remove(self, object_id: Hashable) -> None:
        """Forget an object."""
        if object_id not in self._index:
            raise KeyError(f"unknown object {object_id!r}")
        n = self._index.pop(object_id)
        keep = self._owner != n
        self._centers = self._centers[keep]
        owner = self._owner[keep]
        self._owner = owner - (owner > n)
        del self._ids[n]
        self._index = {i: j for j, i in enumerate(self._ids)}

    @property
    def object_ids(self) -> list[Hashable]:
        """The remembered objects."""
        return list(self._ids)

    @property
    def n_centers(self) -> int:
        """Number of stacked centres M."""
        return len(self._centers)

    @property
    def nbytes(self) -> int:
        """Memory of the stacked centres and owners (bytes)."""
        return int(self._centers.nbytes + self._owner.nbytes)

    def __len__(self) -> int:
        return len(self._ids)

    def __contains__(self, object_id: Hashable) -> bool:
        return object_id in self._index

    # ------------------------------------------------------------ queries
    def query_features(self, features: np.ndarray) -> RecognitionResult:
        """Recognise from the rotations' features (extraction excluded).

        Parameters
        ----------
        features : (R, D) float
            One feature per rotation of the query crop (R = 8), unit rows.

        Returns
        -------
        RecognitionResult
        """
        f = np.asarray(features, dtype=np.float32)
        if f.ndim != 2 or len(f) == 0:
            raise ValueError(f"features must have shape (R >= 1, D), got {f.shape}")
        if not self._ids:
            return RecognitionResult(None, float("inf"), -1, float("inf"))
        if f.shape[1] != self._centers.shape[1]:
            raise ValueError(f"features have D={f.shape[1]}, expected {self._centers.shape[1]}")
        sim = f @ self._centers.T  # (R, M)
        best_per_centre = sim.max(axis=0)  # (M,)
        m = int(np.argmax(best_per_centre))
        rot = int(np.argmax(sim[:, m]))
        owner = int(self._owner[m])
        dist = float(1.0 - best_per_centre[m])
        others = best_per_centre[self._owner != owner]
        second = float(1.0 - others.max()) if len(others) else float("inf")
        nearest = self._ids[owner]
        found = nearest if dist < self.delta else None
        logger.debug(
            "query: nearest %r at %.4f (rotation %d), next %.4f", nearest, dist, rot, second
        )
        return RecognitionResult(found, dist, rot, second, nearest)

    def query_crop(self, crop: np.ndarray) -> RecognitionResult:
        """Recognise from an object crop ``(S, S, 3) uint8`` (8 rotations, extraction)."""
        return self.query_features(self.extractor.extract(rotations(crop, N_ROTATIONS)))

    def query(self, rgb: np.ndarray, mask: np.ndarray) -> RecognitionResult:
        """Recognise the object in ``rgb (H, W, 3) uint8`` under ``mask (H, W) bool``.

        Raises
        ------
        ValueError
            If the mask is empty, the crop all black, or the shapes are wrong.
        """
        return self.query_crop(crop_object(rgb, mask, size=self.crop_size))
