"""The simulated torso camera: renders through the camera model and adds the sensor's noise.

The camera model itself (L515 intrinsics, mounting) is the robot's configuration,
:func:`lifelong_manip.robot.camera.default_camera`; the noise is
:class:`~lifelong_manip.sim.noise.DepthNoiseModel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..robot.camera import default_camera
from ..robot.cell import FLOOR_Z
from .noise import DepthNoiseModel
from .rendering import BulletClient, RenderOutput, render

__all__ = ["RGBDSensor"]


@dataclass
class RGBDSensor:
    """A camera model and its noise; captures frames from a pybullet client.

    Attributes
    ----------
    camera : CameraModel
    noise : DepthNoiseModel
    near, far : float
        Rendering clip depths (m).
    floor_z : float or None
        Height of the room's floor: a ray that hits nothing in the scene ends on
        it, as in a room (a valid depth, which carves free space), instead of in an
        empty sky. The floor is drawn here rather than as a pybullet visual body,
        which would make pybullet's EGL renderer give new bodies wrong textures.
        None: no floor.
    floor_rgb : (3,) int
        The floor's colour.
    """

    camera: CameraModel = field(default_factory=default_camera)
    noise: DepthNoiseModel = field(default_factory=DepthNoiseModel)
    near: float = 0.05
    far: float = 4.0
    floor_z: float | None = FLOOR_Z
    floor_rgb: tuple[int, int, int] = (107, 107, 115)

    def render_perfect(self, client: BulletClient, segmentation: bool = True) -> RenderOutput:
        """Noise-free RGB, depth and segmentation (ground truth: judge and metrics only)."""
        out = render(client, self.camera, self.near, self.far, segmentation=segmentation)
        floor = self._floor_depth()
        if floor is None:
            return out
        empty = (out.depth <= 0) & (floor > 0)
        depth = np.where(empty, floor, out.depth).astype(np.float32)
        rgb = out.rgb.copy()
        rgb[empty] = self.floor_rgb
        return replace(out, rgb=rgb, depth=depth)

    def _floor_depth(self) -> np.ndarray | None:
        """Depth ``(H, W)`` of the floor plane along each pixel's ray (0 where it misses)."""
        if self.floor_z is None:
            return None
        cam = self.camera
        key = (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height, cam.T_world_cam.tobytes())
        cached = getattr(self, "_floor_cache", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        u, v = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
        rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], axis=-1)
        dz = rays @ cam.T_world_cam[2, :3]  # world z of each ray per metre of depth
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(dz < 0, (self.floor_z - cam.T_world_cam[2, 3]) / dz, 0.0)
        depth = np.where((depth > self.near) & (depth < self.far), depth, 0.0).astype(np.float32)
        self._floor_cache = (key, depth)
        return depth

    def capture(
        self, client: BulletClient, rng: np.random.Generator, time: float = 0.0
    ) -> RGBDFrame:
        """What the real camera would give: noisy RGB and depth, no segmentation."""
        out = self.render_perfect(client, segmentation=False)
        return self.corrupt(out, rng, time)

    def corrupt(self, out: RenderOutput, rng: np.random.Generator, time: float = 0.0) -> RGBDFrame:
        """Apply the noise model to a perfect rendering."""
        depth = self.noise.apply_depth(out.depth, self.camera, rng)
        rgb = self.noise.apply_rgb(out.rgb, rng)
        return RGBDFrame(rgb=rgb, depth=depth, camera=self.camera, time=time)
