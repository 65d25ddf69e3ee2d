"""Grasps, suction points and placements on shapes whose answers are known."""

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from lifelong_manip.geometry.se3 import rotation_about_axis
from lifelong_manip.planning.estimate import ObjectEstimate, grid_subsample
from lifelong_manip.planning.grasps import antipodal_grasps
from lifelong_manip.planning.placement import (
    axis_rotations,
    placements,
    settles_inside,
    tilted_placement,
    tipped_footprint,
)
from lifelong_manip.planning.suction import suction_points
from lifelong_manip.robot import ParallelGripper, SceneLayout, TargetRegion


def _box(extents, T=None):
    return ObjectEstimate.from_mesh(trimesh.creation.box(extents), np.eye(4) if T is None else T)


def test_suction_points_lie_on_the_top_face_only():
    est = _box((0.10, 0.06, 0.04))
    pts = suction_points(est)
    assert len(pts) > 20
    tops = np.array([s.point for s in pts])
    np.testing.assert_allclose(tops[:, 2], 0.02, atol=1e-6)
    # The cup's disc (radius 18 mm) stays on the face, to the surface's sample spacing (2 mm).
    assert np.all(np.abs(tops[:, 0]) <= 0.05 - 0.016) and np.all(np.abs(tops[:, 1]) <= 0.03 - 0.016)
    # Ranked by unflatness under the cup plus distance from the face's centre: the
    # centre first.
    key = [s.unflatness + 0.03 * s.distance for s in pts]
    assert key == sorted(key) and np.linalg.norm(tops[0, :2]) < 0.01
    # Turned on its side, the former top is a side: the points move to the new top face.
    T = np.eye(4)
    T[:3, :3] = rotation_about_axis(np.array([1.0, 0.0, 0.0]), np.pi / 2)
    side = suction_points(_box((0.10, 0.06, 0.04), T))
    normals_world = np.array([T[:3, :3] @ s.normal for s in side])
    assert len(side) > 0 and np.all(normals_world[:, 2] > 0.99)


def test_suction_points_prefer_a_flat_face_to_a_curved_one():
    # A cylinder lying along x beside a box of the same height: the box's flat top
    # comes first, the cylinder's crown (its lip stands off by millimetres) after.
    box = trimesh.creation.box((0.10, 0.10, 0.06))
    box.apply_translation([0.0, 0.0, 0.03])
    cyl = trimesh.creation.cylinder(radius=0.06, height=0.12, sections=128)
    cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    cyl.apply_translation([0.0, 0.14, 0.0])
    est = ObjectEstimate.from_mesh(trimesh.util.concatenate([box, cyl]), np.eye(4))
    pts = suction_points(est)
    assert pts and abs(pts[0].point[1]) < 0.05 and pts[0].unflatness < 5e-4
    on_cyl = [s for s in pts if s.point[1] > 0.09]
    assert all(s.unflatness > pts[0].unflatness for s in on_cyl)


def test_no_suction_point_on_a_surface_too_small_for_the_cup():
    assert suction_points(_box((0.03, 0.03, 0.10))) == []


def test_antipodal_grasps_on_a_box_close_across_its_narrow_sides():
    est = _box((0.16, 0.05, 0.20))
    grasps = antipodal_grasps(est, rng=np.random.default_rng(0))
    assert len(grasps) > 10
    widths = np.array([g.width for g in grasps])
    # Only the 5 cm thickness fits in the 8 cm gripper: every grasp spans it.
    np.testing.assert_allclose(widths, 0.05, atol=2e-3)
    for g in grasps[:10]:
        y = g.T_obj_tool[:3, 1]
        assert abs(y[1]) > 0.99  # the fingers close along the box's y axis
    q = [g.quality for g in grasps]
    assert q == sorted(q, reverse=True)


def test_no_grasp_on_a_box_wider_than_the_gripper():
    assert antipodal_grasps(_box((0.12, 0.10, 0.09))) == []


