import numpy as np
import pytest

from lifelong_manip.geometry.frame import RGBDFrame
from lifelong_manip.perception import find_table, segment_object
from lifelong_manip.robot import RobotModel
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import SimWorld


@pytest.fixture(scope="module")
def world():
    w = SimWorld()
    yield w
    w.close()


@pytest.fixture(scope="module")
def robot_model():
    m = RobotModel()
    yield m
    m.close()


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.mark.parametrize(
    "task",
    [
        Task(0, "cracker_box", 1, 0.3, (0.45, 0.0)),
        Task(1, "mustard_bottle", 0, 2.0, (0.40, 0.1)),
        Task(2, "sugar_box", 2, -1.0, (0.55, -0.1)),
    ],
)
def test_segmentation_finds_the_object_without_ground_truth(world, robot_model, task):
    body = world.setup_task(task)
    frame = world.capture(np.random.default_rng(task.index))
    rng = np.random.default_rng(0)
    robot = robot_model.pixel_mask(frame.camera, world.robot_state(), frame.depth)
    table = find_table(frame, rng, exclude=robot)
    assert abs(table.normal[2]) > 0.999 and abs(table.d) < 0.003  # the table is z = 0
    mask = segment_object(frame, table, exclude=robot, workspace=world.layout.workspace())
    truth = world.sensor.render_perfect(world.client).segmentation == body  # judge only
    # The lowest few millimetres of the object cannot be told from the table.
    assert _iou(mask, truth & frame.valid) > 0.85


def test_the_arm_is_masked_out_by_its_own_model(world, robot_model):
    body = world.setup_task(Task(0, "sugar_box", 0, 0.0, (0.45, 0.05)))
    # Bring the gripper down next to the object, into the camera's view of the table.
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.45, -0.08, 0.08]
    q = robot_model.inverse_kinematics("right", T)
    world.robot.reset_joint_positions("right", q)
    frame = world.capture(np.random.default_rng(5))
    robot = robot_model.pixel_mask(frame.camera, world.robot_state(), frame.depth)
    assert robot.sum() > 2000
    table = find_table(frame, np.random.default_rng(0), exclude=robot)
    mask = segment_object(frame, table, exclude=robot, workspace=world.layout.workspace())
    perfect = world.sensor.render_perfect(world.client).segmentation
    truth = perfect == body
    arm = perfect == world.robot.bodies["right"]
    assert _iou(mask, truth & frame.valid) > 0.85
    assert (mask & arm).sum() < 0.01 * mask.sum()
    world.robot.reset_joint_positions("right", world.robot.specs["right"].home)


def test_no_object_is_a_clear_error(world):
    world.clear_objects()
    frame = world.capture(np.random.default_rng(0))
    table = find_table(frame, np.random.default_rng(0))
    with pytest.raises(ValueError, match="no object found"):
        segment_object(frame, table, workspace=world.layout.workspace())
    with pytest.raises(ValueError, match=r"exclude must have shape \(480, 640\)"):
        segment_object(frame, table, exclude=np.zeros((3, 3), bool))
    empty = RGBDFrame(frame.rgb, np.zeros_like(frame.depth), frame.camera)
    with pytest.raises(ValueError, match="need at least 100 valid depth pixels"):
        find_table(empty, np.random.default_rng(0))
