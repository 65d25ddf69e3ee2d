"""Recordings of simulated task sequences: object crops, labels, task order, features.

A recording is what the recognition benchmark and ablation replay. Saved as
one ``.npz`` with these arrays:

``query_crops (T, S, S, 3) uint8``
    The first view of each task's object (the recognition query), cropped by
    :func:`~.crop.crop_object`.
``view_crops (T, V, S, S, 3) uint8``
    ``V`` views of the object during the task's manipulation (its features are
    added to the object's record after the task).
``labels (T,) int64``
    Ground-truth object of each task, an index into ``object_names``.
``object_names (O,) str``
    Object names.
``task_index (T,) int64``
    Position of each task in the recorded sequence (``0 .. T-1``).
``seed () int64``
    Seed of the task sequence (:func:`lifelong_manip.sim.tasks.paper_protocol`).
``query_scales (T,) float32`` and ``view_scales (T, V) float32``
    Optional: metres per crop pixel of every crop (:func:`~.crop.crop_scale`,
    from the depth image), for descriptors that use the object's metric size.
``extractor () str`` and ``query_features (T, 8, D) float32``, ``view_features (T, V, D) float32``
    Optional: features of the 8 rotations of each query crop and of every view
    crop, with the extractor's ``name`` (recomputed when it does not match).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .crop import rotations
from .features import FeatureExtractor
from .recognizer import N_ROTATIONS

__all__ = ["Recording", "load_recording", "save_recording"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Recording:
    """A recorded task sequence (see the module docstring for the arrays)."""

    query_crops: np.ndarray
    view_crops: np.ndarray
    labels: np.ndarray
    object_names: tuple[str, ...]
    task_index: np.ndarray
    seed: int = 0
    extractor: str = ""
    query_features: np.ndarray | None = None
    view_features: np.ndarray | None = None
    query_scales: np.ndarray | None = None
    view_scales: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = len(self.labels)
        if (self.query_scales is None) != (self.view_scales is None):
            raise ValueError("query_scales and view_scales come together")
        if self.query_scales is not None:
            if self.query_scales.shape != (t,):
                raise ValueError(f"query_scales must be ({t},), got {self.query_scales.shape}")
            if self.view_scales.shape != self.view_crops.shape[:2]:
                raise ValueError(
                    f"view_scales must be {self.view_crops.shape[:2]}, got {self.view_scales.shape}"
                )
        if self.query_crops.ndim != 4 or len(self.query_crops) != t:
            raise ValueError(f"query_crops must be (T={t}, S, S, 3), got {self.query_crops.shape}")
        if self.view_crops.ndim != 5 or len(self.view_crops) != t:
            raise ValueError(f"view_crops must be (T={t}, V, S, S, 3), got {self.view_crops.shape}")
        if self.task_index.shape != (t,):
            raise ValueError(f"task_index must be ({t},), got {self.task_index.shape}")
        if t and (self.labels.min() < 0 or self.labels.max() >= len(self.object_names)):
            raise ValueError("labels must index object_names")

    @property
    def n_tasks(self) -> int:
        """Number of tasks T."""
        return len(self.labels)

    def select_objects(self, names: Sequence[str]) -> Recording:
        """The tasks of the objects ``names`` only, in their recorded order (features kept).

        Raises
        ------
        ValueError
            If a name is not an object of the recording.
        """
        unknown = sorted(set(names) - set(self.object_names))
        if unknown:
            raise ValueError(f"unknown objects {unknown}; the recording has {self.object_names}")
        keep = [o for o, n in enumerate(self.object_names) if n in set(names)]
        remap = np.full(len(self.object_names), -1, np.int64)
        remap[keep] = np.arange(len(keep))
        idx = np.nonzero(np.isin(self.labels, keep))[0]

        def take(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[idx]

        return replace(
            self,
            query_crops=self.query_crops[idx],
            view_crops=self.view_crops[idx],
            labels=remap[self.labels[idx]],
            object_names=tuple(self.object_names[o] for o in keep),
            task_index=np.arange(len(idx), dtype=np.int64),
            query_features=take(self.query_features),
            view_features=take(self.view_features),
            query_scales=take(self.query_scales),
            view_scales=take(self.view_scales),
        )

    def with_features(self, extractor: FeatureExtractor) -> Recording:
        """The recording with the features of ``extractor`` (computed unless stored)."""
        if (
            self.extractor == extractor.name
            and self.query_features is not None
            and self.view_features is not None
        ):
            return self
        t, v = self.view_crops.shape[:2]
        if getattr(extractor, "needs_scale", False) and self.query_scales is None:
            raise ValueError(
                f"extractor {extractor.name} needs the crops' scales (metres per pixel); "
                "this recording has none: render it again"
            )
        if getattr(extractor, "needs_scale", False):
            q = np.stack(
                [
                    extractor.extract(rotations(c, N_ROTATIONS), np.full(N_ROTATIONS, s))
                    for c, s in zip(self.query_crops, self.query_scales, strict=True)
                ]
            )
            views = extractor.extract(
                self.view_crops.reshape(t * v, *self.view_crops.shape[2:]),
                self.view_scales.reshape(t * v),
            )
        else:
            q = np.stack([extractor.extract(rotations(c, N_ROTATIONS)) for c in self.query_crops])
            views = extractor.extract(self.view_crops.reshape(t * v, *self.view_crops.shape[2:]))
        return replace(
            self,
            extractor=extractor.name,
            query_features=q,
            view_features=views.reshape(t, v, -1),
        )


def save_recording(path: str | Path, rec: Recording) -> Path:
    """Write a recording to ``path`` (``.npz``, compressed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {
        "query_crops": rec.query_crops,
        "view_crops": rec.view_crops,
        "labels": rec.labels.astype(np.int64),
        "object_names": np.array(rec.object_names, dtype=str),
        "task_index": rec.task_index.astype(np.int64),
        "seed": np.int64(rec.seed),
        "extractor": np.array(rec.extractor),
    }
    if rec.query_scales is not None and rec.view_scales is not None:
        arrays["query_scales"] = rec.query_scales.astype(np.float32)
        arrays["view_scales"] = rec.view_scales.astype(np.float32)
    if rec.query_features is not None and rec.view_features is not None:
        arrays["query_features"] = rec.query_features.astype(np.float32)
        arrays["view_features"] = rec.view_features.astype(np.float32)
    np.savez_compressed(path, **arrays)
    return path


def load_recording(path: str | Path) -> Recording:
    """Read a recording written by :func:`save_recording`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no recording at {path}")
    with np.load(path, allow_pickle=False) as z:
        missing = {"query_crops", "view_crops", "labels", "object_names"} - set(z.files)
        if missing:
            raise ValueError(f"{path} is not a recognition recording: missing {sorted(missing)}")
        has_f = "query_features" in z.files and "view_features" in z.files
        has_s = "query_scales" in z.files and "view_scales" in z.files
        labels = z["labels"].astype(np.int64)
        return Recording(
            query_crops=z["query_crops"],
            view_crops=z["view_crops"],
            labels=labels,
            object_names=tuple(str(s) for s in z["object_names"]),
            task_index=z["task_index"] if "task_index" in z.files else np.arange(len(labels)),
            seed=int(z["seed"]) if "seed" in z.files else 0,
            extractor=str(z["extractor"]) if "extractor" in z.files else "",
            query_features=z["query_features"] if has_f else None,
            view_features=z["view_features"] if has_f else None,
            query_scales=z["query_scales"] if has_s else None,
            view_scales=z["view_scales"] if has_s else None,
        )
