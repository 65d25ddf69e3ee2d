import numpy as np
import pytest

from lifelong_manip.robot import SceneLayout
from lifelong_manip.sim.objects import builtin_object
from lifelong_manip.sim.tasks import (
    PAPER_COUNTS,
    Task,
    generate_tasks,
    paper_protocol,
    task_by_index,
)


def test_paper_protocol_counts_and_order():
    tasks = paper_protocol(seed=3)
    assert len(tasks) == 55
    names = [t.object_name for t in tasks]
    assert {n: names.count(n) for n in PAPER_COUNTS} == PAPER_COUNTS
    assert [t.index for t in tasks] == list(range(55))
    assert names != sorted(names, key=list(PAPER_COUNTS).index)  # shuffled, not grouped


def test_tasks_are_deterministic_for_a_seed():
    a, b, c = paper_protocol(7), paper_protocol(7), paper_protocol(8)
    assert a == b
    assert a != c


def test_tasks_lie_in_the_pick_area_on_valid_faces():
    area = SceneLayout().pick_area
    tasks = paper_protocol(0)
    xy = np.array([t.xy for t in tasks])
    assert area.contains(xy).all()
    for t in tasks:
        assert 0 <= t.face < len(builtin_object(t.object_name).resting_rotations)
        assert -np.pi <= t.yaw <= np.pi
    faces = {(t.object_name, t.face) for t in tasks}
    assert len(faces) > 8  # objects appear on different sides


def test_bleach_only_stands_or_lies_flat():
    bleach = builtin_object("bleach_cleanser")
    up = np.array([0.0, 0.0, 1.0])
    for R in bleach.resting_rotations:
        standing = abs(R[:, 2] @ up) > 0.99  # its long axis vertical
        flat = abs(R[:, 1] @ up) > 0.99  # its thin axis vertical: lying on a broad side
        assert standing or flat


def test_task_pose_rests_on_the_table():
    task = paper_protocol(0)[0]
    asset = builtin_object(task.object_name)
    T = task.pose(asset)
    world_vertices = asset.mesh.vertices @ T[:3, :3].T + T[:3, 3]
    assert abs(world_vertices[:, 2].min()) < 1e-6
    np.testing.assert_allclose(T[:2, 3], task.xy)
    assert Task.from_dict(task.to_dict()) == task


def test_bad_input():
    with pytest.raises(ValueError, match="unknown object 'teapot'.*cracker_box"):
        generate_tasks({"teapot": 3}, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"unknown task index 55: expected 0 <= index < 55"):
        task_by_index(paper_protocol(0), 55)
    with pytest.raises(ValueError, match="is for"):
        paper_protocol(0)[0].pose(
            builtin_object(
                "sugar_box" if paper_protocol(0)[0].object_name != "sugar_box" else "cracker_box"
            )
        )
