"""The ``lifelong-manip`` command.

Subcommands
-----------
scene
    Set up one generated task in simulation and write its RGB-D frame,
    camera, task and robot state to a folder.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

__all__ = ["main"]


def _cmd_scene(args: argparse.Namespace) -> int:
    from .sim.export import write_scene

    paths = write_scene(
        Path(args.out), seed=args.seed, task_index=args.task, renderer=args.renderer
    )
    for name, path in paths.items():
        print(f"wrote {name:18s} {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(
        prog="lifelong-manip",
        description="Lifelong robot manipulation with online TSDF model reconstruction and reuse.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress")
    sub = parser.add_subparsers(dest="command", required=True)

    scene = sub.add_parser("scene", help="write the RGB-D frame of one simulated task")
    scene.add_argument("--seed", type=int, default=0, help="seed of the task sequence and noise")
    scene.add_argument(
        "--task", type=int, default=0, help="index of the task in the sequence (0-54)"
    )
    scene.add_argument("--out", default="scene", help="output folder (default: ./scene)")
    scene.add_argument("--renderer", choices=("auto", "egl", "tiny"), default="auto")
    scene.set_defaults(func=_cmd_scene)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line interface; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"lifelong-manip {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
