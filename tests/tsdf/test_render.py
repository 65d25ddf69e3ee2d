"""Splatting (fast path) and ray casting (reference path) of TSDF object models."""

import numpy as np
import pytest
from scipy.ndimage import binary_dilation, binary_erosion

from lifelong_manip.geometry.camera import CameraModel
from lifelong_manip.geometry.se3 import so3_exp
from lifelong_manip.tsdf.render import (
    BLOCK_POINTS,
    SplatModel,
    clip_roi,
    raycast_depth,
    render_depth,
    render_inliers,
    render_scores,
)
from lifelong_manip.tsdf.volume import TSDFConfig, TSDFVolume

VOXEL = 0.002
RADIUS = 0.05
BOX_HALF = np.array([0.08, 0.03, 0.105])  # the 0.16 x 0.06 x 0.21 m box
DISTANCE = 0.7
ROI = (240, 160, 160, 160)  # around the principal point


@pytest.fixture(scope="module")
def camera():
    return CameraModel.from_intrinsics(459.9, 460.2, 319.5, 239.5, 640, 480)


def _analytic_volume(sdf, half_extent, margin=0.012):
    lo = -np.asarray(half_extent) - margin
    shape = tuple(int(np.ceil(2 * (h + margin) / VOXEL)) + 1 for h in half_extent)
    vol = TSDFVolume(lo, shape, TSDFConfig(voxel_size=VOXEL))
    axes = [lo[a] + VOXEL * np.arange(shape[a]) for a in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    vol.tsdf[...] = np.clip(sdf(centres), -vol.truncation, vol.truncation)
    vol.weight[...] = 1.0
    return vol, centres


def _sphere_sdf(p):
    return np.linalg.norm(p, axis=-1) - RADIUS


def _box_sdf(p):
    q = np.abs(p) - BOX_HALF
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


@pytest.fixture(scope="module")
def sphere():
    return _analytic_volume(_sphere_sdf, [RADIUS] * 3)[0]


@pytest.fixture(scope="module")
def box():
    return _analytic_volume(_box_sdf, BOX_HALF)[0]


def _poses(n, seed, sigma=0.4, shift=0.01):
    """Random rotations and small shifts of an object ``DISTANCE`` in front of the camera."""
    rng = np.random.default_rng(seed)
    Ts = np.tile(np.eye(4), (n, 1, 1))
    Ts[:, :3, :3] = so3_exp(rng.normal(0.0, sigma, (n, 3))) @ so3_exp(np.array([0.5, 0.3, 0.1]))
    Ts[:, :3, 3] = np.array([0.0, 0.0, DISTANCE]) + rng.normal(0.0, shift, (n, 3))
    return Ts


def _ray_sphere_depth(camera, T, roi):
    """Analytic depth of the sphere centred at ``T[:3, 3]`` for every RoI pixel (0 = miss)."""
    x0, y0, w, h = roi
    u, v = np.meshgrid(np.arange(x0, x0 + w), np.arange(y0, y0 + h))
    d = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1)
    c = T[:3, 3]
    dd, dc = np.einsum("...i,...i", d, d), d @ c
    disc = dc**2 - dd * (c @ c - RADIUS**2)
    depth = (dc - np.sqrt(np.maximum(disc, 0.0))) / dd
    return np.where(disc > 0, depth, 0.0)


def _compare(splat, ref):
    both = (splat > 0) & (ref > 0)
    iou = both.sum() / ((splat > 0) | (ref > 0)).sum()
    err = np.abs(splat[both] - ref[both])
    return iou, np.median(err), np.percentile(err, 95)


def test_raycast_sphere_matches_ray_sphere_intersection(sphere, camera):
    Ts = _poses(2, seed=0)
    depth = raycast_depth(sphere, Ts, camera, ROI)
    assert depth.shape == (2, 160, 160) and depth.dtype == np.float32
    for T, d in zip(Ts, depth, strict=True):
        exact = _ray_sphere_depth(camera, T, ROI)
        interior = binary_erosion(exact > 0, iterations=2)
        assert np.all(d[interior] > 0)
        assert np.abs(d[interior] - exact[interior]).max() < VOXEL
        assert np.median(np.abs(d[interior] - exact[interior])) < 0.2 * VOXEL
        assert not np.any((d > 0) & ~binary_dilation(exact > 0, iterations=2))


