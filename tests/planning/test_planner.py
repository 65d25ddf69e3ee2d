"""The decision and its execution: a planned pick and place succeeds in simulation."""

import json

import numpy as np
import pytest
import trimesh

from lifelong_manip.planning import (
    ManipulationPlanner,
    MotionPlanner,
    ObjectEstimate,
    RoadmapConfig,
    execute_plan,
)
from lifelong_manip.robot import SceneLayout, StaticCell
from lifelong_manip.sim.backend import SimRobot
from lifelong_manip.sim.objects import builtin_object
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import SimWorld


@pytest.fixture(scope="module")
def world():
    w = SimWorld()
    yield w
    w.close()


@pytest.fixture(scope="module")
def planner(world, tmp_path_factory):
    robot = SimRobot(world, np.random.default_rng(0))
    motion = MotionPlanner(
        robot.model,
        world.cell,
        world.camera,
        cache_dir=tmp_path_factory.mktemp("roadmaps"),
        config=RoadmapConfig(n_nodes=250, seed=0),
    )
    return ManipulationPlanner(robot.model, world.cell, world.camera, motion=motion)


def _reset(world):
    for arm, spec in world.robot.specs.items():
        world.robot.reset_joint_positions(arm, spec.home)
    world.robot.reset_gripper_opening(0.08)


def test_a_planned_pick_and_place_of_a_box_succeeds(world, planner):
    _reset(world)
    asset = builtin_object("sugar_box")
    body = world.setup_task(Task(0, "sugar_box", 2, 0.3, (0.45, 0.0)), asset)
    world.judge.start_task(body)
    est = ObjectEstimate.from_mesh(asset.mesh, world.judge.object_pose(body))  # the oracle model
    robot = SimRobot(world, np.random.default_rng(1), model=planner.model)
    plan = planner.plan(est, robot.joint_states())
    assert plan.success, plan.reason
    assert plan.kinds[0] == "pick" and plan.kinds[-1] == "place"
    json.dumps(plan.to_dict())  # every step is data
    assert "pick with the" in str(plan)
    result = execute_plan(robot, plan)
    world.settle()
    verdict = world.judge.verdict()
    assert result.success, result.reason
    assert verdict.success, verdict.reason


def test_an_object_too_big_for_the_region_fails_cleanly(planner):
    est = ObjectEstimate.from_mesh(trimesh.creation.box((0.3, 0.3, 0.3)), _on_table(0.15))
    plan = planner.plan(est)
    assert not plan.success
    assert plan.reason


def test_an_object_out_of_reach_fails_cleanly(planner):
    T = _on_table(0.03)
    T[:2, 3] = (1.6, 0.0)
    plan = planner.plan(ObjectEstimate.from_mesh(trimesh.creation.box((0.1, 0.05, 0.06)), T))
    assert not plan.success and "reach" in plan.reason


def test_an_empty_estimate_fails_cleanly(planner):
    box = ObjectEstimate.from_mesh(trimesh.creation.box((0.1, 0.05, 0.06)), _on_table(0.03))
    empty = ObjectEstimate(
        np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), box.box, box.T_world_obj, 0.0
    )
    plan = planner.plan(empty)
    assert not plan.success and "empty" in plan.reason


def test_a_region_too_small_for_the_object_in_every_orientation(world):
    from dataclasses import replace

    small = StaticCell.from_layout(replace(SceneLayout(), bin_inner_size=(0.05, 0.05, 0.05)))
    from lifelong_manip.planning.placement import placements

    est = ObjectEstimate.from_mesh(trimesh.creation.box((0.1, 0.06, 0.04)), _on_table(0.02))
    assert placements(est, small.region) == []


def _on_table(z):
    T = np.eye(4)
    T[:3, 3] = (0.45, 0.0, z)
    return T


def _flat_sugar_box(world):
    """The oracle estimate of a sugar box lying flat on the table, arms at home."""
    _reset(world)
    asset = builtin_object("sugar_box")
    body = world.setup_task(Task(0, "sugar_box", 2, 0.3, (0.45, 0.0)), asset)
    return ObjectEstimate.from_mesh(asset.mesh, world.judge.object_pose(body))


def test_a_pick_approaches_and_lifts_along_straight_lines(world, planner):
    est = _flat_sugar_box(world)
    plan = planner.plan(est)
    assert plan.success, plan.reason
    pick = plan.actions[0]
    T = pick.T_world_tool
    pre = planner.model.tool_pose(pick.arm, pick.approach[-1])
    np.testing.assert_allclose(pre[:3, 3], T[:3, 3] - planner.config.pregrasp * T[:3, 2], atol=3e-3)
    # Every waypoint of the descent lies on the approach axis, the lift straight above.
    for q in pick.descend:
        p = planner.model.tool_pose(pick.arm, q)[:3, 3] - T[:3, 3]
        assert np.linalg.norm(p - (p @ T[:3, 2]) * T[:3, 2]) < 3e-3
    assert len(pick.descend) >= 5 and len(pick.lift) >= 6
    for q in pick.lift:
        p = planner.model.tool_pose(pick.arm, q)[:3, 3] - T[:3, 3]
        assert np.linalg.norm(p[:2]) < 3e-3 and -1e-3 < p[2] <= planner.config.lift + 3e-3


