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
import numba as nb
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


@nb.njit(cache=True)
def _depth_noise_kernel(
    depth,
    u4,
    gauss,
    fx,
    fy,
    cx,
    cy,
    sigma_0,
    sigma_k,
    z_0,
    edge_jump,
    edge_dropout,
    edge_jitter,
    cos_start,
    cos_full,
    dropout,
    min_depth,
    max_depth,
    step,
):  # pragma: no cover - compiled
    """The steps of :meth:`DepthNoiseModel.apply_depth` in one pass over the image.

    ``u4`` (4, H, W) holds the uniform draws (edge, jitter, grazing, dropout) and
    ``gauss`` one standard normal draw per valid pixel, in row-major order.
    """
    h, w = depth.shape
    out = np.zeros((h, w), np.float32)
    k = 0
    for v in range(h):
        for u in range(w):
            d = depth[v, u]
            if not d > 0:
                continue
            big = d
            far = -1.0
            near = 1e30
            for dv, du in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                vv = min(max(v + dv, 0), h - 1)
                uu = min(max(u + du, 0), w - 1)
                n = depth[vv, uu]
                n = n if n > 0 else np.float32(1e3)
                far = max(far, n)
                near = min(near, n)
            edge = max(far - big, big - near) > edge_jump
            z = d
            if edge and u4[1, v, u] < edge_jitter:
                z = np.float32(far)
            sig = sigma_0 + sigma_k * (np.float64(d) - z_0) ** 2
            z = np.float32(z + np.float32(gauss[k] * np.float32(sig)))
            k += 1
            drop = (edge and u4[0, v, u] < edge_dropout) or u4[3, v, u] < dropout
            if not drop and 0 < v < h - 1 and 0 < u < w - 1:
                # |cos| between the surface normal (central differences) and the ray.
                zl, zr = depth[v, u - 1], depth[v, u + 1]
                zu, zd = depth[v - 1, u], depth[v + 1, u]
                if zl > 0 and zr > 0 and zu > 0 and zd > 0:
                    xl, xr = (u - 1 - cx) / fx * zl, (u + 1 - cx) / fx * zr
                    yl, yr = (v - cy) / fy * zl, (v - cy) / fy * zr
                    xu, xd = (u - cx) / fx * zu, (u - cx) / fx * zd
                    yu, yd = (v - 1 - cy) / fy * zu, (v + 1 - cy) / fy * zd
                    ax, ay, az = xr - xl, yr - yl, zr - zl
                    bx, by, bz = xd - xu, yd - yu, zd - zu
                    nx = ay * bz - az * by
                    ny = az * bx - ax * bz
                    nz = ax * by - ay * bx
                    px, py, pz = (u - cx) / fx * d, (v - cy) / fy * d, d
                    den = np.sqrt((nx * nx + ny * ny + nz * nz) * (px * px + py * py + pz * pz))
                    if den > 0:
                        cos = abs(nx * px + ny * py + nz * pz) / den
                        p = min(max((cos_start - cos) / (cos_start - cos_full), 0.0), 1.0)
                        drop = u4[2, v, u] < p
            if drop or z < min_depth or z > max_depth:
                continue
            out[v, u] = np.float32(np.round(z / step) * step)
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
        u4 = rng.random((4, *depth.shape), dtype=np.float32)
        gauss = rng.standard_normal(int(np.count_nonzero(valid)), dtype=np.float32)
        return _depth_noise_kernel(
            np.ascontiguousarray(depth),
            u4,
            gauss,
            float(camera.fx),
            float(camera.fy),
            float(camera.cx),
            float(camera.cy),
            self.sigma_0,
            self.sigma_k,
            self.z_0,
            self.edge_jump,
            self.edge_dropout,
            self.edge_jitter,
            float(np.cos(self.grazing_start)),
            float(np.cos(self.grazing_full)),
            self.dropout,
            self.min_depth,
            self.max_depth,
            np.float32(self.depth_step),
        )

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
