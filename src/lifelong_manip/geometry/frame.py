"""An RGB-D frame: the images and the camera that took them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import CameraModel

__all__ = ["RGBDFrame", "decode_depth", "encode_depth"]


@dataclass(frozen=True)
class RGBDFrame:
    """One registered colour and depth image pair.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
        Colour image, RGB order.
    depth : (H, W) float32
        Depth along the optical axis in metres; 0 = invalid (NaN on input is
        turned into 0).
    camera : CameraModel
        Intrinsics and ``T_world_cam`` of the camera, both images share them.
    time : float
        Capture time (s).

    Raises
    ------
    ValueError
        If the image shapes disagree with each other or with the camera.
    """

    rgb: np.ndarray
    depth: np.ndarray
    camera: CameraModel
    time: float = 0.0

    def __post_init__(self) -> None:
        rgb = np.asarray(self.rgb)
        depth = np.asarray(self.depth, dtype=np.float32)
        shape = self.camera.shape
        if rgb.shape != (*shape, 3):
            raise ValueError(f"rgb must have shape {(*shape, 3)} (H, W, 3), got {rgb.shape}")
        if rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
        if depth.shape != shape:
            raise ValueError(f"depth must have shape {shape} (H, W), got {depth.shape}")
        depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
        if np.any(depth < 0):
            raise ValueError("depth must be >= 0 (0 marks invalid pixels)")
        object.__setattr__(self, "rgb", rgb)
        object.__setattr__(self, "depth", depth)

    @property
    def valid(self) -> np.ndarray:
        """Pixels with a depth reading, ``(H, W) bool``."""
        return self.depth > 0

    def points(self, mask: np.ndarray | None = None, frame: str = "world") -> np.ndarray:
        """Valid (and masked) pixels as points ``(n, 3)`` in the world or camera frame."""
        return self.camera.depth_to_points(self.depth, mask=mask, frame=frame)


def encode_depth(depth: np.ndarray, depth_scale: float) -> np.ndarray:
    """Metric depth ``(H, W) float`` to a 16-bit image ``(H, W) uint16`` of ``depth * depth_scale``.

    0 (invalid) stays 0. Raises ``ValueError`` if a depth does not fit in 16 bits.
    """
    if depth_scale <= 0:
        raise ValueError(f"depth_scale must be positive, got {depth_scale}")
    d = np.asarray(depth, dtype=np.float64)
    d = np.where(np.isfinite(d) & (d > 0), d, 0.0)
    units = np.round(d * depth_scale)
    if units.max(initial=0) > np.iinfo(np.uint16).max:
        raise ValueError(
            f"depth up to {d.max():.3f} m does not fit in 16 bits at depth_scale {depth_scale}"
        )
    return units.astype(np.uint16)


def decode_depth(image: np.ndarray, depth_scale: float) -> np.ndarray:
    """A 16-bit depth image ``(H, W) uint16`` to metres ``(H, W) float32`` (0 = invalid)."""
    if depth_scale <= 0:
        raise ValueError(f"depth_scale must be positive, got {depth_scale}")
    image = np.asarray(image)
    if image.ndim != 2:
        raise ValueError(f"a depth image must have shape (H, W), got {image.shape}")
    return (image.astype(np.float64) / depth_scale).astype(np.float32)
