import numpy as np
import pytest
from synthetic import box_depth, box_sdf, camera_looking_at, sphere_depth

from lifelong_manip.geometry.frame import RGBDFrame
from lifelong_manip.geometry.plane import Plane
from lifelong_manip.tsdf import (
    TSDFConfig,
    TSDFFileError,
    TSDFVolume,
    carving_depth,
    integrate_kernel,
    pixel_labels,
)

VOXEL = 0.002
CFG = TSDFConfig(voxel_size=VOXEL, truncation_voxels=4)
BOX_LO, BOX_HI = np.array([-0.04, -0.025, 0.0]), np.array([0.04, 0.025, 0.1])
EYES = [
    (0.5, 0.0, 0.35),
    (-0.5, 0.05, 0.35),
    (0.05, 0.5, 0.35),
    (0.0, -0.5, 0.4),
    (0.35, 0.35, 0.3),
    (-0.35, -0.35, 0.3),
    (0.3, -0.3, 0.45),
    (-0.2, 0.3, 0.5),
]


def _box_views(n, size=(200, 150), f=250.0):
    """Noise-free views of a box standing on a table at z = 0: (camera, depth, mask)."""
    views = []
    for eye in EYES[:n]:
        cam = camera_looking_at(eye, (0, 0, 0.05), size=size, f=f)
        depth = box_depth(cam, BOX_LO, BOX_HI, background_z=0.0)
        mask = (depth > 0) & (np.abs(depth - box_depth(cam, BOX_LO, BOX_HI)) < 1e-6)
        views.append((cam, depth, mask))
    return views


def _centres(vol):
    idx = np.indices(vol.shape).reshape(3, -1).T
    return vol.voxel_centers(idx).reshape(*vol.shape, 3)


def test_sphere_tsdf_matches_the_exact_signed_distance():
    r = 0.05
    vol = TSDFVolume.from_bounds(-np.full(3, 0.07), np.full(3, 0.07), CFG)
    for eye in [
        (0.5, 0, 0.1),
        (-0.5, 0, 0.1),
        (0, 0.5, -0.1),
        (0, -0.5, 0.2),
        (0.01, 0, 0.5),
        (0.1, 0, -0.5),
    ]:
        cam = camera_looking_at(eye, size=(240, 180), f=300)
        # Like a real sensor, drop the grazing returns (see sim.noise).
        depth = sphere_depth(cam, [0, 0, 0], r, max_incidence_deg=75.0)
        vol.integrate(depth, cam, cam.T_cam_world)
    exact = np.linalg.norm(_centres(vol), axis=-1) - r
    near = (np.abs(exact) < 1.5 * VOXEL) & (vol.weight > 0)
    assert near.sum() > 5000
    err = np.abs(vol.tsdf[near] - exact[near])
    # Projective distances: exact at the surface, too long away from it at oblique views.
    assert np.median(err) < 0.6 * VOXEL and np.quantile(err, 0.95) < 2.0 * VOXEL
    pts, normals, _ = vol.surface_points()
    radial = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    assert np.quantile(np.abs(np.linalg.norm(pts, axis=1) - r), 0.95) < 0.5 * VOXEL
    assert np.median(np.sum(normals * radial, axis=1)) > 0.99  # outward normals
    mesh = vol.mesh()
    assert len(mesh.faces) > 1000
    assert np.quantile(np.abs(np.linalg.norm(mesh.vertices, axis=1) - r), 0.95) < VOXEL
    # Faces point outward: the mesh's signed volume is positive and near the sphere's.
    assert 0.8 < mesh.volume / (4 / 3 * np.pi * r**3) < 1.1


def test_box_tsdf_matches_the_exact_signed_distance_on_faces():
    vol = TSDFVolume.from_bounds(BOX_LO - 0.02, BOX_HI + 0.02, CFG)
    for cam, depth, mask in _box_views(8):
        vol.integrate(depth, cam, cam.T_cam_world, mask=mask)
    exact = box_sdf(_centres(vol).reshape(-1, 3), BOX_LO, BOX_HI).reshape(vol.shape)
    near = (np.abs(exact) < VOXEL) & (vol.weight > 0) & (np.abs(vol.tsdf) < vol.truncation)
    assert near.sum() > 2000
    assert np.median(np.abs(vol.tsdf[near] - exact[near])) < 0.5 * VOXEL


