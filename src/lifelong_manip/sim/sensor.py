"""The static RGB-D camera on the robot's torso.

A RealSense L515 at 480p: 640 x 480 with fx 459.906, fy 460.156, cx 347.191,
cy 256.039 (pixels), depth quantised at 0.25 mm (16-bit at a depth scale of
4000 per metre), with the noise of :class:`~lifelong_manip.sim.noise.DepthNoiseModel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..geometry.se3 import look_at
from .layout import SceneLayout
from .noise import DepthNoiseModel
from .rendering import BulletClient, RenderOutput, render

__all__ = ["DEPTH_SCALE", "L515_480P", "RGBDSensor", "default_camera"]

#: Intrinsics of a RealSense L515 at 640 x 480.
L515_480P = {
    "width": 640,
    "height": 480,
    "fx": 459.906,
    "fy": 460.156,
    "cx": 347.191,
    "cy": 256.039,
}
#: Units per metre of the 16-bit depth images written to disk (0.25 mm steps).
DEPTH_SCALE = 4000.0


def default_camera(layout: SceneLayout | None = None) -> CameraModel:
    """The torso camera of a layout: L515 intrinsics, looking from the mast at the pick area."""
    layout = layout or SceneLayout()
    T_world_cam = look_at(np.array(layout.camera_eye), np.array(layout.camera_target))
    return CameraModel.from_intrinsics(T_world_cam=T_world_cam, **L515_480P)


@dataclass
class RGBDSensor:
    """A camera model and its noise; captures frames from a pybullet client.

    Attributes
    ----------
    camera : CameraModel
    noise : DepthNoiseModel
    near, far : float
        Rendering clip depths (m).
    """

    camera: CameraModel = field(default_factory=default_camera)
    noise: DepthNoiseModel = field(default_factory=DepthNoiseModel)
    near: float = 0.05
    far: float = 4.0

    def render_perfect(self, client: BulletClient, segmentation: bool = True) -> RenderOutput:
        """Noise-free RGB, depth and segmentation (ground truth: judge and metrics only)."""
        return render(client, self.camera, self.near, self.far, segmentation=segmentation)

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
