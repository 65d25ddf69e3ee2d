"""``lifelong-manip run``: the lifelong sequence with the three systems, and Table I."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

__all__ = ["add_run_parser", "default_memory_dir", "format_table"]

_LABELS = {"proposed": "proposed", "no_reuse": "proposed, no reuse", "baseline": "baseline"}


def default_memory_dir() -> Path:
    """``$LIFELONG_MANIP_MEMORY``, else ``$XDG_DATA_HOME/lifelong-manip/memory``
    (``~/.local/share/lifelong-manip/memory``): a robot's memory outlives its runs.
    """
    env = os.environ.get("LIFELONG_MANIP_MEMORY")
    if env:
        return Path(env).expanduser()
    data = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return data / "lifelong-manip" / "memory"


def format_table(results: dict) -> str:
    """Table I as text: success, tasks with handoffs, tasks with active perception."""
    rows = [f"{'system':20s} {'success':>9s} {'handoff':>9s} {'active perc.':>12s}"]
    for system in ("proposed", "no_reuse", "baseline"):
        if system not in results:
            continue
        r = results[system]
        n = r["tasks"]
        rows.append(
            f"{_LABELS[system]:20s} {r['success']:>5d}/{n:<3d} {r['handoff']:>5d}/{n:<3d} "
            f"{r['active_perception']:>8d}/{n:<3d}"
        )
    return "\n".join(rows)


def _cmd_run(args: argparse.Namespace) -> int:
    from ..pipeline import SYSTEMS
    from .lifelong import ExperimentOptions, OutputExistsError, note_interrupt, run_experiment

    systems = tuple(args.systems.split(",")) if args.systems else SYSTEMS
    options = ExperimentOptions(
        out=Path(args.out),
        memory=Path(args.memory) if args.memory else default_memory_dir(),
        protocol=args.protocol,
        seed=args.seed,
        systems=systems,
        workers=args.workers,
        jobs=args.jobs,
        objects=Path(args.objects) if args.objects else None,
        resume=args.resume,
        overwrite=args.overwrite,
        fresh=args.fresh,
        max_tasks=args.tasks,
        order=tuple(args.sequence.split(",")) if args.sequence else None,
        fast=args.fast,
        delta=args.delta,
        fps=args.fps,
        progress=not args.quiet,
    )
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, note_interrupt)
    try:
        results = run_experiment(options)
    except OutputExistsError as err:
        print(f"lifelong-manip run: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print()
    print(
        f"Table I ({results['tasks_in_sequence']} tasks, {options.protocol} protocol, "
        f"seed {options.seed}; {results['wall_s']:.0f} s on {results['cpu']})"
    )
    print(format_table(results))
    proposed = results.get("proposed")
    if proposed:
        rec = proposed["recognition"]
        ratio = proposed["uncertainty_ratio_mean"]
        print(
            f"recognition tp {rec['tp']} fn {rec['fn']} fp {rec['fp']} tn {rec['tn']}; "
            f"rejected {proposed['rejected']['total']}; fp executed {proposed['fp_executed']}; "
            f"uncertainty ratio mean {'-' if ratio is None else f'{ratio:.2f}'}"
        )
    print(f"results, per-task records, summary.md and report.html in {options.out}")
    return 0


def add_run_parser(sub) -> None:
    """Add the ``run`` subcommand to ``lifelong-manip``'s subparsers."""
    run = sub.add_parser(
        "run",
        help="run the lifelong sequence in simulation with the proposed system, its no-reuse "
        "ablation and the baseline, and print Table I",
    )
    run.add_argument(
        "--protocol",
        choices=("short", "paper"),
        default="short",
        help="short: 12 tasks, every object 3 times (default); paper: the paper's 55 tasks",
    )
    run.add_argument("--seed", type=int, default=0, help="task sequence and noise seed")
    run.add_argument("--objects", default=None, help="folder of object folders (meshes)")
    run.add_argument(
        "--memory",
        default=None,
        help="object memory folder (default: $LIFELONG_MANIP_MEMORY or "
        "~/.local/share/lifelong-manip/memory); it persists between runs",
    )
    run.add_argument("--fresh", action="store_true", help="start from an empty memory")
    run.add_argument("--out", default="lifelong-run", help="output folder (./lifelong-run)")
    run.add_argument("--resume", action="store_true", help="go on with an interrupted run")
    run.add_argument("--overwrite", action="store_true", help="replace the output folder")
    run.add_argument(
        "--workers", type=int, default=1, help="robots running the proposed system on one memory"
    )
    run.add_argument(
        "--jobs", type=int, default=None, help="parallel processes (default: the CPU count)"
    )
    run.add_argument(
        "--systems", default=None, help="comma-separated subset of proposed,no_reuse,baseline"
    )
    run.add_argument("--tasks", type=int, default=None, help="only the first N tasks")
    run.add_argument(
        "--sequence",
        default=None,
        help="comma-separated object names, in order, instead of the protocol's sequence",
    )
    run.add_argument(
        "--fast",
        action="store_true",
        help="2 mm voxels and few tracking particles (quick checks, not the paper's figures)",
    )
    run.add_argument("--fps", type=float, default=10.0, help="frames per second while moving")
    run.add_argument(
        "--delta", type=float, default=None, help="recognition's novelty threshold (calibrated)"
    )
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.set_defaults(func=_cmd_run)
