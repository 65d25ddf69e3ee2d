import lifelong_manip.geometry as geometry


def test_all_names_are_exported():
    for name in geometry.__all__:
        assert hasattr(geometry, name), name
    assert len(set(geometry.__all__)) == len(geometry.__all__)


def test_expected_api_present():
    expected = {
        "CameraModel",
        "OrientedBox",
        "Plane",
        "chamfer_one_sided",
        "chamfer_symmetric",
        "compose",
        "fit_plane_ransac",
        "invert_transform",
        "look_at",
        "make_transform",
        "nearest_distances",
        "random_rotation",
        "random_rotations",
        "se3_exp",
        "se3_log",
        "so3_exp",
        "so3_log",
        "transform_points",
    }
    assert expected <= set(geometry.__all__)
