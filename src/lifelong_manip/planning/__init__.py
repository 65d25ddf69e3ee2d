"""Manipulation planning: grasps, suction points, placements, the decision, motion.

From the object estimate Ô = S ∪ U (:class:`ObjectEstimate`) the planner
decides how to pick the object, whether to look at it more closely first
(active perception) or pass it to the other hand (handoff), where it goes in
the target region, and how each arm moves there without collision
(PRM* roadmaps queried with lazy A*). It knows the robot and the cell only
through :mod:`lifelong_manip.robot`.
"""

from .actions import ActivePerception, Handoff, Pick, Place, PutDown, TaskPlan
from .collision import AttachedObject, CollisionModel
from .estimate import ObjectEstimate, grid_subsample
from .exact import ExactCollisionPeer
from .execute import ExecutionResult, HoldCallback, execute_plan, let_go
from .grasps import GraspConfig, ParallelGrasp, antipodal_grasps, gripper_boxes
from .lazy_astar import lazy_astar
from .motion import MotionPlan, MotionPlanner
from .placement import (
    Placement,
    axis_rotations,
    footprint_inside,
    placements,
    settles_inside,
    tilted_placement,
    tipped_footprint,
)
from .planner import ManipulationPlanner, PlannerConfig
from .roadmap import Roadmap, RoadmapConfig, load_or_build
from .suction import SuctionConfig, SuctionPoint, suction_points

__all__ = [
    "ActivePerception",
    "AttachedObject",
    "CollisionModel",
    "ExactCollisionPeer",
    "ExecutionResult",
    "HoldCallback",
    "GraspConfig",
    "Handoff",
    "ManipulationPlanner",
    "MotionPlan",
    "MotionPlanner",
    "ObjectEstimate",
    "ParallelGrasp",
    "Pick",
    "Place",
    "Placement",
    "PutDown",
    "PlannerConfig",
    "Roadmap",
    "RoadmapConfig",
    "SuctionConfig",
    "SuctionPoint",
    "TaskPlan",
    "antipodal_grasps",
    "axis_rotations",
    "execute_plan",
    "let_go",
    "grid_subsample",
    "gripper_boxes",
    "lazy_astar",
    "footprint_inside",
    "load_or_build",
    "placements",
    "suction_points",
    "settles_inside",
    "tilted_placement",
    "tipped_footprint",
]
