"""The robot's own kinematics and mask agree with the simulated bodies they describe."""

import numpy as np
import pybullet as p
import pytest

from lifelong_manip.geometry.se3 import transform_from_quaternion
from lifelong_manip.robot import RobotModel, RobotState, StaticCell, default_camera
from lifelong_manip.sim.world import SimWorld


@pytest.fixture(scope="module")
def world():
    w = SimWorld()
    yield w
    w.close()


@pytest.fixture(scope="module")
def model():
    return RobotModel()


def _random_q(model, arm, rng):
    lower, upper = model.joint_limits(arm)
    return rng.uniform(lower + 0.1, upper - 0.1)


@pytest.mark.parametrize("arm", ["left", "right"])
def test_forward_kinematics_matches_the_simulated_links(world, model, arm):
    rng = np.random.default_rng(0)
    chain = model.chains[arm]
    body = world.robot.bodies[arm]
    for _ in range(5):
        q = _random_q(model, arm, rng)
        for j, v in zip(world.robot.joints[arm], q, strict=True):
            p.resetJointState(body, j, float(v), physicsClientId=world.client.id)
        poses = model.link_poses_of(arm, q)
        for name, index in world.robot.links[arm].items():
            if index < 0 or name not in chain.link_index or "finger" in name:
                continue
            state = p.getLinkState(
                body, index, computeForwardKinematics=True, physicsClientId=world.client.id
            )
            T_sim = transform_from_quaternion(np.asarray(state[5]), np.asarray(state[4]))
            np.testing.assert_allclose(poses[chain.link_index[name]], T_sim, atol=1e-6)
    world.robot.reset_joint_positions(arm, model.specs[arm].home)


def test_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(1)
    chain = model.chains["left"]
    q = _random_q(model, "left", rng)
    T, J = chain.jacobian(q, "suction_tip")
    eps = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        T2 = chain.link_pose("suction_tip", q + dq)
        np.testing.assert_allclose((T2[:3, 3] - T[:3, 3]) / eps, J[:3, i], atol=1e-4)
        dR = T2[:3, :3] @ T[:3, :3].T
        omega = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / 2
        np.testing.assert_allclose(omega / eps, J[3:, i], atol=1e-4)


def test_inverse_kinematics_round_trips(model):
    rng = np.random.default_rng(2)
    for arm in ("left", "right"):
        for _ in range(4):
            q = _random_q(model, arm, rng)
            T = model.tool_pose(arm, q)
            q_ik = model.inverse_kinematics(arm, T, q_seed=q + rng.normal(0, 0.1, 7))
            assert q_ik is not None
            reached = model.tool_pose(arm, q_ik)
            np.testing.assert_allclose(reached[:3, 3], T[:3, 3], atol=1e-3)


def test_the_mask_covers_the_simulated_arm(world, model):
    q = model.inverse_kinematics("right", _down([0.45, -0.05, 0.10]))
    world.robot.reset_joint_positions("right", q)
    state = world.robot_state()
    camera = default_camera(world.layout)
    truth = world.sensor.render_perfect(world.client).segmentation == world.robot.bodies["right"]
    mask = model.pixel_mask(camera, state, dilate_px=0)
    iou = (mask & truth).sum() / (mask | truth).sum()
    assert truth.sum() > 3000 and iou > 0.8, iou
    # The dilated mask holds every pixel the simulator draws of the arm.
    dilated = model.pixel_mask(camera, state)
    assert (truth & ~dilated).sum() < 0.01 * truth.sum()
    world.robot.reset_joint_positions("right", model.specs["right"].home)


def test_the_cell_is_what_the_simulator_built(world):
    cell = StaticCell.from_layout(world.layout)
    for name in cell.body_names():
        lo, hi = np.array(p.getAABB(world.static_bodies[name], physicsClientId=world.client.id))
        boxes = cell.boxes_of(name)
        corners = np.concatenate(
            [
                b.T_world_box[:3, 3]
                + np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                * b.half_extents
                for b in boxes
            ]
        )
        np.testing.assert_allclose(lo, corners.min(axis=0), atol=0.01)
        np.testing.assert_allclose(hi, corners.max(axis=0), atol=0.01)
    with pytest.raises(ValueError, match="unknown static body 'shelf'"):
        cell.boxes_of("shelf")


def test_robot_state_copies_are_independent():
    s = RobotState({"left": np.zeros(7)}, 0.05, 1.0)
    c = s.copy()
    c.joints["left"][0] = 1.0
    assert s.joints["left"][0] == 0.0


def _down(xyz):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = xyz
    return T
