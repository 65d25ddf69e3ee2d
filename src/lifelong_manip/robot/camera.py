"""The torso camera as the robot's configuration knows it: intrinsics and mounting.

A RealSense L515 at 480p: 640 x 480 with fx 459.906, fy 460.156, cx 347.191,
cy 256.039 (pixels), depth quantised at 0.25 mm (16-bit at a depth scale of
4000 per metre). Its extrinsics come from the layout's mast (calibration, on a
real robot). The simulator renders through the same model and adds its noise.
"""

from __future__ import annotations

import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.se3 import look_at
from .layout import SceneLayout

__all__ = ["DEPTH_SCALE", "L515_480P", "default_camera"]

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
