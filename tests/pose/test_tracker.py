import numpy as np
import pytest

from lifelong_manip.geometry.se3 import make_transform, rotation_about_axis
from lifelong_manip.pose import Tracker, TrackerConfig, pose_errors
from lifelong_manip.sim.objects import builtin_object, set_object_pose
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import SimWorld
from lifelong_manip.tsdf import TSDFConfig, TSDFVolume


def _box_model(extents, voxel=0.002):
    """An analytic TSDF of a centred box (the sugar box's true shape)."""
    half = np.asarray(extents) / 2
    vol = TSDFVolume.from_bounds(-half - 0.02, half + 0.02, TSDFConfig(voxel_size=voxel))
    idx = np.indices(vol.shape).reshape(3, -1).T
    p = vol.voxel_centers(idx)
    q = np.abs(p) - half
    sdf = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    vol.tsdf[:] = np.clip(sdf, -vol.truncation, vol.truncation).reshape(vol.shape)
    vol.weight[:] = 1.0
    return vol


@pytest.fixture(scope="module")
def in_hand():
    """Frames of the sugar box turning in a hand, then knocked out of it.

    Returns ``(asset, poses, ee, frames, n_held)``: the object's true poses, the
    hand's poses (its forward kinematics err a little every frame) and one noisy
    frame per pose; the first ``n_held`` poses follow the hand, in the rest the
    object drops away to the side while the hand goes on lifting.
    """
    asset = builtin_object("sugar_box")
    rng = np.random.default_rng(0)
    start = make_transform(np.eye(3), np.array([0.40, 0.0, 0.25]))
    poses = [start]
    for k in range(1, 16):  # lift a little and turn 8 degrees per frame about z
        R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.deg2rad(8.0 * k))
        poses.append(make_transform(R, start[:3, 3] + [0.0, 0.0, 0.003 * k]))
    # The "end effector" is rigidly attached; its FK has a small error every frame.
    ee = [poses[0]]
    for k in range(1, len(poses)):
        step = poses[k] @ np.linalg.inv(poses[k - 1])
        noise = make_transform(
            rotation_about_axis(np.array([1.0, 0, 0]), np.deg2rad(1.0)),
            np.array([0.002, -0.002, 0.0]),
        )
        ee.append(step @ ee[-1] @ noise)  # the error is in the hand frame
    n_held = len(poses)
    for k in range(1, 6):  # knocked out: the box falls sideways, the hand lifts on
        dropped = poses[n_held - 1].copy()
        dropped[:3, 3] += [0.0, 0.035 * k, -0.03 * k]
        poses.append(dropped)
        hand = ee[-1].copy()
        hand[2, 3] += 0.01
        ee.append(hand)
    frames = []
    with SimWorld(with_robot=False) as world:
        body = world.setup_task(Task(0, "sugar_box", 0, 0.0, (0.45, 0.0)), settle=False)
        for T in poses:
            set_object_pose(body, T, world.client.id)
            frames.append(world.capture(rng))
    return asset, poses, ee, frames, n_held


def test_tracker_follows_a_scripted_in_hand_motion(in_hand):
    asset, poses, ee, frames, n_held = in_hand
    tracker = Tracker(
        _box_model(asset.mesh.extents),
        poses[0],
        np.random.default_rng(0),
        TrackerConfig(n_particles=150),
    )
    errors, open_loop = [], []
    for k in range(1, n_held):
        result = tracker.step(frames[k], ee[k - 1], ee[k])
        assert not result.lost, result.reason
        errors.append(pose_errors(result.T_world_obj, poses[k]))
        open_loop.append(pose_errors(ee[k] @ np.linalg.inv(ee[0]) @ poses[0], poses[k]))
    t_err = np.array([e[0] for e in errors])
    r_err = np.array([e[1] for e in errors])
    open_t = np.array([e[0] for e in open_loop])
    open_r = np.array([e[1] for e in open_loop])
    assert open_t[-1] > 0.02  # dead reckoning on the arm's kinematics drifts away
    # Frames fused at slightly wrong poses feed back into the model: the bound is loose.
    assert t_err.mean() < 0.0075 and t_err.max() < 0.015
    # Depth pins the rotation less well than the position: the tracker bounds it.
    assert r_err.mean() < 0.7 * open_r.mean() and r_err.max() < 0.8 * open_r.max()
    assert tracker.volume.weight.max() > 1  # the frames were fused into the model


def _track(in_hand, config, seed=0):
    asset, poses, ee, frames, n_held = in_hand
    tracker = Tracker(_box_model(asset.mesh.extents), poses[0], np.random.default_rng(seed), config)
    results = [tracker.step(frames[k], ee[k - 1], ee[k]) for k in range(1, n_held)]
    errors = np.array([pose_errors(r.T_world_obj, poses[k + 1]) for k, r in enumerate(results)])
    return results, errors


