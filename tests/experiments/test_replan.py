"""Before a place, a hold that is not the planned one is planned again from the hand."""

from __future__ import annotations

import numpy as np
import trimesh

from lifelong_manip.pipeline import LifelongPipeline, PipelineConfig, TaskRecord, _Timer
from lifelong_manip.planning import ObjectEstimate, Pick, Place, TaskPlan
from lifelong_manip.robot import RobotState


class _Model:
    def __init__(self, T_world_tool):
        self.T_world_tool = T_world_tool

    def tool_pose(self, arm, q):
        return self.T_world_tool


class _Robot:
    def __init__(self, T_world_tool):
        self.model = _Model(T_world_tool)

    def joint_states(self):
        return RobotState({"right": np.zeros(7), "left": np.zeros(7)})


class _Estimator:
    def __init__(self, T_world_obj):
        self.est = ObjectEstimate.from_mesh(trimesh.creation.box((0.1, 0.05, 0.2)), T_world_obj)

    def estimate(self):
        return self.est


class _Planner:
    def __init__(self):
        self.calls = []

    def plan_held(self, est, arm, T_obj_tool, state):
        self.calls.append((arm, T_obj_tool))
        place = Place(arm, 3, np.eye(4), np.zeros((1, 7)), np.zeros((1, 7)), np.zeros((1, 7)))
        return TaskPlan(True, [place])


def _setup(tool_offset):
    T_world_obj = np.eye(4)
    T_world_obj[:3, 3] = (0.45, 0.0, 0.2)
    planned = np.eye(4)
    planned[:3, :3] = np.diag([1.0, -1.0, -1.0])
    planned[:3, 3] = (0.0, 0.0, 0.1)
    actual = planned.copy()
    actual[:3, 3] += tool_offset
    planner = _Planner()
    pipe = LifelongPipeline(
        _Robot(T_world_obj @ actual), PipelineConfig(system="no_reuse"), planner=planner
    )
    pick = Pick("right", "gripper", planned, T_world_obj @ planned, *(np.zeros((1, 7)),) * 3)
    record = TaskRecord(task=0, system="no_reuse")
    return pipe, planner, pick, record, _Estimator(T_world_obj)


def test_a_hold_as_planned_keeps_the_planned_place():
    pipe, planner, pick, record, est = _setup((0.002, 0.0, 0.0))
    assert pipe._replan_place(record, _Timer(record.times), est, pick, "") is None
    assert planner.calls == [] and record.replanned == 0


def test_a_hold_off_the_plan_is_planned_again_from_the_hand():
    pipe, planner, pick, record, est = _setup((0.0, 0.0, 0.012))  # stopped 12 mm short
    rest = pipe._replan_place(record, _Timer(record.times), est, pick, "")
    assert rest is not None and rest.kinds == ["place"]
    ((arm, T_obj_tool),) = planner.calls
    assert arm == "right"
    np.testing.assert_allclose(T_obj_tool[:3, 3], (0.0, 0.0, 0.112), atol=1e-9)
    assert record.replanned == 1 and record.times["planning"] >= 0.0


def test_no_replan_from_a_lost_track():
    pipe, planner, pick, record, est = _setup((0.0, 0.0, 0.012))
    assert pipe._replan_place(record, _Timer(record.times), est, pick, "the object left") is None
    assert planner.calls == []


class _Arm:
    """Records what the pipeline asks of the robot when it backs off."""

    def __init__(self):
        self.calls = []

    def open_gripper(self):
        from lifelong_manip.robot import ActionResult

        self.calls.append("open")
        return ActionResult(True)

    def follow_path(self, arm, path, on_frame=None, fps=10.0):
        from lifelong_manip.robot import MotionResult

        self.calls.append((arm, np.asarray(path)))
        return MotionResult(True)


def test_a_missed_pick_lets_go_and_backs_out_along_its_approach_to_home():
    class _P:
        home = {"right": np.full(7, 9.0)}

    robot = _Arm()
    pipe = LifelongPipeline.__new__(LifelongPipeline)
    pipe.robot, pipe.planner, pipe.config = robot, _P(), PipelineConfig(system="no_reuse")
    approach = np.array([[1.0] * 7, [2.0] * 7])
    descend = np.array([[3.0] * 7, [4.0] * 7])
    pick = Pick("right", "gripper", np.eye(4), np.eye(4), approach, descend, np.zeros((1, 7)))
    pipe._back_off(pick)
    assert robot.calls[0] == "open"
    arm, path = robot.calls[1]
    assert arm == "right"
    np.testing.assert_array_equal(path[:, 0], [4.0, 3.0, 2.0, 1.0, 9.0])
