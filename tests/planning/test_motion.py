"""Motion planning: lazy A* queries on the roadmap, clean failures, and execution in simulation."""

import numpy as np
import pytest

from lifelong_manip.planning.collision import AttachedObject
from lifelong_manip.planning.motion import MotionPlan, MotionPlanner
from lifelong_manip.planning.roadmap import RoadmapConfig
from lifelong_manip.robot import RobotModel, StaticCell, default_camera

CONFIG = RoadmapConfig(n_nodes=250, seed=0)


def _top_down(xyz, yaw=0.0):
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = xyz
    return T


def _box_points(size, offset=0.0, step=0.01):
    """Points on the surface of a box hanging from the tool (tool frame, +z = approach)."""
    sx, sy, sz = size
    xs = np.linspace(-sx / 2, sx / 2, max(2, int(np.ceil(sx / step)) + 1))
    ys = np.linspace(-sy / 2, sy / 2, max(2, int(np.ceil(sy / step)) + 1))
    zs = np.linspace(offset, offset + sz, max(2, int(np.ceil(sz / step)) + 1))
    g = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
    on = (
        np.isclose(np.abs(g[:, 0]), sx / 2)
        | np.isclose(np.abs(g[:, 1]), sy / 2)
        | np.isclose(g[:, 2], offset)
        | np.isclose(g[:, 2], offset + sz)
    )
    return g[on]


@pytest.fixture(scope="module")
def planner(tmp_path_factory):
    model = RobotModel()
    cell = StaticCell.from_layout()
    return MotionPlanner(
        model, cell, default_camera(), cache_dir=tmp_path_factory.mktemp("rm"), config=CONFIG
    )


def _check_plan(planner, arm, q_start, q_goal, plan, **kwargs):
    assert isinstance(plan, MotionPlan)
    assert plan.success, plan.reason
    assert plan.path.ndim == 2 and plan.path.shape[1] == 7 and len(plan.path) >= 1
    np.testing.assert_allclose(plan.path[-1], q_goal)
    assert planner.path_free(arm, q_start, plan.path, **kwargs) is None
    planner.model.check_path(arm, plan.path)


@pytest.mark.parametrize("arm", ["left", "right"])
def test_plans_from_home_to_the_pick_area_handoff_and_bin(planner, arm):
    home = np.array(planner.model.specs[arm].home)
    goals = [(0.45, 0.0, 0.2), (0.36, 0.0, 0.3)]
    if arm == "right":
        goals.append((0.52, -0.28, 0.3))
    for xyz in goals:
        q_goal = planner.inverse_kinematics(arm, _top_down(xyz), q_seed=home)
        assert q_goal is not None, xyz
        plan = planner.plan(arm, home, q_goal)
        _check_plan(planner, arm, home, q_goal, plan)


def test_a_held_object_makes_the_planner_go_around(planner):
    arm = "right"
    model = planner.model
    home = np.array(model.specs[arm].home)
    bin_goal = planner.inverse_kinematics(arm, _top_down((0.52, -0.28, 0.33)), q_seed=home)
    start = planner.inverse_kinematics(arm, _top_down((0.45, 0.05, 0.3)), q_seed=home)
    assert bin_goal is not None and start is not None
    held = AttachedObject(arm, _box_points((0.06, 0.06, 0.12), offset=0.0))
    assert not planner.collision.in_collision(arm, start, attached=held)
    assert not planner.collision.in_collision(arm, bin_goal, attached=held)
    plan = planner.plan(arm, start, bin_goal, attached=held)
    _check_plan(planner, arm, start, bin_goal, plan, attached=held)
    assert plan.edges_checked >= 1 and plan.time_s > 0


def test_lazy_edges_are_checked_against_the_obstacles(planner):
    arm = "left"
    model = planner.model
    home = np.array(model.specs[arm].home)
    a = planner.inverse_kinematics(arm, _top_down((0.40, 0.12, 0.25)), q_seed=home)
    b = planner.inverse_kinematics(arm, _top_down((0.55, -0.10, 0.25)), q_seed=home)
    assert a is not None and b is not None
    free = planner.plan(arm, a, b)
    assert free.success
    # A ball of points where the tool passes halfway along the straight joint segment.
    mid = model.tool_pose(arm, (a + b) / 2)[:3, 3]
    d = np.random.default_rng(1).normal(size=(300, 3))
    wall = mid + 0.04 * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert not planner.collision.in_collision(arm, a, obstacles=wall)
    assert not planner.collision.in_collision(arm, b, obstacles=wall)
    assert not planner.collision.segment_free(arm, a, b, obstacles=wall)
    plan = planner.plan(arm, a, b, obstacles=wall)
    if plan.success:
        _check_plan(planner, arm, a, b, plan, obstacles=wall)
        assert plan.searches >= 1
    else:
        assert "no path" in plan.reason