def test_icp_refinement_tightens_the_pose_that_is_fused(in_hand):
    # The same frames with the filter alone (the paper's tracker) and refined by ICP.
    plain, plain_err = _track(in_hand, TrackerConfig(n_particles=150, refine=None))
    refined, refined_err = _track(in_hand, TrackerConfig(n_particles=150))
    assert not any(r.refined for r in plain)
    assert all(r.refined for r in refined)  # every frame here is well supported
    assert refined_err[:, 0].mean() < 0.3 * plain_err[:, 0].mean()
    assert refined_err[:, 0].max() < 0.003
    assert refined_err[:, 1].mean() < 0.3 * plain_err[:, 1].mean()


def test_icp_refinement_keeps_the_filter_pose_when_the_fit_runs_off(in_hand):
    # A correction cap under the filter's error: ICP's result is refused, the
    # filter's pose stands and the frame is still tracked and fused.
    from lifelong_manip.geometry import ICPConfig

    tight = ICPConfig(max_distance=0.01, max_correction_m=1e-5, max_correction_rad=1e-5)
    results, _ = _track(in_hand, TrackerConfig(n_particles=150, refine=tight))
    assert not any(r.refined for r in results)
    assert not any(r.lost for r in results)


def test_tracker_reports_an_object_knocked_out_of_the_hand(in_hand):
    asset, poses, ee, frames, n_held = in_hand
    config = TrackerConfig(n_particles=150)
    tracker = Tracker(_box_model(asset.mesh.extents), poses[0], np.random.default_rng(1), config)
    lost_at = None
    for k in range(1, len(poses)):
        result = tracker.step(frames[k], ee[k - 1], ee[k])
        if k < n_held:
            assert not result.lost and result.support > config.min_support
        elif result.lost and lost_at is None:
            lost_at = k
            fused = tracker.volume.weight.copy()
    assert lost_at is not None and lost_at - n_held < config.lost_after + 1
    assert "fit collapsed" in tracker.step(frames[-1], ee[-2], ee[-1]).reason
    np.testing.assert_array_equal(tracker.volume.weight, fused)  # nothing fused once lost
    # A new registration starts it again.
    tracker.reset(poses[-1])
    assert not tracker.lost


def test_tracker_reports_an_object_out_of_view(in_hand):
    asset, poses, ee, frames, _ = in_hand
    tracker = Tracker(_box_model(asset.mesh.extents), poses[0], np.random.default_rng(2))
    away = ee[0].copy()
    away[:3, 3] += [0.0, 5.0, 0.0]  # the hand moves 5 m to the side
    result = tracker.step(frames[1], ee[0], away)
    assert result.lost and "view" in result.reason
    np.testing.assert_allclose(result.T_world_obj[:3, 3], poses[0][:3, 3] + [0.0, 5.0, 0.0])


def test_tracker_bad_input():
    vol = _box_model((0.05, 0.05, 0.05))
    with pytest.raises(ValueError, match=r"T_world_obj must have shape \(4, 4\)"):
        Tracker(vol, np.eye(3), np.random.default_rng(0))


def test_a_known_motion_moves_the_pose_and_every_particle():
    from lifelong_manip.geometry.se3 import se3_exp

    vol = _box_model((0.05, 0.05, 0.05))
    T0 = se3_exp(np.array([0.4, 0.0, 0.2, 0.0, 0.0, 0.3]))
    tr = Tracker(vol, T0, np.random.default_rng(0), TrackerConfig(n_particles=20))
    tr.particles = tr.particles @ se3_exp(np.random.default_rng(1).normal(0, 0.01, (20, 6)))
    before = tr.particles.copy()
    u = se3_exp(np.array([0.0, 0.1, 0.05, 0.2, 0.0, 0.0]))
    tr.move(u)
    np.testing.assert_allclose(tr.T_world_obj, u @ T0, atol=1e-12)
    np.testing.assert_allclose(tr.particles, u @ before, atol=1e-12)
    with pytest.raises(ValueError, match=r"u must be a finite \(4, 4\) matrix"):
        tr.move(np.full((4, 4), np.nan))


