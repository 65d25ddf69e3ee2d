"""The simulated torso camera: renders through the camera model and adds the sensor's noise.

The camera model itself (L515 intrinsics, mounting) is the robot's configuration,
:func:`lifelong_manip.robot.camera.default_camera`; the noise is
:class:`~lifelong_manip.sim.noise.DepthNoiseModel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame
from ..robot.camera import default_camera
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
