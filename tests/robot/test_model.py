import numpy as np
import pytest

from lifelong_manip.geometry.se3 import look_at, rotation_about_axis
from lifelong_manip.robot import (
    ParallelGripper,
    RobotModel,
    RobotState,
    SceneLayout,
    SuctionTool,
    default_camera,
)

LAYOUT = SceneLayout()


@pytest.fixture(scope="module")
def model():
    m = RobotModel()
    yield m
    m.close()


def _top_down(xyz, yaw=0.0):
    T = np.eye(4)
    T[:3, :3] = rotation_about_axis(np.array([0.0, 0.0, 1.0]), yaw) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = xyz
    return T


def test_tools(model):
    assert isinstance(model.specs["left"].tool, SuctionTool)
    assert isinstance(model.specs["right"].tool, ParallelGripper)
    # The cup's contact point is one cup length from the flange along the approach axis.
    q = np.array(model.specs["left"].home)
    T_flange = model.link_pose("left", "panda_link8", q)
    T_tip = model.tool_pose("left", q)
    np.testing.assert_allclose(T_tip[:3, 3], T_flange[:3, 3] + 0.10 * T_flange[:3, 2], atol=1e-6)
    tool = SuctionTool()
    assert tool.orientation_feasible(_top_down([0.4, 0.0, 0.1]))
    tilted = _top_down([0.4, 0.0, 0.1])
    tilted[:3, :3] = rotation_about_axis(np.array([1.0, 0, 0]), np.deg2rad(50)) @ tilted[:3, :3]
    assert not tool.orientation_feasible(tilted)
    assert np.isclose(tool.approach_tilt(tilted), np.deg2rad(50))


@pytest.mark.parametrize("tool", [SuctionTool(), ParallelGripper()])
def test_a_tools_solid_boxes_lie_behind_its_contact(tool):
    boxes = tool.solid_boxes()
    assert boxes
    for T, half in boxes:
        assert T.shape == (4, 4) and half.shape == (3,) and np.all(half > 0)
        far_end = T[2, 3] + half[2]  # the box's end nearest the object, along +z
        assert far_end < 0.0  # nothing of the tool's body reaches the contact point
    if isinstance(tool, SuctionTool):
        ((T, half),) = boxes
        np.testing.assert_allclose(half[:2], tool.radius)
        assert np.isclose(T[2, 3] - half[2], -tool.length - 0.003)


@pytest.mark.parametrize("arm", ["left", "right"])
def test_both_arms_reach_the_pick_area_from_above(model, arm):
    failures = []
    for xy in LAYOUT.pick_area.grid(3):
        for z in (0.02, 0.15):
            T = _top_down([xy[0], xy[1], z], yaw=0.3)
            q = model.inverse_kinematics(arm, T)
            if q is None:
                failures.append((xy, z))
                continue
            lower, upper = model.joint_limits(arm)
            assert np.all(q >= lower) and np.all(q <= upper)
            np.testing.assert_allclose(model.tool_pose(arm, q)[:3, 3], T[:3, 3], atol=1e-3)
    assert not failures, failures


def test_both_arms_reach_the_handoff_zone_facing_each_other(model):
    c = np.array(LAYOUT.handoff_center)
    for arm, y in (("left", -1.0), ("right", 1.0)):
        # Approach axis horizontal, pointing at the other arm.
        T = look_at(c - 0.1 * np.array([0, y, 0]), c, up=np.array([0.0, 0.0, 1.0]))
        T[:3, 3] = c
        reached = 0
        for roll in np.linspace(0, 2 * np.pi, 8, endpoint=False):
            T_roll = T.copy()
            T_roll[:3, :3] = T[:3, :3] @ rotation_about_axis(np.array([0.0, 0.0, 1.0]), roll)
            reached += model.inverse_kinematics(arm, T_roll) is not None
        assert reached >= 6, (arm, reached)
        down = _top_down(c)
        assert model.inverse_kinematics(arm, down) is not None, arm


def test_unreachable_pose_returns_none(model):
    assert model.inverse_kinematics("right", _top_down([2.0, 0.0, 0.1])) is None
    with pytest.raises(ValueError, match="unknown arm 'middle'"):
        model.tool_pose("middle")
    with pytest.raises(ValueError, match=r"must have shape \(7,\), got \(3,\)"):
        model.tool_pose("left", np.zeros(3))


def test_robot_pixel_mask_from_its_own_model(model):
    camera = default_camera(LAYOUT)
    home = RobotState({n: np.array(s.home) for n, s in model.specs.items()})
    # At home the arms stay out of the pick area's view.
    mask_home = model.pixel_mask(camera, home, dilate_px=0)
    corners = np.array([[x, y, 0.0] for x in (0.33, 0.58) for y in (-0.14, 0.14)])
    uv, _ = camera.project_world(corners)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int)
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int)
    assert mask_home[v0:v1, u0:u1].mean() < 0.02
    # Reaching into the pick area, the gripper covers the pixels around its tool point.
    T = _top_down([0.45, 0.0, 0.12])
    q = model.inverse_kinematics("right", T)
    reach = RobotState({"left": np.array(model.specs["left"].home), "right": q})
    mask = model.pixel_mask(camera, reach, dilate_px=0)
    (u, v) = camera.project_world(T[None, :3, 3] + [0, 0, 0.05])[0][0]
    assert mask[int(v) - 3 : int(v) + 4, int(u) - 3 : int(u) + 4].mean() > 0.5
    assert mask.sum() > mask_home.sum()
    # Something in front of the arm (nearer to the camera) is not masked out.
    observed = np.where(mask, 0.1, 0.0).astype(np.float32)
    assert not model.pixel_mask(camera, reach, observed_depth=observed, dilate_px=0).any()


def test_hidden_fraction_counts_points_behind_the_arm(model):
    cam = default_camera(LAYOUT)
    home = RobotState({a: np.asarray(s.home) for a, s in model.specs.items()})
    rng = np.random.default_rng(0)
    on_table = rng.uniform([0.40, -0.10, 0.0], [0.50, 0.0, 0.05], (200, 3))
    assert model.hidden_fraction(cam, home, on_table) == 0.0
    # Points just behind a link of the arm, seen from the camera, are hidden.
    link = model.link_pose("left", model.specs["left"].tool.link, home.joints["left"])[:3, 3]
    ray = link - cam.position
    behind = cam.position + ray * 1.3 + rng.normal(0, 0.002, (50, 3))
    assert model.hidden_fraction(cam, home, behind) > 0.9
    assert model.hidden_fraction(cam, home, np.zeros((0, 3))) == 0.0
    outside = np.array([[0.0, 5.0, 0.0]])
    assert model.hidden_fraction(cam, home, outside) == 1.0