def test_a_grasp_that_would_put_the_palm_into_the_object_is_refused():
    gripper = ParallelGripper()
    est = _box((0.30, 0.04, 0.30))  # a wide plate: fingers can only reach its rim
    grasps = antipodal_grasps(est, gripper)
    for g in grasps:
        centre = g.T_obj_tool[:3, 3] - 0.012 * g.T_obj_tool[:3, 2]
        # the grasp centre is within finger reach of the plate's edge
        assert np.max(np.abs(centre[[0, 2]])) > 0.15 - 0.06


def test_the_24_rotations_are_proper_and_distinct():
    R = axis_rotations()
    assert R.shape == (24, 3, 3)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    assert len({tuple(r.ravel()) for r in R}) == 24


def test_a_box_that_fits_one_way_gets_exactly_the_fitting_orientations():
    narrow = replace(SceneLayout(), bin_inner_size=(0.27, 0.12, 0.17))
    region = TargetRegion.from_layout(narrow)
    est = _box((0.16, 0.06, 0.21))  # fits one way: 0.21 along the bin, 0.16 up
    found = placements(est, region)
    expected = [
        k
        for k, R in enumerate(axis_rotations())
        if np.all(np.abs(R) @ est.box.extents <= region.inner_size - [0.008, 0.008, 0.0])
    ]
    assert sorted(p.index for p in found) == expected and len(expected) > 0
    for p in found:
        size = np.abs(p.R_region_box) @ est.box.extents
        np.testing.assert_allclose(size, [0.21, 0.06, 0.16], atol=1e-6)
        corners = trimesh.creation.box((0.16, 0.06, 0.21)).vertices
        world = corners @ p.T_world_obj[:3, :3].T + p.T_world_obj[:3, 3]
        assert region.contains(world).all()
    assert placements(_box((0.30, 0.30, 0.30)), region) == []


def test_the_margin_is_kept_from_the_walls_not_from_the_floor_or_open_top():
    region = TargetRegion.from_layout(SceneLayout())  # 0.17 deep
    depth = float(region.inner_size[2])
    tall = _box((0.21, 0.06, depth - 0.001))
    on_side = placements(tall, region, margin=0.004)
    heights = [(np.abs(p.R_region_box) @ tall.box.extents)[2] for p in on_side]
    assert np.isclose(max(heights), depth - 0.001)  # it may stand on its side
    assert all(p.clearance[2] > 0 for p in on_side)
    taller = _box((0.21, 0.06, depth + 0.002))
    lying = placements(taller, region, margin=0.004)
    assert lying and all((np.abs(p.R_region_box) @ taller.box.extents)[2] < 0.1 for p in lying)
    for p in on_side:
        corners = trimesh.creation.box((0.21, 0.06, depth - 0.001)).vertices
        world = corners @ p.T_world_obj[:3, :3].T + p.T_world_obj[:3, 3]
        world[:, 2] -= 0.006  # at rest, the release's drop below
        assert region.contains(world, tol=1e-9).all()


def test_a_tilted_placement_keeps_the_object_in_the_region_at_the_release_height():
    region = TargetRegion.from_layout(SceneLayout())
    cylinder = trimesh.creation.cylinder(radius=0.03, height=0.19)  # a bottle, lying
    est = ObjectEstimate.from_mesh(cylinder, np.eye(4))
    pl = next(p for p in placements(est, region) if (np.abs(p.R_region_box) @ [0, 0, 1])[2] < 0.5)
    shell_before = est.shell @ pl.T_world_obj[:3, :3].T + pl.T_world_obj[:3, 3]
    R = rotation_about_axis(np.array([1.0, 1.0, 0.0]), np.deg2rad(13.0))
    turned = tilted_placement(est, region, pl, R)
    assert turned is not None and turned.index == pl.index
    # Turned by R in the world frame ...
    np.testing.assert_allclose(turned.T_world_obj[:3, :3], R @ pl.T_world_obj[:3, :3], atol=1e-12)
    # ... inside the region with its margin, its lowest point where the box's was.
    shell = est.shell @ turned.T_world_obj[:3, :3].T + turned.T_world_obj[:3, 3]
    assert region.contains(shell).all()
    assert np.isclose(shell[:, 2].min(), shell_before[:, 2].min(), atol=1e-9)
    assert np.all(turned.clearance >= 0)
    # A box that fits only axis-aligned does not fit turned.
    snug = _box((0.258, 0.228, 0.05))
    flat = next(
        p
        for p in placements(snug, region)
        if np.isclose((np.abs(p.R_region_box) @ snug.box.extents)[2], 0.05)
    )
    assert tilted_placement(snug, region, flat, rotation_about_axis(np.eye(3)[2], 0.3)) is None
    with pytest.raises(ValueError, match=r"R_world must have shape \(3, 3\)"):
        tilted_placement(est, region, pl, np.eye(4))


