"""Noise of a time-of-flight/structured-light RGB-D camera such as the RealSense L515.

The model, applied to a perfect rendered depth image, in this order:

1. **Axial noise** growing with distance: Gaussian with standard deviation
   ``sigma(z) = sigma_0 + k * (z - z_0)^2`` (the quadratic model of Nguyen et
   al. 2012), about 1.4 mm at 0.7 m with the defaults.
2. **Lateral edge jitter**: at depth discontinuities a pixel takes its
   neighbour's depth with some probability, as real sensors blur edges.
3. **Missing depth at depth edges**: pixels next to a jump larger than
   ``edge_jump`` drop out with probability ``edge_dropout``.
4. **Missing depth at grazing angles**: pixels whose surface normal makes an
   angle above ``grazing_start`` with the viewing ray drop out with a
   probability that ramps to 1 at ``grazing_full``.
5. **Random dropouts** of a small fraction of pixels.
6. **Range limits** and **quantisation** to ``depth_step`` (0.25 mm for the
   L515's 16-bit depth at scale 4000).

RGB gets mild Gaussian noise. All randomness comes from the caller's
``numpy.random.Generator``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..geometry.camera import CameraModel

__all__ = ["DepthNoiseModel", "surface_normals_from_depth"]


def _point_components(depth: np.ndarray, camera: CameraModel) -> tuple[np.ndarray, ...]:
    """Camera-frame x, y, z images ``(H, W) float32`` of a depth image (NaN = invalid)."""
    z = np.where(depth > 0, depth, np.nan).astype(np.float32)
    u = ((np.arange(camera.width, dtype=np.float32) - camera.cx) / camera.fx)[None, :]
    v = ((np.arange(camera.height, dtype=np.float32) - camera.cy) / camera.fy)[:, None]
    return u * z, v * z, z


def _interior_normals(x, y, z) -> tuple[np.ndarray, ...]:
    """Unnormalised normals of the interior pixels from central differences."""
    ax, ay, az = (c[1:-1, 2:] - c[1:-1, :-2] for c in (x, y, z))
    bx, by, bz = (c[2:, 1:-1] - c[:-2, 1:-1] for c in (x, y, z))
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


def _view_cosine(depth: np.ndarray, camera: CameraModel) -> np.ndarray:
    """|cos| of the angle between each pixel's surface normal and its viewing ray, ``(H, W)``.

    1 where the surface faces the camera, 0 at grazing incidence; 1 where the
    normal is unknown (border or invalid neighbours), so no dropout is drawn there.
    Vectorised float32 numpy.
    """
    x, y, z = _point_components(depth, camera)
    nx, ny, nz = _interior_normals(x, y, z)
    px, py, pz = x[1:-1, 1:-1], y[1:-1, 1:-1], z[1:-1, 1:-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_inner = np.abs(nx * px + ny * py + nz * pz) / np.sqrt(
            (nx * nx + ny * ny + nz * nz) * (px * px + py * py + pz * pz)
        )
    cos = np.ones(depth.shape, dtype=np.float32)
    cos[1:-1, 1:-1] = np.where(np.isfinite(cos_inner), cos_inner, 1.0)
    return cos


def surface_normals_from_depth(depth: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Per-pixel unit normals ``(H, W, 3) float32`` in the camera frame from a depth image.

    Central differences of the back-projected points (vectorised numpy); NaN
    where a neighbour is invalid and on the image border. Normals point towards
    the camera.
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.shape != camera.shape:
        raise ValueError(f"depth must have shape {camera.shape}, got {depth.shape}")
    x, y, z = _point_components(depth, camera)
    n = np.stack(_interior_normals(x, y, z), axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        p = np.stack([x[1:-1, 1:-1], y[1:-1, 1:-1], z[1:-1, 1:-1]], axis=-1)
        n[np.einsum("hwc,hwc->hw", n, p) > 0] *= -1
    out = np.full((*depth.shape, 3), np.nan, dtype=np.float32)
    out[1:-1, 1:-1] = n
    return out


@dataclass(frozen=True)
class DepthNoiseModel:
    """Parameters of the simulated depth noise (metres, radians, probabilities).

    Set ``enabled=False`` for perfect depth (still quantised).
    """

    enabled: bool = True
    sigma_0: float = 0.0012
    sigma_k: float = 0.0019
    z_0: float = 0.4
    edge_jump: float = 0.02
    edge_dropout: float = 0.6
    edge_jitter: float = 0.25
    grazing_start: float = float(np.deg2rad(75.0))
    grazing_full: float = float(np.deg2rad(87.0))
    dropout: float = 0.003
    min_depth: float = 0.25
    max_depth: float = 3.0
    depth_step: float = 0.00025
    rgb_sigma: float = 2.0

    def sigma(self, z: np.ndarray) -> np.ndarray:
        """Axial standard deviation (m) at depth ``z`` (m)."""
        z = np.asarray(z, dtype=np.float64)
        return self.sigma_0 + self.sigma_k * (z - self.z_0) ** 2

    def quantize(self, depth: np.ndarray) -> np.ndarray:
        """Round depth to the sensor's step; keeps 0 as invalid."""
        step = np.float32(self.depth_step)
        return (np.round(np.asarray(depth, np.float32) / step) * step).astype(np.float32)

    def apply_depth(
        self, depth: np.ndarray, camera: CameraModel, rng: np.random.Generator
    ) -> np.ndarray:
        """Return a noisy copy of a perfect depth image.

        Parameters
        ----------
        depth : (H, W) float
            Perfect depth in metres, 0 = nothing hit.
        camera : CameraModel
            Used for the surface normals of the grazing-angle model.
        rng : numpy.random.Generator

        Returns
        -------
        (H, W) float32
            Noisy, quantised depth, 0 = invalid.
        """
        depth = np.asarray(depth, dtype=np.float32)
        if depth.shape != camera.shape:
            raise ValueError(f"depth must have shape {camera.shape}, got {depth.shape}")
        valid = depth > 0
        if not self.enabled:
            return self.quantize(np.where(valid, depth, 0.0))
        u_edge, u_jitter, u_graze, u_drop = rng.random((4, *depth.shape), dtype=np.float32)

        # Depth jumps to the 4-neighbours (an invalid neighbour counts as a jump).
        big = np.where(valid, depth, np.float32(1e3))
        pad = np.pad(big, 1, mode="edge")
        neighbours = (pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:])
        farthest = np.maximum.reduce(neighbours)
        nearest = np.minimum.reduce(neighbours)
        edge = valid & (np.maximum(farthest - big, big - nearest) > self.edge_jump)

        out = depth.copy()
        # Lateral jitter: an edge pixel takes the depth of its farthest neighbour.
        jitter = edge & (u_jitter < self.edge_jitter)
        out[jitter] = farthest[jitter]
        z = depth[valid]
        out[valid] += rng.standard_normal(z.size, dtype=np.float32) * self.sigma(z).astype(
            np.float32
        )

        drop = (edge & (u_edge < self.edge_dropout)) | (u_drop < self.dropout)
        cos = _view_cosine(depth, camera)
        cos_start, cos_full = np.cos(self.grazing_start), np.cos(self.grazing_full)
        p_graze = np.clip((cos_start - cos) / (cos_start - cos_full), 0.0, 1.0)
        drop |= u_graze < p_graze
        out[drop | ~valid] = 0.0
        out[(out < self.min_depth) | (out > self.max_depth)] = 0.0
        return self.quantize(out)

    def apply_rgb(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Blur slightly and add Gaussian noise of ``rgb_sigma`` levels to ``(H, W, 3) uint8``."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"rgb must have shape (H, W, 3), got {rgb.shape}")
        if not self.enabled:
            return rgb.astype(np.uint8, copy=True)
        noisy = cv2.GaussianBlur(rgb, (3, 3), 0.6).astype(np.float32)
        noise = rng.standard_normal(rgb.shape, dtype=np.float32)
        noise *= np.float32(self.rgb_sigma)
        noisy += noise
        np.maximum(noisy, 0.0, out=noisy)
        return cv2.convertScaleAbs(noisy)  # rounds and saturates at 255 into uint8
