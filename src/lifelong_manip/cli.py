"""The ``lifelong-manip`` command.

Subcommands
-----------
run
    The main job: a lifelong sequence of constrained placement tasks in
    simulation with the proposed system, its no-reuse ablation and the
    baseline; prints Table I and writes results, plots and a report.
scene
    Set up one generated task in simulation and write its RGB-D frame,
    camera, task and robot state to a folder.
fuse
    Fuse a recorded RGB-D sequence (7-Scenes / 3DMatch layout) into one TSDF
    volume and write its mesh.
register
    Register a model (saved TSDF or mesh) on one RGB-D frame with the particle
    filter; print ``T_cam_obj`` and write an overlay.
memory
    List, show, export, remove, merge and verify the records of an object memory.
ablate-recognition
    The Table II ablation (precision/recall over K and delta) on a recording.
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


_MESH_FORMATS = (".ply", ".obj", ".stl")


def _parse_intrinsics(text: str) -> tuple[float, float, float, float]:
    """``"fx,fy,cx,cy"`` to four floats, or ``ValueError``."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4:
        raise ValueError(f"--intrinsics must be four numbers fx,fy,cx,cy, got {text!r}")
    return values


def _cmd_fuse(args: argparse.Namespace) -> int:
    from .fileio import atomic_write_bytes
    from .tsdf.recording import RecordingFolder, fuse_recording

    out = Path(args.out)
    if out.suffix.lower() not in _MESH_FORMATS:
        raise ValueError(f"--out must end in one of {', '.join(_MESH_FORMATS)}, got {out}")
    intrinsics = None if args.intrinsics is None else _parse_intrinsics(args.intrinsics)
    folder = RecordingFolder(
        args.dir, depth_scale=args.depth_scale, intrinsics=intrinsics, mask_dir=args.mask_dir
    )
    volume, stats = fuse_recording(
        folder,
        voxel_size=args.voxel_size,
        frames=args.frames,
        stride=args.stride,
        max_depth=args.max_depth,
    )
    nx, ny, nz = stats.shape
    print(
        f"fused {stats.n_frames} frames of {folder.path} in {stats.seconds:.2f} s "
        f"({stats.fps:.1f} frames per second)"
    )
    print(
        f"volume {nx} x {ny} x {nz} = {stats.n_voxels:,} voxels of {stats.voxel_size * 1000:g} mm "
        f"({stats.nbytes / 2**20:.1f} MiB)"
    )
    mesh = volume.mesh()
    if len(mesh.faces) == 0:
        raise ValueError("the fused volume holds no surface; nothing to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    data = mesh.export(file_type=out.suffix.lower()[1:])
    atomic_write_bytes(out, data.encode() if isinstance(data, str) else data)
    print(f"wrote mesh ({len(mesh.vertices):,} vertices, {len(mesh.faces):,} faces) to {out}")
    return 0


def _cmd_register(args: argparse.Namespace) -> int:
    import dataclasses

    import cv2
    import numpy as np

    from .fileio import atomic_write_bytes
    from .pose import ParticleFilterConfig
    from .pose.register import load_model, overlay_image, read_frame, register_frame

    model = load_model(args.model)
    frame = read_frame(args.rgb, args.depth, args.depth_scale, _parse_intrinsics(args.intrinsics))
    mask = None
    if args.mask is not None:
        raw = cv2.imread(str(args.mask), cv2.IMREAD_GRAYSCALE)
        if raw is None:
            raise FileNotFoundError(f"cannot read the mask {args.mask}")
        if raw.shape != frame.depth.shape:
            raise ValueError(
                f"mask {args.mask} has shape {raw.shape}, expected {frame.depth.shape}"
            )
        mask = raw > 0
    config = ParticleFilterConfig(n_particles=args.particles)
    if args.iterations is not None:
        config = dataclasses.replace(config, n_iterations=args.iterations)
    result, mask = register_frame(model, frame, np.random.default_rng(args.seed), mask, config)
    if result.accepted:
        print("T_cam_obj =")
        print(np.array2string(result.T_cam_obj, precision=5, suppress_small=True))
    else:
        print(f"no registration: {result.reason}")
    print(
        f"inlier ratio {result.inlier_ratio:.3f}, {result.beta_free:.3f} of the model in free "
        f"space, {result.beta_collide:.3f} below the table, {result.seconds:.2f} s"
    )
    if args.out:
        ok, png = cv2.imencode(".png", overlay_image(frame, model, result.T_cam_obj, mask))
        atomic_write_bytes(Path(args.out), png.tobytes())
        print(f"wrote overlay to {args.out}")
    return 0 if result.accepted else 1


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

    fuse = sub.add_parser(
        "fuse", help="fuse an RGB-D recording (7-Scenes / 3DMatch layout) into a TSDF mesh"
    )
    fuse.add_argument("dir", help="folder of frame-XXXXXX.{color,depth,pose}.* files")
    fuse.add_argument("--voxel-size", type=float, required=True, help="voxel edge, metres")
    fuse.add_argument("--frames", type=int, default=None, help="fuse at most N frames")
    fuse.add_argument("--stride", type=int, default=1, help="fuse every S-th frame (default 1)")
    fuse.add_argument(
        "--depth-scale", type=float, default=1000.0, help="depth units per metre (default 1000)"
    )
    fuse.add_argument(
        "--intrinsics",
        default=None,
        metavar="FX,FY,CX,CY",
        help="pinhole intrinsics, pixels, if the recording has no camera-intrinsics.txt "
        "(7-Scenes: 585,585,320,240)",
    )
    fuse.add_argument(
        "--mask-dir", default=None, help="folder of object masks frame-XXXXXX[.mask].png"
    )
    fuse.add_argument(
        "--max-depth", type=float, default=3.0, help="ignore depth beyond this, metres (3.0)"
    )
    fuse.add_argument("--out", required=True, help="mesh file to write (.ply, .obj or .stl)")
    fuse.set_defaults(func=_cmd_fuse)

    reg = sub.add_parser("register", help="register a model on one RGB-D frame")
    reg.add_argument("--model", required=True, help="saved TSDF volume or mesh (PLY/OBJ/STL)")
    reg.add_argument("--rgb", required=True, help="colour image")
    reg.add_argument("--depth", required=True, help="16-bit depth image")
    reg.add_argument(
        "--depth-scale",
        type=float,
        default=1000.0,
        help="depth units per metre (1000 = mm; the scene command writes 4000)",
    )
    reg.add_argument("--intrinsics", required=True, metavar="FX,FY,CX,CY")
    reg.add_argument("--mask", default=None, help="object mask image (nonzero = object)")
    reg.add_argument("--out", default=None, help="overlay PNG to write")
    reg.add_argument("--particles", type=int, default=625, help="M (default 625)")
    reg.add_argument(
        "--iterations", type=int, default=None, help="K iterations (default: the library's)"
    )
    reg.add_argument("--seed", type=int, default=0)
    reg.set_defaults(func=_cmd_register)

    from .experiments.cli import add_run_parser
    from .memory.cli import add_memory_parser
    from .recognition.cli import add_ablate_parser

    add_run_parser(sub)
    add_memory_parser(sub)
    add_ablate_parser(sub)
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
