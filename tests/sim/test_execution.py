"""Execution by physics through the robot interface, judged by the ground-truth judge."""

import numpy as np
import pytest

from lifelong_manip.geometry.se3 import rotation_about_axis
from lifelong_manip.robot import Robot
from lifelong_manip.sim.backend import SimRobot
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import SimWorld

FLAT = 2  # the sugar box's resting face lying flat (0.045 m tall)
STANDING = 0  # standing on its small face (0.175 m tall)
PICK_XY = (0.45, 0.05)


@pytest.fixture(scope="module")
def world():
    w = SimWorld()
    yield w
    w.close()


@pytest.fixture
def robot(world):
    r = SimRobot(world, np.random.default_rng(0))
    for arm, spec in world.robot.specs.items():
        world.robot.reset_joint_positions(arm, spec.home)
    world.robot.reset_gripper_opening(0.08)
    return r


def _top_down(xyz, yaw=0.0):
    T = np.eye(4)
    T[:3, :3] = rotation_about_axis(np.array([0.0, 0.0, 1.0]), yaw) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = xyz
    return T


def _ik(robot, arm, xyz, yaw=0.0, seed=None):
    q = robot.model.inverse_kinematics(arm, _top_down(xyz, yaw), q_seed=seed)
    assert q is not None, (arm, xyz)
    return q


def _go(robot, arm, xyz, yaw=0.0, **kwargs):
    q = _ik(robot, arm, xyz, yaw, robot.joint_states().joints[arm])
    result = robot.follow_path(arm, [q], **kwargs)
    return result


def _pick_flat_box(world, robot):
    body = world.setup_task(Task(0, "sugar_box", FLAT, np.pi / 2, PICK_XY))
    world.judge.start_task(body)
    top = world.judge.object_mesh(body).bounds[1, 2]  # truth, to script the test only
    assert _go(robot, "left", [*PICK_XY, top + 0.10]).success
    assert _go(robot, "left", [*PICK_XY, top + 0.002]).success
    sealed = robot.suction_on()
    assert sealed.success and sealed.holding, sealed.reason
    assert _go(robot, "left", [*PICK_XY, top + 0.20]).success
    return body


def _place(world, robot, offset):
    # Towards the suction arm's side of the bin, which the arm reaches.
    c = world.region.T_world_region[:3, 3] + np.array([-0.03, 0.05, 0.0]) + offset
    over = _go(robot, "left", [c[0], c[1], 0.30])
    assert over.success and over.holding["left"], over.reason
    down = _go(robot, "left", [c[0], c[1], world.region.floor_z + 0.045 + 0.025])
    robot.suction_off()
    _go(robot, "left", [c[0], c[1], 0.30])
    world.settle()
    return down


def test_the_simulated_back_end_is_a_robot(robot):
    assert isinstance(robot, Robot)
    assert robot.camera.shape == (480, 640)
    assert robot.cell.region is not None


def test_scripted_suction_pick_and_place_succeeds(world, robot):
    body = _pick_flat_box(world, robot)
    lifted = world.judge.object_pose(body)[2, 3]
    assert lifted > 0.15  # the box came up with the cup, moved by physics
    _place(world, robot, offset=np.zeros(3))
    verdict = world.judge.verdict()
    assert verdict.success, verdict.reason
    assert verdict.inside and not verdict.contacts and not verdict.dropped


def test_a_place_driven_into_the_bin_wall_fails_with_the_contact_named(world, robot):
    _pick_flat_box(world, robot)
    _place(world, robot, offset=np.array([0.0, 0.09, 0.0]))  # half the box over the wall
    verdict = world.judge.verdict()
    assert not verdict.success
    assert any({e.a, e.b} == {"bin wall", "object"} for e in verdict.contacts), verdict.contacts
    assert "bin wall" in verdict.reason


def test_suction_two_centimetres_above_the_object_does_not_seal(world, robot):
    body = world.setup_task(Task(0, "sugar_box", FLAT, 0.0, PICK_XY))
    top = world.judge.object_mesh(body).bounds[1, 2]
    assert _go(robot, "left", [*PICK_XY, top + 0.02]).success
    result = robot.suction_on()
    assert not result.success and not result.holding
    assert "no seal" in result.reason or "touches no surface" in result.reason
    assert not robot.holding("left")


