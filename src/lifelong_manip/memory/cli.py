"""The ``lifelong-manip memory`` subcommand: inspect and maintain an object memory.

Usage::

    lifelong-manip memory [--memory DIR] list
    lifelong-manip memory [--memory DIR] show ID
    lifelong-manip memory [--memory DIR] export ID --mesh out.ply
    lifelong-manip memory [--memory DIR] remove ID
    lifelong-manip memory [--memory DIR] merge KEEP_ID OTHER_ID
    lifelong-manip memory [--memory DIR] verify [--repair]

``--memory`` may also follow the sub-subcommand. Exit status: 0 on success,
1 when ``verify`` leaves problems, 2 on errors (printed as
``lifelong-manip memory: error: ...``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..fileio import atomic_write_bytes
from .store import ObjectMemory

__all__ = ["DEFAULT_MEMORY", "add_memory_parser", "run_memory"]

DEFAULT_MEMORY = "./object_memory"
_MESH_FORMATS = (".ply", ".obj", ".stl")


def _open(args: argparse.Namespace) -> ObjectMemory:
    return ObjectMemory(Path(args.memory), create=False)


def _table(header: list[str], rows: list[list[str]]) -> str:
    """Rows as a left-aligned text table."""
    widths = [max(len(str(c)) for c in column) for column in zip(header, *rows, strict=True)]
    lines = [header, ["-" * w for w in widths], *rows]
    return "\n".join(
        "  ".join(str(c).ljust(w) for c, w in zip(line, widths, strict=True)).rstrip()
        for line in lines
    )


def cmd_list(args: argparse.Namespace) -> int:
    """Print one line per stored object."""
    with _open(args) as memory:
        infos = [memory.info(object_id) for object_id in memory.ids()]
    if not infos:
        print(f"memory {args.memory} holds no objects")
        return 0
    rows = [
        [
            i["id"],
            i["name"] or "-",
            str(i["task_count"]),
            str(i["model_version"]),
            f"{i['n_features']} x {i['feature_dim']}",
            str(i["n_centers"]),
            i["updated"],
        ]
        for i in infos
    ]
    header = ["ID", "NAME", "TASKS", "REVISION", "FEATURES", "CENTERS", "UPDATED"]
    print(_table(header, rows))
    print(f"{len(infos)} objects in {args.memory}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    """Print one object's record and files."""
    with _open(args) as memory:
        info = memory.info(args.id)
        model = memory.load_model(args.id)
    nx, ny, nz = model.shape
    fields = [
        ("id", info["id"]),
        ("name", info["name"] or "-"),
        ("created", info["created"]),
        ("updated", info["updated"]),
        ("tasks", info["task_count"]),
        ("revision", info["model_version"]),
        ("features", f"{info['n_features']} x {info['feature_dim']}"),
        ("centers", f"{info['n_centers']} x {info['feature_dim']}"),
        (
            "model",
            f"{nx} x {ny} x {nz} voxels of {model.voxel_size * 1000:g} mm, "
            f"{model.unseen_fraction():.0%} unseen",
        ),
    ]
    for key, value in fields:
        print(f"{key + ':':10s}{value}")
    rows = [
        [role, str(f["version"]), f"{f['size']:,}", f["sha256"][:16], f["path"]]
        for role, f in sorted(info["files"].items())
    ]
    print()
    print(_table(["ROLE", "VERSION", "BYTES", "SHA256", "PATH"], rows))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """Write the observed surface of an object's model as a mesh file."""
    out = Path(args.mesh)
    if out.suffix.lower() not in _MESH_FORMATS:
        raise ValueError(f"--mesh must end in one of {', '.join(_MESH_FORMATS)}, got {out}")
    with _open(args) as memory:
        model = memory.load_model(args.id)
    mesh = model.mesh()
    if len(mesh.faces) == 0:
        raise ValueError(f"the model of {args.id} holds no observed surface; nothing to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    data = mesh.export(file_type=out.suffix.lower()[1:])
    atomic_write_bytes(out, data.encode() if isinstance(data, str) else data)
    print(
        f"wrote the mesh of {args.id} ({len(mesh.vertices):,} vertices, "
        f"{len(mesh.faces):,} faces) to {out}"
    )
    return 0


def cmd_remove(args: argparse.Namespace) -> int:
    """Forget one object."""
    with _open(args) as memory:
        memory.remove(args.id)
    print(f"removed {args.id} from {args.memory}")
    return 0


def cmd_merge(args: argparse.Namespace) -> int:
    """Fold the second object into the first."""
    with _open(args) as memory:
        revision = memory.merge(args.keep, args.other)
        info = memory.info(args.keep)
    print(
        f"merged {args.other} into {args.keep} (revision {revision}, "
        f"{info['n_features']} features, {info['n_centers']} centres, "
        f"{info['task_count']} tasks)"
    )
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    """Check the memory; exit status 1 if problems remain."""
    with _open(args) as memory:
        problems = memory.verify(repair=args.repair)
        n_objects = len(memory)
    for problem in problems:
        print(problem)
    left = [p for p in problems if not p.repaired]
    errors = sum(p.severity == "error" for p in left)
    warnings = len(left) - errors
    repaired = len(problems) - len(left)
    summary = f"memory {args.memory}: {n_objects} objects"
    if not left:
        summary += ", no problems" if not repaired else f", {repaired} stray entries deleted"
    else:
        summary += f", {errors} errors, {warnings} warnings"
        if warnings and not args.repair:
            summary += " (run with --repair to delete the stray files)"
    print(summary)
    return 1 if left else 0


def run_memory(args: argparse.Namespace) -> int:
    """Run the chosen ``memory`` sub-subcommand; errors print to stderr and return 2."""
    try:
        return args.memory_func(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"lifelong-manip memory: error: {err}", file=sys.stderr)
        return 2


def add_memory_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``memory`` subcommand to ``subparsers``; its ``func`` is :func:`run_memory`."""
    memory = subparsers.add_parser("memory", help="inspect and maintain an object memory")
    memory.add_argument(
        "--memory",
        default=DEFAULT_MEMORY,
        metavar="DIR",
        help=f"the memory folder (default: {DEFAULT_MEMORY})",
    )
    memory.set_defaults(func=run_memory)
    sub = memory.add_subparsers(dest="memory_command", required=True, metavar="COMMAND")

    def command(name: str, func, text: str) -> argparse.ArgumentParser:
        parser = sub.add_parser(name, help=text)
        # Also accepted after the sub-subcommand; SUPPRESS keeps the value given before it.
        parser.add_argument(
            "--memory", default=argparse.SUPPRESS, metavar="DIR", help="the memory folder"
        )
        parser.set_defaults(memory_func=func)
        return parser

    command("list", cmd_list, "list the stored objects")
    command("show", cmd_show, "show one object's record").add_argument("id")
    export = command("export", cmd_export, "write an object's model surface as a mesh")
    export.add_argument("id")
    export.add_argument("--mesh", required=True, help="mesh file to write (.ply, .obj or .stl)")
    command("remove", cmd_remove, "forget an object").add_argument("id")
    merge = command("merge", cmd_merge, "fold the second object into the first")
    merge.add_argument("keep", metavar="KEEP_ID")
    merge.add_argument("other", metavar="OTHER_ID")
    verify = command("verify", cmd_verify, "check every file; exit status 1 on problems")
    verify.add_argument(
        "--repair",
        action="store_true",
        help="delete stray files left by crashes (never indexed data)",
    )
    return memory
