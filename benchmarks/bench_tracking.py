"""Tracking as the pipeline sees it: the object in the suction cup, moved by physics.

Usage: python benchmarks/bench_tracking.py [--seed 0] [--fps 10]

The sugar box lies on the table; a TSDF model starts from the first view (the
robot masked out by its own model). The suction arm picks it from above, lifts
it in front of the camera and turns it 180 degrees about the vertical through
``SimRobot.follow_path`` (position control, physics steps), while frames are
captured at ``--fps`` per second of simulated time. Every frame: the robot's
pixel mask from the joint states, one tracker step from the tool's forward
kinematics (the end-effector motion), fusion.

- ``track_err_mm``, ``track_err_deg``: mean error of the tracked pose against
  the simulator's truth (read here, by the evaluation, only to score), up to the
  box's symmetries.
- ``track_fps``: frames per second of mask + tracking + fusion (not the simulator).
- ``mask_ms``, ``track_ms``: their shares per frame; ``frames``, ``lost``.

The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from _common import machine  # benchmarks/ is on sys.path when run as a script
from lifelong_manip.geometry.se3 import rotation_about_axis
from lifelong_manip.perception import find_table, segment_object
from lifelong_manip.planning import ObjectEstimate, suction_points
from lifelong_manip.pose import Tracker, TrackerConfig
from lifelong_manip.pose.metrics import symmetric_pose_errors
from lifelong_manip.sim.backend import SimRobot
from lifelong_manip.sim.objects import builtin_object
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import SimWorld
from lifelong_manip.tsdf import TSDFVolume

ARM = "left"


def _top_down(xyz, yaw=0.0):
    T = np.eye(4)
    T[:3, :3] = rotation_about_axis(np.array([0.0, 0.0, 1.0]), yaw) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = xyz
    return T


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fps", type=float, default=10.0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)

    world = SimWorld()
    robot = SimRobot(world, rng)
    model = robot.model
    asset = builtin_object("sugar_box")
    body = world.setup_task(Task(0, "sugar_box", 2, 0.4, (0.45, 0.05)), asset)

    # The first view: the model starts from what the camera sees, the robot masked out.
    frame = robot.capture()
    state = robot.joint_states()
    robot_mask = model.pixel_mask(frame.camera, state, frame.depth)
    table = find_table(frame, rng, exclude=robot_mask)
    mask = segment_object(frame, table, exclude=robot_mask, workspace=world.layout.workspace())
    volume = TSDFVolume.from_first_view(frame, mask, table)
    T_true0 = world.judge.object_pose(body)  # truth, for scoring only
    T_asset_model = np.linalg.inv(T_true0) @ volume.T_world_obj

    # A scripted pick from above at the model's best suction point (the pipeline plans it).
    points = suction_points(ObjectEstimate.from_tsdf(volume, volume.T_world_obj))
    if not points:
        raise SystemExit("no suction point on the first view's model")
    T_tool = volume.T_world_obj @ points[0].T_obj_tool()
    centre, top = T_tool[:3, 3], float(T_tool[2, 3])

    def go(xyz, yaw=0.0, on_frame=None):
        q = model.inverse_kinematics(ARM, _top_down(xyz, yaw), q_seed=state.joints[ARM])
        if q is None:
            raise SystemExit(f"no IK for {xyz}")
        state.joints[ARM] = q
        return robot.follow_path(ARM, [q], on_frame=on_frame, fps=args.fps)

    for z in (top + 0.10, top + 0.002):
        moved = go([centre[0], centre[1], z])
        if not moved.success:
            raise SystemExit(f"the approach failed: {moved.reason}")
    sealed = robot.suction_on()
    if not sealed.success:
        raise SystemExit(f"the pick failed: {sealed.reason}")

    tracker = Tracker(
        volume, volume.T_world_obj, np.random.default_rng(args.seed + 1), TrackerConfig()
    )
    ee_prev = model.tool_pose(ARM, robot.joint_states().joints[ARM])
    errors, t_mask, t_track, lost = [], 0.0, 0.0, 0

    def on_frame(frame, state):
        nonlocal ee_prev, t_mask, t_track, lost
        t0 = time.perf_counter()
        exclude = model.pixel_mask(frame.camera, state, frame.depth)
        t1 = time.perf_counter()
        ee = model.tool_pose(ARM, state.joints[ARM])
        result = tracker.step(frame, ee_prev, ee, exclude=exclude)
        t2 = time.perf_counter()
        t_mask += t1 - t0
        t_track += t2 - t1
        ee_prev = ee
        lost += bool(result.lost)
        truth = world.judge.object_pose(body)  # scoring only
        mm, deg = symmetric_pose_errors(
            result.T_world_obj @ np.linalg.inv(T_asset_model), truth, asset.symmetries
        )
        errors.append((1000 * mm, deg))

    view = np.asarray(world.layout.handoff_center) + np.array([0.0, 0.0, 0.05])
    go([centre[0], centre[1], top + 0.15], on_frame=on_frame)
    go(view, on_frame=on_frame)
    q_view = state.joints[ARM]
    lower, upper = model.joint_limits(ARM)
    sign = 1.0 if q_view[6] + np.pi <= upper[6] else -1.0
    turn = np.array(
        [q_view + sign * np.array([0, 0, 0, 0, 0, 0, np.pi * k / 8]) for k in range(1, 9)]
    )
    robot.follow_path(ARM, np.clip(turn, lower, upper), on_frame=on_frame, fps=args.fps)
    world.close()

    errors = np.array(errors)
    n = len(errors)
    fig = {
        "frames": n,
        "track_err_mm": float(errors[:, 0].mean()),
        "track_err_deg": float(errors[:, 1].mean()),
        "track_err_mm_max": float(errors[:, 0].max()),
        "track_fps": n / (t_mask + t_track),
        "mask_ms": 1000 * t_mask / n,
        "track_ms": 1000 * t_track / n,
        "lost": lost,
    }
    print(f"CPU: {machine()}")
    goals = {"track_err_mm": "<= 5", "track_err_deg": "<= 3", "track_fps": ">= 15"}
    for key, value in fig.items():
        print(f"  {key:18s} {value:10.3f}  {goals.get(key, '')}")
    print(json.dumps(fig))


if __name__ == "__main__":
    main()