def test_shifted_placements_keep_the_object_inside_the_region(planner):
    from lifelong_manip.planning.placement import placements

    est = ObjectEstimate.from_mesh(trimesh.creation.box((0.16, 0.06, 0.04)), np.eye(4))
    region = planner.cell.region
    T_obj_tool = np.eye(4)
    T_obj_tool[:3, :3] = np.diag([1.0, -1.0, -1.0])  # from above
    T_obj_tool[:3, 3] = [0.06, 0.0, 0.02]  # off the centre: the shift brings the tool in
    shifted = 0
    for pl in placements(est, region):
        variants = planner._variants(planner.gripper_arm, T_obj_tool, pl)
        assert variants[0] is pl
        shifted += len(variants) - 1
        for v in variants[1:]:
            pts = est.moved(v.T_world_obj).world_shell()
            local = (pts - region.T_world_region[:3, 3]) @ region.T_world_region[:3, :3]
            room = region.inner_size[:2] / 2 - 0.004 - planner.config.shift_keep
            assert np.all(np.abs(local[:, :2]) <= room + 1e-6)
            assert np.all(v.clearance >= -1e-9)
    assert shifted > 0


def test_active_perception_turns_the_object_half_round_on_one_ik_branch(world, planner):
    from dataclasses import replace

    _reset(world)
    # Too long for the bin in every orientation, and not fully seen: look closer.
    est = replace(
        ObjectEstimate.from_mesh(trimesh.creation.box((0.06, 0.16, 0.30)), _on_table(0.15)),
        complete=False,
    )
    plan = planner.plan(est)
    assert plan.success, plan.reason
    assert plan.replan_after and plan.kinds == ["pick", "active_perception"]
    ap = plan.actions[1]
    path = np.vstack([ap.to_view[-1:], ap.turn])
    assert np.max(np.abs(np.diff(path, axis=0))) <= 0.8  # no jump to another branch
    start = planner.model.tool_pose(ap.arm, path[0])
    end = planner.model.tool_pose(ap.arm, path[-1])
    # A half turn about the world's vertical.
    np.testing.assert_allclose(end[:3, :3] @ start[:3, :3].T, np.diag([-1.0, -1.0, 1.0]), atol=0.03)
    # Put back down: the way it came, to ``rise`` above where it rested, then home.
    pick = plan.actions[0]
    down = planner.plan_put_down(est.moved(est.T_world_obj), pick, ap, pick.T_obj_tool, rise=0.02)
    assert down.success and down.kinds == ["put_down"], down.reason
    put = down.actions[0]
    np.testing.assert_allclose(put.path[0], ap.turn[-2])  # the turn undone first
    T_release = planner.model.tool_pose(put.arm, put.path[-1])
    np.testing.assert_allclose(T_release[:3, 3], pick.T_world_tool[:3, 3] + [0, 0, 0.02], atol=1e-3)
    np.testing.assert_allclose(put.retreat[0], pick.descend[-1])
    np.testing.assert_allclose(put.retreat[-1], planner.home[put.arm])
    with pytest.raises(ValueError, match=r"T_obj_tool must have shape \(4, 4\)"):
        planner.plan_put_down(est, pick, ap, np.eye(3))


def test_a_blocked_last_step_releases_higher_but_not_above_the_limit(planner, monkeypatch):
    from dataclasses import replace

    from lifelong_manip.planning.placement import placements

    est = ObjectEstimate.from_mesh(trimesh.creation.box((0.1, 0.06, 0.04)), np.eye(4))
    arm = planner.gripper_arm
    T_obj_tool = np.eye(4)
    T_obj_tool[:3, :3] = np.diag([1.0, -1.0, -1.0])  # from above, fingers 1.5 cm down
    T_obj_tool[:3, 3] = [0.0, 0.0, 0.005]
    fits = placements(est, planner.cell.region)
    pl = next(p for p in fits if (p.T_world_obj @ T_obj_tool)[2, 2] < -0.99)
    z_release = (pl.T_world_obj @ T_obj_tool)[2, 3]
    home = planner.model.specs[arm].home
    free = planner.fine.segment_free

    def blocked_at_the_floor(arm_, a, b, **kw):
        # A finger by the floor: any step ending within 3 mm of the planned release.
        z = planner.model.tool_pose(arm_, b)[2, 3]
        return z > z_release + 0.003 and free(arm_, a, b, **kw)

    monkeypatch.setattr(planner.fine, "segment_free", blocked_at_the_floor)
    placed = planner._place(est, arm, T_obj_tool, home, pl)
    assert placed is not None
    z_end = planner.model.tool_pose(arm, placed[1][-1])[2, 3]
    # The smallest rise that clears: 5 mm, the box's bottom 11 mm above the floor.
    assert z_end == pytest.approx(z_release + 0.005, abs=1e-3)
    # A limit of 1 cm above the floor (the box is released 6 mm above it) takes no rise.
    monkeypatch.setattr(planner, "config", replace(planner.config, max_release_height=0.01))
    assert planner._place(est, arm, T_obj_tool, home, pl) is None


