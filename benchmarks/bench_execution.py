"""Execution figures: physics steps, frames during motion, the robot mask, real-time factor.

Usage: python benchmarks/bench_execution.py [--repeats 20] [--renderer auto]

- ``sim_step_ms``: one physics step (1/240 s) with both arms under position
  control, a task object on the table and the judge watching contacts, median
  over blocks of 240 steps; ``bare_step_ms`` the same without the judge.
- ``frame_ms``: one noisy RGB-D frame captured while an arm moves (render plus
  the noise model), median.
- ``mask_ms``: the robot's pixel mask from the joint states (forward kinematics,
  rasterising the link meshes, the observed depth test and a 2 px dilation),
  median; ``mask_peer_ms`` the peer, the same robot rendered by pybullet's own
  renderer in a private client holding only the robot (the previous way), on
  the same states; ``mask_speedup`` = peer / ours; ``mask_iou`` the agreement of
  the two masks.
- ``realtime_factor``: simulated seconds per wall second while the left arm
  follows a path through the pick area and frames are captured at 10 per second
  of simulated time (the callback only receives them); ``exec_frames`` their count.

The last line is one JSON object with these keys.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import pybullet as p

from _common import cpu_model  # benchmarks/ is on sys.path when run as a script
from lifelong_manip.geometry.se3 import rotation_about_axis
from lifelong_manip.robot import RobotState, default_arm_specs, default_camera
from lifelong_manip.sim.backend import SimRobot
from lifelong_manip.sim.rendering import connect, render
from lifelong_manip.sim.robot import load_arm
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import SimWorld


def _top_down(xyz):
    T = np.eye(4)
    T[:3, :3] = rotation_about_axis(np.array([0.0, 0.0, 1.0]), 0.3) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = xyz
    return T


class _PybulletMaskPeer:
    """The robot twin in a private pybullet client, rendered by pybullet (the peer)."""

    def __init__(self, renderer: str) -> None:
        self.client = connect(renderer)
        self.specs = default_arm_specs()
        self.bodies = {n: load_arm(s, self.client.id) for n, s in self.specs.items()}
        from lifelong_manip.sim.robot import joint_index_map

        self.joints = {}
        for n, b in self.bodies.items():
            jmap = joint_index_map(b, self.client.id)
            self.joints[n] = [jmap[f"panda_joint{i}"] for i in range(1, 8)]

    def mask(self, camera, state: RobotState, observed: np.ndarray) -> np.ndarray:
        import cv2

        for arm, q in state.joints.items():
            for j, v in zip(self.joints[arm], q, strict=True):
                p.resetJointState(self.bodies[arm], j, float(v), physicsClientId=self.client.id)
        depth = render(self.client, camera, segmentation=False).depth
        m = depth > 0
        m &= ~((observed > 0) & (observed < depth - 0.01))
        return cv2.dilate(m.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)

    def close(self) -> None:
        self.client.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--renderer", default="auto", choices=("auto", "egl", "tiny"))
    args = ap.parse_args()
    rng = np.random.default_rng(0)

    world = SimWorld(renderer=args.renderer)
    robot = SimRobot(world, rng)
    model = robot.model
    body = world.setup_task(Task(0, "cracker_box", 0, 0.3, (0.47, 0.05)))

    # Physics steps, bare and with the judge watching.
    bare, watched = [], []
    for _ in range(args.repeats):
        t = time.perf_counter()
        for _ in range(240):
            p.stepSimulation(physicsClientId=world.client.id)
        bare.append((time.perf_counter() - t) / 240 * 1e3)
    world.judge.start_task(body)
    for _ in range(args.repeats):
        t = time.perf_counter()
        world.step(240)
        watched.append((time.perf_counter() - t) / 240 * 1e3)

    # A path through the pick area and back, timed with frames at 10 fps.
    q_a = model.inverse_kinematics("left", _top_down([0.40, 0.18, 0.30]))
    q_b = model.inverse_kinematics("left", _top_down([0.52, -0.05, 0.35]), q_seed=q_a)
    path = np.array([q_a, q_b, q_a, model.specs["left"].home])
    frames, masks_in = [], []

    def on_frame(frame, state):
        frames.append(frame)
        masks_in.append(state)

    t = time.perf_counter()
    sim0 = world.time
    result = robot.follow_path("left", path, on_frame=on_frame, fps=10.0)
    wall = time.perf_counter() - t
    realtime = (world.time - sim0) / wall

    # Frames during motion.
    frame_ms = []
    robot.model.set_state(robot.joint_states())
    q_now = world.robot.joint_positions("left")
    world.robot.command("left", q_a)
    for _ in range(args.repeats):
        world.step(4)
        t = time.perf_counter()
        robot.capture()
        frame_ms.append((time.perf_counter() - t) * 1e3)
    world.robot.command("left", q_now)

    # The robot mask from the joint states, ours and the pybullet peer.
    camera = default_camera(world.layout)
    peer = _PybulletMaskPeer("tiny" if world.client.egl else args.renderer)
    ours_ms, peer_ms, ious = [], [], []
    pairs = list(zip(frames, masks_in, strict=True))
    model.pixel_mask(camera, pairs[0][1], pairs[0][0].depth)  # compile
    for frame, state in pairs[: args.repeats]:
        t = time.perf_counter()
        ours = model.pixel_mask(camera, state, frame.depth)
        ours_ms.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        theirs = peer.mask(camera, state, frame.depth)
        peer_ms.append((time.perf_counter() - t) * 1e3)
        union = (ours | theirs).sum()
        if union > 500:
            ious.append((ours & theirs).sum() / union)
    peer.close()
    world.close()

    fig = {
        "sim_step_ms": float(np.median(watched)),
        "bare_step_ms": float(np.median(bare)),
        "frame_ms": float(np.median(frame_ms)),
        "mask_ms": float(np.median(ours_ms)),
        "mask_peer_ms": float(np.median(peer_ms)),
        "mask_speedup": float(np.median(peer_ms) / np.median(ours_ms)),
        "mask_iou": float(np.mean(ious)) if ious else None,
        "realtime_factor": float(realtime),
        "exec_frames": len(frames),
        "exec_success": bool(result.success),
        "renderer": "egl" if world.client.egl else "tiny",
    }
    print(f"CPU: {cpu_model()}, {os.cpu_count()} logical cores; renderer {fig['renderer']}")
    print(f"{'figure':18s} {'value':>10s}  goal")
    goals = {"realtime_factor": ">= 0.5", "mask_ms": "<= 15"}
    for key, value in fig.items():
        text = f"{value:10.3f}" if isinstance(value, float) else f"{value!s:>10s}"
        print(f"{key:18s} {text}  {goals.get(key, '')}")
    print(json.dumps(fig))


if __name__ == "__main__":
    main()
