"""Per-object feature sets and their cluster centres (MiniBatchKMeans)."""

from __future__ import annotations

import logging

import numpy as np
from sklearn.cluster import MiniBatchKMeans

from .features import l2_normalize

__all__ = ["ObjectFeatures"]

logger = logging.getLogger(__name__)


class ObjectFeatures:
    """The features of one remembered object and their ``K`` cluster centres.

    Features are added after every task (the crops seen while the object was
    manipulated). While the object has fewer than ``k`` features, its centres
    are the features themselves (``K`` is capped by the number of samples).
    Once it has ``k``, a :class:`sklearn.cluster.MiniBatchKMeans` is fitted on
    all of them, and later batches update it incrementally with
    ``partial_fit``. Centres are returned L2-normalised (cosine distance).

    Parameters
    ----------
    k : int
        Number of cluster centres (64 in the paper).
    seed : int
        ``random_state`` of the clustering: the same seed and the same batches
        give the same centres.
    """

    def __init__(self, k: int = 64, seed: int = 0) -> None:
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        self.k = int(k)
        self.seed = int(seed)
        self._features: list[np.ndarray] = []
        self._kmeans: MiniBatchKMeans | None = None
        self._centers: np.ndarray | None = None

    @property
    def n_samples(self) -> int:
        """Number of features added so far."""
        return sum(len(f) for f in self._features)

    @property
    def features(self) -> np.ndarray:
        """All features added so far, ``(n, D) float32``."""
        if not self._features:
            raise ValueError("no feature has been added yet")
        return np.concatenate(self._features)

    def add(self, features: np.ndarray) -> None:
        """Add one task's features ``(n, D) float32`` and update the centres.

        Raises
        ------
        ValueError
            If ``features`` is not ``(n, D)`` with ``n >= 1``, ``D`` differs from
            earlier batches, or it holds non-finite values.
        """
        f = np.asarray(features, dtype=np.float32)
        if f.ndim != 2 or f.shape[0] == 0:
            raise ValueError(f"features must have shape (n >= 1, D), got {f.shape}")
        if self._features and f.shape[1] != self._features[0].shape[1]:
            raise ValueError(f"features have D={f.shape[1]}, expected {self._features[0].shape[1]}")
        if not np.all(np.isfinite(f)):
            raise ValueError("features must be finite")
        f = l2_normalize(f)
        self._features.append(f)
        n = self.n_samples
        if n < self.k:
            self._centers = np.concatenate(self._features)
        elif self._kmeans is None:
            self._kmeans = MiniBatchKMeans(
                n_clusters=self.k, random_state=self.seed, n_init=1, batch_size=1024, max_iter=20
            )
            self._kmeans.fit(np.concatenate(self._features))
            self._centers = l2_normalize(self._kmeans.cluster_centers_)
        else:
            if len(f) < self.k:  # partial_fit is fine with small batches once initialised
                logger.debug("partial_fit with %d samples for k=%d", len(f), self.k)
            self._kmeans.partial_fit(f)
            self._centers = l2_normalize(self._kmeans.cluster_centers_)

    def centers(self) -> np.ndarray:
        """Cluster centres ``(min(k, n), D) float32``, rows of unit norm.

        Raises
        ------
        ValueError
            If no feature has been added yet.
        """
        if self._centers is None:
            raise ValueError("no feature has been added yet")
        return self._centers.copy()