def test_the_guarded_descent_reaches_past_the_floor_from_the_seen_bottom(planner, monkeypatch):
    from dataclasses import replace

    from lifelong_manip.planning.placement import placements

    # Depths the fingers (4 cm up the box's sides) allow before they meet the floor.
    monkeypatch.setattr(
        planner, "config", replace(planner.config, guard_past=0.02, guard_depth=0.05)
    )
    est = ObjectEstimate.from_mesh(trimesh.creation.box((0.08, 0.06, 0.08)), np.eye(4))
    arm = planner.gripper_arm
    T_obj_tool = np.eye(4)
    T_obj_tool[:3, :3] = np.diag([1.0, -1.0, -1.0])  # from above, the fingers well up
    T_obj_tool[:3, 3] = [0.0, 0.0, 0.04]
    pl = next(
        p
        for p in placements(est, planner.cell.region)
        if (p.T_world_obj @ T_obj_tool)[2, 2] < -0.99
    )
    placed = planner._place(est, arm, T_obj_tool, planner.model.specs[arm].home, pl)
    assert placed is not None
    q_release = placed[1][-1]
    T_release = planner.model.tool_pose(arm, q_release)
    floor = planner.cell.region.floor_z
    gap = est.moved(T_release @ np.linalg.inv(T_obj_tool)).world_shell()[:, 2].min() - floor
    cfg = planner.config

    def depth_of(guard):
        poses = [planner.model.tool_pose(arm, q) for q in guard]
        for T in poses:  # straight down, orientation kept
            assert np.linalg.norm(T[:2, 3] - T_release[:2, 3]) < 1e-3
            np.testing.assert_allclose(T[:3, :3], T_release[:3, :3], atol=1e-3)
        z = np.array([T[2, 3] for T in poses])
        assert np.all(np.diff(z) < 0)
        return T_release[2, 3] - z[-1]

    # A complete estimate: down to its bottom at the floor, and guard_past beyond.
    complete = planner._guard(est, arm, T_obj_tool, q_release)
    assert depth_of(complete) == pytest.approx(gap + cfg.guard_past, abs=1e-3)
    # Seen only down to 2 cm above its bottom, U 3 cm deeper than the box: the
    # guard follows S.
    top = est.surface[:, 2] > -0.02
    partial = ObjectEstimate(
        est.surface[top],
        est.normals[top],
        np.vstack([est.shell, est.shell - [0.0, 0.0, 0.03]]),
        est.box,
        est.T_world_obj,
        est.volume,
    )
    want = min(cfg.guard_depth, gap + 0.02 + cfg.guard_past)
    assert depth_of(planner._guard(partial, arm, T_obj_tool, q_release)) == pytest.approx(
        want, abs=1e-3
    )
    # Deeper than the fingers allow: it stops before the arm would meet the floor.
    monkeypatch.setattr(planner, "config", replace(cfg, guard_past=0.08, guard_depth=0.12))
    deep = planner._guard(est, arm, T_obj_tool, q_release)
    assert 0 < depth_of(deep) < gap + 0.08
    assert all(
        planner.fine.segment_free(arm, a, b) for a, b in zip(deep[:-1], deep[1:], strict=True)
    )
    monkeypatch.setattr(planner, "config", replace(cfg, guard_depth=0.0))
    assert planner._guard(partial, arm, T_obj_tool, q_release).shape == (0, 7)


def test_a_grasp_to_avoid_is_not_planned_again(world, planner):
    est = _flat_sugar_box(world)
    first = planner.plan(est)
    assert first.success, first.reason
    pick = first.actions[0]
    again = planner.plan(est, avoid=[(pick.tool, pick.T_world_tool)])
    assert again.success, again.reason
    other = again.actions[0]
    T, A = other.T_world_tool, pick.T_world_tool
    assert (
        other.tool != pick.tool
        or np.linalg.norm(T[:3, 3] - A[:3, 3]) >= 0.02
        or T[:3, 2] @ A[:3, 2] <= np.cos(np.deg2rad(25.0))
    )
    # The avoided grasps are this plan's only: the next plan may take it again.
    assert planner.plan(est).actions[0].T_world_tool == pytest.approx(A)


def test_picks_that_hide_the_object_are_taken_when_there_is_no_other(
    world, planner, monkeypatch, caplog
):
    est = _flat_sugar_box(world)
    seen = planner.plan(est)
    assert seen.success, seen.reason
    # Every pick's arm would hide the object at the lift: planned with them all the same.
    monkeypatch.setattr(planner, "_hides", lambda *a, **k: True)
    with caplog.at_level("INFO", logger="lifelong_manip.planning.planner"):
        hidden = planner.plan(est)
    assert hidden.success, hidden.reason
    assert "hide the object at the lift: planned with them" in caplog.text
    assert planner._may_hide is False  # only for that plan
