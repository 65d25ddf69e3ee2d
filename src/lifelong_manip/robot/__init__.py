"""What the robot knows about itself, and the interface a robot back end implements.

The arms (URDFs, bases, tools, home poses), their kinematics and inverse
kinematics, the robot's own pixel mask, the torso camera's model, the cell's
static geometry and the target region: everything a real robot has from its
configuration and encoders, and nothing read from a simulator. The
:class:`Robot` protocol is what the pipeline drives; the simulator implements
it in :class:`lifelong_manip.sim.backend.SimRobot`.
"""

from .arms import (
    ARM_JOINTS,
    FINGER_JOINTS,
    ArmSpec,
    ParallelGripper,
    RobotState,
    SuctionTool,
    default_arm_specs,
)
from .camera import DEPTH_SCALE, L515_480P, default_camera
from .cell import CellBox, StaticCell
from .interface import DEFAULT_FPS, ActionResult, FrameCallback, MotionResult, Robot
from .kinematics import KinematicChain
from .layout import Box2D, SceneLayout
from .mask import rasterize_depth
from .model import RobotModel
from .region import TargetRegion

__all__ = [
    "ARM_JOINTS",
    "DEFAULT_FPS",
    "DEPTH_SCALE",
    "FINGER_JOINTS",
    "L515_480P",
    "ActionResult",
    "ArmSpec",
    "Box2D",
    "CellBox",
    "FrameCallback",
    "KinematicChain",
    "MotionResult",
    "ParallelGripper",
    "Robot",
    "RobotModel",
    "RobotState",
    "SceneLayout",
    "StaticCell",
    "SuctionTool",
    "TargetRegion",
    "default_arm_specs",
    "default_camera",
    "rasterize_depth",
]
