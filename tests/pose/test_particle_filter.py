import numpy as np
import pytest

from lifelong_manip.perception import find_table, segment_object
from lifelong_manip.pose import (
    ParticleFilter,
    ParticleFilterConfig,
    add_distance,
    add_s_distance,
    count_inliers,
    pose_errors,
    roi_of_mask,
    systematic_resample,
)
from lifelong_manip.sim.tasks import Task
from lifelong_manip.sim.world import SimWorld
from lifelong_manip.tsdf.scene import SceneTSDF

FAST = ParticleFilterConfig(n_particles=400, n_iterations=40)
ONCE = ParticleFilterConfig(n_particles=300, n_iterations=30, n_restarts=0)


@pytest.fixture(scope="module")
def scene():
    """A bleach bottle standing on the table, one noisy frame, its mask and the truth."""
    with SimWorld(with_robot=False) as world:
        body = world.setup_task(Task(0, "bleach_cleanser", 0, 1.0, (0.45, 0.02)))
        frame = world.capture(np.random.default_rng(0))
        table = find_table(frame, np.random.default_rng(0))
        mask = segment_object(frame, table, workspace=world.layout.workspace())
        model = world.judge.object_mesh(body, frame="object")  # a full model, for the test
        truth = world.judge.object_pose(body)
    return frame, mask, table, model, truth


def test_registration_recovers_the_pose(scene):
    frame, mask, table, model, truth = scene
    result = ParticleFilter(FAST).estimate(model, frame, mask, table, np.random.default_rng(1))
    assert result.accepted, result.reason
    # The procedural bottle is symmetric under a half turn about its axis, which depth
    # alone cannot tell apart: score with ADD-S (and the translation).
    t_err, _ = pose_errors(result.T_world_obj, truth)
    assert t_err < 0.01
    assert add_s_distance(model.sample(3000, seed=0), result.T_world_obj, truth) < 0.01
    assert result.inlier_ratio > 0.8
    assert result.beta_free < 0.2 and result.beta_collide < 0.2
    np.testing.assert_allclose(frame.camera.T_world_cam @ result.T_cam_obj, result.T_world_obj)


def test_same_seed_same_result(scene):
    frame, mask, table, model, _ = scene
    cfg = ParticleFilterConfig(n_particles=100, n_iterations=5)
    a = ParticleFilter(cfg).estimate(model, frame, mask, table, np.random.default_rng(3))
    b = ParticleFilter(cfg).estimate(model, frame, mask, table, np.random.default_rng(3))
    assert a.weight == b.weight
    np.testing.assert_array_equal(a.T_cam_obj, b.T_cam_obj)


def test_rejection_fires_in_free_space_and_under_the_table(scene):
    frame, mask, table, model, truth = scene
    pf = ParticleFilter(FAST)
    c = truth[:3, 3]
    scene_tsdf = SceneTSDF.from_frame(frame, bounds_world=np.stack([c - 0.5, c + 0.5]))
    T_cam_true = frame.camera.T_cam_world @ truth
    free, below = pf.rejection_ratios(model, T_cam_true, frame, table, scene_tsdf)
    assert free < 0.2 and below < 0.05
    # In the air between the camera and the table, which the camera sees through it.
    toward = truth.copy()
    toward[:3, 3] += [-0.12, 0.0, 0.12]
    free, _ = pf.rejection_ratios(
        model, frame.camera.T_cam_world @ toward, frame, table, scene_tsdf
    )
    assert free > pf.config.beta_free
    # Sunk 30 cm into the table.
    sunk = truth.copy()
    sunk[2, 3] -= 0.3
    _, below = pf.rejection_ratios(model, frame.camera.T_cam_world @ sunk, frame, table, scene_tsdf)
    assert below > pf.config.beta_collide


@pytest.fixture(scope="module")
def right(scene):
    """The right model registered with the defaults that bench_pose.py calibrates."""
    frame, mask, table, model, _ = scene
    return ParticleFilter().estimate(model, frame, mask, table, np.random.default_rng(4))


@pytest.mark.parametrize("wrong", ["mustard_bottle", "cracker_box"])
def test_a_wrong_model_is_rejected_and_the_right_one_accepted(scene, right, wrong):
    frame, mask, table, _, _ = scene
    from lifelong_manip.sim.objects import builtin_object

    assert right.accepted, right.reason
    assert right.explained >= FAST.min_explained and right.see_through < FAST.max_see_through
    # The smaller mustard bottle explains too little of the bleach bottle; the larger
    # cracker box explains them only where it stands in space the camera saw
    # through, which the search's weights avoid, so it lands where it explains
    # fewer. Without the rejection tests both would be accepted at their best fit.
    pf = ParticleFilter(ONCE)
    result = pf.estimate(builtin_object(wrong).mesh, frame, mask, table, np.random.default_rng(4))
    assert not result.accepted and "failed the rejection tests" in result.reason
    assert result.T_world_obj is None and len(result.checks) == FAST.n_verify
    assert not any(c.passed for c in result.checks)
    best = result.checks[0]
    assert best.explained < FAST.min_explained or best.see_through >= FAST.max_see_through
    assert best.weight > 0.3 * right.weight  # it does explain a good part of the object


