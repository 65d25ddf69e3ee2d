import numpy as np
import pytest
from baseline_views import TABLE, box_pose, camera_at, frame_of

from lifelong_manip.baseline import FREE, OCCUPIED, UNSEEN, OccupancyConfig, OccupancyGrid
from lifelong_manip.planning.estimate import ObjectEstimate

EXT = (0.08, 0.05, 0.12)


def _views(n, radius=0.6, height=0.45, start=-0.5):
    return [
        camera_at((radius * np.cos(a + start), radius * np.sin(a + start), height))
        for a in np.linspace(0, 2 * np.pi, n, endpoint=False)
    ]


def _in_box(grid, T_world_box, extents, points):
    T = np.linalg.inv(T_world_box) @ grid.T_world_obj
    q = points @ T[:3, :3].T + T[:3, 3]
    return q, np.abs(q) - np.asarray(extents) / 2


@pytest.fixture(scope="module")
def carved():
    T = box_pose(EXT, yaw=0.3)
    cams = _views(6)
    frame, mask = frame_of(cams[0], EXT, T)
    grid = OccupancyGrid.from_first_view(frame, mask, TABLE)
    first = grid.conservative_volume()
    for cam in cams[1:]:
        f, m = frame_of(cam, EXT, T)
        grid.integrate_frame(f, grid.T_world_obj, m)
    return grid, T, first


def test_carving_a_box_keeps_its_cells_and_frees_the_space_in_front(carved):
    grid, T, first = carved
    centres = grid.cell_centers(np.argwhere(np.ones(grid.shape, bool)))
    _, excess = _in_box(grid, T, EXT, centres)
    state = grid.state.reshape(-1)
    # No cell of the box is ever carved (the carving is conservative).
    inside = np.all(excess < 0, axis=1)
    assert np.all(state[inside] != FREE)
    # Occupied cells are the box's surface cells.
    occ = state == OCCUPIED
    gap = np.max(excess[occ], axis=1)
    assert np.all(np.abs(gap) <= grid.cell_size)
    # Everything a cell and a half or more away from the box (above the table) is free.
    outside = np.linalg.norm(np.maximum(excess, 0), axis=1)
    world_z = (centres @ grid.T_world_obj[:3, :3].T + grid.T_world_obj[:3, 3])[:, 2]
    far = (outside > 2.0 * grid.cell_size) & (world_z > 0.0)
    assert np.mean(state[far] == FREE) > 0.97
    # U holds the box and shrank from the first view.
    assert grid.conservative_volume() >= np.prod(EXT)
    assert grid.conservative_volume() < first
    # The surface points lie on the box, normals point out of it.
    points, normals = grid.surface_points()
    q, ex = _in_box(grid, T, EXT, points)
    assert np.abs(np.max(ex, axis=1)).max() < 2e-3
    R = (np.linalg.inv(T) @ grid.T_world_obj)[:3, :3]
    face = np.argmax(ex, axis=1)
    n_box = normals @ R.T
    out = n_box[np.arange(len(q)), face] * np.sign(q[np.arange(len(q)), face])
    assert np.median(out) > 0.95


def test_the_first_view_shadow_is_unseen_and_below_table_free():
    T = box_pose(EXT)
    frame, mask = frame_of(camera_at((0.6, 0.0, 0.45)), EXT, T)
    grid = OccupancyGrid.from_first_view(frame, mask, TABLE)
    centres = grid.cell_centers(np.argwhere(np.ones(grid.shape, bool)))
    world = centres @ grid.T_world_obj[:3, :3].T + grid.T_world_obj[:3, 3]
    state = grid.state.reshape(-1)
    assert np.all(state[world[:, 2] < -grid.cell_size] == FREE)
    # The back half of the box is hidden: unseen, in U.
    _, excess = _in_box(grid, T, EXT, centres)
    inside = np.all(excess < -grid.cell_size, axis=1)
    assert np.all(state[inside] == UNSEEN)
    assert grid.conservative_volume() > np.prod(EXT)


