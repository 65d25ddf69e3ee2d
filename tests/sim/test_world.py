import json

import cv2
import numpy as np
import pybullet as p
import pytest

from lifelong_manip.cli import main
from lifelong_manip.geometry.chamfer import nearest_distances
from lifelong_manip.geometry.se3 import rotation_angle
from lifelong_manip.sim.objects import BUILTIN_OBJECTS, builtin_object, set_object_pose
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import VERDICT_MIN_STEPS, SimWorld


@pytest.fixture(scope="module")
def world():
    w = SimWorld()
    yield w
    w.close()


def _task(name, face=0, yaw=0.4, xy=(0.45, 0.02)):
    return Task(0, name, face, yaw, xy)


@pytest.mark.parametrize("name", BUILTIN_OBJECTS)
def test_objects_rest_where_the_task_puts_them(world, name):
    asset = builtin_object(name)
    for face in range(len(asset.resting_rotations)):
        task = _task(name, face)
        body = world.setup_task(task)
        T = world.judge.object_pose(body)
        T_task = task.pose(asset)
        assert np.linalg.norm(T[:3, 3] - T_task[:3, 3]) < 0.005, (name, face)
        assert np.degrees(rotation_angle(T[:3, :3], T_task[:3, :3])) < 3.0, (name, face)


def test_camera_sees_the_whole_pick_area_and_the_bin(world):
    area = world.layout.pick_area
    corners = np.array(
        [
            [x, y, z]
            for x in (area.x_min, area.x_max)
            for y in (area.y_min, area.y_max)
            for z in (0.0, 0.25)
        ]
    )
    uv, z = world.camera.project_world(corners)
    assert world.camera.in_image(uv, margin=5).all()
    assert np.all((z > 0.4) & (z < 1.0))
    uv_bin, _ = world.camera.project_world(world.region.corners())
    assert world.camera.in_image(uv_bin).all()
    # Nothing of the robot hides the pick area at its home pose: the table is seen there.
    world.clear_objects()
    frame = world.capture(np.random.default_rng(0))
    grid = np.array([[x, y, 0.0] for x, y in area.grid(5)])
    uv, z = world.camera.project_world(grid)
    seen = frame.depth[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)]
    assert np.mean(np.abs(seen - z) < 0.01) > 0.9


def test_rays_that_miss_the_table_end_on_the_floor(world):
    perfect = world.sensor.render_perfect(world.client)
    cam = world.camera
    pts = cam.depth_to_points(perfect.depth, mask=perfect.depth > 0, frame="world")
    assert (perfect.depth > 0).mean() > 0.99  # no empty sky: every ray ends somewhere
    floor = pts[:, 2] < world.cell.floor_z + 0.01
    assert floor.any() and np.all(pts[floor, 2] > world.cell.floor_z - 0.01)


def test_captured_frame_shows_the_object(world):
    body = world.setup_task(_task("mustard_bottle", face=0))
    frame = world.capture(np.random.default_rng(1))
    perfect = world.sensor.render_perfect(world.client)
    obj = perfect.segmentation == body
    assert obj.sum() > 2000
    both = obj & (frame.depth > 0)
    err = frame.depth[both] - perfect.depth[both]
    assert 0.0005 < np.median(np.abs(err)) < 0.003  # noisy, by millimetres
    # Back-projected object pixels lie on the true mesh.
    mesh = world.judge.object_mesh(body)
    surface = mesh.sample(50000, seed=0)
    dist = nearest_distances(frame.points(mask=both), surface)
    assert np.median(dist) < 0.003


def test_judge_containment_and_the_bin_is_constrained(world):
    body = world.setup_task(_task("cracker_box"))
    assert not world.judge.inside_region(body, world.region)
    assert world.judge.contacts(body, world.static_bodies["table"])
    extents = builtin_object("cracker_box").mesh.extents
    inner = world.region.inner_size
    # Of the 6 axis assignments of the box to the bin's axes, only some fit.
    import itertools

    fits = [
        perm for perm in itertools.permutations(range(3)) if np.all(extents[list(perm)] < inner)
    ]
    assert 0 < len(fits) < 6
    # Put it in the bin in a fitting orientation (long side along the bin, thin side across).
    perm = fits[0]
    R = np.zeros((3, 3))
    for bin_axis, obj_axis in enumerate(perm):
        R[bin_axis, obj_axis] = 1.0
    if np.linalg.det(R) < 0:
        R[:, perm[0]] *= -1
    T = world.region.T_world_region.copy()
    T[:3, :3] = R
    T[2, 3] = world.region.floor_z + extents[perm[2]] / 2 + 0.002
    set_object_pose(body, T, world.client.id)
    assert world.judge.inside_region(body, world.region)
    # Standing up it sticks out of the bin.
    T[:3, :3] = np.eye(3)
    T[2, 3] = world.region.floor_z + extents[2] / 2 + 0.002
    set_object_pose(body, T, world.client.id)
    assert not world.judge.inside_region(body, world.region)
    # Pushed into a wall, it collides with the bin.
    T[0, 3] += world.region.inner_size[0] / 2
    set_object_pose(body, T, world.client.id)
    p.performCollisionDetection(physicsClientId=world.client.id)
    assert world.static_bodies["bin"] in world.judge.colliding_bodies(
        body, list(world.static_bodies.values())
    )