@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_splat_agrees_with_raycast(shape, request, camera):
    vol = request.getfixturevalue(shape)
    model = SplatModel.from_volume(vol)
    Ts = _poses(4, seed=1)
    splat = render_depth(model, Ts, camera, ROI)
    ref = raycast_depth(vol, Ts, camera, ROI)
    for s, r in zip(splat, ref, strict=True):
        iou, median, p95 = _compare(s, r)
        assert iou > 0.9
        assert median < 1.5e-3
        assert p95 < 4e-3


@pytest.mark.parametrize("distance", [0.16, 0.3])
def test_wide_splats_near_the_camera_agree_with_raycast(sphere, camera, distance):
    """Close up, splats are 4 to 12 pixels wide: every raster path, no holes, right depth."""
    model = SplatModel.from_volume(sphere)
    Ts = _poses(2, seed=5, shift=0.002)
    Ts[:, :3, 3] *= distance / DISTANCE
    roi = (0, 0, camera.width, camera.height)
    splat = render_depth(model, Ts, camera, roi)
    ref = raycast_depth(sphere, Ts, camera, roi)
    for T, s, r in zip(Ts, splat, ref, strict=True):
        iou, median, p95 = _compare(s, r)
        assert iou > 0.9
        assert median < 1.0e-3
        assert p95 < 3e-3
        inside = binary_erosion(r > 0, iterations=2)
        assert not np.any(inside & (s == 0))
        np.testing.assert_array_equal(render_depth(model, T, camera, roi)[0], s)


def test_splat_box_has_no_holes(box, camera):
    model = SplatModel.from_volume(box)
    Ts = _poses(6, seed=2, sigma=0.6)
    splat = render_depth(model, Ts, camera, ROI)
    ref = raycast_depth(box, Ts, camera, ROI)
    for s, r in zip(splat, ref, strict=True):
        inside = binary_erosion(r > 0, iterations=2)
        assert inside.sum() > 5000
        assert not np.any(inside & (s == 0))


def test_batch_equals_single_renders(box, camera):
    model = SplatModel.from_volume(box)
    Ts = _poses(5, seed=3)
    batch = render_depth(model, Ts, camera, ROI)
    for T, b in zip(Ts, batch, strict=True):
        single = render_depth(model, T, camera, ROI)
        assert single.shape == (1, 160, 160)
        np.testing.assert_array_equal(single[0], b)
    ref = raycast_depth(box, Ts, camera, ROI)
    for T, r in zip(Ts, ref, strict=True):
        np.testing.assert_array_equal(raycast_depth(box, T, camera, ROI)[0], r)


def test_roi_crop_matches_full_image(box, camera):
    model = SplatModel.from_volume(box)
    T = _poses(1, seed=4)
    full = render_depth(model, T, camera, (0, 0, camera.width, camera.height))[0]
    x0, y0, w, h = 270, 190, 70, 50  # cuts through the object
    crop = render_depth(model, T, camera, (x0, y0, w, h))[0]
    window = full[y0 : y0 + h, x0 : x0 + w]
    assert (crop > 0).sum() > 1000
    np.testing.assert_array_equal(crop > 0, window > 0)
    np.testing.assert_allclose(crop, window, rtol=0, atol=1e-6)
    ref_full = raycast_depth(box, T, camera, (0, 0, camera.width, camera.height))[0]
    ref_crop = raycast_depth(box, T, camera, (x0, y0, w, h))[0]
    np.testing.assert_allclose(ref_crop, ref_full[y0 : y0 + h, x0 : x0 + w], rtol=0, atol=1e-6)


def test_roi_partly_outside_image_is_clipped(box, camera):
    model = SplatModel.from_volume(box)
    T = _poses(1, seed=5, shift=0.0)
    T[0, 0, 3] = -0.3  # object near the left image border
    roi = (-40, 150, 120, 160)
    assert clip_roi(camera, roi) == (0, 150, 80, 160)
    full = render_depth(model, T, camera, (0, 0, camera.width, camera.height))[0]
    for render in (render_depth(model, T, camera, roi), raycast_depth(box, T, camera, roi)):
        assert render.shape == (1, 160, 120)
        assert np.all(render[0, :, :40] == 0)
    clipped = render_depth(model, T, camera, roi)[0, :, 40:]
    assert (clipped > 0).sum() > 1000
    np.testing.assert_allclose(clipped, full[150:310, 0:80], rtol=0, atol=1e-6)


