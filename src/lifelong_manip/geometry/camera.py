"""Pinhole camera model with OpenCV axes.

Frames
------
The camera frame is OpenCV's: x to the right of the image, y down, z forward
along the optical axis. ``T_world_cam`` is the pose of the camera in the world,
so ``p_world = T_world_cam @ p_cam``. Pixel ``(u, v)`` has ``u`` along the image
columns and ``v`` along the rows; the centre of pixel ``(0, 0)`` is at
``(0.0, 0.0)`` (OpenCV's convention), so pixel ``(u, v)`` covers
``[u - 0.5, u + 0.5) x [v - 0.5, v + 0.5)``.

Depth images are ``(H, W) float32`` metres along the optical axis (z in the
camera frame, not the ray length); ``0`` marks an invalid pixel, and NaN on
input is treated as invalid too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .validation import check_points

__all__ = ["CameraModel"]


def _check_pose(T: np.ndarray, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be finite")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError(f"{name} must hold a rotation matrix in its upper-left 3x3 block")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{name} must have last row [0, 0, 0, 1], got {T[3].tolist()}")
    return T


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera: image size, intrinsics and pose.

    Parameters
    ----------
    width, height : int
        Image size in pixels (columns, rows).
    K : (3, 3) float64
        Intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    T_world_cam : (4, 4) float64
        Pose of the camera (OpenCV axes) in the world frame. Defaults to identity,
        which makes "world" coordinates camera coordinates.

    Raises
    ------
    ValueError
        If the size is not positive, K is not a valid pinhole matrix
        (positive focal lengths, zero skew, last row ``[0, 0, 1]``) or the pose is
        not a rigid transform.
    """

    width: int
    height: int
    K: np.ndarray
    T_world_cam: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must have shape (3, 3), got {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ValueError("K must be finite")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
        if K[0, 1] != 0 or K[1, 0] != 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]):
            raise ValueError(f"K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
        K = K.copy()
        K.setflags(write=False)
        T = _check_pose(self.T_world_cam, "T_world_cam").copy()
        T.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "T_world_cam", T)

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_intrinsics(
        cls,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
        T_world_cam: np.ndarray | None = None,
    ) -> CameraModel:
        """Build a camera from focal lengths and principal point (pixels)."""
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)
        return cls(width, height, K, np.eye(4) if T_world_cam is None else T_world_cam)

    def with_pose(self, T_world_cam: np.ndarray) -> CameraModel:
        """The same intrinsics at another pose ``T_world_cam (4, 4)``."""
        return CameraModel(self.width, self.height, self.K, T_world_cam)

    def crop(self, x0: int, y0: int, width: int, height: int) -> CameraModel:
        """The camera that sees the window ``[x0, x0 + width) x [y0, y0 + height)``.

        Pixel ``(u, v)`` of the crop is pixel ``(u + x0, v + y0)`` of this camera.
        Used to render only a region of interest.
        """
        K = self.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
        return CameraModel(int(width), int(height), K, self.T_world_cam)

    # ------------------------------------------------------------ properties
    @property
    def fx(self) -> float:
        """Focal length along x, pixels."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length along y, pixels."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point column, pixels."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point row, pixels."""
        return float(self.K[1, 2])

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)`` as numpy arrays have it."""
        return (self.height, self.width)

    @property
    def T_cam_world(self) -> np.ndarray:
        """Inverse of ``T_world_cam`` (4, 4)."""
        R = self.T_world_cam[:3, :3]
        T = np.eye(4)
        T[:3, :3] = R.T
        T[:3, 3] = -R.T @ self.T_world_cam[:3, 3]
        return T

    @property
    def position(self) -> np.ndarray:
        """Optical centre in the world frame (3,)."""
        return self.T_world_cam[:3, 3].copy()

    # ------------------------------------------------------------ projection
    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project camera-frame points to pixels.

        Parameters
        ----------
        points_cam : (n, 3) float
            Points in the camera frame, metres.

        Returns
        -------
        uv : (n, 2) float64
            Pixel coordinates ``(u, v)``; NaN for points with ``z <= 0``.
        z : (n,) float64
            Depth of each point along the optical axis.
        """
        points = check_points(points_cam, "points_cam", finite=False)
        z = points[:, 2]
        uv = np.full((len(points), 2), np.nan)
        front = z > 0
        uv[front, 0] = self.fx * points[front, 0] / z[front] + self.cx
        uv[front, 1] = self.fy * points[front, 1] / z[front] + self.cy
        return uv, z.copy()

    def project_world(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world-frame points ``(n, 3)`` to pixels; see :meth:`project`."""
        return self.project(self.world_to_cam(points_world))

    def world_to_cam(self, points_world: np.ndarray) -> np.ndarray:
        """Express world points ``(n, 3)`` in the camera frame ``(n, 3)``."""
        points = check_points(points_world, "points_world", finite=False)
        T = self.T_cam_world
        return points @ T[:3, :3].T + T[:3, 3]

    def cam_to_world(self, points_cam: np.ndarray) -> np.ndarray:
        """Express camera points ``(n, 3)`` in the world frame ``(n, 3)``."""
        points = check_points(points_cam, "points_cam", finite=False)
        T = self.T_world_cam
        return points @ T[:3, :3].T + T[:3, 3]

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether pixel coordinates ``uv (n, 2)`` fall inside the image, ``(n,) bool``."""
        uv = np.asarray(uv, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return (
                (uv[:, 0] >= -0.5 + margin)
                & (uv[:, 0] < self.width - 0.5 - margin)
                & (uv[:, 1] >= -0.5 + margin)
                & (uv[:, 1] < self.height - 0.5 - margin)
            )

    # ------------------------------------------------------- back-projection
    def pixel_rays(self) -> np.ndarray:
        """Viewing direction of every pixel centre in the camera frame.

        Returns
        -------
        (H, W, 3) float64
            Rays scaled so that their z component is 1: a pixel with depth ``d``
            sees the point ``d * rays[v, u]``. Normalise them for unit directions.
        """
        u = np.arange(self.width, dtype=np.float64)
        v = np.arange(self.height, dtype=np.float64)
        uu, vv = np.meshgrid(u, v)
        rays = np.empty((self.height, self.width, 3))
        rays[..., 0] = (uu - self.cx) / self.fx
        rays[..., 1] = (vv - self.cy) / self.fy
        rays[..., 2] = 1.0
        return rays

    def backproject(self, depth: np.ndarray) -> np.ndarray:
        """Back-project a depth image to an organised point image in the camera frame.

        Parameters
        ----------
        depth : (H, W) float
            Depth along the optical axis in metres; 0 or NaN is invalid.

        Returns
        -------
        (H, W, 3) float64
            The point seen by each pixel, camera frame; invalid pixels are NaN.
        """
        depth = self._check_depth(depth)
        points = self.pixel_rays() * depth[..., None]
        points[~(depth > 0)] = np.nan
        return points

    def depth_to_points(
        self,
        depth: np.ndarray,
        mask: np.ndarray | None = None,
        frame: str = "camera",
    ) -> np.ndarray:
        """Valid pixels of a depth image as a point cloud.

        Parameters
        ----------
        depth : (H, W) float
            Depth in metres; 0 or NaN is invalid.
        mask : (H, W) bool, optional
            Only these pixels are used.
        frame : {"camera", "world"}
            Frame of the returned points.

        Returns
        -------
        (n, 3) float64
            Points of the valid (and masked) pixels in row-major pixel order.
        """
        depth = self._check_depth(depth)
        valid = depth > 0
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != self.shape:
                raise ValueError(f"mask must have shape {self.shape}, got {mask.shape}")
            valid &= mask.astype(bool)
        v, u = np.nonzero(valid)
        z = depth[v, u].astype(np.float64)
        points = np.stack([(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z], axis=1)
        if frame == "camera":
            return points
        if frame == "world":
            return self.cam_to_world(points)
        raise ValueError(f"frame must be 'camera' or 'world', got {frame!r}")

    # --------------------------------------------------------------- frustum
    def frustum_corners(self, near: float, far: float) -> np.ndarray:
        """Corners of the view frustum between two depths, world frame.

        Returns
        -------
        (8, 3) float64
            The four image corners at ``near`` then at ``far``, each in the order
            top-left, top-right, bottom-right, bottom-left.
        """
        if not 0 < near < far:
            raise ValueError(f"need 0 < near < far, got near={near}, far={far}")
        u = np.array([-0.5, self.width - 0.5, self.width - 0.5, -0.5])
        v = np.array([-0.5, -0.5, self.height - 0.5, self.height - 0.5])
        rays = np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones(4)], axis=1)
        corners = np.concatenate([rays * near, rays * far])
        return self.cam_to_world(corners)

    def in_frustum(self, points_world: np.ndarray, near: float, far: float) -> np.ndarray:
        """Whether world points ``(n, 3)`` lie in the frustum ``near <= z <= far``: (n,) bool."""
        uv, z = self.project_world(points_world)
        return self.in_image(uv) & (z >= near) & (z <= far)

    # ------------------------------------------------------------- serialise
    def to_dict(self) -> dict:
        """A JSON-friendly description (intrinsics, size, ``T_world_cam``)."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "K": self.K.tolist(),
            "T_world_cam": self.T_world_cam.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> CameraModel:
        """Inverse of :meth:`to_dict`; ``K`` or ``fx, fy, cx, cy`` must be present."""
        try:
            if "K" in data:
                K = np.asarray(data["K"], dtype=np.float64)
            else:
                K = np.array(
                    [[data["fx"], 0, data["cx"]], [0, data["fy"], data["cy"]], [0, 0, 1]],
                    dtype=np.float64,
                )
            T = np.asarray(data.get("T_world_cam", np.eye(4)), dtype=np.float64)
            return cls(int(data["width"]), int(data["height"]), K, T)
        except KeyError as err:
            raise ValueError(f"camera description lacks the key {err}") from None

    # --------------------------------------------------------------- helpers
    def _check_depth(self, depth: np.ndarray) -> np.ndarray:
        depth = np.asarray(depth)
        if depth.shape != self.shape:
            raise ValueError(f"depth must have shape {self.shape} (H, W), got {depth.shape}")
        depth = depth.astype(np.float64)
        return np.where(np.isfinite(depth), depth, 0.0)
