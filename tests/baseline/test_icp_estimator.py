import ast
import inspect
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from baseline_views import TABLE, box_pose, box_surface, camera_at, frame_of

import lifelong_manip.baseline as baseline
from lifelong_manip.baseline import (
    ICPConfig,
    ObjectEstimator,
    OccupancyEstimator,
    TSDFEstimator,
    icp_point_to_plane,
)
from lifelong_manip.geometry.se3 import make_transform, rotation_about_axis, se3_exp
from lifelong_manip.planning.estimate import ObjectEstimate

EXT = (0.07, 0.05, 0.11)
BASELINE_DIR = Path(baseline.__file__).parent


def _errors(T_a, T_b):
    d = np.linalg.inv(T_a) @ T_b
    angle = np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1))
    return float(np.linalg.norm(d[:3, 3])), float(np.rad2deg(angle))


# --------------------------------------------------------------------------- ICP
def test_icp_recovers_a_small_rigid_motion_of_a_box():
    rng = np.random.default_rng(0)
    target, normals = box_surface(EXT, spacing=0.004)
    T_true = make_transform(
        rotation_about_axis(np.array([0.3, -0.2, 1.0]), np.deg2rad(4.0)), [0.5, 0.1, 0.2]
    ) @ se3_exp(np.array([0.006, -0.004, 0.003, 0.0, 0.0, 0.0]))
    src_obj = box_surface(EXT, spacing=0.0055)[0] + rng.normal(0, 0.0005, (1, 3))
    src_obj = src_obj[rng.random(len(src_obj)) < 0.6]  # a partial, different sampling
    source = src_obj @ T_true[:3, :3].T + T_true[:3, 3]
    T_init = T_true @ se3_exp(np.array([-0.008, 0.005, 0.004, 0.03, -0.04, 0.05]))
    result = icp_point_to_plane(source, target, normals, T_init, rng=rng)
    assert result.ok, result.reason
    assert result.converged and result.fitness > 0.9
    mm, deg = _errors(result.T_world_obj, T_true)
    assert mm < 1.5e-3 and deg < 0.5


def test_icp_fails_cleanly():
    target, normals = box_surface(EXT)
    T = np.eye(4)
    few = icp_point_to_plane(target[:5], target, normals, T)
    assert not few.ok and "no object points" in few.reason
    one = icp_point_to_plane(target + 0.003, target, normals, T, config=ICPConfig(max_iterations=1))
    assert not one.ok and not one.converged and "converge" in one.reason
    far = icp_point_to_plane(target + [0.5, 0, 0], target, normals, T)
    assert not far.ok and far.reason
    np.testing.assert_array_equal(far.T_world_obj, T)
    with pytest.raises(ValueError, match=r"target_normals must have shape"):
        icp_point_to_plane(target, target, normals[:-1], T)
    with pytest.raises(ValueError, match=r"source_normals must have shape"):
        icp_point_to_plane(target, target, normals, T, source_normals=normals[:-1])
    with pytest.raises(ValueError, match=r"source_world must have shape \(n, 3\)"):
        icp_point_to_plane(target[:, :2], target, normals, T)


# --------------------------------------------------------------------- in hand
@pytest.fixture(scope="module")
def in_hand():
    """A box lifted off the table and turned about z in front of a fixed camera.

    Returns ``(camera, poses, ee, frames, masks)``; the hand's forward kinematics
    err a little every frame.
    """
    rng = np.random.default_rng(1)
    cam = camera_at((0.65, 0.0, 0.5), target=(0.0, 0.0, 0.1), size=(320, 240), f=420.0)
    start = box_pose(EXT, yaw=0.4)
    poses = [start]
    for k in range(1, 13):
        R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.deg2rad(5.0 * k)) @ start[:3, :3]
        poses.append(make_transform(R, start[:3, 3] + [0.0, 0.0, 0.006 * k]))
    # The hand holds the box at a fixed grasp; its forward kinematics err by about
    # 1.5 mm and 0.6 degrees, independently every frame (as in bench_pose.py).
    grasp = se3_exp(np.array([0.0, 0.01, 0.05, 0.1, 0.0, 0.0]))
    noise_rng = np.random.default_rng(2)
    ee = []
    for T in poses:
        xi = np.concatenate(
            [noise_rng.normal(0, 0.0015, 3), noise_rng.normal(0, np.deg2rad(0.6), 3)]
        )
        ee.append(T @ grasp @ se3_exp(xi))
    frames, masks = [], []
    for k, T in enumerate(poses):
        f, m = frame_of(cam, EXT, T, table=k == 0, noise=0.0005, rng=rng)
        frames.append(f)
        masks.append(m)
    return cam, poses, ee, frames, masks


def test_the_baseline_tracks_an_in_hand_turn(in_hand):
    cam, poses, ee, frames, masks = in_hand
    est = OccupancyEstimator(np.random.default_rng(0))
    est.initialize(frames[0], masks[0], TABLE)
    T_box_obj = np.linalg.inv(poses[0]) @ est.T_world_obj
    v0 = est.estimate().volume
    est.grasped(ee[0])
    errors, open_loop = [], []
    for k in range(1, len(poses)):
        r = est.update(frames[k], ee[k])
        assert r.ok, r.reason
        errors.append(_errors(r.T_world_obj, poses[k] @ T_box_obj))
        hand = ee[k] @ np.linalg.inv(ee[0]) @ poses[0] @ T_box_obj
        open_loop.append(_errors(hand, poses[k] @ T_box_obj))
    errors, open_loop = np.array(errors), np.array(open_loop)
    assert errors[:, 0].max() < 3e-3 and errors[:, 1].max() < 1.5, errors
    # Better than following the hand alone.
    assert np.all(errors.mean(axis=0) < open_loop.mean(axis=0)), (errors, open_loop)
    e = est.estimate()
    assert isinstance(e, ObjectEstimate)
    assert e.volume < v0