def test_object_behind_camera_renders_nothing(box, camera):
    model = SplatModel.from_volume(box)
    Ts = _poses(3, seed=6)
    Ts[:, 2, 3] = -DISTANCE
    assert not render_depth(model, Ts, camera, ROI).any()
    assert not raycast_depth(box, Ts, camera, ROI).any()
    # Straddling the camera plane, points project far outside the image (they are
    # not clamped): what is drawn lies in front of the camera and within the box.
    Ts[:, 2, 3] = 0.05
    depth = render_depth(model, Ts, camera, ROI)
    drawn = depth[depth > 0]
    assert drawn.size > 1000
    assert drawn.min() >= 1e-3 and drawn.max() <= 0.05 + np.linalg.norm(BOX_HALF) + 0.01


def test_unseen_voxels_do_not_render_in_the_raycast(camera):
    vol, centres = _analytic_volume(_sphere_sdf, [RADIUS] * 3)
    unseen = centres[..., 0] > 0  # never observed: back to the initial state
    vol.tsdf[unseen] = -vol.truncation
    vol.weight[unseen] = 0.0
    T = np.eye(4)
    T[2, 3] = DISTANCE  # object x along the image columns
    depth = raycast_depth(vol, T, camera, ROI)[0]
    exact = _ray_sphere_depth(camera, T, ROI)
    cols = np.arange(ROI[0], ROI[0] + ROI[2]) - camera.cx
    seen_side = binary_erosion(exact > 0, iterations=2) & (cols < -8)[None, :]
    unseen_side = (exact > 0) & (cols > 2)[None, :]
    assert seen_side.sum() > 500 and unseen_side.sum() > 500
    assert np.all(depth[seen_side] > 0)
    assert not np.any(depth[unseen_side])
    # The splat model holds only the observed surface as well.
    model = SplatModel.from_volume(vol)
    assert np.all(model.points[:, 0] < VOXEL)


def test_mesh_model_renders_like_the_tsdf(box, camera):
    trimesh = pytest.importorskip("trimesh")
    model = SplatModel.from_mesh(trimesh.creation.box(extents=2 * BOX_HALF), spacing=0.003)
    Ts = _poses(2, seed=7)
    splat = render_depth(model, Ts, camera, ROI)
    ref = raycast_depth(box, Ts, camera, ROI)
    for s, r in zip(splat, ref, strict=True):
        iou, median, p95 = _compare(s, r)
        assert iou > 0.9 and median < 1.5e-3 and p95 < 4e-3


def test_model_downsampling(box):
    model = SplatModel.from_volume(box)
    assert model.spacing == pytest.approx(VOXEL)  # 3 mm rounded down to whole 2 mm voxels
    assert model.points.dtype == np.float32 and model.normals.dtype == np.float32
    assert model.radii.shape == (model.n_points,)
    np.testing.assert_allclose(np.linalg.norm(model.normals, axis=1), 1.0, atol=1e-5)
    area = 8 * (BOX_HALF[0] * BOX_HALF[1] + BOX_HALF[0] * BOX_HALF[2] + BOX_HALF[1] * BOX_HALF[2])
    assert 0.8 * area / model.spacing**2 < model.n_points < 1.5 * area / model.spacing**2


def test_points_without_normals_render_where_they_project(camera):
    points = np.array([[0.0, 0.0, 0.0], [0.05, -0.02, 0.1]])
    model = SplatModel(points, np.zeros((2, 3)), spacing=0.003)
    T = np.eye(4)
    T[2, 3] = DISTANCE
    depth = render_depth(model, T, camera, (0, 0, camera.width, camera.height))[0]
    for x, y, z in points + T[:3, 3]:
        u, v = round(camera.fx * x / z + camera.cx), round(camera.fy * y / z + camera.cy)
        assert depth[v, u] == pytest.approx(z, abs=1e-6)
    assert (depth > 0).sum() <= 2 * 9