def test_the_conservative_volume_only_shrinks_without_new_object_points():
    rng = np.random.default_rng(3)
    T = box_pose(EXT, yaw=-0.4)
    cams = _views(5)
    frame, mask = frame_of(cams[0], EXT, T, noise=0.001, rng=rng)
    grid = OccupancyGrid.from_first_view(frame, mask, TABLE)
    volumes = [grid.conservative_volume()]
    for cam in cams[1:] + cams[:1]:
        f, m = frame_of(cam, EXT, T, noise=0.001, rng=rng)
        # Carving only: the object's pixels are given, but as "not the object".
        grid.integrate_frame(f, grid.T_world_obj, np.zeros_like(m))
        volumes.append(grid.conservative_volume())
    assert np.all(np.diff(volumes) <= 0)
    assert volumes[-1] < volumes[0]


def test_occupied_cells_come_back_only_with_object_points():
    T = box_pose(EXT)
    cam = camera_at((0.6, 0.0, 0.45))
    frame, mask = frame_of(cam, EXT, T)
    grid = OccupancyGrid.from_first_view(frame, mask, TABLE)
    occupied = grid.state == OCCUPIED
    grid.integrate_frame(frame, grid.T_world_obj, mask)
    assert np.all(grid.state[occupied] == OCCUPIED)


def test_to_estimate_builds_the_planner_view(carved):
    grid, T, _ = carved
    est = grid.to_estimate(grid.T_world_obj)
    assert isinstance(est, ObjectEstimate)
    assert len(est.surface) == np.count_nonzero(grid.state == OCCUPIED)
    assert est.volume == pytest.approx(grid.conservative_volume())
    assert np.all(est.box.extents >= np.sort(EXT) - 1e-3)
    assert not est.empty
    assert grid.nbytes > 0


def test_bad_input_raises_value_errors():
    T = box_pose(EXT)
    cam = camera_at((0.6, 0.0, 0.45))
    frame, mask = frame_of(cam, EXT, T)
    with pytest.raises(ValueError, match="mask must have shape"):
        OccupancyGrid.from_first_view(frame, mask[:-1], TABLE)
    with pytest.raises(ValueError, match="need at least 10"):
        OccupancyGrid.from_first_view(frame, np.zeros_like(mask), TABLE)
    grid = OccupancyGrid.from_first_view(frame, mask, TABLE)
    with pytest.raises(ValueError, match="depth must have shape"):
        grid.integrate(frame.depth[:-1], cam, np.eye(4))
    with pytest.raises(ValueError, match="T_cam_obj"):
        grid.integrate(frame.depth, cam, np.eye(3))
    with pytest.raises(ValueError, match="cell_size"):
        OccupancyConfig(cell_size=0.0)
    with pytest.raises(ValueError, match="needs"):
        OccupancyGrid.from_bounds(-np.ones(3), np.ones(3), OccupancyConfig(cell_size=0.001))


def test_the_footprint_minimum_table_is_exact():
    from lifelong_manip.baseline.occupancy import _min_table

    rng = np.random.default_rng(0)
    depth = rng.random((37, 53)).astype(np.float32)
    table = _min_table(depth, 5)
    for k in range(5):
        p = 1 << k
        for v in range(0, 37 - p + 1, 3):
            for u in range(0, 53 - p + 1, 4):
                assert table[k, v, u] == depth[v : v + p, u : u + p].min()


def test_exclude_space_frees_only_unseen_cells_in_the_boxes():
    T = box_pose(EXT)
    frame, mask = frame_of(camera_at((0.6, 0.0, 0.45)), EXT, T)
    grid = OccupancyGrid.from_first_view(frame, mask, TABLE)
    before = grid.state.copy()
    # The camera looks from +x: the shadow reaches past the box's back (x = -0.04).
    wall = (
        np.array([[1, 0, 0, -0.55], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]),
        np.full(3, 0.5),
    )
    freed = grid.exclude_space([wall])
    centres = grid.cell_centers(np.argwhere(np.ones(grid.shape, bool))).reshape(*grid.shape, 3)
    world = centres @ grid.T_world_obj[:3, :3].T + grid.T_world_obj[:3, 3]
    in_wall = world[..., 0] <= -0.05 + 1e-9
    assert freed == int(np.count_nonzero((before == UNSEEN) & in_wall)) and freed > 0
    assert np.all(grid.state[in_wall] != UNSEEN)
    np.testing.assert_array_equal(grid.state[before == OCCUPIED], OCCUPIED)
    np.testing.assert_array_equal(grid.state[~in_wall], before[~in_wall])