def test_carving_shrinks_u_and_u_holds_the_object():
    vol = TSDFVolume.from_bounds(BOX_LO - 0.03, BOX_HI + 0.03, CFG)
    vol._carve_below(Plane.from_point_normal(np.zeros(3), np.array([0.0, 0.0, 1.0])))
    centres = _centres(vol).reshape(-1, 3)
    # Voxels more than one voxel inside the box; those nearer the faces are the surface S.
    inside = box_sdf(centres, BOX_LO, BOX_HI) < -VOXEL
    sizes = [vol.conservative_volume()]
    u_prev, carved_prev = vol.conservative_mask(), vol.carved.copy()
    for cam, depth, mask in _box_views(8):
        vol.integrate(depth, cam, cam.T_cam_world, mask=mask)
        u = vol.conservative_mask()
        sizes.append(vol.conservative_volume())
        # Carving only ever grows; U only gains voxels in the band around the observed
        # surface, where oblique views can turn a distance negative.
        assert np.all(vol.carved >= carved_prev)
        band = np.abs(vol.tsdf) < vol.truncation
        assert not (u & ~u_prev & ~band).any()
        assert sizes[-1] <= sizes[-2] * 1.005
        # Noise-free views never carve the true object.
        assert u.reshape(-1)[inside].all()
        u_prev, carved_prev = u, vol.carved.copy()
    true_volume = np.prod(BOX_HI - BOX_LO)
    assert sizes[1] > 1.5 * true_volume  # one view leaves the hidden side unknown
    assert sizes[-1] < 0.75 * sizes[1]
    assert sizes[-1] < 1.35 * true_volume
    assert vol.unseen_fraction() < 0.5


