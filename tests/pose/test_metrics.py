import numpy as np
import pytest

from lifelong_manip.geometry.se3 import make_transform, rotation_about_axis
from lifelong_manip.pose import (
    pose_success,
    symmetric_pose_errors,
    symmetric_rotation_error,
)
from lifelong_manip.sim.objects import builtin_object

Z = np.array([0.0, 0.0, 1.0])


def test_symmetric_rotation_error_of_a_box():
    box = builtin_object("cracker_box")
    rng = np.random.default_rng(0)
    truth = make_transform(rotation_about_axis(rng.normal(size=3), 1.1), [0.4, 0.1, 0.1])
    for axis in np.eye(3):  # a half-turn about any of its axes is no error
        turned = truth @ make_transform(rotation_about_axis(axis, np.pi), np.zeros(3))
        assert symmetric_rotation_error(turned, truth, box.symmetries) == pytest.approx(0, abs=1e-6)
        assert symmetric_rotation_error(turned, truth) == pytest.approx(180.0)
        assert pose_success(turned, truth, box.symmetries)
        assert not pose_success(turned, truth)
    # 30 degrees about its thin axis (ADD-S of a few mm) is 30 degrees.
    thin = np.eye(3)[np.argmin(box.extents)]
    turned = truth @ make_transform(rotation_about_axis(thin, np.deg2rad(30.0)), np.zeros(3))
    assert symmetric_rotation_error(turned, truth, box.symmetries) == pytest.approx(30.0)
    assert not pose_success(turned, truth, box.symmetries)
    # A half-turn and 30 degrees more is 30 degrees from the nearest symmetric pose.
    more = turned @ make_transform(rotation_about_axis(thin, np.pi), np.zeros(3))
    assert symmetric_rotation_error(more, truth, box.symmetries) == pytest.approx(30.0)


def test_success_needs_the_translation_and_the_rotation():
    bottle = builtin_object("mustard_bottle")
    truth = make_transform(np.eye(3), [0.5, 0.0, 0.1])
    half = truth @ make_transform(rotation_about_axis(Z, np.pi), np.zeros(3))
    t_err, r_err = symmetric_pose_errors(half, truth, bottle.symmetries)
    assert t_err == 0 and r_err == pytest.approx(0.0, abs=1e-6)
    shifted = half.copy()
    shifted[0, 3] += 0.012
    assert not pose_success(shifted, truth, bottle.symmetries)
    shifted[0, 3] -= 0.004  # 8 mm
    assert pose_success(shifted, truth, bottle.symmetries)
    quarter = truth @ make_transform(rotation_about_axis(Z, np.pi / 2), np.zeros(3))
    assert symmetric_rotation_error(quarter, truth, bottle.symmetries) == pytest.approx(90.0)


def test_symmetries_are_checked():
    with pytest.raises(ValueError, match="proper rotations"):
        symmetric_rotation_error(np.eye(3), np.eye(3), np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match=r"shape \(k, 3, 3\)"):
        symmetric_rotation_error(np.eye(3), np.eye(3), np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"R_est must have shape \(3, 3\) or \(4, 4\)"):
        symmetric_rotation_error(np.eye(2), np.eye(3))