def test_suction_on_touching_nothing_is_reported(world, robot):
    world.clear_objects()
    result = robot.suction_on()
    assert not result.success
    assert "suction on nothing" in result.reason


def test_gripper_closed_on_a_box_holds_it_through_a_path(world, robot):
    xy = (0.45, -0.05)
    body = world.setup_task(Task(0, "sugar_box", STANDING, 0.0, xy))
    world.judge.start_task(body)
    top = world.judge.object_mesh(body).bounds[1, 2]
    assert _go(robot, "right", [*xy, top + 0.08]).success
    assert _go(robot, "right", [*xy, top - 0.015]).success
    closed = robot.close_gripper()
    assert closed.success and closed.holding, closed.reason
    z0 = world.judge.object_pose(body)[2, 3]
    up = _ik(robot, "right", [*xy, top + 0.15], seed=robot.joint_states().joints["right"])
    aside = _ik(robot, "right", [xy[0] - 0.05, xy[1] - 0.08, top + 0.15], seed=up)
    moved = robot.follow_path("right", [up, aside])
    assert moved.success and moved.holding["right"], moved.reason
    assert world.judge.object_pose(body)[2, 3] > z0 + 0.12
    assert not world.judge.unexpected_contacts, world.judge.unexpected_contacts
    assert robot.open_gripper().success
    assert not robot.holding("right")


def test_gripper_closed_beside_a_box_holds_nothing(world, robot):
    xy = (0.45, -0.05)
    body = world.setup_task(Task(0, "sugar_box", STANDING, 0.0, xy))
    top = world.judge.object_mesh(body).bounds[1, 2]
    beside = [xy[0] + 0.12, xy[1], top - 0.015]
    assert _go(robot, "right", [beside[0], beside[1], top + 0.05]).success
    assert _go(robot, "right", beside).success
    result = robot.close_gripper()
    assert not result.success and not result.holding
    assert "closed on nothing" in result.reason
    robot.open_gripper()


def test_frames_arrive_along_a_path_at_the_asked_rate(world, robot):
    world.clear_objects()
    seen = []

    def on_frame(frame, state):
        seen.append((frame.time, state.time, state.joints["right"].copy()))
        # The joint states handed over are those of the frame's instant.
        np.testing.assert_allclose(state.joints["right"], world.robot.joint_positions("right"))

    q = _ik(robot, "right", [0.45, -0.05, 0.25])
    result = robot.follow_path("right", [q], on_frame=on_frame, fps=20.0)
    assert result.success, result.reason
    times = np.array([s[0] for s in seen])
    assert result.frames == len(seen) >= 10
    np.testing.assert_allclose(np.diff(times), 1 / 20, atol=1.5 / 240)
    np.testing.assert_allclose(times, [s[1] for s in seen])
    assert not np.allclose(seen[0][2], seen[-1][2])  # the arm moved between frames
    assert len(seen) == pytest.approx(result.duration * 20, abs=2)


def test_the_frame_callback_can_stop_a_motion(world, robot):
    q = _ik(robot, "right", [0.45, -0.05, 0.25])
    result = robot.follow_path("right", [q], on_frame=lambda f, s: False)
    assert not result.success and "stopped by the frame callback" in result.reason
    assert result.frames == 1


def test_bad_paths_and_arms_are_refused(robot):
    home = np.array(robot.model.specs["left"].home)
    with pytest.raises(ValueError, match=r"shape \(n, 7\).*got \(2, 6\)"):
        robot.follow_path("left", np.zeros((2, 6)))
    outside = home.copy()
    outside[3] = 0.5  # joint 4's upper limit is 0
    with pytest.raises(ValueError, match="joint 4 at 0.5000 rad is outside its limits"):
        robot.follow_path("left", [home, outside])
    with pytest.raises(ValueError, match="unknown arm 'middle'"):
        robot.follow_path("middle", [home])
    with pytest.raises(ValueError, match="fps"):
        robot.follow_path("left", [home], fps=-1.0)


