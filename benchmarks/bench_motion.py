"""Motion-planning core: roadmap build and load, collision-check cost, lazy A* queries, exact peer.

Usage::

    python benchmarks/bench_motion.py [--nodes 1500] [--states 10000] [--queries 60] [--quick]

Prints the CPU model, a table, and as its last line one JSON object with
``roadmap_build_s``, ``roadmap_nodes``, ``roadmap_cached_s``, ``check_us``,
``query_ms`` (median over the held-object queries that needed the roadmap,
i.e. whose straight segment was blocked), ``missed_collisions``,
``false_alarm_rate`` and more.

The exact peer is coal (``pip install coal``): the distance between the link
meshes (the gripper's fingers at a random opening) and the cell's boxes, the
other arm's meshes at home and the arm's own covered link pairs. A missed
collision is a state whose exact distance is below the checker's margin while
the sphere check calls it free; a false alarm is a state whose exact distance
is at least the margin while the spheres flag it.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import cpu_model
from lifelong_manip.planning.collision import AttachedObject, CollisionModel
from lifelong_manip.planning.exact import (
    ExactCollisionPeer,  # benchmarks/ is on sys.path when run as a script
)
from lifelong_manip.planning.motion import MotionPlanner
from lifelong_manip.planning.roadmap import RoadmapConfig, load_or_build
from lifelong_manip.robot import RobotModel, StaticCell, default_camera


def top_down(xyz, yaw=0.0):
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = xyz
    return T


def box_points(size, step=0.01):
    """Surface points of a box hanging from the tool (tool frame, +z = approach axis)."""
    axes = [np.linspace(-a / 2, a / 2, int(np.ceil(a / step)) + 1) for a in size[:2]]
    axes.append(np.linspace(0.0, size[2], int(np.ceil(size[2] / step)) + 1))
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    on = (
        np.isclose(np.abs(g[:, 0]), size[0] / 2)
        | np.isclose(np.abs(g[:, 1]), size[1] / 2)
        | np.isclose(g[:, 2], 0.0)
        | np.isclose(g[:, 2], size[2])
    )
    return g[on]


def bench_exact(model, cm, n_states, rng):
    peer = ExactCollisionPeer(model, cm)
    missed = false_alarm = exact_free = exact_coll = 0
    cutoff = 0.2
    t0 = time.perf_counter()
    per_arm = n_states // len(model.arm_names)
    worst = []
    for arm in model.arm_names:
        lo, hi = model.joint_limits(arm)
        for q in rng.uniform(lo, hi, size=(per_arm, 7)):
            opening = rng.uniform(0.0, 0.08)
            # Only "below the margin or not" matters: pairs surely farther are skipped.
            d = peer.distance(arm, q, opening, cm.margin)
            flagged = cm.in_collision(arm, q)
            if d < cm.margin:
                exact_coll += 1
                missed += not flagged
            else:
                exact_free += 1
                false_alarm += flagged
                if flagged:
                    worst.append(peer.distance(arm, q, opening, cutoff))
    return {
        "exact_states": per_arm * len(model.arm_names),
        "exact_colliding": exact_coll,
        "exact_free": exact_free,
        "missed_collisions": int(missed),
        "false_alarms": int(false_alarm),
        "false_alarm_rate": false_alarm / max(exact_free, 1),
        "false_alarm_max_clearance_m": float(max(worst)) if worst else 0.0,
        "exact_s": time.perf_counter() - t0,
    }


def bench_check(model, cm, rng, n=20000):
    out = {}
    for arm in model.arm_names:
        lo, hi = model.joint_limits(arm)
        qs = rng.uniform(lo, hi, size=(n, 7))
        free = qs[cm.states_free(arm, qs)]
        cm.in_collision(arm, free[0])
        t = time.perf_counter()
        for q in free:
            cm.in_collision(arm, q)
        out[f"check_us_{arm}"] = 1e6 * (time.perf_counter() - t) / len(free)
        t = time.perf_counter()
        cm.states_free(arm, free)
        out[f"check_kernel_us_{arm}"] = 1e6 * (time.perf_counter() - t) / len(free)
    out["check_us"] = float(np.mean([out[f"check_us_{a}"] for a in model.arm_names]))
    out["check_kernel_us"] = float(np.mean([out[f"check_kernel_us_{a}"] for a in model.arm_names]))
    return out


def _sample_pose(rng, layout, where):
    if where == "pick":
        x = rng.uniform(layout.pick_area.x_min, layout.pick_area.x_max)
        y = rng.uniform(layout.pick_area.y_min, layout.pick_area.y_max)
        return top_down((x, y, rng.uniform(0.22, 0.32)), rng.uniform(-np.pi / 2, np.pi / 2))
    if where == "handoff":
        hx, hy, hz = layout.handoff_center
        d = rng.uniform(-layout.handoff_radius, layout.handoff_radius, size=3)
        return top_down((hx + d[0], hy + d[1], hz + d[2]), rng.uniform(-np.pi / 2, np.pi / 2))
    bx, by = layout.bin_center_xy
    xyz = (bx + rng.uniform(-0.05, 0.05), by + rng.uniform(-0.02, 0.02), rng.uniform(0.3, 0.4))
    return top_down(xyz, rng.choice([0.0, np.pi / 2]))


#: The moves of a task with an object held: the suction arm from the pick area to
#: the handoff zone, the gripper from the pick area or the handoff zone to the bin.
ROUTES = {"left": [("pick", "handoff")], "right": [("pick", "bin"), ("handoff", "bin")]}


def query_set(planner, arm, rng, n, held):
    """Start/goal pairs along the arm's routes (alternating directions), IK free of the object."""
    layout = planner.cell.layout
    pairs = []
    tries = 0
    while len(pairs) < n and tries < 30 * n:
        tries += 1
        a, b = ROUTES[arm][len(pairs) % len(ROUTES[arm])]
        qa = planner.inverse_kinematics(arm, _sample_pose(rng, layout, a), attached=held)
        qb = planner.inverse_kinematics(arm, _sample_pose(rng, layout, b), attached=held)
        if qa is None or qb is None:
            continue
        pairs.append((qa, qb) if len(pairs) % 2 == 0 else (qb, qa))
    return pairs