def test_a_box_too_long_for_the_region_lies_along_its_diagonal():
    region = TargetRegion.from_layout(SceneLayout())  # B_place 0.262 x 0.232 x 0.17
    long = _box((0.275, 0.06, 0.05))
    assert placements(long, region, yaws=()) == []
    turned = placements(long, region)
    assert turned
    corners = trimesh.creation.box(long.box.extents).vertices
    half = (np.asarray(region.inner_size) - [0.008, 0.008, 0.0]) / 2
    for pl in turned:
        R = pl.R_region_box
        assert np.isclose(R[2, 2] ** 2 + R[2, 0] ** 2 + R[2, 1] ** 2, 1.0)
        assert not np.allclose(np.abs(R).max(axis=1), 1.0)  # turned about the vertical
        T = np.linalg.inv(region.T_world_region) @ pl.T_world_obj @ long.box.T_world_box
        inside = corners @ T[:3, :3].T + T[:3, 3]
        assert np.all(np.abs(inside[:, :2]) <= half[:2] + 1e-9)
        assert np.all(pl.clearance >= 0)
    # Too long for the diagonal too.
    assert placements(_box((0.32, 0.10, 0.10)), region) == []


def test_a_turned_placement_tips_back_and_must_still_lie_inside():
    region = TargetRegion.from_layout(SceneLayout())  # inner 0.27 x 0.24, B_place 0.262 x 0.232
    x = region.T_world_region[:3, 0]

    def turned(width, degrees):
        est = _box((0.15, width, 0.03))
        flat = next(
            p
            for p in placements(est, region)
            if np.allclose(np.abs(p.R_region_box) @ est.box.extents, (0.15, width, 0.03))
        )
        assert settles_inside(est, region, flat)  # level: rests on a face
        for sign in (1.0, -1.0):
            pl = tilted_placement(
                est, region, flat, rotation_about_axis(x, sign * np.deg2rad(degrees))
            )
            assert pl is not None
            yield est, pl

    # Turned 10 degrees about x, a 21.5 cm wide slab rests on its lower edge at
    # y = -0.103 m and tips back about it to span [-0.103, 0.112]: inside B_place
    # (half-width 0.116). Turned 30 degrees the edge is at -0.086 and the slab
    # tips to 0.129, past it, though the turned slab itself fits.
    assert all(settles_inside(est, region, pl) for est, pl in turned(0.215, 10.0))
    for est, pl in turned(0.215, 10.0):
        (x0, y0), (x1, y1) = tipped_footprint(est, region, pl)
        assert (x0, x1) == pytest.approx((-0.075, 0.075), abs=1e-6)
        assert sorted([abs(y0), abs(y1)]) == pytest.approx([0.1033, 0.1117], abs=5e-4)
        # 2 cm from the walls is asked for and not kept.
        assert not settles_inside(est, region, pl, margin=0.02)
    assert not any(settles_inside(est, region, pl) for est, pl in turned(0.215, 30.0))
    # Turned past the diagonal, its centre lies beyond the edge: it tips forward.
    assert not any(settles_inside(est, region, pl) for est, pl in turned(0.05, 70.0))