def test_the_tsdf_adapter_runs_the_same_interface(in_hand):
    cam, poses, ee, frames, masks = in_hand
    est = TSDFEstimator(np.random.default_rng(0))
    est.initialize(frames[0], masks[0], TABLE)
    est.grasped(ee[0])
    r = est.update(frames[1], ee[1])
    assert r.T_world_obj.shape == (4, 4) and isinstance(r.ok, bool)
    assert isinstance(est.estimate(), ObjectEstimate)


@pytest.mark.parametrize("kind", [OccupancyEstimator, TSDFEstimator])
def test_the_pose_follows_the_hand_between_frames(in_hand, kind):
    cam, poses, ee, frames, masks = in_hand
    est = kind(np.random.default_rng(0))
    est.initialize(frames[0], masks[0], TABLE)
    T_box_obj = np.linalg.inv(poses[0]) @ est.T_world_obj
    before = est.T_world_obj.copy()
    est.moved(ee[3])  # not held yet: nothing moves
    np.testing.assert_array_equal(est.T_world_obj, before)
    est.grasped(ee[0])
    assert est.update(frames[1], ee[1]).ok
    tracked = est.T_world_obj.copy()
    # The hand moves on by two frames' worth with no frame: the pose goes with it.
    est.moved(ee[3])
    np.testing.assert_allclose(est.T_world_obj, ee[3] @ np.linalg.inv(ee[1]) @ tracked, atol=1e-12)
    np.testing.assert_allclose(est.estimate().T_world_obj, est.T_world_obj, atol=1e-12)
    # The next frame's prediction starts from there: the motion is not counted twice.
    r = est.update(frames[3], ee[3])
    assert r.ok, r.reason
    mm, deg = _errors(r.T_world_obj, poses[3] @ T_box_obj)
    assert mm < 3e-3 and deg < 1.5, (mm, deg)
    with pytest.raises(ValueError, match=r"T_world_ee must be a finite \(4, 4\) matrix"):
        est.moved(np.eye(3))


def test_both_systems_satisfy_the_protocol():
    rng = np.random.default_rng(0)
    assert isinstance(OccupancyEstimator(rng), ObjectEstimator)
    assert isinstance(TSDFEstimator(rng), ObjectEstimator)


def test_bad_frames_fail_cleanly_with_their_reason(in_hand):
    cam, poses, ee, frames, masks = in_hand
    est = OccupancyEstimator(np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="before initialize"):
        est.update(frames[1], ee[1])
    est.initialize(frames[0], masks[0], TABLE)
    est.grasped(ee[0])
    # No object pixels: the depth is empty.
    empty = type(frames[1])(frames[1].rgb, np.zeros_like(frames[1].depth), cam)
    r = est.update(empty, ee[1])
    assert not r.ok and "no object points" in r.reason and not r.lost
    # The robot hides the whole object.
    r = est.update(frames[1], ee[1], robot_mask=np.ones(cam.shape, bool))
    assert not r.ok and "no object points" in r.reason
    # The object left the view: the hand moved it 2 m away.
    away = make_transform(np.eye(3), [0.0, 2.0, 0.0]) @ ee[1]
    r = est.update(frames[1], away)
    assert not r.ok and "left the camera's view" in r.reason
    assert r.lost  # three failures in a row
    r = est.update(frames[2], ee[2])
    assert not r.ok and r.lost
    with pytest.raises(ValueError, match="robot_mask must have shape"):
        est.update(frames[2], ee[2], robot_mask=np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="T_world_ee must be a finite"):
        est.update(frames[2], np.eye(3))


def test_an_icp_that_does_not_converge_is_a_clean_failure(in_hand):
    cam, poses, ee, frames, masks = in_hand
    cfg = baseline.OccupancyEstimatorConfig(icp=ICPConfig(max_iterations=1, tolerance_m=1e-12))
    est = OccupancyEstimator(np.random.default_rng(0), cfg)
    est.initialize(frames[0], masks[0], TABLE)
    est.grasped(ee[0])
    r = est.update(frames[1], ee[1])
    assert not r.ok and "did not converge" in r.reason


# -------------------------------------------------------------- no object memory
def _imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names.append("." * node.level + (node.module or ""))
            names += ["." * node.level + (node.module or "") + "." + a.name for a in node.names]
    return names


def test_the_baseline_has_no_access_to_an_object_memory():
    files = sorted(BASELINE_DIR.glob("*.py"))
    assert len(files) >= 3  # __init__, estimator, occupancy
    for path in files:
        text = path.read_text()
        for name in _imports(path):
            assert "memory" not in name.split("."), f"{path.name} imports {name}"
        assert "importlib" not in text and "__import__" not in text, path.name
    # Its estimator API takes no memory.
    for cls in (baseline.OccupancyEstimator, baseline.OccupancyGrid):
        for _, fn in inspect.getmembers(cls, inspect.isfunction):
            params = inspect.signature(fn).parameters
            assert not any("memory" in p.lower() for p in params), fn.__qualname__
    # Importing the baseline loads no memory module.
    code = (
        "import sys, lifelong_manip.baseline; "
        "bad = [m for m in sys.modules if m.startswith('lifelong_manip.memory')]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