def test_checks_of_given_poses(scene):
    frame, mask, table, model, truth = scene
    pf = ParticleFilter(FAST)
    T_cam = frame.camera.T_cam_world @ truth
    lifted = T_cam.copy()
    lifted[:3, 3] += frame.camera.T_cam_world[:3, :3] @ np.array([0.0, 0.0, 0.05])
    at_truth, above = pf.check(model, np.stack([T_cam, lifted]), frame, mask, table)
    assert at_truth.passed and at_truth.explained > 0.95 and at_truth.see_through < 0.05
    # 5 cm up, the bottle stands in air the camera saw through and explains less.
    assert not above.passed and above.see_through > 0.3 and above.explained < 0.9
    with pytest.raises(ValueError, match="covers no pixel with valid depth"):
        pf.check(model, T_cam, frame, np.zeros_like(mask), table)


def test_wrong_model_is_not_a_good_fit(scene):
    frame, mask, table, _, _ = scene
    import trimesh

    # A small cube cannot explain the bottle's pixels.
    cube = trimesh.creation.box((0.03, 0.03, 0.03))
    result = ParticleFilter(FAST).estimate(cube, frame, mask, table, np.random.default_rng(1))
    assert result.inlier_ratio < 0.3
    # Every search explained too little, so all the restarts ran; without restarts, one.
    assert result.searches == FAST.n_restarts + 1 == 3
    once = ParticleFilterConfig(n_particles=300, n_iterations=5, n_restarts=0)
    result = ParticleFilter(once).estimate(cube, frame, mask, table, np.random.default_rng(1))
    assert result.searches == 1


def test_bad_input_gives_reasons(scene):
    frame, mask, table, model, _ = scene
    pf = ParticleFilter(FAST)
    tiny = np.zeros_like(mask)
    tiny[np.nonzero(mask)[0][0], np.nonzero(mask)[1][0]] = True
    result = pf.estimate(model, frame, tiny, table, np.random.default_rng(0))
    assert not result.accepted and "pixels with valid depth" in result.reason
    with pytest.raises(ValueError, match=r"mask must have shape \(480, 640\)"):
        pf.estimate(model, frame, mask[:10], table, np.random.default_rng(0))
    with pytest.raises(ValueError, match="n_particles must be >= 2"):
        ParticleFilterConfig(n_particles=1)
    with pytest.raises(ValueError, match="n_restarts must be >= 0"):
        ParticleFilterConfig(n_restarts=-1)
    with pytest.raises(ValueError, match=r"restart_below must be in \(0, 1\]"):
        ParticleFilterConfig(restart_below=1.5)
    with pytest.raises(ValueError, match=r"min_explained must be in \[0, 1\]"):
        ParticleFilterConfig(min_explained=1.2)
    with pytest.raises(ValueError, match="n_verify must be >= 1"):
        ParticleFilterConfig(n_verify=0)
    with pytest.raises(ValueError, match="partial_retries must be >= 0"):
        ParticleFilterConfig(partial_retries=-1)


def test_pose_metrics():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(500, 3))
    T = np.eye(4)
    shifted = T.copy()
    shifted[0, 3] = 0.01
    assert abs(add_distance(points, shifted, T) - 0.01) < 1e-12
    flip = np.diag([-1.0, -1.0, 1.0, 1.0])  # a half turn about z
    sym = np.concatenate([points, points * [-1, -1, 1]])  # a shape with that symmetry
    assert add_s_distance(sym, flip, T) < 1e-9 < add_distance(sym, flip, T)
    t_err, r_err = pose_errors(flip, T)
    assert t_err == 0 and abs(r_err - 180) < 1e-9


