"""A hold that is not the planned one, or a missed handoff, is planned again from the hand."""

from __future__ import annotations

import numpy as np
import trimesh

from lifelong_manip.pipeline import LifelongPipeline, PipelineConfig, TaskRecord, _Timer
from lifelong_manip.planning import (
    ActivePerception,
    Handoff,
    ObjectEstimate,
    Pick,
    Place,
    PutDown,
    TaskPlan,
)
from lifelong_manip.robot import ActionResult, MotionResult, RobotState
from lifelong_manip.robot.arms import ParallelGripper, SuctionTool


class _Spec:
    def __init__(self, tool):
        self.tool = tool


class _Model:
    specs = {"right": _Spec(ParallelGripper()), "left": _Spec(SuctionTool())}

    def __init__(self, T_world_tool=None):
        self.T_world_tool = np.eye(4) if T_world_tool is None else T_world_tool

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
    assert pipe._replan_held(record, _Timer(record.times), est, pick, "") is None
    assert planner.calls == [] and record.replanned == 0


def test_a_hold_off_the_plan_is_planned_again_from_the_hand():
    pipe, planner, pick, record, est = _setup((0.0, 0.0, 0.012))  # stopped 12 mm short
    rest = pipe._replan_held(record, _Timer(record.times), est, pick, "")
    assert rest is not None and rest.kinds == ["place"]
    ((arm, T_obj_tool),) = planner.calls
    assert arm == "right"
    np.testing.assert_allclose(T_obj_tool[:3, 3], (0.0, 0.0, 0.112), atol=1e-9)
    assert record.replanned == 1 and record.times["planning"] >= 0.0


def test_no_replan_from_a_lost_track():
    pipe, planner, pick, record, est = _setup((0.0, 0.0, 0.012))
    assert pipe._replan_held(record, _Timer(record.times), est, pick, "the object left") is None
    assert planner.calls == []


class _Arm:
    """Records what the pipeline asks of the robot; the first ``misses`` grasps hold nothing."""

    def __init__(self, misses=0, knocks_off=False):
        self.calls, self.misses, self.model = [], misses, _Model()
        self.knocks_off, self.sealed = knocks_off, False

    def joint_states(self):
        return RobotState({"right": np.zeros(7), "left": np.zeros(7)})

    def _tool(self, what, holds=True):
        self.calls.append(what)
        return ActionResult(holds, "" if holds else "the fingers closed on nothing")

    def open_gripper(self):
        return self._tool("open")

    def close_gripper(self):
        self.misses -= 1
        if self.misses >= 0 and self.knocks_off:
            self.sealed = False
        return self._tool("close", self.misses < 0)

    def suction_on(self):
        self.sealed = True
        return self._tool("suction on")

    def suction_off(self):
        self.sealed = False
        return self._tool("suction off")

    def follow_path(self, arm, path, on_frame=None, fps=10.0, stop_at_contact=False):
        self.calls.append((arm, np.asarray(path)))
        return MotionResult(True, holding={"left": self.sealed})


def test_a_missed_pick_lets_go_and_backs_out_along_its_approach_to_home():
    class _P:
        home = {"right": np.full(7, 9.0)}

    robot = _Arm()
    pipe = LifelongPipeline.__new__(LifelongPipeline)
    pipe.robot, pipe.planner, pipe.config = robot, _P(), PipelineConfig(system="no_reuse")
    approach = np.array([[1.0] * 7, [2.0] * 7])
    descend = np.array([[3.0] * 7, [4.0] * 7])
    pipe._back_off("right", descend, approach, "pick")
    assert robot.calls[0] == "open"
    arm, path = robot.calls[1]
    assert arm == "right"
    np.testing.assert_array_equal(path[:, 0], [4.0, 3.0, 2.0, 1.0, 9.0])


def _path(v):
    return np.full((1, 7), float(v))


class _HeldEstimator(_Estimator):
    def grasped(self, T_world_tool):
        pass

    def moved(self, T_world_tool):
        pass

    def exclude_space(self, boxes):
        pass


class _HandoffPlanner:
    """Pick with the suction, hand off to the gripper, place; again from the hand on demand."""

    home = {"right": np.full(7, 9.0), "left": np.full(7, 8.0)}

    def __init__(self):
        self.held = []

    @staticmethod
    def _rest():
        handoff = Handoff(
            "left", "right", np.eye(4), _path(1), _path(2), _path(3), _path(4), _path(5)
        )
        place = Place("right", 0, np.eye(4), _path(6), _path(7), _path(8))
        return [handoff, place]

    def plan(self, est, state, avoid=()):
        pick = Pick("left", "suction", np.eye(4), np.eye(4), _path(0), _path(0), _path(0))
        return TaskPlan(True, [pick, *self._rest()])

    def plan_held(self, est, arm, T_obj_tool, state):
        self.held.append(arm)
        return TaskPlan(True, self._rest())