def test_mean_pose_of_the_best_particles():
    from lifelong_manip.geometry.se3 import se3_exp
    from lifelong_manip.pose.tracker import _mean_pose

    rng = np.random.default_rng(2)
    T = make_transform(rotation_about_axis(np.array([0.3, 0.5, 0.8]), 0.7), [0.1, -0.2, 0.6])
    centre = make_transform(np.eye(3), [0.01, 0.02, 0.03])
    xi = rng.normal(0.0, [0.004] * 3 + [0.03] * 3, (6, 6))
    # Perturbations in symmetric pairs about the centre frame average back to T ...
    about_centre = se3_exp(np.concatenate([xi, -xi]))
    particles = T @ centre @ about_centre @ np.linalg.inv(centre)
    mean = _mean_pose(particles, np.ones(12), 12, centre)
    t_err, r_err = pose_errors(mean, T)
    assert t_err < 2e-4 and r_err < 0.05
    # ... and only the best k count.
    bad = np.concatenate([particles, np.tile(make_transform(np.eye(3), [5.0, 5, 5]), (3, 1, 1))])
    weights = np.concatenate([np.full(12, 10), np.zeros(3)])
    assert pose_errors(_mean_pose(bad, weights, 12, centre), T)[0] < 2e-4
    with pytest.raises(ValueError, match="estimate_top must be in"):
        TrackerConfig(estimate_top=0)


def test_object_pixels_are_searched_only_where_the_box_projects():
    from lifelong_manip.geometry.camera import CameraModel
    from lifelong_manip.pose.tracker import _box_window, _pixels_in_box

    camera = CameraModel.from_intrinsics(460.0, 460.0, 319.5, 239.5, 640, 480)
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.3, 0.9, camera.shape).astype(np.float32)
    depth[rng.random(camera.shape) < 0.1] = 0.0
    lo, hi = np.array([-0.05, -0.04, -0.1]), np.array([0.05, 0.04, 0.1])
    T_cam_obj = make_transform(rotation_about_axis(np.array([1.0, 2.0, 0.5]), 0.6), [0.05, 0, 0.6])
    args = (camera.fx, camera.fy, camera.cx, camera.cy, np.linalg.inv(T_cam_obj), lo, hi)
    window = np.asarray(_box_window(camera, T_cam_obj, lo, hi), np.int64)
    full = np.array([0, camera.width, 0, camera.height], np.int64)
    assert (window[1] - window[0]) * (window[3] - window[2]) < 0.25 * depth.size
    inside = _pixels_in_box(depth, *args, window)
    assert inside.sum() > 100
    np.testing.assert_array_equal(inside, _pixels_in_box(depth, *args, full))
    # A box reaching behind the camera searches the whole image.
    behind = make_transform(np.eye(3), [0.0, 0.0, 0.05])
    assert _box_window(camera, behind, lo, hi) == (0, 640, 0, 480)


def test_pixels_in_volume_leave_out_known_free_space():
    from lifelong_manip.geometry.camera import CameraModel
    from lifelong_manip.pose import pixels_in_box, pixels_in_volume

    cam = CameraModel.from_intrinsics(60.0, 60.0, 32.0, 24.0, 64, 48)
    vol = TSDFVolume.from_bounds(np.full(3, -0.05), np.full(3, 0.05), TSDFConfig(voxel_size=0.01))
    T_cam_obj = make_transform(np.eye(3), np.array([0.0, 0.0, 0.5]))
    depth = np.full((48, 64), 0.5, np.float32)  # a wall through the volume's centre
    inside = pixels_in_box(depth, cam, T_cam_obj, *vol.bounds)
    assert inside.any()
    np.testing.assert_array_equal(pixels_in_volume(depth, cam, T_cam_obj, vol), inside)  # unseen
    vol.weight[:] = 1.0
    vol.tsdf[:] = vol.truncation  # all carved: the wall is not the object
    assert not pixels_in_volume(depth, cam, T_cam_obj, vol).any()
    vol.tsdf[:, :, 5] = 0.0  # the surface band at the wall's depth
    np.testing.assert_array_equal(pixels_in_volume(depth, cam, T_cam_obj, vol), inside)


def test_an_exact_hand_is_not_walked_off_by_the_fit(in_hand):
    # The hand's own motion, exact: every correction the fit proposes is noise.
    asset, poses, _, frames, n_held = in_hand
    ee = poses[:n_held]
    errors = {}
    for margin in (0.02, None):
        config = TrackerConfig(n_particles=150, correction_margin=margin)
        tracker = Tracker(
            _box_model(asset.mesh.extents), poses[0], np.random.default_rng(0), config
        )
        steps = [tracker.step(frames[k], ee[k - 1], ee[k]) for k in range(1, n_held)]
        errors[margin] = np.mean(
            [pose_errors(r.T_world_obj, poses[k + 1])[0] for k, r in enumerate(steps)]
        )
    assert errors[0.02] < 0.5 * errors[None]


def test_correction_parameters_are_checked():
    with pytest.raises(ValueError, match=r"correction_margin must be None or in \[0, 1\], got 2"):
        TrackerConfig(correction_margin=2.0)
    with pytest.raises(ValueError, match="correction_threshold must be positive, got 0"):
        TrackerConfig(correction_threshold=0.0)