def test_scoring_helpers():
    rendered = np.zeros((3, 4, 5), np.float32)
    observed = np.zeros((4, 5), np.float32)
    observed[1:3, 1:4] = 0.7
    rendered[0, 1:3, 1:4] = 0.705  # all six inliers
    rendered[1, 1:3, 1:4] = 0.75  # drawn, but 5 cm off
    rendered[2, 0, 0] = 0.7  # drawn where nothing was observed
    inliers, drawn = count_inliers(rendered, observed, 0.01)
    assert inliers.tolist() == [6, 0, 0] and drawn.tolist() == [6, 6, 1]
    rng = np.random.default_rng(0)
    idx = systematic_resample(np.array([0.0, 3.0, 1.0]), 400, rng)
    assert 0 not in idx and abs(np.mean(idx == 1) - 0.75) < 0.01
    assert len(systematic_resample(np.zeros(4), 10, rng)) == 10
    mask = np.zeros((100, 100), bool)
    mask[40:60, 20:30] = True
    assert roi_of_mask(mask, 0.3, mask.shape) == (17, 34, 16, 32)
    with pytest.raises(ValueError, match="mask is empty"):
        roi_of_mask(np.zeros((4, 4), bool), 0.3, (4, 4))


def test_unknown_space_of_a_tsdf_model():
    import trimesh

    from lifelong_manip.pose.particle_filter import _unknown_space
    from lifelong_manip.tsdf import TSDFConfig, TSDFVolume

    vol = TSDFVolume.from_bounds(-np.full(3, 0.05), np.full(3, 0.05), TSDFConfig(voxel_size=0.002))
    # Seen free everywhere but the half-space x < 0, never seen.
    vol.tsdf[:] = vol.truncation
    vol.weight[:] = 1.0
    vol.carved[:] = 1
    centres = vol.voxel_centers(np.indices(vol.shape).reshape(3, -1).T)
    unseen = (centres[:, 0] < 0).reshape(vol.shape)
    vol.weight[unseen] = 0.0
    inside = _unknown_space(vol, 0.003)
    points = np.array([[-0.02, 0.0, 0.0], [0.02, 0.0, 0.0], [0.002, 0.0, 0.0], [0.2, 0.0, 0.0]])
    # In U; seen free; within the tolerance of U; outside the volume.
    assert inside(points).tolist() == [True, False, True, False]
    assert _unknown_space(trimesh.creation.box((0.1, 0.1, 0.1)), 0.003) is None


def test_the_search_weights_penalise_a_model_floating_over_what_the_camera_saw(scene):
    """Moved sideways by a third of its width, the model still explains part of the
    object's pixels; with the see-through penalty it pays for what hangs over the
    table, and the true pose hardly pays."""
    frame, mask, table, model, truth = scene
    from lifelong_manip.pose.particle_filter import as_splat_model
    from lifelong_manip.pose.scoring import roi_of_mask

    splats = as_splat_model(model)
    roi = roi_of_mask(mask & frame.valid, 0.3, frame.camera.shape)
    x0, y0, w, h = roi
    observed = np.where(mask & frame.valid, frame.depth, 0.0)[y0 : y0 + h, x0 : x0 + w]
    scene_depth = np.where(frame.valid, frame.depth, 0.0)[y0 : y0 + h, x0 : x0 + w]
    aside = truth.copy()
    aside[:3, 3] += 0.35 * np.ptp(model.vertices[:, 0]) * truth[:3, 0]
    Ts = frame.camera.T_cam_world @ np.stack([truth, aside])
    plain = ParticleFilter(ParticleFilterConfig(see_through_weight=0.0))
    fair = ParticleFilter(ParticleFilterConfig(see_through_weight=0.5))
    w0 = plain._weights(splats, Ts, frame.camera, roi, observed, scene_depth)
    w1 = fair._weights(splats, Ts, frame.camera, roi, observed, scene_depth)
    assert w0[1] > 0.2 * w0[0]  # aside, it still explains a fair part of the pixels
    assert w1[0] > 0.9 * w0[0]  # the true pose hardly pays
    assert w1[1] < 0.7 * w0[1]  # the one aside pays for what floats


def test_the_pipelines_beta2_rejects_a_model_sunk_into_the_table(scene):
    from lifelong_manip.pipeline import PipelineConfig

    frame, mask, table, model, truth = scene
    cfg = PipelineConfig().registration
    pf = ParticleFilter(cfg)
    c = truth[:3, 3]
    scene_tsdf = SceneTSDF.from_frame(frame, bounds_world=np.stack([c - 0.5, c + 0.5]))
    below = {}
    for dz in (0.0, 0.01, 0.03):
        sunk = truth.copy()
        sunk[2, 3] -= dz
        below[dz] = pf.rejection_ratios(
            model, frame.camera.T_cam_world @ sunk, frame, table, scene_tsdf
        )[1]
    # A centimetre is within the noise of a right pose; three are a wrong one, which
    # the paper's beta2 of 0.95, taken literally, would let through.
    assert below[0.0] < cfg.beta_collide and below[0.01] < cfg.beta_collide
    assert cfg.beta_collide < below[0.03] < ParticleFilterConfig().beta_collide
