"""Recognition figures: precision/recall on simulated and real objects, query and extraction speed.

Usage: python benchmarks/bench_recognition.py [--objects DIR] [--seed 0] [--shuffles 30]
       [--views 8] [--tasks-per-object 3] [--cache DIR] [--calibrate] [--compare]

Data, recorded in the simulator (``SimWorld(with_robot=False)``), masks from the
depth segmentation the robot uses, crops' scales from the depth image:

- the built-in objects: the paper's 55 tasks (``paper_protocol(seed)``);
- with ``--objects DIR``: every object folder in ``DIR`` (any number; YCB
  ``google_16k`` folders work), ``--tasks-per-object`` tasks each (random face,
  yaw and position). The objects are split in two halves by name (sorted; even
  positions calibrate, odd ones report): ``real_precision`` / ``real_recall``
  are measured on the reporting half only.

Per task the first view is the query and ``--views`` more views (other yaws,
sometimes another face) stand in for the manipulation frames. Crops, scales and
features are cached as recording ``.npz`` files (layout in
``lifelong_manip.recognition.recording``) in ``--cache``; reruns only replay.

- ``precision``, ``recall``: Table II of the paper on the built-in objects, at
  K = 64 and the default extractor's shipped delta, averaged over ``--shuffles``
  random task orders. A positive is a query of an object handled in an earlier
  task; a true positive is a query answered with a record of the right object;
  precision = TP / queries answered with a record; recall = TP / positives.
  After each task its views' features are added to the answered record, or to
  a new one if judged novel.
- ``real_precision``, ``real_recall``, ``real_objects``: the same on the
  reporting half of ``--objects`` (null without it).
- ``table2``: K in {1, 16, 64, 128} x four deltas around the shipped one (built-in objects).
- ``query_ms_10k``: median ms of one query (8 rotations' features, extraction
  excluded) against 10,000 objects x 64 centres (random unit vectors);
  ``memory_mb_10k``: the stacked centres' size; ``rss_delta_mb_10k``: process
  RSS growth while building them.
- ``extract_ms``: ms per crop of the default extractor; ``query_total_ms_10k``:
  one whole query (8 rotations, their extraction, the 10k-object search);
  ``query_ms_10k_d75``: the same search at the previous default's D = 75,
  timed in the same run (a reference when the machine is busy).
- ``--calibrate``: calibrate delta again (the delta of largest mean recall with
  mean precision >= 0.98 on every calibration recording: the built-in objects
  of seed + 1000 and, with ``--objects``, the calibrating half); how the shipped
  delta was chosen.
- ``--compare``: candidate descriptors side by side, each with its own delta
  calibrated the same way (``--compare-shuffles`` orders, default
  ``--shuffles``), scored on the reporting half and the built-ins; and SIFT /
  ORB direct matching (ratio test) as a leave-one-task-out nearest neighbour.

The last line is one JSON object with these keys.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from _common import cpu_model  # benchmarks/ is on sys.path when run as a script
from lifelong_manip.experiments import object_folders, render_object_recording, render_recording
from lifelong_manip.recognition import (
    ColorShapeSizeExtractor,
    ColorTextureExtractor,
    HueHistogramExtractor,
    LabHistogramExtractor,
    Recognizer,
    calibrate_delta,
    default_delta,
    load_recording,
    rotations,
    save_recording,
    score_grid,
)
from lifelong_manip.recognition.shape_color import default_color

CAL_DELTAS = np.round(np.arange(0.02, 0.1201, 0.01), 4)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def builtin_recording(seed: int, views: int, cache: Path):
    # v4: crops rendered without pybullet's texture mix-up (bodies reused by the world),
    # masks from depth only, with the crops' scales
    path = cache / f"recognition_v4_seed{seed}_v{views}.npz"
    if path.exists():
        return load_recording(path), path
    print(f"rendering the 55 tasks of seed {seed} (1 to 2 min) -> {path}", flush=True)
    rec = render_recording(seed, views=views)
    save_recording(path, rec)
    return rec, path


def real_recording(folders: list[Path], seed: int, tasks: int, views: int, cache: Path):
    key = hashlib.sha256("\n".join(str(f.resolve()) for f in folders).encode()).hexdigest()[:10]
    path = cache / f"recognition_real_v1_{key}_seed{seed}_t{tasks}_v{views}.npz"
    if path.exists():
        return load_recording(path), path
    print(f"rendering {tasks} tasks of {len(folders)} objects (about 1 min) -> {path}", flush=True)
    rec = render_object_recording(folders, tasks_per_object=tasks, seed=seed, views=views)
    save_recording(path, rec)
    return rec, path


def split_objects(names: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """Sorted names: even positions calibrate, odd positions report."""
    ordered = sorted(names)
    return ordered[0::2], ordered[1::2]


def speed(
    dim: int, rng: np.random.Generator, delta: float, k: int = 64
) -> tuple[list, float, float, Recognizer]:
    curve = []
    mem = rss = 0.0
    q = rng.normal(size=(8, dim)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    rec = None
    for n in (1, 10, 100, 1000, 10000):
        rec = None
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
    return curve, mem, rss, rec


def keypoint_matching(rec, kind: str = "sift", ratio: float = 0.75) -> dict:
    """Direct keypoint matching (Lowe's ratio test) as a nearest-neighbour recogniser.

    Leave-one-task-out over the recording: a task's query crop is matched with
    every view crop of every other task; the object with the most ratio-test
    matches in one view is the answer. Returns the median number of keypoints
    per query crop, ms per crop (detection and description) and the rank-1
    accuracy (no novelty threshold: an upper bound on what a threshold keeps).
    """
    import cv2

    if kind == "sift":
        det, norm = cv2.SIFT_create(), cv2.NORM_L2
    else:
        det, norm = cv2.ORB_create(nfeatures=200, edgeThreshold=8, patchSize=15), cv2.NORM_HAMMING

    def describe(img):
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        mask = (img > 0).any(-1).astype(np.uint8) * 255
        return det.detectAndCompute(grey, mask)

    t = time.perf_counter()
    queries = [describe(c) for c in rec.query_crops]
    views = [[describe(c)[1] for c in vs] for vs in rec.view_crops]
    n_crops = rec.query_crops.shape[0] * (1 + rec.view_crops.shape[1])
    ms = 1000 * (time.perf_counter() - t) / n_crops
    matcher = cv2.BFMatcher(norm)

    def good(a, b) -> int:
        if a is None or b is None or len(a) < 2 or len(b) < 2:
            return 0
        pairs = matcher.knnMatch(a, b, k=2)
        return sum(1 for p in pairs if len(p) == 2 and p[0].distance < ratio * p[1].distance)

    right = 0
    for i, (_, d) in enumerate(queries):
        best: dict[int, int] = {}
        for j in range(rec.n_tasks):
            if j != i:
                g = max(good(d, v) for v in views[j])
                best[int(rec.labels[j])] = max(best.get(int(rec.labels[j]), 0), g)
        winner = max(best, key=best.get)
        right += winner == int(rec.labels[i]) and best[winner] > 0
    return {
        "descriptor": f"{kind} direct matching, ratio {ratio}",
        "keypoints_median": float(np.median([len(k) for k, _ in queries])),
        "extract_ms": ms,
        "rank1": right / rec.n_tasks,
    }


def candidates() -> dict:
    return {
        "lab_hist (previous default)": LabHistogramExtractor(),
        "color_texture": ColorTextureExtractor(),
        "hue_hist": HueHistogramExtractor(),
        "hue_hist + lab_hist 5x5 (default colour)": default_color(),
        "hue_hist + silhouette + size": ColorShapeSizeExtractor(color=HueHistogramExtractor()),
        "lab_hist + silhouette + size": ColorShapeSizeExtractor(
            weights=(1.0, 0.4, 0.6, 0.0), color=LabHistogramExtractor()
        ),
        "colour + silhouette": ColorShapeSizeExtractor(weights=(1.0, 0.6, 0.0, 0.0)),
        "colour + size": ColorShapeSizeExtractor(weights=(1.0, 0.0, 0.8, 0.0)),
        "colour + silhouette + size (default)": ColorShapeSizeExtractor(),
        "colour + silhouette + size + LBP": ColorShapeSizeExtractor(
            weights=(*ColorShapeSizeExtractor().weights[:3], 0.4)
        ),
        "colour + silhouette + size, soft bins": ColorShapeSizeExtractor(
            silhouette=("elongation", "solidity", "circularity", "rectangularity"),
            extents=("sqrt_area", "length", "width"),
            shape_scales=None,
            size_scales=None,
        ),
    }


def main() -> None:
    # the replays cluster small batches: one thread each is fastest (and no oversubscription);
    # the query speed is measured with the default threads
    with threadpool_limits(1):
        state = replays()
    timing(*state)


def replays():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=Path, default=None, help="folder of object folders")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shuffles", type=int, default=30)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--tasks-per-object", type=int, default=3)
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "lm_recognition")
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--compare", action="store_true")
    ap.add_argument("--compare-shuffles", type=int, default=None, help="default: --shuffles")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.compare_shuffles is None:
        args.compare_shuffles = args.shuffles
    cpu = cpu_model()
    print(f"CPU: {cpu}")

    ex = ColorShapeSizeExtractor()
    delta = default_delta(ex)
    raw_builtin, path = builtin_recording(args.seed, args.views, args.cache)
    rec = raw_builtin.with_features(ex)
    real_cal = real_rep = None
    if args.objects is not None:
        folders = object_folders(args.objects)
        raw_real, real_path = real_recording(
            folders, args.seed, args.tasks_per_object, args.views, args.cache
        )
        cal_names, rep_names = split_objects(raw_real.object_names)
        print(f"real objects: calibration {cal_names}\n              report {rep_names}")
        real_cal = raw_real.select_objects(cal_names)
        real_rep = raw_real.select_objects(rep_names)

    crops, scales = rec.query_crops[:32], rec.query_scales[:32]
    ex.extract(crops[:2], scales[:2])
    t = time.perf_counter()
    ex.extract(crops, scales)
    extract_ms = 1000 * (time.perf_counter() - t) / len(crops)
    times = []
    for c, s in zip(crops[:16], scales[:16], strict=True):
        t = time.perf_counter()
        ex.extract(rotations(c, 8), np.full(8, s))
        times.append(time.perf_counter() - t)
    rot_extract_ms = 1000 * float(np.median(times))

    result: dict = {
        "cpu": cpu,
        "extractor": ex.name,
        "dim": ex.dim,
        "recording": str(path),
        "delta": delta,
        "k": 64,
        "extract_ms": extract_ms,
        "rotations_extract_ms": rot_extract_ms,
    }

    cal_recs = None
    if args.calibrate or args.compare:
        raw_cal_builtin, _ = builtin_recording(args.seed + 1000, args.views, args.cache)
        cal_recs = [raw_cal_builtin] + ([real_cal] if real_cal is not None else [])
    if args.calibrate:
        d, rows = calibrate_delta(
            [r.with_features(ex) for r in cal_recs],
            deltas=CAL_DELTAS,
            shuffles=args.shuffles,
            criterion="precision",
        )
        print(
            f"calibration (built-ins of seed {args.seed + 1000}"
            + (", real calibrating half)" if real_cal is not None else ")")
        )
        for r in rows:
            cells = r.get("per_recording", [r])
            print(
                f"  delta {r['delta']:.3f}  "
                + "  ".join(f"{c['precision']:.3f}/{c['recall']:.3f}" for c in cells)
            )
        print(f"  -> delta {d} (largest mean recall with precision >= 0.98 on each)")
        result["calibrated_delta"] = d

    main_row = score_grid(rec, [64], [delta], args.shuffles, args.seed)[0]
    deltas = [round(delta * f, 4) for f in (0.5, 0.75, 1.0, 1.5)]
    table = score_grid(rec, [1, 16, 64, 128], deltas, args.shuffles, args.seed)
    print(f"\nTable II, built-in objects ({rec.n_tasks} tasks, {args.shuffles} shuffles)")
    print("K \\ delta " + "".join(f"{d:>14.4f}" for d in deltas))
    for k in (1, 16, 64, 128):
        cells = [r for r in table if r["k"] == k]
        print(f"{k:<10d}" + "".join(f"   {r['precision']:.3f}/{r['recall']:.3f}" for r in cells))

    real_row = None
    if real_rep is not None:
        real_feat = real_rep.with_features(ex)
        real_row = score_grid(real_feat, [64], [delta], args.shuffles, args.seed)[0]
        print(
            f"\nreal objects, reporting half ({len(real_rep.object_names)} objects, "
            f"{real_rep.n_tasks} tasks): precision {real_row['precision']:.3f} "
            f"recall {real_row['recall']:.3f} (K=64, delta={delta})"
        )

    if args.compare:
        print(
            "\ncandidates (delta calibrated for each as above; P/R at it; '-': no delta of "
            "the grid reaches precision 0.98 on every calibration recording)"
        )
        print(
            f"  {'descriptor':40s} {'D':>4s} {'delta':>6s} {'ms/crop':>8s} "
            f"{'built-in P/R':>13s} {'real P/R':>13s}"
        )
        compare = []
        for label, cand in candidates().items():
            try:
                d, _ = calibrate_delta(
                    [r.with_features(cand) for r in cal_recs],
                    deltas=CAL_DELTAS,
                    shuffles=args.compare_shuffles,
                )
            except ValueError:
                d = None
            needs = getattr(cand, "needs_scale", False)
            t = time.perf_counter()
            cand.extract(crops, scales) if needs else cand.extract(crops)
            ms = 1000 * (time.perf_counter() - t) / len(crops)
            row = {"descriptor": label, "dim": int(cand.dim), "delta": d, "extract_ms": ms}
            if d is not None:
                b = score_grid(
                    rec.with_features(cand), [64], [d], args.compare_shuffles, args.seed
                )[0]
                row.update(precision=b["precision"], recall=b["recall"])
                if real_rep is not None:
                    r = score_grid(
                        real_rep.with_features(cand), [64], [d], args.compare_shuffles, args.seed
                    )[0]
                    row.update(real_precision=r["precision"], real_recall=r["recall"])
            compare.append(row)

            def pr(p: str, r: str, row: dict = row) -> str:
                return f"{row[p]:.3f}/{row[r]:.3f}" if p in row else "-"

            print(
                f"  {label:40s} {row['dim']:4d} {d if d is not None else '-':>6} {ms:8.2f} "
                f"{pr('precision', 'recall'):>13s} {pr('real_precision', 'real_recall'):>13s}"
            )
        result["compare"] = compare
        if real_rep is not None:
            both = [raw_real.select_objects(cal_names), raw_real.select_objects(rep_names)]
            print(
                "\nkeypoint matching, leave-one-task-out rank-1 over each half of the real objects"
            )
            for kind in ("sift", "orb"):
                rows = [keypoint_matching(r, kind) for r in both]
                row = {
                    "descriptor": rows[0]["descriptor"],
                    "keypoints_median": float(np.median([r["keypoints_median"] for r in rows])),
                    "extract_ms": float(np.mean([r["extract_ms"] for r in rows])),
                    "rank1": float(np.mean([r["rank1"] for r in rows])),
                }
                print(
                    f"  {row['descriptor']:32s} keypoints/crop {row['keypoints_median']:5.0f}  "
                    f"{row['extract_ms']:6.2f} ms/crop  rank-1 {row['rank1']:.3f}"
                )
                result.setdefault("keypoints", []).append(row)

    return (
        args,
        ex,
        delta,
        crops,
        scales,
        extract_ms,
        rot_extract_ms,
        result,
        main_row,
        table,
        real_row,
        real_rep,
    )


def timing(
    args,
    ex,
    delta,
    crops,
    scales,
    extract_ms,
    rot_extract_ms,
    result,
    main_row,
    table,
    real_row,
    real_rep,
) -> None:
    curve, mem, rss, big = speed(ex.dim, np.random.default_rng(args.seed), delta)
    print("\nquery speed (8 rotations, extraction excluded), 64 centres per object:")
    for c in curve:
        print(
            f"  {c['objects']:6d} objects  {c['query_ms']:8.3f} ms  "
            f"{c['memory_mb']:8.1f} MB centres  {c['rss_delta_mb']:8.1f} MB RSS"
        )
    # the previous default's dimension, timed in the same run (a reference on a busy machine)
    ref_curve = speed(LabHistogramExtractor().dim, np.random.default_rng(args.seed), delta)[0]
    ref_ms = ref_curve[-1]["query_ms"]
    print(f"  reference: D = {LabHistogramExtractor().dim} (previous default) {ref_ms:8.3f} ms")
    big.extractor = ex
    totals = []
    for c, s in zip(crops[:10], scales[:10], strict=True):
        t = time.perf_counter()
        big.query_crop(c, float(s))
        totals.append(time.perf_counter() - t)
    total_ms = 1000 * float(np.median(totals))
    del big
    print(
        f"\nbuilt-in objects: precision {main_row['precision']:.3f}  "
        f"recall {main_row['recall']:.3f} (K=64, delta={delta})\n"
        f"extraction {extract_ms:.2f} ms/crop, 8 rotations + extraction {rot_extract_ms:.2f} ms, "
        f"whole query against 10,000 objects {total_ms:.1f} ms"
    )
    result.update(
        precision=main_row["precision"],
        recall=main_row["recall"],
        real_precision=None if real_row is None else real_row["precision"],
        real_recall=None if real_row is None else real_row["recall"],
        real_objects=0 if real_rep is None else len(real_rep.object_names),
        real_tasks=0 if real_rep is None else real_rep.n_tasks,
        table2=table,
        query_ms_10k=curve[-1]["query_ms"],
        query_total_ms_10k=total_ms,
        query_ms_10k_d75=ref_ms,
        memory_mb_10k=mem,
        rss_delta_mb_10k=rss,
        speed_curve=curve,
        shuffles=args.shuffles,
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