def _handoff_pipeline(misses, retries=1, knocks_off=False):
    robot, planner = _Arm(misses, knocks_off), _HandoffPlanner()
    cfg = PipelineConfig(system="no_reuse", handoff_retries=retries, replan_shift=1.0)
    pipe = LifelongPipeline(robot, cfg, planner=planner)
    record = TaskRecord(task=0, system="no_reuse")
    return pipe, robot, planner, record


def test_a_missed_handoff_backs_the_taker_off_and_plans_again_from_the_giver():
    pipe, robot, planner, record = _handoff_pipeline(misses=1)
    pipe._plan_and_execute(record, _Timer(record.times), _HeldEstimator(np.eye(4)), [])
    assert record.success and record.actions == ["pick", "handoff", "place"]
    assert planner.held == ["left"] and record.handoff_retries == 1 and record.replanned == 1
    # The taker opened and went back along its grasp and approach to home.
    i = robot.calls.index("close")
    assert robot.calls[i + 1] == "open"
    arm, path = robot.calls[i + 2]
    assert arm == "right"
    np.testing.assert_array_equal(path[:, 0], [3.0, 2.0, 9.0])
    assert robot.calls.count("close") == 2


def test_a_handoff_that_misses_again_fails_the_task():
    from lifelong_manip.pipeline import _Failure

    pipe, robot, planner, record = _handoff_pipeline(misses=2)
    try:
        pipe._plan_and_execute(record, _Timer(record.times), _HeldEstimator(np.eye(4)), [])
    except _Failure as failure:
        assert "closed on nothing" in str(failure)
    else:
        raise AssertionError("a second missed handoff must fail the task")
    assert planner.held == ["left"] and record.handoff_retries == 1


def test_a_handoff_that_knocks_the_object_off_the_giver_is_not_tried_again():
    from lifelong_manip.pipeline import _Failure

    pipe, robot, planner, record = _handoff_pipeline(misses=1, knocks_off=True)
    try:
        pipe._plan_and_execute(record, _Timer(record.times), _HeldEstimator(np.eye(4)), [])
    except _Failure as failure:
        assert "the left arm's tool lost the object" in str(failure)
    else:
        raise AssertionError("an object off the giver's tool cannot be handed off again")
    assert planner.held == [] and robot.calls.count("close") == 1


class _PutDownPlanner:
    """Pick and look closer; nothing from the hand; put down; then pick and place."""

    home = {"right": np.full(7, 9.0), "left": np.full(7, 8.0)}

    def __init__(self, second_needs_look=False):
        self.calls, self.second_needs_look = [], second_needs_look

    def plan(self, est, state, avoid=()):
        self.calls.append("plan")
        pick = Pick("left", "suction", np.eye(4), np.eye(4), _path(0), _path(1), _path(2))
        if len(self.calls) == 1 or self.second_needs_look:
            ap = ActivePerception("left", _path(3), _path(4), np.pi)
            return TaskPlan(True, [pick, ap], replan_after=True)
        return TaskPlan(True, [pick, Place("left", 0, np.eye(4), _path(6), _path(7), _path(8))])

    def plan_held(self, est, arm, T_obj_tool, state):
        self.calls.append("held")
        return TaskPlan(False, reason="nothing from the hand")

    def plan_put_down(self, est, pick, active, T_obj_tool, rise=0.02):
        self.calls.append("put down")
        return TaskPlan(True, [PutDown(pick.arm, pick.tool, _path(5), _path(5.5), rise)])


class _ResetEstimator(_HeldEstimator):
    def __init__(self, T_world_obj):
        super().__init__(T_world_obj)
        self.resets = []

    def reset(self, T_world_obj):
        self.resets.append(np.array(T_world_obj))
        self.est = self.est.moved(T_world_obj)


def _put_down_pipeline(second_needs_look=False, put_down=True):
    robot, planner = _Arm(0), _PutDownPlanner(second_needs_look)
    cfg = PipelineConfig(system="no_reuse", replan_shift=1.0, put_down=put_down)
    pipe = LifelongPipeline(robot, cfg, planner=planner)
    pipe._relocate = lambda est, timer: est.T_world_obj  # no camera in this test
    record = TaskRecord(task=0, system="no_reuse")
    T = np.eye(4)
    T[2, 3] = 0.3
    return pipe, robot, planner, record, _ResetEstimator(T)


