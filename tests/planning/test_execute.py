"""The executor follows the tools' own sensors: an object lost on the way ends the plan."""

from __future__ import annotations

import numpy as np

from lifelong_manip.planning import Pick, Place, TaskPlan, execute_plan, let_go
from lifelong_manip.robot import ActionResult, MotionResult
from lifelong_manip.robot.arms import ParallelGripper, SuctionTool


class _Spec:
    def __init__(self, tool):
        self.tool = tool


class _Model:
    specs = {"right": _Spec(ParallelGripper()), "left": _Spec(SuctionTool())}


class _Robot:
    """The suction seals; the object falls off during the ``drop_on``-th motion."""

    def __init__(self, drop_on=None):
        self.model, self.calls, self.moves, self.drop_on = _Model(), [], 0, drop_on
        self.held, self.contact_on = False, None

    def suction_on(self):
        self.calls.append("suction on")
        self.held = True
        return ActionResult(True, holding=True)

    def suction_off(self):
        self.calls.append("suction off")
        self.held = False
        return ActionResult(True)

    def open_gripper(self):
        self.calls.append("open")
        return ActionResult(True)

    def follow_path(self, arm, path, on_frame=None, fps=10.0, stop_at_contact=False):
        self.moves += 1
        self.calls.append(("guarded" if stop_at_contact else "move", np.asarray(path)[:, 0]))
        self.framed = [*getattr(self, "framed", []), on_frame is not None]
        if self.moves == self.drop_on:
            self.held = False
        if stop_at_contact and self.contact_on is not None:
            # Stops at the floor (or, blocked, short of it): either way it lets go there.
            return MotionResult(
                self.contact_on == "contact",
                "" if self.contact_on == "contact" else "blocked",
                holding={"left": self.held, "right": False},
                contact=self.contact_on == "contact",
            )
        return MotionResult(True, holding={"left": self.held, "right": False})


def _plan():
    z = np.zeros((1, 7))
    pick = Pick("left", "suction", np.eye(4), np.eye(4), z, z, z)
    return TaskPlan(True, [pick, Place("left", 0, np.eye(4), z, z, z)])


def test_a_plan_whose_tools_hold_runs_to_the_end():
    result = execute_plan(_Robot(), _plan())
    assert result.success and result.done == ["pick", "place"]


def test_an_object_lost_on_the_way_fails_the_step_and_tells_the_caller():
    holds = []
    result = execute_plan(_Robot(drop_on=4), _plan(), on_hold=lambda a, h: holds.append((a, h)))
    assert not result.success and result.done == ["pick"]
    assert "over the region: the left arm's tool lost the object" in result.reason
    assert holds == [("left", True), ("left", False)]


def test_let_go_uses_the_arms_own_tool():
    robot = _Robot()
    let_go(robot, "left")
    let_go(robot, "right")
    assert robot.calls == ["suction off", "open"]


def _path(*values):
    return np.array([[v] * 7 for v in values], dtype=np.float64)


def test_the_last_step_of_a_descent_and_the_guard_are_one_guarded_motion():
    for stop in (None, "contact", "blocked"):
        robot = _Robot()
        robot.contact_on = stop
        z = np.zeros((1, 7))
        pick = Pick("left", "suction", np.eye(4), np.eye(4), z, z, z)
        place = Place("left", 0, np.eye(4), _path(1), _path(2, 3, 4), _path(9), guard=_path(5, 6))
        result = execute_plan(robot, TaskPlan(True, [pick, place]))
        assert result.success and result.done == ["pick", "place"], (stop, result.reason)
        moves = [c for c in robot.calls if isinstance(c, tuple)][3:]  # after the pick's three
        kinds = [kind for kind, _ in moves]
        assert kinds == ["move", "move", "guarded", "move"]
        np.testing.assert_array_equal(moves[1][1], [2, 3])  # the descent but its last step
        np.testing.assert_array_equal(moves[2][1], [4, 5, 6])  # its last step and the guard
        # Let go where the guarded motion ended, then the retreat.
        i = robot.calls.index("suction off")
        assert robot.calls[i - 1] is moves[2] and robot.calls[i + 1] is moves[3]


def test_frames_are_captured_only_while_a_tool_holds_the_object():
    robot = _Robot()
    result = execute_plan(robot, _plan(), on_frame=lambda frame, state: True)
    assert result.success
    # approach, descent | lift, over the region, descent | retreat
    assert robot.framed == [False, False, True, True, True, False]
    # A plan from the hand (the pick done by an earlier plan) starts held.
    robot = _Robot()
    robot.held = True
    place = _plan().actions[1]
    assert execute_plan(robot, TaskPlan(True, [place]), on_frame=lambda f, s: True).success
    assert robot.framed == [True, True, False]
