"""Planning figures on the paper's 55 tasks with the true mesh as the estimate.

Usage: python benchmarks/bench_planning.py [--tasks 55] [--seed 0] [--no-execute]
       [--cache DIR] [--out tasks.jsonl] [--no-motion]

- ``plan_success``: the fraction of the tasks of ``paper_protocol(seed)`` for which
  the planner finds a complete plan when Ô is the object's true mesh at its true
  resting pose (an upper bound for the planner alone); ``plan_s`` the median
  planning time.
- ``oracle_success``: the same plans executed in simulation (physics, frames
  captured at 10 per second): the fraction the judge calls a success (inside the
  region, at rest, no unexpected contact, not dropped); ``exec_s_per_task`` the
  median wall time of one execution, frames included.
- ``active_perception``, ``handoff``: how many plans needed each, with the reasons
  in the table.
- The motion-planning figures (``roadmap_build_s``, ``roadmap_nodes``,
  ``roadmap_cached_s``, ``check_us``, ``query_ms``, ``missed_collisions`` against
  the exact check on 10,000 random states, ...) are ``benchmarks/bench_motion.py``'s,
  measured first in the same run and merged into the JSON line (``--no-motion``
  skips them).

The simulator's truth (the mesh, the pose, the judge) is read here, by the
evaluation, never by the planner's own code. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from collections import Counter
from pathlib import Path

import numpy as np

from _common import cpu_model  # benchmarks/ is on sys.path when run as a script
from bench_motion import motion_figures
from lifelong_manip.planning import ManipulationPlanner, MotionPlanner, ObjectEstimate, execute_plan
from lifelong_manip.robot import RobotModel
from lifelong_manip.sim.backend import SimRobot
from lifelong_manip.sim.objects import builtin_object
from lifelong_manip.sim.tasks import paper_protocol
from lifelong_manip.sim.world import VERDICT_SETTLE_STEPS, SimWorld


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=55)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-execute", action="store_true")
    ap.add_argument("--cache", type=Path, default=None, help="roadmap cache folder")
    ap.add_argument("--out", type=Path, default=None, help="per-task records (JSON lines)")
    ap.add_argument("--only", type=int, nargs="*", default=None, help="run these task indices")
    ap.add_argument("--no-motion", action="store_true", help="skip bench_motion's figures")
    args = ap.parse_args()
    motion_fig = {} if args.no_motion else motion_figures()
    logging.basicConfig(level=logging.WARNING)

    world = SimWorld()
    robot = SimRobot(world, np.random.default_rng(args.seed))
    model: RobotModel = robot.model
    t = time.perf_counter()
    motion = MotionPlanner(model, world.cell, world.camera, cache_dir=args.cache)
    for arm in model.arm_names:
        motion.roadmap(arm)
    roadmaps_s = time.perf_counter() - t
    planner = ManipulationPlanner(model, world.cell, world.camera, motion=motion)

    records = []
    tasks = paper_protocol(seed=args.seed)[: args.tasks]
    if args.only:
        tasks = [t for t in tasks if t.index in args.only]
    print(
        f"CPU: {cpu_model()}, {os.cpu_count()} logical cores; roadmaps ready in {roadmaps_s:.1f} s"
    )
    print(
        f"{'task':>4s} {'object':16s} {'face':>4s} {'plan':>6s} {'actions':28s} {'exec':>6s} result"
    )
    for task in tasks:
        asset = builtin_object(task.object_name)
        robot.reset()
        body = world.setup_task(task, asset)
        world.judge.start_task(body)
        est = ObjectEstimate.from_mesh(asset.mesh, world.judge.object_pose(body))  # truth
        plan = planner.plan(est, robot.joint_states())
        rec = {
            "task": task.index,
            "object": task.object_name,
            "face": task.face,
            "plan": plan.success,
            "actions": plan.kinds,
            "plan_s": plan.time_s,
            "reason": plan.reason,
        }
        exec_s = float("nan")
        if plan.success and not args.no_execute:
            t = time.perf_counter()
            result = execute_plan(robot, plan, on_frame=lambda frame, state: None)  # 10 fps
            world.settle(max_steps=VERDICT_SETTLE_STEPS)  # as the lifelong evaluation
            exec_s = time.perf_counter() - t
            verdict = world.judge.verdict()
            rec.update(
                executed=result.success,
                success=verdict.success,
                exec_s=exec_s,
                exec_reason=result.reason or verdict.reason,
            )
        else:
            rec.update(executed=False, success=False, exec_s=None, exec_reason="")
        world.judge.stop_task()
        records.append(rec)
        result_text = ("ok" if rec["success"] else rec["exec_reason"] or rec["reason"])[:90]
        print(
            f"{task.index:4d} {task.object_name:16s} {task.face:4d} {plan.time_s:6.1f} "
            f"{','.join(plan.kinds):28s} {exec_s:6.1f} {result_text}"
        )
        if args.out:
            with args.out.open("a") as f:
                f.write(json.dumps(rec) + "\n")
    world.close()

    n = len(records)
    kinds = Counter(k for r in records for k in set(r["actions"]))
    reasons = Counter(r["reason"].split(" (")[0] for r in records if r["reason"])
    executed = [r["exec_s"] for r in records if r["exec_s"] is not None]
    fig = {
        "tasks": n,
        "plan_success": sum(r["plan"] for r in records) / n,
        "plan_s": float(np.median([r["plan_s"] for r in records])),
        "oracle_success": None if args.no_execute else sum(r["success"] for r in records) / n,
        "exec_s_per_task": float(np.median(executed)) if executed else None,
        "active_perception": kinds.get("active_perception", 0),
        "handoff": kinds.get("handoff", 0),
        "roadmaps_ready_s": roadmaps_s,
    }
    keep = ("roadmap_build_s", "roadmap_nodes", "roadmap_cached_s", "check_us", "query_ms")
    fig.update(
        {k: motion_fig[k] for k in (*keep, "missed_collisions", "exact_states") if k in motion_fig}
    )
    fig["cpu"] = cpu_model()
    print("why active perception or no plan:", dict(reasons))
    for key, value in fig.items():
        print(f"  {key:18s} {value}")
    print(json.dumps(fig))


if __name__ == "__main__":
    main()
