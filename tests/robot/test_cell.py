import numpy as np
import pytest

from lifelong_manip.robot import StaticCell, default_camera


def _table_depth(camera):
    """Depth of the plane z = 0 (the table top) along every pixel's ray, 0 where it misses."""
    rays = camera.pixel_rays()  # (H, W, 3), camera frame, z = 1
    R, t = camera.T_world_cam[:3, :3], camera.T_world_cam[:3, 3]
    dz = rays @ R[2]  # world z of each ray per unit depth
    depth = np.where(dz < -1e-6, -t[2] / np.where(dz < -1e-6, dz, -1.0), 0.0)
    return depth


def test_pixel_mask_sees_the_table_top_not_what_hovers_above_it():
    cell = StaticCell.from_layout()
    camera = default_camera(cell.layout)
    depth = _table_depth(camera)
    table = cell.boxes_of("table")[0]
    on_table = np.zeros(camera.shape, bool)
    valid = depth > 0
    on_table[valid] = table.contains(camera.depth_to_points(depth, valid, frame="world"), 1e-6)
    assert on_table.mean() > 0.2
    mask = cell.pixel_mask(camera, depth, margin=0.006)
    assert mask[on_table].all()
    # 3 cm nearer along every ray: above the table, and not in a bin wall or the bin's floor.
    rise = 0.03 / np.abs(camera.pixel_rays() @ camera.T_world_cam[2, :3])
    above = np.where(valid, depth - rise, 0.0)
    points = camera.depth_to_points(above, on_table, frame="world")
    clear = np.ones(len(points), bool)
    for box in cell.boxes:
        clear &= ~box.contains(points, 0.006)
    lifted = np.zeros(camera.shape, bool)
    lifted[on_table] = clear
    assert lifted.mean() > 0.1
    assert not cell.pixel_mask(camera, above, margin=0.006)[lifted].any()
    assert not cell.pixel_mask(camera, np.zeros(camera.shape), margin=0.006).any()


def test_pixel_mask_bad_input():
    cell = StaticCell.from_layout()
    camera = default_camera(cell.layout)
    with pytest.raises(ValueError, match="depth must have shape"):
        cell.pixel_mask(camera, np.zeros((4, 4)))
    with pytest.raises(ValueError, match="margin must be >= 0"):
        cell.pixel_mask(camera, np.zeros(camera.shape), margin=-0.01)