def test_an_object_that_cannot_be_placed_after_looking_is_put_down_and_picked_again():
    pipe, robot, planner, record, est = _put_down_pipeline()
    pipe._plan_and_execute(record, _Timer(record.times), est, [])
    assert record.success
    assert record.actions == ["pick", "active_perception", "put_down", "pick", "place"]
    assert planner.calls == ["plan", "held", "put down", "plan"]
    # Let go at the end of the put-down path, then back along the approach.
    i = robot.calls.index("suction off")
    assert robot.calls[i - 1][1][0, 0] == 5.0 and robot.calls[i + 1][1][0, 0] == 5.5
    # The pose fell the release's height onto the table.
    assert len(est.resets) == 1 and np.isclose(est.resets[0][2, 3], 0.3 - 0.02)


def test_an_object_is_put_down_once_at_most():
    from lifelong_manip.pipeline import _Failure

    for second_needs_look, put_down in ((True, True), (False, False)):
        pipe, robot, planner, record, est = _put_down_pipeline(second_needs_look, put_down)
        try:
            pipe._plan_and_execute(record, _Timer(record.times), est, [])
        except _Failure as failure:
            assert "planning after active perception: nothing from the hand" in str(failure)
        else:
            raise AssertionError("no plan from the hand a second time must fail the task")
        assert planner.calls.count("put down") == int(put_down)


class _MissedPickPlanner(_HandoffPlanner):
    """A gripper pick that misses; the grasps it was told to avoid are kept."""

    def __init__(self):
        super().__init__()
        self.avoided = []

    def plan(self, est, state, avoid=()):
        self.avoided.append(list(avoid))
        T = np.eye(4)
        T[:3, 3] = (0.45, 0.0, 0.1)
        pick = Pick("right", "gripper", np.eye(4), T, _path(0), _path(1), _path(2))
        return TaskPlan(True, [pick, Place("right", 0, np.eye(4), _path(6), _path(7), _path(8))])


def test_a_missed_pick_is_retried_with_that_grasp_avoided():
    from lifelong_manip.pipeline import _Retry

    robot, planner = _Arm(misses=1), _MissedPickPlanner()
    pipe = LifelongPipeline(robot, PipelineConfig(system="no_reuse"), planner=planner)
    record = TaskRecord(task=0, system="no_reuse")
    pipe._failed_grasps = []
    try:
        pipe._plan_and_execute(record, _Timer(record.times), _HeldEstimator(np.eye(4)), [], True)
    except _Retry:
        pass
    else:
        raise AssertionError("a missed pick with a retry left must ask for the retry")
    ((tool, T),) = pipe._failed_grasps
    assert tool == "gripper"
    np.testing.assert_allclose(T[:3, 3], (0.45, 0.0, 0.1))
    # The retry's plan is told to avoid it.
    pipe._plan_and_execute(record, _Timer(record.times), _HeldEstimator(np.eye(4)), [], False)
    assert planner.avoided[0] == [] and len(planner.avoided[1]) == 1
    assert record.success


def test_a_missed_pick_on_a_stored_model_distrusts_it_for_the_retries():
    from lifelong_manip.pipeline import _Retry

    cases = (("obj-000007", False, ["obj-000007"]), (None, False, []), ("obj-000007", True, []))
    for reused_id, relocated, expected in cases:
        robot, planner = _Arm(misses=1), _MissedPickPlanner()
        pipe = LifelongPipeline(robot, PipelineConfig(system="no_reuse"), planner=planner)
        record = TaskRecord(task=0, system="no_reuse")
        pipe._failed_grasps, pipe._reused_id, pipe._relocated = [], reused_id, relocated
        try:
            pipe._plan_and_execute(
                record, _Timer(record.times), _HeldEstimator(np.eye(4)), [], True
            )
        except _Retry:
            pass
        assert record.distrusted == expected


def test_a_distrusted_model_is_not_updated_the_task_stores_a_new_object():
    from lifelong_manip.baseline import TSDFEstimator
    from lifelong_manip.tsdf import TSDFVolume

    class _Memory:
        def __init__(self):
            self.calls = []

        def load_features(self, object_id):
            return np.zeros((4, 8), np.float32)

        def update(self, object_id, volume, features, centers):
            self.calls.append(("update", object_id))

        def add(self, volume, features, centers, name):
            self.calls.append(("add", name))
            return "obj-000009"

    for distrusted, expected in (
        ([], ("update", "obj-000007")),
        (["obj-000007"], ("add", "robot-0 task 0")),
    ):
        memory = _Memory()
        pipe = LifelongPipeline(
            _Robot(np.eye(4)), PipelineConfig(system="proposed"), memory=memory, planner=object()
        )
        estimator = TSDFEstimator(np.random.default_rng(0))
        estimator.volume = TSDFVolume(np.zeros(3), (4, 4, 4))
        pipe._centers = lambda features: features[:1]
        record = TaskRecord(
            task=0,
            system="proposed",
            reused=True,
            recognized_id="obj-000007",
            distrusted=distrusted,
        )
        pipe._remember(record, estimator, None, [np.ones((1, 8), np.float32)], [])
        assert memory.calls == [expected]