def bench_queries(planner, rng, n):
    rows = []  # (ms, edges checked, searches, success, direct)
    for arm in planner.model.arm_names:
        held = AttachedObject(arm, box_points((0.06, 0.06, 0.12)))
        for qa, qb in query_set(planner, arm, rng, n // 2, held):
            plan = planner.plan(arm, qa, qb, attached=held)
            direct = plan.success and plan.searches == 0
            rows.append(
                (1000 * plan.time_s, plan.edges_checked, plan.searches, plan.success, direct)
            )
    r = np.array(rows, dtype=np.float64).reshape(-1, 5)
    lazy = r[r[:, 4] == 0]  # queries that went through the roadmap (the direct segment blocked)
    med = lambda x: float(np.median(x)) if len(x) else float("nan")  # noqa: E731
    return {
        "query_ms": med(lazy[:, 0]),
        "query_ms_p90": float(np.percentile(lazy[:, 0], 90)) if len(lazy) else float("nan"),
        "query_ms_all": med(r[:, 0]),
        "query_success": float(r[:, 3].mean()) if len(r) else float("nan"),
        "queries": int(len(r)),
        "queries_direct": int(r[:, 4].sum()),
        "query_edges_checked_median": med(lazy[:, 1]),
        "query_searches_median": med(lazy[:, 2]),
    }


def bench_ompl(model, cm, camera, arm, seconds):
    """OMPL's PRMstar grown for ``seconds`` with the same checker (eager edges): its milestones."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
    except ImportError:
        return {"ompl": "not installed"}
    lo, hi = model.joint_limits(arm)
    space = ob.RealVectorStateSpace(7)
    bounds = ob.RealVectorBounds(7)
    for i in range(7):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    chain = model.chains[arm]
    tool = chain.link_index[model.specs[arm].tool.link]

    def valid(state) -> bool:
        q = np.array([state[i] for i in range(7)])
        if cm.in_collision(arm, q):
            return False
        p = chain.fk(q)[tool, :3, 3]
        uv, z = camera.project_world(p[None])
        return bool(camera.in_image(uv, 20.0)[0] and z[0] > 0.15)

    si.setStateValidityChecker(valid)
    si.setStateValidityCheckingResolution(0.02 / space.getMaximumExtent())
    si.setup()
    planner = og.PRMstar(si)
    planner.setProblemDefinition(ob.ProblemDefinition(si))
    planner.setup()
    t = time.perf_counter()
    planner.growRoadmap(float(seconds))
    grown = time.perf_counter() - t
    data = ob.PlannerData(si)
    planner.getPlannerData(data)
    return {"ompl_prmstar_s": grown, "ompl_prmstar_nodes": int(data.numVertices())}


def motion_figures(
    nodes: int = 1500,
    states: int = 10000,
    queries: int = 60,
    ompl_s: float = 20.0,
    cache: Path | None = None,
) -> dict:
    """The motion-planning figures (roadmaps, checks, queries, the exact and OMPL peers)."""
    rng = np.random.default_rng(0)
    model = RobotModel()
    cell = StaticCell.from_layout()
    camera = default_camera()
    t = time.perf_counter()
    cm = CollisionModel(model, cell)
    collision_model_s = time.perf_counter() - t
    config = RoadmapConfig(n_nodes=nodes)
    figures: dict = {"cpu": cpu_model(), "collision_model_s": collision_model_s}
    figures["spheres"] = {a: int(len(s.radii)) for a, s in cm.spheres.items()}
    with tempfile.TemporaryDirectory() as tmp:
        cache = cache or Path(tmp)
        t = time.perf_counter()
        roadmaps = {a: load_or_build(model, cm, camera, a, config, cache) for a in model.arm_names}
        figures["roadmap_build_s"] = time.perf_counter() - t
        figures["roadmap_nodes"] = int(sum(len(r) for r in roadmaps.values()))
        figures["roadmap_edges"] = int(sum(r.n_edges for r in roadmaps.values()))
        figures["roadmap_k"] = int(roadmaps[model.arm_names[0]].meta["k"])
        figures["roadmap_task_nodes"] = int(sum(r.meta["n_task_nodes"] for r in roadmaps.values()))
        t = time.perf_counter()
        for a in model.arm_names:
            load_or_build(model, cm, camera, a, config, cache)
        figures["roadmap_cached_s"] = time.perf_counter() - t
        planner = MotionPlanner(model, cell, camera, cache_dir=cache, config=config, collision=cm)
        figures.update(bench_check(model, cm, rng))
        figures.update(bench_queries(planner, rng, queries))
        figures.update(bench_exact(model, cm, states, rng))
        figures.update(
            bench_ompl(model, cm, camera, "right", min(ompl_s, figures["roadmap_build_s"] / 2))
        )
    figures["roadmap"] = "own PRM* (k-nearest rule, numba-batched edge checks)"
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=1500, help="random nodes per arm")
    parser.add_argument("--states", type=int, default=10000, help="states for the exact peer")
    parser.add_argument("--queries", type=int, default=60, help="lazy A* queries (both arms)")
    parser.add_argument("--ompl-s", type=float, default=20.0, help="seconds to grow OMPL PRMstar")
    parser.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    parser.add_argument("--cache", type=Path, help="keep the roadmaps here (default: a temp dir)")
    args = parser.parse_args()
    if args.quick:
        args.nodes, args.states, args.queries, args.ompl_s = 200, 400, 10, 3.0
    print(f"CPU: {cpu_model()}")
    figures = motion_figures(args.nodes, args.states, args.queries, args.ompl_s, args.cache)
    rows = [
        ("collision model (sphere fit)", f"{figures['collision_model_s']:.2f} s"),
        ("spheres per arm", str(figures["spheres"])),
        ("roadmap build (both arms)", f"{figures['roadmap_build_s']:.1f} s"),
        ("roadmap nodes / edges", f"{figures['roadmap_nodes']} / {figures['roadmap_edges']}"),
        ("roadmap load (both arms)", f"{figures['roadmap_cached_s']:.3f} s"),
        ("check, one state via API", f"{figures['check_us']:.1f} us"),
        ("check, one state in a batch", f"{figures['check_kernel_us']:.1f} us"),
        ("lazy A* query, median (held)", f"{figures['query_ms']:.1f} ms"),
        ("lazy A* query, 90th percentile", f"{figures['query_ms_p90']:.1f} ms"),
        ("all queries incl. direct, median", f"{figures['query_ms_all']:.1f} ms"),
        ("queries answered by the direct segment", str(figures["queries_direct"])),
        ("query success", f"{figures['query_success']:.2f} of {figures['queries']}"),
        ("exact peer states", str(figures["exact_states"])),
        ("missed collisions", str(figures["missed_collisions"])),
        ("false alarm rate", f"{figures['false_alarm_rate']:.3f}"),
        ("largest clearance flagged", f"{figures['false_alarm_max_clearance_m'] * 100:.1f} cm"),
    ]
    if "ompl_prmstar_nodes" in figures:
        rows.append(
            (
                "OMPL PRMstar (eager) nodes",
                f"{figures['ompl_prmstar_nodes']} in {figures['ompl_prmstar_s']:.1f} s",
            )
        )
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
