"""Replaying recorded task sequences: precision / recall of recognition (Table II).

The protocol, per task in sequence order: the 8 rotations of the task's query
crop are matched against every record's centres
(:meth:`~.recognizer.Recognizer.query_features`); below ``delta`` the nearest
record is the answer, else the object is novel and gets a new record. Then the
features of the task's manipulation views are added to that record (as in the
paper, a missed recognition stores the object a second time, and a wrong one
mixes two objects' features). Each record's true object is the object of the
task that created it.

Definitions (Table II of the paper):

- a *positive* is a query of an object that was handled in an earlier task;
- a *true positive* is a query answered with a record of the right object;
- ``precision = TP / (queries answered with some record)`` (1.0 if none);
- ``recall = TP / positives``.

The paper counts true positives, false negatives (a handled object judged
novel) and false positives (an object answered with another object's record)
over its 55 tasks, and reports Table II's precision / recall from them. Here a
handled object answered with the *wrong* record counts against precision (it is
an answer, not a TP) and against recall (it is a positive, not a TP), so the
recall is at most the paper's TP / (TP + FN).

Both are computed per shuffle of the task order and averaged.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .clustering import ObjectFeatures
from .features import FeatureExtractor
from .recognizer import Recognizer, default_delta
from .recording import Recording, load_recording
from .shape_color import ColorShapeSizeExtractor

__all__ = [
    "SequenceScore",
    "ablate",
    "calibrate_delta",
    "replay_sequence",
    "score_grid",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SequenceScore:
    """Counts of one replayed sequence.

    Attributes
    ----------
    true_positives, answered, positives, queries : int
        Right answers, queries answered with a record, queries of objects seen
        before, all queries.
    n_records : int
        Records at the end (objects stored twice count twice).
    """

    true_positives: int
    answered: int
    positives: int
    queries: int
    n_records: int

    @property
    def precision(self) -> float:
        """TP / answered (1.0 when nothing was answered)."""
        return self.true_positives / self.answered if self.answered else 1.0

    @property
    def recall(self) -> float:
        """TP / positives (1.0 when there is no positive)."""
        return self.true_positives / self.positives if self.positives else 1.0


def replay_sequence(
    query_features: np.ndarray,
    view_features: np.ndarray,
    labels: np.ndarray,
    order: Sequence[int],
    k: int = 64,
    delta: float = 0.15,
    seed: int = 0,
) -> SequenceScore:
    """Replay the tasks in ``order`` and count (see the module docstring).

    Parameters
    ----------
    query_features : (T, R, D) float32
        Features of the R rotations of each task's query crop.
    view_features : (T, V, D) float32
        Features of each task's manipulation views.
    labels : (T,) int
        True object of each task.
    order : sequence of int
        Task order (a permutation of ``range(T)``).
    k : int
        Cluster centres per record.
    delta : float
        Novelty threshold.
    seed : int
        Clustering seed.
    """
    recognizer = Recognizer(extractor=_NoExtractor(), delta=delta)
    records: list[ObjectFeatures] = []
    record_label: list[int] = []
    seen: set[int] = set()
    tp = answered = positives = 0
    for t in order:
        t = int(t)
        label = int(labels[t])
        result = recognizer.query_features(query_features[t])
        if label in seen:
            positives += 1
        if result.object_id is None:
            rid = len(records)
            records.append(ObjectFeatures(k=k, seed=seed + rid))
            record_label.append(label)
        else:
            rid = int(result.object_id)
            answered += 1
            tp += record_label[rid] == label
        records[rid].add(view_features[t])
        recognizer.set_object(rid, records[rid].centers())
        seen.add(label)
    return SequenceScore(tp, answered, positives, len(order), len(records))


class _NoExtractor:
    """Placeholder: replays use stored features only."""

    input_size = 128
    name = "none"

    def extract(self, images: np.ndarray) -> np.ndarray:
        raise RuntimeError("replays use stored features")


def _shuffles(n_tasks: int, shuffles: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.permutation(n_tasks) for _ in range(shuffles)]


def score_grid(
    rec: Recording,
    ks: Sequence[int],
    deltas: Sequence[float],
    shuffles: int = 30,
    seed: int = 0,
) -> list[dict]:
    """Mean precision / recall over ``shuffles`` task orders for every (k, delta).

    Parameters
    ----------
    rec : Recording
        With features (see :meth:`~.recording.Recording.with_features`).
    ks, deltas : sequences
        The grid.
    shuffles : int
        Number of random task orders (the same ones for every cell).
    seed : int
        Seed of the orders and of the clustering.

    Returns
    -------
    list of dict
        ``{"k", "delta", "precision", "recall", "precision_std", "recall_std"}``.
    """
    if rec.query_features is None or rec.view_features is None:
        raise ValueError("the recording has no features: call with_features(extractor) first")
    orders = _shuffles(rec.n_tasks, shuffles, seed)
    rows = []
    for k in ks:
        for delta in deltas:
            scores = [
                replay_sequence(
                    rec.query_features, rec.view_features, rec.labels, o, k, delta, seed
                )
                for o in orders
            ]
            p = np.array([s.precision for s in scores])
            r = np.array([s.recall for s in scores])
            rows.append(
                {
                    "k": int(k),
                    "delta": float(delta),
                    "precision": float(p.mean()),
                    "recall": float(r.mean()),
                    "precision_std": float(p.std()),
                    "recall_std": float(r.std()),
                }
            )
            logger.info("k=%d delta=%.3f: precision %.3f recall %.3f", k, delta, p.mean(), r.mean())
    return rows


def calibrate_delta(
    rec: Recording | Sequence[Recording],
    deltas: Sequence[float] | None = None,
    min_precision: float = 0.98,
    k: int = 64,
    shuffles: int = 30,
    seed: int = 0,
    criterion: str = "precision",
) -> tuple[float, list[dict]]:
    """Choose delta on one calibration recording or several.

    ``criterion="precision"``: the delta of largest mean recall with mean
    precision >= ``min_precision`` (ties: the middle of the plateau). With
    several recordings (e.g. simulated objects and real ones), every one must
    reach ``min_precision`` and the recall is the mean of their mean recalls;
    the rows' ``precision`` is then the lowest of the recordings' and
    ``per_recording`` holds each one's row.
    ``criterion="f1"``: the delta of largest ``2 P R / (P + R)`` of the mean
    precision P and recall R. ``deltas`` default: 0.050 .. 0.120 by 0.005 (the
    range that matters for :class:`~.features.LabHistogramExtractor`).
    ``rec`` must hold features (see :meth:`~.recording.Recording.with_features`).

    Returns
    -------
    delta : float
    rows : list of dict
        The scores of every delta tried (see :func:`score_grid`).

    Raises
    ------
    ValueError
        If no delta reaches ``min_precision`` (``criterion="precision"``) or
        the criterion is unknown.
    """
    if criterion not in ("precision", "f1"):
        raise ValueError(f"criterion must be 'precision' or 'f1', got {criterion!r}")
    if deltas is None:
        deltas = np.round(np.arange(0.05, 0.1201, 0.005), 4)
    recs = [rec] if isinstance(rec, Recording) else list(rec)
    if not recs:
        raise ValueError("no calibration recording")
    grids = [score_grid(r, [k], deltas, shuffles, seed) for r in recs]
    if len(grids) == 1:
        rows = grids[0]
    else:
        rows = [
            {
                "k": int(k),
                "delta": float(cells[0]["delta"]),
                "precision": min(c["precision"] for c in cells),
                "recall": float(np.mean([c["recall"] for c in cells])),
                "per_recording": list(cells),
            }
            for cells in zip(*grids, strict=True)
        ]
    if criterion == "f1":
        f1 = [
            2 * r["precision"] * r["recall"] / max(r["precision"] + r["recall"], 1e-12)
            for r in rows
        ]
        return float(rows[int(np.argmax(f1))]["delta"]), rows
    ok = [r for r in rows if r["precision"] >= min_precision]
    if not ok:
        raise ValueError(f"no delta in the grid reaches precision {min_precision}")
    best = max(r["recall"] for r in ok)
    plateau = [r["delta"] for r in ok if r["recall"] >= best - 1e-9]
    return float(plateau[len(plateau) // 2]), rows


def ablate(
    recording_path: str | Path,
    shuffles: int = 30,
    ks: Sequence[int] = (1, 16, 64, 128),
    deltas: Sequence[float] | None = None,
    extractor: FeatureExtractor | None = None,
    k: int = 64,
    delta: float | None = None,
    seed: int = 0,
) -> dict:
    """Precision / recall of recognition replaying a recording (Table II).

    Parameters
    ----------
    recording_path : str or Path
        A ``.npz`` recording (layout in :mod:`~.recording`).
    shuffles : int
        Random task orders averaged over.
    ks : sequence of int
        Cluster counts of the grid.
    deltas : sequence of float, optional
        Thresholds of the grid (default: 0.5, 0.75, 1 and 1.5 times the
        default delta).
    extractor : FeatureExtractor, optional
        Default :class:`~.shape_color.ColorShapeSizeExtractor`; features stored in
        the recording are used when they come from the same extractor.
    k, delta : optional
        The default operating point (``delta`` default: the extractor's).
    seed : int
        Seed of the orders and the clustering.

    Returns
    -------
    dict
        ``precision``, ``recall`` (at ``k``, ``delta``), ``k``, ``delta``,
        ``shuffles``, ``n_tasks`` and ``table2`` (rows of :func:`score_grid`).
    """
    extractor = extractor or ColorShapeSizeExtractor()
    delta = float(default_delta(extractor) if delta is None else delta)
    if deltas is None:
        deltas = [round(delta * f, 4) for f in (0.5, 0.75, 1.0, 1.5)]
    rec = load_recording(recording_path).with_features(extractor)
    main = score_grid(rec, [k], [delta], shuffles, seed)[0]
    table = score_grid(rec, ks, deltas, shuffles, seed)
    return {
        "precision": main["precision"],
        "recall": main["recall"],
        "k": int(k),
        "delta": delta,
        "shuffles": int(shuffles),
        "n_tasks": rec.n_tasks,
        "table2": table,
    }
