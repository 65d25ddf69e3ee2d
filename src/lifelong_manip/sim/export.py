"""Write one simulated task's first frame to disk, as a real recording would look.

Files written into the output folder:

- ``rgb.png``: colour, 8-bit RGB.
- ``depth.png``: depth as uint16 in units of 1/``depth_scale`` m (0.25 mm,
  scale 4000), 0 = invalid.
- ``depth_vis.png``: a false-colour picture of the depth for people.
- ``camera.json``: ``width, height, fx, fy, cx, cy, K, T_world_cam, depth_scale``.
- ``task.json``: the task (object, face, yaw, position) and the seed.
- ``robot_state.json``: joint positions of both arms (what the encoders read).
- ``overview.png``: the work cell seen from a viewer's corner (for people).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from ..fileio import atomic_write_bytes
from ..geometry.frame import RGBDFrame, encode_depth
from ..robot.camera import DEPTH_SCALE
from .tasks import paper_protocol, task_by_index
from .world import SimWorld

__all__ = ["depth_visualisation", "write_scene", "write_frame"]


def _write_png(path: Path, image: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {path}")
    atomic_write_bytes(path, buf.tobytes())


def _write_json(path: Path, data: dict) -> None:
    atomic_write_bytes(path, (json.dumps(data, indent=2) + "\n").encode())


def depth_visualisation(depth: np.ndarray, near: float | None = None, far: float | None = None):
    """False-colour BGR image ``(H, W, 3) uint8`` of a depth image; invalid pixels black."""
    depth = np.asarray(depth, dtype=np.float32)
    valid = depth > 0
    if not valid.any():
        return np.zeros((*depth.shape, 3), np.uint8)
    lo = float(np.percentile(depth[valid], 1)) if near is None else near
    hi = float(np.percentile(depth[valid], 99)) if far is None else far
    scaled = np.clip((depth - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    vis = cv2.applyColorMap((255 * (1.0 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)
    vis[~valid] = 0
    return vis


def write_frame(out: Path, frame: RGBDFrame, depth_scale: float = DEPTH_SCALE) -> dict[str, Path]:
    """Write ``rgb.png``, ``depth.png``, ``depth_vis.png`` and ``camera.json`` of a frame."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: out / name for name in ("rgb.png", "depth.png", "depth_vis.png", "camera.json")}
    _write_png(paths["rgb.png"], frame.rgb[..., ::-1])
    _write_png(paths["depth.png"], encode_depth(frame.depth, depth_scale))
    _write_png(paths["depth_vis.png"], depth_visualisation(frame.depth))
    camera = frame.camera.to_dict()
    camera["depth_scale"] = depth_scale
    _write_json(paths["camera.json"], camera)
    return paths


def write_scene(out: Path, seed: int, task_index: int, renderer: str = "auto") -> dict[str, Path]:
    """Set up task ``task_index`` of the paper protocol for ``seed``, capture and write it.

    Returns
    -------
    dict of file name to path
    """
    task = task_by_index(paper_protocol(seed), task_index)
    out = Path(out)
    with SimWorld(renderer=renderer) as world:
        world.setup_task(task)
        frame = world.capture(np.random.default_rng([seed, task_index]))
        paths = write_frame(out, frame)
        paths["task.json"] = out / "task.json"
        _write_json(paths["task.json"], {"seed": seed, **task.to_dict()})
        paths["robot_state.json"] = out / "robot_state.json"
        _write_json(paths["robot_state.json"], world.robot_state().to_dict())
        paths["overview.png"] = out / "overview.png"
        _write_png(paths["overview.png"], world.overview()[..., ::-1])
    return paths