def _seen_cube(voxel_size, truncation_voxels, weight):
    """A 6 cm cube's TSDF, seen all round (inside negative, outside positive and carved).

    Returns the volume and its voxel centres ``(nx, ny, nz, 3)``.
    """
    from lifelong_manip.tsdf import TSDFConfig, TSDFVolume

    cfg = TSDFConfig(voxel_size=voxel_size, truncation_voxels=truncation_voxels)
    vol = TSDFVolume.from_bounds(np.full(3, -0.05), np.full(3, 0.05), cfg)
    centres = vol.voxel_centers(np.argwhere(np.ones(vol.shape, bool))).reshape(*vol.shape, 3)
    d = np.max(np.abs(centres), axis=-1) - 0.03
    vol.tsdf[:] = np.clip(d, -vol.truncation, vol.truncation)
    vol.weight[:] = weight
    vol.carved[d > vol.truncation * 0.99] = 1
    return vol, centres


def test_a_tsdf_estimate_bounds_its_surface_where_carving_removed_u():
    vol, centres = _seen_cube(0.004, 3.0, 1.0)
    # One view saw the cube's top 2 cm as free (a tracking error): U loses it, S keeps it.
    vol.carved[centres[..., 2] > 0.01] = 1
    est = ObjectEstimate.from_tsdf(vol, np.eye(4))
    assert est.surface[:, 2].max() > 0.025
    top_of_u = vol.conservative_points()[:, 2].max()
    assert top_of_u < 0.015
    assert est.shell[:, 2].max() > 0.025
    assert est.box.extents.max() > 0.055


def test_grid_subsample_keeps_one_point_per_cell():
    pts = np.random.default_rng(0).uniform(0, 0.1, (5000, 3))
    sub = grid_subsample(pts, 0.02)
    assert len(sub) == 125
    assert len(np.unique(np.floor(sub / 0.02), axis=0)) == 125


def _cube_with_a_faint_layer():
    """A 6 cm cube seen often (weight 64) with a faint second layer 1 cm under its top."""
    vol, c = _seen_cube(0.002, 5.0, 64.0)
    # A view fused 1 cm low, a few times: a thin positive sheet inside the cube.
    inner = (np.abs(c[..., 0]) < 0.028) & (np.abs(c[..., 1]) < 0.028)
    z = c[..., 2]
    for lo, hi, value in ((0.014, 0.018, -0.003), (0.018, 0.022, 0.002), (0.022, 0.026, -0.003)):
        sheet = inner & (z >= lo) & (z < hi)
        vol.tsdf[sheet] = value
        vol.weight[sheet] = 3.0
    return vol


def test_a_faint_second_layer_is_left_out_of_the_surface():
    vol = _cube_with_a_faint_layer()
    weights = vol.surface_weights(vol.surface_points()[0])
    assert weights.max() == 64.0 and weights.min() == 3.0

    def layer(est):
        s = est.surface
        middle = np.abs(s[:, :2]).max(axis=1) < 0.02
        return np.count_nonzero(middle & (np.abs(s[:, 2] - 0.02) < 0.006))

    everything = ObjectEstimate.from_tsdf(vol, np.eye(4))  # the default keeps it all
    kept = ObjectEstimate.from_tsdf(vol, np.eye(4), min_weight_fraction=0.2)
    assert layer(everything) > 100 and layer(kept) == 0
    # The top face is flat again for the cup; U and the box are unchanged.
    assert len(suction_points(everything)) == 0
    tops = np.array([s.point for s in suction_points(kept)])
    assert len(tops) > 0 and np.allclose(tops[:, 2], 0.03, atol=0.002)
    np.testing.assert_allclose(kept.box.extents, everything.box.extents, atol=1e-9)
    assert kept.volume == everything.volume


def test_a_one_view_model_keeps_its_whole_surface():
    vol = _cube_with_a_faint_layer()
    vol.weight[vol.weight > 0] = 1.0
    a = ObjectEstimate.from_tsdf(vol, np.eye(4), min_weight_fraction=0.2)
    b = ObjectEstimate.from_tsdf(vol, np.eye(4))
    assert len(a.surface) == len(b.surface)
    with pytest.raises(ValueError, match="min_weight_fraction must be >= 0"):
        ObjectEstimate.from_tsdf(vol, np.eye(4), min_weight_fraction=-0.1)