def test_bad_inputs(box, camera):
    model = SplatModel.from_volume(box)
    T = _poses(1, seed=8)
    with pytest.raises(ValueError, match=r"\(P, 4, 4\) or \(4, 4\), got \(3, 4\)"):
        render_depth(model, np.eye(4)[:3], camera, ROI)
    with pytest.raises(ValueError, match=r"got \(2, 4, 3\)"):
        raycast_depth(box, np.zeros((2, 4, 3)), camera, ROI)
    with pytest.raises(ValueError, match="finite"):
        render_depth(model, np.full((4, 4), np.nan), camera, ROI)
    for roi in [(0, 0, 0, 10), (0, 0, 10, -1)]:
        with pytest.raises(ValueError, match="positive"):
            render_depth(model, T, camera, roi)
    for roi in [(640, 0, 10, 10), (-20, 100, 20, 10), (0, 480, 5, 5)]:
        with pytest.raises(ValueError, match="does not overlap"):
            raycast_depth(box, T, camera, roi)
    with pytest.raises(ValueError, match="four integers"):
        render_depth(model, T, camera, (0.5, 0, 10, 10))
    empty = SplatModel.from_points(np.zeros((0, 3)), np.zeros((0, 3)), 0.003)
    with pytest.raises(ValueError, match="model has no surface points"):
        render_depth(empty, T, camera, ROI)
    with pytest.raises(ValueError, match="out must be"):
        render_depth(model, T, camera, ROI, out=np.zeros((1, 160, 160)))
    with pytest.raises(TypeError, match="CameraModel"):
        render_depth(model, T, "camera", ROI)
    with pytest.raises(ValueError, match=r"normals must have the shape"):
        SplatModel.from_points(np.zeros((5, 3)), np.zeros((4, 3)), 0.003)


def test_out_buffer_is_reused(box, camera):
    model = SplatModel.from_volume(box)
    Ts = _poses(3, seed=9)
    out = np.full((3, 160, 160), 7.0, np.float32)
    result = render_depth(model, Ts, camera, ROI, out=out)
    assert result is out
    np.testing.assert_array_equal(out, render_depth(model, Ts, camera, ROI))


@pytest.mark.parametrize("offset", [0, 1, 3, 7])
def test_out_buffers_at_any_alignment_get_the_same_images(box, camera, offset):
    """The output pass streams 32-byte aligned vectors; the pixels before and after them too."""
    model = SplatModel.from_volume(box)
    Ts = _poses(2, seed=4)
    roi = (250, 170, 37, 29)  # rows of an odd length: every image starts at another alignment
    raw = np.full(2 * 29 * 37 + 8, 7.0, np.float32)
    out = raw[offset : offset + 2 * 29 * 37].reshape(2, 29, 37)
    render_depth(model, Ts, camera, roi, out=out)
    expected = render_depth(model, Ts, camera, roi)
    assert np.all((expected > 0).mean(axis=(1, 2)) > 0.2)  # the box fills part of each image
    np.testing.assert_array_equal(out, expected)
    assert np.all(raw[:offset] == 7.0) and np.all(raw[offset + out.size :] == 7.0)