def test_an_object_put_back_on_the_table_may_be_picked_again(world, robot):
    body = _pick_flat_box(world, robot)
    top = world.judge.object_mesh(body).bounds[1, 2]
    rest = world.judge.object_mesh(body).bounds[0, 2]
    # Down to 1 cm above the table, let go: it rests on the table again.
    assert _go(robot, "left", [*PICK_XY, top - rest + 0.01]).success
    robot.suction_off()
    world.settle()
    assert _go(robot, "left", [*PICK_XY, 0.3]).success
    top = world.judge.object_mesh(body).bounds[1, 2]
    assert _go(robot, "left", [*PICK_XY, top + 0.002]).success
    assert robot.suction_on().success
    assert _go(robot, "left", [*PICK_XY, top + 0.20]).success
    verdict = world.judge.verdict()
    assert not verdict.contacts and not verdict.dropped, verdict.reason
    # Held against the table after the lift is a collision.
    _go(robot, "left", [*PICK_XY, top - 0.005])
    assert any({e.a, e.b} == {"object", "table"} for e in world.judge.verdict().contacts)
    robot.suction_off()
    assert _go(robot, "left", [*PICK_XY, 0.3]).success
    world.settle()


def test_a_guarded_descent_stops_with_the_box_on_the_floor(world, robot):
    body = _pick_flat_box(world, robot)
    c = world.region.T_world_region[:3, 3] + np.array([-0.03, 0.05, 0.0])
    assert _go(robot, "left", [c[0], c[1], 0.30]).success
    # Unguarded and in free air, a guarded motion reaches the end of its path.
    free = _go(robot, "left", [c[0], c[1], world.region.floor_z + 0.12], stop_at_contact=True)
    assert free.success and not free.contact and free.holding["left"], free.reason
    # Aimed 3 cm below where the box's bottom meets the floor: it stops at contact.
    down = _go(
        robot, "left", [c[0], c[1], world.region.floor_z + 0.045 - 0.03], stop_at_contact=True
    )
    assert down.success and down.contact and down.holding["left"], down.reason
    bottom = world.judge.object_mesh(body).bounds[0, 2] - world.region.floor_z
    assert abs(bottom) < 0.003
    robot.suction_off()
    _go(robot, "left", [c[0], c[1], 0.30])
    world.settle()
    verdict = world.judge.verdict()
    assert verdict.success and not verdict.dropped, verdict.reason


def test_a_guarded_motion_holding_nothing_is_an_ordinary_one(world, robot):
    world.clear_objects()
    q = _ik(robot, "right", [0.45, -0.05, 0.25])
    result = robot.follow_path("right", [q], stop_at_contact=True)
    assert result.success and not result.contact, result.reason


def test_a_guarded_motion_into_the_table_stops_blocked_and_soon(world, robot):
    world.clear_objects()
    assert _go(robot, "right", [0.45, -0.05, 0.25]).success
    assert _go(robot, "right", [0.45, -0.05, 0.06]).success
    # The table top is z = 0: the fingers meet it 2 to 3 cm before the end.
    result = _go(robot, "right", [0.45, -0.05, -0.03], stop_at_contact=True)
    assert not result.success and not result.contact
    assert "blocked" in result.reason
    assert result.max_error < 0.1  # stopped at once, not after 0.2 rad of push


def test_a_released_object_settling_against_a_bin_wall_is_reported_not_failed(world, robot):
    from lifelong_manip.sim.objects import builtin_object

    world.clear_objects()
    asset = builtin_object("sugar_box")
    region = world.region
    # On its long side (0.09 m tall, 0.045 m across y), 1 cm from the bin's +y wall,
    # leaning 35 degrees towards it (past its tipping angle): let go, no tool near, it
    # falls against the wall.
    T = asset.resting_pose(4, 0.0, np.zeros(2), 0.0)
    lean = rotation_about_axis(np.array([1.0, 0.0, 0.0]), -0.61)
    T[:3, :] = np.hstack([lean, np.zeros((3, 1))]) @ T
    wall_y = region.T_world_region[1, 3] + region.inner_size[1] / 2
    verts = asset.mesh.vertices @ T[:3, :3].T
    T[:3, 3] = [
        region.T_world_region[0, 3],
        wall_y - 0.01 - verts[:, 1].max(),
        region.floor_z + 0.002 - verts[:, 2].min(),
    ]
    body = world.add_object(asset, T)
    world.judge.start_task(body)
    world.settle()
    verdict = world.judge.verdict()
    settled = [e for e in verdict.contacts if e.settling]
    assert settled and {settled[0].a, settled[0].b} == {"bin wall", "object"}, verdict.contacts
    assert verdict.success, verdict.reason
    assert "settled against" in settled[0].describe()