def test_first_view_initialisation_covers_the_occluded_region():
    cam, depth, mask = _box_views(1)[0]
    frame = RGBDFrame(np.full((*depth.shape, 3), 128, np.uint8), depth, cam)
    table = Plane.from_point_normal(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    vol = TSDFVolume.from_first_view(frame, mask, table, CFG)
    # The object frame is an oriented box around the object and its shadow on the table.
    T = vol.T_world_obj
    corners = np.array(
        [
            [x, y, z]
            for x in BOX_LO[[0]].tolist() + BOX_HI[[0]].tolist()
            for y in (BOX_LO[1], BOX_HI[1])
            for z in (BOX_LO[2], BOX_HI[2])
        ]
    )
    local = (corners - T[:3, 3]) @ T[:3, :3]
    lo, hi = vol.bounds
    assert np.all(local > lo - 1e-9) and np.all(local < hi + 1e-9)
    # U holds the box, nothing below the table, and shrank from the whole volume.
    world = _centres(vol).reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
    u = vol.conservative_mask().reshape(-1)
    assert u[box_sdf(world, BOX_LO, BOX_HI) < -VOXEL].all()
    assert not u[world[:, 2] < -VOXEL].any()
    assert vol.conservative_volume() < 0.8 * vol.n_voxels * VOXEL**3
    box = vol.conservative_box()
    assert box.volume >= vol.conservative_volume() * 0.99
    hull = vol.conservative_hull()
    assert hull.is_watertight and hull.volume >= vol.conservative_volume() * 0.99


def test_colour_is_fused_near_the_surface():
    cam, depth, mask = _box_views(1)[0]
    rgb = np.zeros((*depth.shape, 3), np.uint8)
    rgb[..., 0] = 200
    vol = TSDFVolume.from_bounds(BOX_LO - 0.02, BOX_HI + 0.02, CFG)
    vol.integrate(depth, cam, cam.T_cam_world, mask=mask, rgb=rgb)
    _, _, colors = vol.surface_points()
    assert len(colors) > 100 and np.all(colors[:, 0] >= 199) and np.all(colors[:, 1] == 0)
    assert vol.mesh().visual.vertex_colors[:, 0].min() >= 199


def _reference_update(vol, depth, cam, T, mask):
    """Straightforward per-voxel numpy version of the update rule (no colour)."""
    tsdf, weight = vol.tsdf.copy(), vol.weight.copy()
    c = _centres(vol).reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
    labels = pixel_labels(depth, mask)
    carve = carving_depth(depth)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = cam.fx * c[:, 0] / c[:, 2] + cam.cx
        v = cam.fy * c[:, 1] / c[:, 2] + cam.cy
    ok = (
        (c[:, 2] > 1e-6)
        & (u >= -0.5)
        & (v >= -0.5)
        & (u < cam.width - 0.5)
        & (v < cam.height - 0.5)
    )
    ui = np.where(ok, np.floor(u + 0.5), 0).astype(int)
    vi = np.where(ok, np.floor(v + 0.5), 0).astype(int)
    lab, d, cd = labels[vi, ui], depth[vi, ui], carve[vi, ui]
    sdf = d - c[:, 2]
    trunc = vol.truncation
    carve_it = ok & (lab > 0) & (sdf > trunc) & (cd - c[:, 2] > trunc)
    clamp = ok & (lab == 2) & (sdf > trunc)
    surf = ok & (lab == 2) & (np.abs(sdf) <= trunc)
    value = np.where(sdf > trunc, trunc, sdf)
    upd = (carve_it | clamp | surf).reshape(vol.shape)
    w = weight[upd]
    tsdf[upd] = (tsdf[upd] * w + value.reshape(vol.shape)[upd]) / (w + 1)
    weight[upd] = np.minimum(w + 1, vol.config.max_weight)
    carved = vol.carved | carve_it.reshape(vol.shape)
    return tsdf, weight, carved


def test_blocked_kernel_equals_the_per_voxel_rule():
    views = _box_views(3)
    vol = TSDFVolume.from_bounds(BOX_LO - 0.03, BOX_HI + 0.03, CFG)
    for cam, depth, mask in views:
        T = cam.T_cam_world
        ref_tsdf, ref_weight, ref_carved = _reference_update(vol, depth, cam, T, mask)
        vol.integrate(depth, cam, T, mask=mask)
        np.testing.assert_array_equal(vol.weight, ref_weight)
        np.testing.assert_array_equal(vol.carved, ref_carved)
        # A few voxels project exactly onto a pixel border, where rounding may differ.
        assert np.mean(np.abs(vol.tsdf - ref_tsdf) > 1e-6) < 1e-3
    assert callable(integrate_kernel)


def test_save_load_round_trip_bit_for_bit(tmp_path):
    cam, depth, mask = _box_views(1)[0]
    vol = TSDFVolume.from_bounds(
        BOX_LO - 0.02, BOX_HI + 0.02, CFG, T_world_obj=np.diag([1.0, -1.0, -1.0, 1.0])
    )
    vol.integrate(
        depth,
        cam,
        cam.T_cam_world,
        mask=mask,
        rgb=np.random.default_rng(0).integers(0, 255, (*depth.shape, 3), np.uint8),
    )
    path = vol.save(tmp_path / "box.tsdf")
    again = TSDFVolume.load(path)
    for name in ("tsdf", "weight", "color", "carved", "origin", "T_world_obj"):
        a, b = getattr(vol, name), getattr(again, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
    assert again.config == vol.config
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was moved into place


def test_damaged_and_foreign_files_are_named(tmp_path):
    vol = TSDFVolume.from_bounds(np.zeros(3), np.full(3, 0.02), CFG)
    vol.tsdf[:] = np.random.default_rng(1).uniform(-0.008, 0.008, vol.shape)
    path = vol.save(tmp_path / "v.tsdf")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "bad.tsdf"
    bad.write_bytes(bytes(data))
    with pytest.raises(TSDFFileError, match="bad.tsdf"):
        TSDFVolume.load(bad)
    foreign = tmp_path / "foreign.tsdf"
    foreign.write_text("hello")
    with pytest.raises(TSDFFileError, match="foreign.tsdf.*damaged or not a TSDF"):
        TSDFVolume.load(foreign)
    with pytest.raises(TSDFFileError, match="missing.tsdf does not exist"):
        TSDFVolume.load(tmp_path / "missing.tsdf")


def test_checksum_catches_a_consistent_but_altered_archive(tmp_path):
    import zipfile

    vol = TSDFVolume.from_bounds(np.zeros(3), np.full(3, 0.02), CFG)
    path = vol.save(tmp_path / "v.tsdf")
    altered = tmp_path / "altered.tsdf"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(altered, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "weight.npy":
                data = data[:-4] + np.float32(7).tobytes()
            dst.writestr(item, data)
    with pytest.raises(TSDFFileError, match="altered.tsdf is damaged: checksum mismatch"):
        TSDFVolume.load(altered)


def test_bad_input():
    cam, depth, mask = _box_views(1)[0]
    vol = TSDFVolume.from_bounds(BOX_LO - 0.02, BOX_HI + 0.02, CFG)
    before = vol.tsdf.copy()
    assert vol.integrate(np.zeros_like(depth), cam, cam.T_cam_world) == 0  # all invalid: no-op
    np.testing.assert_array_equal(vol.tsdf, before)
    with pytest.raises(ValueError, match=r"mask must have shape \(150, 200\), got \(3, 3\)"):
        vol.integrate(depth, cam, cam.T_cam_world, mask=np.ones((3, 3), bool))
    with pytest.raises(ValueError, match=r"depth must have shape \(150, 200\)"):
        vol.integrate(depth[:10], cam, cam.T_cam_world)
    with pytest.raises(ValueError, match="behind the camera"):
        vol.integrate(depth, cam, _behind(cam))
    frame = RGBDFrame(np.zeros((*depth.shape, 3), np.uint8), depth, cam)
    table = Plane.from_point_normal(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="mask covers 0 pixels with valid depth"):
        TSDFVolume.from_first_view(frame, np.zeros_like(mask), table, CFG)
    with pytest.raises(ValueError, match="needs .* MiB, more than the limit"):
        TSDFVolume.from_bounds(np.zeros(3), np.ones(3), TSDFConfig(voxel_size=0.0005))
    with pytest.raises(ValueError, match="voxel_size must be positive"):
        TSDFConfig(voxel_size=0.0)
    with pytest.raises(ValueError, match="need finite lo < hi"):
        TSDFVolume.from_bounds(np.ones(3), np.zeros(3), CFG)


def _behind(cam):
    T = cam.T_cam_world.copy()
    T[2, 3] -= 5.0  # push the volume 5 m behind the camera
    return T


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_mesh_has_no_faces_at_the_edge_of_observed_space(side):
    # A plane z = 0 observed only on one side of x = 0: the cut is not a surface.
    vol = TSDFVolume.from_bounds(np.full(3, -0.02), np.full(3, 0.02), CFG)
    centres = _centres(vol)
    seen = side * centres[..., 0] > 0
    vol.tsdf[:] = np.where(
        seen, np.clip(centres[..., 2], -vol.truncation, vol.truncation), -vol.truncation
    )
    vol.weight[:] = seen
    mesh = vol.mesh()
    assert len(mesh.faces) > 100
    assert np.abs(mesh.vertices[:, 2]).max() < 1e-6  # only the plane
    assert (side * mesh.vertices[:, 0]).min() > 0.0


def test_round_trip_with_fractional_weights(tmp_path):
    vol = TSDFVolume.from_bounds(np.zeros(3), np.full(3, 0.02), CFG)
    rng = np.random.default_rng(2)
    vol.tsdf[:] = rng.uniform(-0.008, 0.008, vol.shape)
    vol.weight[:] = rng.uniform(0, 3, vol.shape)  # not whole counts: stored as float32
    again = TSDFVolume.load(vol.save(tmp_path / "w.tsdf"))
    assert again.weight.tobytes() == vol.weight.tobytes()
    assert again.tsdf.tobytes() == vol.tsdf.tobytes()


def test_skip_carved_leaves_carved_blocks_and_fuses_the_rest():
    views = _box_views(4)
    vol = TSDFVolume.from_bounds(BOX_LO - 0.03, BOX_HI + 0.03, CFG)
    for cam, depth, mask in views[:3]:
        vol.integrate(depth, cam, cam.T_cam_world, mask=mask)
    cam, depth, mask = views[3]
    before = (vol.tsdf.copy(), vol.weight.copy(), vol.carved.copy())
    vol.integrate(depth, cam, cam.T_cam_world, mask=mask, skip_carved=True)
    # Blocks of 8^3 voxels that were carved through did not change at all ...
    nx, ny, nz = vol.shape
    full = [slice(0, (n // 8) * 8) for n in (nx, ny, nz)]
    c = before[2][tuple(full)].reshape(nx // 8, 8, ny // 8, 8, nz // 8, 8)
    carved_blocks = c.min(axis=(1, 3, 5)).astype(bool)
    assert carved_blocks.sum() > 10
    for arr, old in zip((vol.tsdf, vol.weight), before[:2], strict=True):
        a = arr[tuple(full)].reshape(c.shape)
        o = old[tuple(full)].reshape(c.shape)
        np.testing.assert_array_equal(
            a.transpose(0, 2, 4, 1, 3, 5)[carved_blocks],
            o.transpose(0, 2, 4, 1, 3, 5)[carved_blocks],
        )
    # ... and everywhere else the update is the plain one.
    ref = TSDFVolume.from_bounds(BOX_LO - 0.03, BOX_HI + 0.03, CFG)
    for cam_, depth_, mask_ in views[:3]:
        ref.integrate(depth_, cam_, cam_.T_cam_world, mask=mask_)
    ref.integrate(depth, cam, cam.T_cam_world, mask=mask)
    other = ~np.repeat(np.repeat(np.repeat(carved_blocks, 8, 0), 8, 1), 8, 2)
    np.testing.assert_array_equal(vol.weight[tuple(full)][other], ref.weight[tuple(full)][other])
    # The plain update did touch the carved blocks (their weights grew).
    assert np.any(ref.weight[tuple(full)][~other] != vol.weight[tuple(full)][~other])


def test_exclude_space_frees_only_unseen_voxels_in_the_boxes():
    cam, depth, mask = _box_views(1)[0]
    frame = RGBDFrame(np.full((*depth.shape, 3), 128, np.uint8), depth, cam)
    table = Plane.from_point_normal(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    vol = TSDFVolume.from_first_view(frame, mask, table, CFG)
    before = vol.conservative_mask().copy()
    tsdf_before = vol.tsdf.copy()
    # The camera looks from +x: the shadow reaches past x = -0.04, where the box
    # ends. A wall at x <= -0.05 cuts it.
    wall = (
        np.array([[1, 0, 0, -0.55], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]),
        np.full(3, 0.5),
    )
    freed = vol.exclude_space([wall])
    after = vol.conservative_mask()
    T = vol.T_world_obj
    world = _centres(vol) @ T[:3, :3].T + T[:3, 3]
    in_wall = world[..., 0] <= -0.05 + 1e-9
    assert freed == int(np.count_nonzero(before & in_wall)) and freed > 0
    assert not (after & in_wall).any()
    np.testing.assert_array_equal(after[~in_wall], before[~in_wall])
    # The observed surface and everything outside U is untouched.
    untouched = ~before | ~in_wall
    np.testing.assert_array_equal(vol.tsdf[untouched], tsdf_before[untouched])
    assert vol.exclude_space([]) == 0


def test_pockets_of_unseen_space_cut_off_from_the_object_are_freed():
    cam, depth, mask = _box_views(1)[0]
    frame = RGBDFrame(np.full((*depth.shape, 3), 128, np.uint8), depth, cam)
    table = Plane.from_point_normal(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    vol = TSDFVolume.from_first_view(frame, mask, table, CFG)
    assert vol.drop_detached_unseen() == 0  # one body: nothing to free
    before = vol.conservative_mask().copy()
    # An unseen pocket of 2 x 2 x 2 voxels in a corner of the grid, cut off from
    # the object by observed free space around it.
    free = np.zeros_like(before)
    free[:6, :6, -6:] = True
    vol.tsdf[free] = vol.truncation
    vol.weight[free] = 1.0
    vol.carved[free] = 1
    pocket = np.zeros_like(before)
    pocket[2:4, 2:4, -4:-2] = True
    vol.weight[pocket] = 0.0
    assert vol.conservative_mask()[pocket].all()
    assert vol.drop_detached_unseen() == 8
    after = vol.conservative_mask()
    assert not after[pocket].any()
    np.testing.assert_array_equal(after[~free], before[~free])  # the object's U is kept
    # Nothing detached is left, whatever the threshold.
    assert vol.drop_detached_unseen(min_fraction=1e-9) == 0


def test_the_estimator_frees_detached_pockets_only_when_asked():
    from lifelong_manip.baseline import TSDFEstimator

    cam, depth, mask = _box_views(1)[0]
    frame = RGBDFrame(np.full((*depth.shape, 3), 128, np.uint8), depth, cam)
    table = Plane.from_point_normal(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    volumes = []
    for drop in (False, True):
        vol = TSDFVolume.from_first_view(frame, mask, table, CFG)
        vol.tsdf[:6, :6, -6:] = vol.truncation  # observed free space in a corner
        vol.weight[:6, :6, -6:] = 1.0
        vol.carved[:6, :6, -6:] = 1
        vol.weight[2:4, 2:4, -4:-2] = 0.0  # an unseen pocket inside it
        est = TSDFEstimator.from_model(
            vol, vol.T_world_obj, np.random.default_rng(0), drop_pockets=drop
        )
        est.estimate()
        volumes.append(vol)
    assert volumes[0].conservative_mask()[2:4, 2:4, -4:-2].all()
    assert not volumes[1].conservative_mask()[2:4, 2:4, -4:-2].any()
