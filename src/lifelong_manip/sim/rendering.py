"""PyBullet rendering through a :class:`~lifelong_manip.geometry.CameraModel`.

PyBullet renders with OpenGL conventions (camera looking down -z, y up, a
normalised depth buffer). This module turns an OpenCV pinhole camera into
pybullet's view and projection matrices so that pixel ``(u, v)`` of the
rendered image is exactly pixel ``(u, v)`` of the camera model, and turns the
depth buffer back into metric depth along the optical axis.

Renderers: the EGL plugin (hardware OpenGL or Mesa's software rasteriser,
headless) when it loads, else TinyRenderer (pure CPU). The plugin must be
loaded before any body is created; :func:`connect` does that.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pkgutil
import sys
from dataclasses import dataclass

import numpy as np
import pybullet as p

from ..geometry.camera import CameraModel

__all__ = ["BulletClient", "connect", "render", "view_matrix", "projection_matrix", "RenderOutput"]

logger = logging.getLogger(__name__)

# Clients of this process that hold the EGL plugin. Two at once corrupt each other's
# images (seen with pybullet 3.2.7 on Mesa), so later clients fall back to TinyRenderer.
_EGL_CLIENTS: set[int] = set()

# OpenCV camera axes (x right, y down, z forward) -> OpenGL (x right, y up, z back).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout (the EGL plugin and pybullet print banners there)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


@dataclass
class BulletClient:
    """A pybullet physics client and the renderer it uses.

    Attributes
    ----------
    id : int
        The ``physicsClientId`` to pass to every pybullet call.
    egl : bool
        Whether the EGL renderer plugin was loaded; if not, TinyRenderer is used.
    """

    id: int
    egl: bool
    _plugin: int = -1

    @property
    def renderer(self) -> int:
        """The pybullet renderer flag to pass to ``getCameraImage``."""
        return p.ER_BULLET_HARDWARE_OPENGL if self.egl else p.ER_TINY_RENDERER

    @property
    def renderer_name(self) -> str:
        """``"egl"`` or ``"tiny"``."""
        return "egl" if self.egl else "tiny"

    def close(self) -> None:
        """Unload the plugin and disconnect (idempotent)."""
        if self.id < 0:
            return
        with _quiet_stdout():
            if self._plugin >= 0:
                p.unloadPlugin(self._plugin, physicsClientId=self.id)
            p.disconnect(self.id)
        _EGL_CLIENTS.discard(self.id)
        self.id = -1


def connect(renderer: str = "auto") -> BulletClient:
    """Start a headless (DIRECT) pybullet client with a renderer.

    Parameters
    ----------
    renderer : {"auto", "egl", "tiny"}
        ``"auto"`` loads the EGL plugin when it is available and no other client
        of this process holds it, and falls back to TinyRenderer; ``"egl"`` raises
        if the plugin does not load or another client holds it.

    Returns
    -------
    BulletClient
        A client with no bodies yet (the EGL plugin must precede every body).
    """
    if renderer not in ("auto", "egl", "tiny"):
        raise ValueError(f"renderer must be 'auto', 'egl' or 'tiny', got {renderer!r}")
    with _quiet_stdout():
        cid = p.connect(p.DIRECT)
    plugin = -1
    if _EGL_CLIENTS and renderer != "tiny":
        if renderer == "egl":
            p.disconnect(cid)
            raise RuntimeError(
                "another pybullet client of this process holds the EGL renderer; close it "
                "first or use renderer='tiny'"
            )
        logger.info("another client holds the EGL renderer; this one uses TinyRenderer")
        renderer = "tiny"
    if renderer in ("auto", "egl"):
        loader = pkgutil.get_loader("eglRenderer")
        if loader is not None:
            with _quiet_stdout():
                plugin = p.loadPlugin(
                    loader.get_filename(), "_eglRendererPlugin", physicsClientId=cid
                )
        if plugin < 0:
            if renderer == "egl":
                p.disconnect(cid)
                raise RuntimeError("the pybullet EGL renderer plugin could not be loaded")
            logger.info("EGL renderer plugin not available; using TinyRenderer")
    if plugin >= 0:
        _EGL_CLIENTS.add(cid)
    return BulletClient(id=cid, egl=plugin >= 0, _plugin=plugin)


def view_matrix(camera: CameraModel) -> list[float]:
    """PyBullet's 16-float column-major view matrix for an OpenCV camera pose."""
    T_gl_world = _CV_TO_GL @ camera.T_cam_world
    return T_gl_world.T.reshape(-1).tolist()


def projection_matrix(camera: CameraModel, near: float, far: float) -> list[float]:
    """PyBullet's 16-float column-major projection matrix matching the intrinsics.

    Maps pixel centres exactly: a point that projects to ``(u, v)`` with K lands on
    the centre of pixel ``(u, v)`` of the rendered image.
    """
    w, h = camera.width, camera.height
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * fx / w
    P[1, 1] = 2.0 * fy / h
    # OpenGL x_ndc = 2 (u + 0.5) / w - 1 with u the pixel index; pixel centre u = fx x/z + cx.
    P[0, 2] = 1.0 - 2.0 * (cx + 0.5) / w
    P[1, 2] = 2.0 * (cy + 0.5) / h - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P.T.reshape(-1).tolist()


def _camera_image(client: BulletClient, camera: CameraModel, near, far, flags, shadow):
    return p.getCameraImage(
        camera.width,
        camera.height,
        viewMatrix=view_matrix(camera),
        projectionMatrix=projection_matrix(camera, near, far),
        renderer=client.renderer,
        flags=flags,
        shadow=int(shadow),
        lightDirection=[0.4, 0.2, 1.0],
        physicsClientId=client.id,
    )


@dataclass
class RenderOutput:
    """One rendered image set.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float32
        Metres along the optical axis; 0 where nothing was hit (beyond ``far``).
    segmentation : (H, W) int32 or None
        PyBullet body ids (-1 = background). Simulator ground truth: only the
        judge and the metrics may read it.
    """

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray | None


def render(
    client: BulletClient,
    camera: CameraModel,
    near: float = 0.05,
    far: float = 4.0,
    segmentation: bool = True,
    shadow: bool = False,
) -> RenderOutput:
    """Render RGB, metric depth and (optionally) body segmentation.

    Parameters
    ----------
    client : BulletClient
    camera : CameraModel
        Image size, intrinsics and pose of the virtual camera.
    near, far : float
        Clipping depths in metres.
    segmentation : bool
        Whether to return the body-id image (skipping it is faster on TinyRenderer).
    shadow : bool
        Cast shadows (TinyRenderer only).
    """
    flags = 0 if segmentation else p.ER_NO_SEGMENTATION_MASK
    # The EGL plugin prints its GL vendor whenever it (re)allocates a frame buffer.
    with _quiet_stdout() if client.egl else contextlib.nullcontext():
        _, _, rgba, zbuf, seg = _camera_image(client, camera, near, far, flags, shadow)
    shape = (camera.height, camera.width)
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(*shape, 4)[..., :3].copy()
    zbuf = np.asarray(zbuf, dtype=np.float64).reshape(shape)
    depth = far * near / (far - (far - near) * zbuf)
    depth[zbuf >= 1.0 - 1e-7] = 0.0
    seg_img = np.asarray(seg, dtype=np.int32).reshape(shape) if segmentation else None
    if seg_img is not None:
        # Bits above 24 encode the link index when that flag is set; keep the body id.
        seg_img = np.where(seg_img >= 0, seg_img & ((1 << 24) - 1), -1)
    return RenderOutput(rgb=rgb, depth=depth.astype(np.float32), segmentation=seg_img)