def test_inliers_match_counts_on_the_rendered_images(box, camera):
    model = SplatModel.from_volume(box)
    Ts = _poses(12, seed=10)
    rendered = render_depth(model, Ts, camera, ROI)
    rng = np.random.default_rng(4)
    observed = rendered[0] + rng.normal(0.0, 0.006, rendered[0].shape).astype(np.float32)
    observed[rng.random(observed.shape) < 0.2] = 0.0
    observed[rendered[0] == 0] = 0.0
    inliers, drawn = render_inliers(model, Ts, camera, ROI, observed, 0.01)
    expect_in = ((rendered > 0) & (observed > 0) & (np.abs(rendered - observed) < 0.01)).sum((1, 2))
    rows, cols = np.nonzero(observed)
    box = (slice(None), slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
    np.testing.assert_array_equal(drawn, (rendered[box] > 0).sum(axis=(1, 2)))
    np.testing.assert_array_equal(inliers, expect_in)
    assert drawn.max() < (rendered > 0).sum(axis=(1, 2)).max()  # only the box is drawn
    nothing = render_inliers(model, Ts, camera, ROI, np.zeros_like(observed), 0.01)
    assert nothing[0].sum() == nothing[1].sum() == 0
    assert inliers[0] == inliers.max() and 0 < inliers[0] < drawn[0]
    with pytest.raises(ValueError, match=r"observed must have the RoI's shape \(160, 160\)"):
        render_inliers(model, Ts, camera, ROI, observed[:10], 0.01)
    with pytest.raises(ValueError, match="threshold must be a positive"):
        render_inliers(model, Ts, camera, ROI, observed, 0.0)


def test_scores_match_counts_on_the_rendered_images(box, camera):
    """Inliers against the object's depth, see-through against all the observed depth."""
    model = SplatModel.from_volume(box)
    Ts = _poses(12, seed=11)
    rendered = render_depth(model, Ts, camera, ROI)
    rng = np.random.default_rng(6)
    observed = rendered[0] + rng.normal(0.0, 0.006, rendered[0].shape).astype(np.float32)
    observed[rendered[0] == 0] = 0.0
    # The rest of the RoI sees a table 5 cm behind the object's nearest point, with holes.
    scene = np.where(observed > 0, observed, rendered[0][rendered[0] > 0].min() + 0.05)
    scene[rng.random(scene.shape) < 0.1] = 0.0
    scene = scene.astype(np.float32)
    inliers, through = render_scores(model, Ts, camera, ROI, observed, scene, 0.01, 0.01)
    hit = rendered > 0
    expect_in = (hit & (observed > 0) & (np.abs(rendered - observed) < 0.01)).sum((1, 2))
    expect_through = (hit & (scene > 0) & (rendered < scene - 0.01)).sum((1, 2))
    np.testing.assert_array_equal(inliers, expect_in)
    np.testing.assert_array_equal(through, expect_through)
    assert through[0] < 0.05 * hit[0].sum() < through.max()  # the true pose hardly floats
    np.testing.assert_array_equal(
        inliers, render_inliers(model, Ts, camera, ROI, observed, 0.01)[0]
    )
    with pytest.raises(ValueError, match=r"scene must have the RoI's shape \(160, 160\)"):
        render_scores(model, Ts, camera, ROI, observed, scene[:10], 0.01, 0.01)
    with pytest.raises(ValueError, match="margin must be a non-negative"):
        render_scores(model, Ts, camera, ROI, observed, scene, 0.01, -0.01)


def test_back_face_blocks_bound_their_points(box):
    """Every point's n . (e - p) is at most its block's bound, for any optical centre."""
    model = SplatModel.from_volume(box)
    soa, starts, cones = model._soa, model._starts, model._cones.T
    assert starts[0] == 0 and starts[-1] == model.n_points
    assert np.diff(starts).max() <= BLOCK_POINTS
    rng = np.random.default_rng(5)
    eyes = rng.normal(0.0, 1.0, (200, 3))
    eyes *= rng.uniform(0.1, 2.0, (200, 1)) / np.linalg.norm(eyes, axis=1, keepdims=True)
    block = np.repeat(np.arange(len(cones)), np.diff(starts))
    c = cones[block].astype(np.float64)
    facing = eyes @ soa[3:6].astype(np.float64) - soa[6]  # (eyes, points)
    bound = eyes @ c[:, :3].T + np.linalg.norm(eyes, axis=1)[:, None] * c[:, 3] - c[:, 4]
    assert np.all(facing <= bound + 1e-9)
    # the bound culls: for a far eye, some whole blocks face away
    assert np.any(bound < 0)


def _look_at(eye, target):
    """``T_cam_obj`` of a camera at ``eye`` (object frame) looking at ``target``."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    T_obj_cam = np.eye(4)
    T_obj_cam[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T_obj_cam[:3, 3] = eye
    return np.linalg.inv(T_obj_cam)


@pytest.mark.parametrize(("away_deg", "drawn"), [(3.0, False), (-3.0, True)])
def test_a_block_whose_mean_normal_faces_away_is_culled(camera, away_deg, drawn):
    """One block of normals spread over 12 degrees, its mean turned 3 degrees away from
    the camera: some points face the camera, none is drawn; turned 3 degrees towards
    it, the block is drawn."""
    rng = np.random.default_rng(7)
    g = 0.003 * np.arange(-5, 6)
    xx, yy = np.meshgrid(g, g)
    points = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], axis=1)
    slopes = rng.uniform(0.26, 0.49, (len(points), 2))  # one cube-map cell of +z
    normals = np.concatenate([slopes, np.ones((len(points), 1))], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    model = SplatModel(points, normals, spacing=0.003)
    assert model._cones.shape[1] == 1  # a single block
    mean = model._cones[:3, 0].astype(np.float64)
    side = np.cross(mean, [1.0, -1.0, 0.0])
    side /= np.linalg.norm(side)  # perpendicular to the mean normal
    angle = np.radians(away_deg)
    view = np.cos(angle) * side - np.sin(angle) * mean  # from the patch to the camera
    eye = points.mean(axis=0) + 0.4 * view
    facing = ((eye - points) * normals).sum(axis=1)
    assert np.any(facing > 0) and np.any(facing < 0)  # per point, some would be drawn
    T = _look_at(eye, points.mean(axis=0))
    depth = render_depth(model, T, camera, (0, 0, camera.width, camera.height))[0]
    assert np.any(depth > 0) == drawn