def test_judge_rest_is_judged_from_the_pose_over_a_window(world):
    body = world.setup_task(_task("mustard_bottle"))
    world.judge.start_task(body)
    world.step(VERDICT_MIN_STEPS // 2)
    cid = world.client.id
    # Too short a watch: the velocity decides, and a resting object has none.
    assert world.judge.at_rest()
    world.step(VERDICT_MIN_STEPS)
    assert world.judge.at_rest()
    # A velocity spike with no motion (as the contact solver gives) is still rest.
    p.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], physicsClientId=cid)
    assert world.judge.at_rest()
    # Sliding over the window is not rest, even when it has stopped at the verdict.
    T = world.judge.object_pose(body)
    for k in range(VERDICT_MIN_STEPS):
        T[0, 3] += 0.01 / VERDICT_MIN_STEPS
        set_object_pose(body, T, cid)
        world.judge.observe(world.time + (k + 1) / 240.0)
    p.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
    assert not world.judge.at_rest()
    assert not world.judge.verdict().at_rest
    world.judge.stop_task()


def test_judge_rejects_unknown_bodies(world):
    with pytest.raises(ValueError, match="is not a task object"):
        world.judge.object_pose(12345)
    with pytest.raises(ValueError, match="unknown arm"):
        world.robot.joint_positions("third")


def test_scene_command_writes_a_task(tmp_path, capsys):
    out = tmp_path / "scene"
    assert main(["scene", "--seed", "2", "--task", "4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in (
        "rgb.png",
        "depth.png",
        "depth_vis.png",
        "camera.json",
        "task.json",
        "robot_state.json",
    ):
        assert (out / name).exists() and str(out / name) in printed
    camera = json.loads((out / "camera.json").read_text())
    assert camera["depth_scale"] == 4000 and camera["fx"] == pytest.approx(459.906)
    assert len(camera["T_world_cam"]) == 4
    depth = cv2.imread(str(out / "depth.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (480, 640)
    metres = depth[depth > 0] / 4000.0
    assert 0.4 < np.median(metres) < 1.2
    rgb = cv2.imread(str(out / "rgb.png"))
    assert rgb.shape == (480, 640, 3)
    task = json.loads((out / "task.json").read_text())
    assert task["seed"] == 2 and task["index"] == 4 and task["object_name"] in BUILTIN_OBJECTS


def test_scene_command_bad_task_index(tmp_path, capsys):
    assert main(["scene", "--task", "99", "--out", str(tmp_path)]) == 2
    assert "unknown task index 99" in capsys.readouterr().err


def _object_colour(world, task):
    body = world.setup_task(task)
    perfect = world.sensor.render_perfect(world.client)
    return body, perfect.rgb[perfect.segmentation == body].mean(axis=0)


def test_a_new_task_object_wears_its_own_texture():
    """pybullet's EGL renderer draws a body that took a removed body's id with the old
    texture; the world parks removed bodies instead, so each object looks like itself."""
    first, second = _task("cracker_box"), _task("sugar_box")
    with SimWorld(with_robot=False) as w:
        body_a, _ = _object_colour(w, first)
        body_b, seen = _object_colour(w, second)
        assert list(w.objects) == [body_b] and body_b != body_a
        body_a2, _ = _object_colour(w, first)
        assert body_a2 == body_a  # the parked body came back
        T = w.judge.object_pose(body_a2)
        assert np.linalg.norm(T[:3, 3] - first.pose(builtin_object("cracker_box"))[:3, 3]) < 0.005
    with SimWorld(with_robot=False) as w:
        _, alone = _object_colour(w, second)
    np.testing.assert_allclose(seen, alone, atol=2.0)
