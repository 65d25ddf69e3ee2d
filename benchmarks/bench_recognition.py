"""Recognition figures: precision/recall over the paper's 55-task protocol, query speed.

Usage: python benchmarks/bench_recognition.py [--seed 0] [--shuffles 30] [--views 8]
       [--cache DIR] [--calibrate]

Data: the paper's 55 tasks (``paper_protocol(seed)``) rendered in the simulator
(``SimWorld(with_robot=False)``); per task the first view is the query and
``--views`` more views (other yaws, sometimes another face) stand in for the
manipulation frames. Masks come from the depth segmentation the robot uses.
Crops and features are cached as a recording ``.npz`` (layout in
``lifelong_manip.recognition.recording``) in ``--cache``; reruns only replay.

- ``precision``, ``recall``: Table II of the paper, at K = 64 and the default
  delta, averaged over ``--shuffles`` random orders of the tasks. A positive is
  a query of an object handled in an earlier task; a true positive is a query
  answered with a record of the right object; precision = TP / queries answered
  with a record; recall = TP / positives. After each task its views' features
  are added to the answered record, or to a new one if judged novel.
- ``table2``: the same over K in {1, 16, 64, 128} x four deltas around the default.
- ``query_ms_10k``: median ms of one query (8 rotations' features, extraction
  excluded) against 10,000 objects x 64 centres (random unit vectors);
  ``memory_mb_10k``: the stacked centres' size; ``rss_delta_mb_10k``: process
  RSS growth while building them. The curve over 1 .. 10,000 objects is printed.
- ``extract_ms``: ms per 128 x 128 crop of the default extractor.
- ``--calibrate``: also calibrate delta on another seed's recording (seed + 1000):
  the delta of largest mean recall with mean precision >= 0.98 (how the default
  delta was chosen; see ``lifelong_manip.recognition.recognizer.DEFAULT_DELTA``).

The last line is one JSON object with these keys.
"""

from __future__ import annotations

import argparse
import json
import logging
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from lifelong_manip.experiments import render_recording
from lifelong_manip.recognition import (
    LabHistogramExtractor,
    Recognizer,
    calibrate_delta,
    default_delta,
    load_recording,
    save_recording,
    score_grid,
)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def recording(seed: int, views: int, cache: Path, extractor) -> object:
    # v3: crops rendered without pybullet's texture mix-up (bodies reused by the world),
    # masks from depth only
    path = cache / f"recognition_v3_seed{seed}_v{views}.npz"
    if path.exists():
        rec = load_recording(path)
    else:
        print(f"rendering the 55 tasks of seed {seed} (1 to 2 min) -> {path}")
        rec = render_recording(seed, views=views)
    rec2 = rec.with_features(extractor)
    if rec2 is not rec or not path.exists():
        save_recording(path, rec2)
    return rec2, path


def speed(
    dim: int, rng: np.random.Generator, delta: float, k: int = 64
) -> tuple[list, float, float]:
    curve = []
    mem = rss = 0.0
    q = rng.normal(size=(8, dim)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for n in (1, 10, 100, 1000, 10000):
        before = _rss_mb()
        c = rng.normal(size=(n * k, dim)).astype(np.float32)
        rec = Recognizer.from_arrays(range(n), c, np.repeat(np.arange(n), k), delta=delta)
        del c
        rss = _rss_mb() - before
        rec.query_features(q)
        times = []
        for _ in range(20 if n < 10000 else 10):
            t = time.perf_counter()
            rec.query_features(q)
            times.append(time.perf_counter() - t)
        ms = 1000 * float(np.median(times))
        mem = rec.nbytes / 2**20
        curve.append({"objects": n, "query_ms": ms, "memory_mb": mem, "rss_delta_mb": rss})
        del rec
    return curve, mem, rss


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shuffles", type=int, default=30)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "lm_recognition")
    ap.add_argument("--calibrate", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)

    ex = LabHistogramExtractor()
    delta = default_delta(ex)
    rec, path = recording(args.seed, args.views, args.cache, ex)
    crops = rec.query_crops[:32]
    t = time.perf_counter()
    ex.extract(crops)
    extract_ms = 1000 * (time.perf_counter() - t) / len(crops)

    result: dict = {"recording": str(path), "delta": delta, "k": 64, "extract_ms": extract_ms}
    if args.calibrate:
        cal, _ = recording(args.seed + 1000, args.views, args.cache, ex)
        d, rows = calibrate_delta(cal, shuffles=args.shuffles, criterion="precision")
        print(f"calibration (seed {args.seed + 1000}):")
        for r in rows:
            print(
                f"  delta {r['delta']:.4f}  precision {r['precision']:.3f}  "
                f"recall {r['recall']:.3f}"
            )
        print(f"  -> delta {d} (largest recall with precision >= 0.98)")
        result["calibrated_delta"] = d
        result["calibration"] = [r for r in rows if r["delta"] == d][0]

    main_row = score_grid(rec, [64], [delta], args.shuffles, args.seed)[0]
    deltas = [round(delta * f, 4) for f in (0.5, 0.75, 1.0, 1.5)]
    table = score_grid(rec, [1, 16, 64, 128], deltas, args.shuffles, args.seed)
    print(f"\nTable II ({rec.n_tasks} tasks, {args.shuffles} shuffles): precision / recall")
    print("K \\ delta " + "".join(f"{d:>14.4f}" for d in deltas))
    for k in (1, 16, 64, 128):
        cells = [r for r in table if r["k"] == k]
        print(f"{k:<10d}" + "".join(f"   {r['precision']:.3f}/{r['recall']:.3f}" for r in cells))

    curve, mem, rss = speed(ex.dim, np.random.default_rng(args.seed), delta)
    print("\nquery speed (8 rotations, extraction excluded), 64 centres per object:")
    for c in curve:
        print(
            f"  {c['objects']:6d} objects  {c['query_ms']:8.3f} ms  "
            f"{c['memory_mb']:8.1f} MB centres  {c['rss_delta_mb']:8.1f} MB RSS"
        )
    print(
        f"\nprecision {main_row['precision']:.3f}  recall {main_row['recall']:.3f} "
        f"(K=64, delta={delta}); extraction {extract_ms:.2f} ms/crop"
    )
    result.update(
        precision=main_row["precision"],
        recall=main_row["recall"],
        table2=table,
        query_ms_10k=curve[-1]["query_ms"],
        memory_mb_10k=mem,
        rss_delta_mb_10k=rss,
        speed_curve=curve,
        shuffles=args.shuffles,
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