def test_failures_are_plans_with_reasons(planner):
    arm = "right"
    model = planner.model
    home = np.array(model.specs[arm].home)
    sunk = model.inverse_kinematics(arm, _top_down((0.45, -0.05, -0.03)), q_seed=home)
    plan = planner.plan(arm, home, sunk)
    assert not plan.success and plan.path.shape == (0, 7)
    assert "goal in collision" in plan.reason and "table" in plan.reason
    plan = planner.plan(arm, sunk, home)
    assert not plan.success and "start in collision" in plan.reason
    beyond = home.copy()
    beyond[3] = 1.0  # joint 4's upper limit is 0
    plan = planner.plan(arm, home, beyond)
    assert not plan.success and "limits" in plan.reason
    # The object on the table surrounding the goal's tool: the goal is in collision.
    tip = model.tool_pose(arm, home)[:3, 3]
    cloud = tip + np.random.default_rng(0).uniform(-0.01, 0.01, size=(30, 3))
    plan = planner.plan(arm, home, home, obstacles=cloud)
    assert not plan.success and "obstacle" in plan.reason


def test_bad_input_raises(planner):
    home = np.array(planner.model.specs["left"].home)
    with pytest.raises(ValueError, match="unknown arm"):
        planner.plan("middle", home, home)
    with pytest.raises(ValueError, match=r"q_goal must have shape \(7,\)"):
        planner.plan("left", home, home[:6])
    with pytest.raises(ValueError, match="other_q"):
        planner.plan("left", home, home, other_q=np.zeros(3))


def test_shortcut_keeps_the_path_valid(planner):
    arm = "right"
    home = np.array(planner.model.specs[arm].home)
    goal = planner.inverse_kinematics(arm, _top_down((0.5, 0.1, 0.2)), q_seed=home)
    plan = planner.plan(arm, home, goal, shortcut=False)
    assert plan.success
    short = planner.shortcut(arm, plan.path, q_start=home)
    assert len(short) <= len(plan.path)
    np.testing.assert_allclose(short[-1], goal)
    assert planner.path_free(arm, home, short) is None


def test_a_planned_path_executes_in_simulation_without_contacts(planner):
    from lifelong_manip.sim.backend import SimRobot
    from lifelong_manip.sim.tasks import Task
    from lifelong_manip.sim.world import SimWorld

    with SimWorld() as world:
        robot = SimRobot(world, np.random.default_rng(0))
        for arm, spec in world.robot.specs.items():
            world.robot.reset_joint_positions(arm, spec.home)
        body = world.setup_task(Task(0, "sugar_box", 2, 0.3, (0.45, 0.05)))
        world.judge.start_task(body)
        # The test reads the object's true mesh to stand in for the perceived estimate.
        cloud = world.judge.object_mesh(body).sample(800, seed=0)
        arm = "right"
        home = np.array(planner.model.specs[arm].home)
        goals = [
            planner.inverse_kinematics(arm, _top_down((0.52, -0.28, 0.32)), obstacles=cloud),
            planner.inverse_kinematics(arm, _top_down((0.40, -0.08, 0.25)), obstacles=cloud),
        ]
        q = home
        for goal in goals:
            assert goal is not None
            plan = planner.plan(arm, q, goal, obstacles=cloud)
            assert plan.success, plan.reason
            result = robot.follow_path(arm, plan.path, fps=0)
            assert result.success, result.reason
            q = goal
        assert world.judge.unexpected_contacts == []


def test_a_path_found_within_the_budget_is_kept_when_shortcutting_exceeds_it(planner):
    arm = "left"
    home = np.array(planner.model.specs[arm].home)
    a = planner.inverse_kinematics(arm, _top_down((0.40, 0.12, 0.25)), q_seed=home)
    b = planner.inverse_kinematics(arm, _top_down((0.55, -0.10, 0.25)), q_seed=home)
    mid = planner.model.tool_pose(arm, (a + b) / 2)[:3, 3]
    d = np.random.default_rng(1).normal(size=(300, 3))
    wall = mid + 0.04 * d / np.linalg.norm(d, axis=1, keepdims=True)
    full = planner.plan(arm, a, b, obstacles=wall, shortcut=False)
    if not full.success:
        pytest.skip("no path around the wall on this roadmap")
    # Just enough segment checks for the search, none to spare for the shortcut.
    plan = planner.plan(arm, a, b, obstacles=wall, max_edges=full.edges_checked)
    assert plan.success, plan.reason
    _check_plan(planner, arm, a, b, plan, obstacles=wall)
