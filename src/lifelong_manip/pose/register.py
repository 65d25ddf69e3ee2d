"""Registering a model on one real RGB-D frame: what ``lifelong-manip register`` does.

Without extrinsics the "world" is the camera frame. The table is the dominant
plane (its normal turned towards the camera); without a mask the object is the
blob above it nearest the image centre.
"""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame, decode_depth
from ..perception import find_table, segment_object
from ..tsdf.render import render_depth
from ..tsdf.volume import TSDFVolume
from .config import ParticleFilterConfig
from .particle_filter import ParticleFilter, PoseResult, as_splat_model

__all__ = ["load_model", "overlay_image", "read_frame", "register_frame"]

logger = logging.getLogger(__name__)

_MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb")


def load_model(path: str | Path):
    """A saved TSDF volume (any other suffix) or a mesh (``.ply .obj .stl .off .glb``)."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file {path} does not exist")
    if path.suffix.lower() in _MESH_SUFFIXES:
        mesh = trimesh.load(path, force="mesh")
        if len(mesh.faces) == 0:
            raise ValueError(f"mesh {path} has no faces")
        return mesh
    return TSDFVolume.load(path)


def read_frame(rgb_path, depth_path, depth_scale: float, intrinsics) -> RGBDFrame:
    """An :class:`RGBDFrame` in the camera frame from a colour and a 16-bit depth image."""
    rgb = cv2.imread(str(rgb_path), cv2.IMREAD_COLOR)
    if rgb is None:
        raise FileNotFoundError(f"cannot read the colour image {rgb_path}")
    raw = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise FileNotFoundError(f"cannot read the depth image {depth_path}")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise ValueError(
            f"depth image {depth_path} must be 16-bit single channel, got {raw.dtype} "
            f"with shape {raw.shape}"
        )
    if rgb.shape[:2] != raw.shape:
        raise ValueError(f"colour {rgb.shape[:2]} and depth {raw.shape} sizes differ")
    fx, fy, cx, cy = intrinsics
    camera = CameraModel.from_intrinsics(fx, fy, cx, cy, raw.shape[1], raw.shape[0])
    return RGBDFrame(rgb[..., ::-1].copy(), decode_depth(raw, depth_scale), camera)


def register_frame(
    model,
    frame: RGBDFrame,
    rng: np.random.Generator,
    mask: np.ndarray | None = None,
    config: ParticleFilterConfig | None = None,
) -> tuple[PoseResult, np.ndarray]:
    """Find the table and (unless given) the object, and register ``model``.

    Returns
    -------
    result : PoseResult
        ``T_cam_obj`` (the frame's world is the camera frame).
    mask : (H, W) bool
        The object pixels used.
    """
    table = find_table(frame, rng, up=None)
    if mask is None:
        mask = segment_object(frame, table, prefer="central")
    result = ParticleFilter(config).estimate(model, frame, mask, table, rng)
    return result, mask


def overlay_image(frame: RGBDFrame, model, T_cam_obj: np.ndarray | None, mask: np.ndarray):
    """BGR picture: the frame, the mask outline (blue) and the model at the pose (green)."""
    bgr = frame.rgb[..., ::-1].copy()
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if T_cam_obj is not None:
        cam = frame.camera
        depth = render_depth(as_splat_model(model), T_cam_obj, cam, (0, 0, cam.width, cam.height))
        drawn = depth[0] > 0
        tint = bgr.astype(np.float32)
        tint[drawn] = 0.45 * tint[drawn] + 0.55 * np.array([60, 220, 60])
        bgr = tint.astype(np.uint8)
    cv2.drawContours(bgr, contours, -1, (255, 80, 0), 1)
    return bgr
