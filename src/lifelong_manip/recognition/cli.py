"""The ``ablate-recognition`` subcommand (wired into the main CLI by the caller)."""

from __future__ import annotations

import argparse
import json
import logging

__all__ = ["add_ablate_parser", "run_ablate"]

logger = logging.getLogger(__name__)


def add_ablate_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``ablate-recognition RECORDING [--shuffles 30] ...`` to ``subparsers``.

    The parser's ``func`` default is :func:`run_ablate`.
    """
    p = subparsers.add_parser(
        "ablate-recognition",
        help="precision/recall of object recognition replaying a recording (Table II)",
        description=(
            "Replay a recognition recording (.npz written by benchmarks/bench_recognition.py; "
            "layout in lifelong_manip.recognition.recording) over random task orders and "
            "print precision/recall at the default operating point and over a K x delta grid, "
            "as one JSON object."
        ),
    )
    p.add_argument("recording", help="recording .npz")
    p.add_argument("--shuffles", type=int, default=30, help="random task orders (default 30)")
    p.add_argument("--k", type=int, default=64, help="cluster centres per object (default 64)")
    p.add_argument(
        "--delta", type=float, default=None, help="novelty threshold (default: calibrated)"
    )
    p.add_argument("--ks", type=int, nargs="+", default=[1, 16, 64, 128], help="K of the grid")
    p.add_argument("--deltas", type=float, nargs="+", default=None, help="deltas of the grid")
    p.add_argument("--seed", type=int, default=0, help="seed of the orders and clustering")
    p.set_defaults(func=run_ablate)
    return p


def run_ablate(args: argparse.Namespace) -> int:
    """Run the ablation for parsed ``args``; prints one JSON object; returns 0."""
    from .ablation import ablate

    result = ablate(
        args.recording,
        shuffles=args.shuffles,
        ks=args.ks,
        deltas=args.deltas,
        k=args.k,
        delta=args.delta,
        seed=args.seed,
    )
    print(json.dumps(result))  # the command's output
    return 0
