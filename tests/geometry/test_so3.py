import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from lifelong_manip.geometry.se3 import rotation_angle
from lifelong_manip.geometry.so3 import random_rotation, random_rotations

N = 20000


def haar_angle_pvalue(R):
    """KS p-value of the rotation angles against the Haar density (1 - cos t) / pi."""
    theta = rotation_angle(np.eye(3), R)
    return stats.kstest(theta, lambda t: (t - np.sin(t)) / np.pi).pvalue


def sphere_pvalue(R):
    """KS p-value of z-coordinates of R @ e_z against U[-1, 1] (Archimedes' theorem)."""
    z = (R @ np.array([0.0, 0.0, 1.0]))[:, 2]
    return stats.kstest(z, stats.uniform(loc=-1, scale=2).cdf).pvalue


def uniform_euler_rotations(n, rng):
    """The biased sampler: ZYZ Euler angles each drawn uniformly."""
    angles = np.column_stack(
        [rng.uniform(0, 2 * np.pi, n), rng.uniform(0, np.pi, n), rng.uniform(0, 2 * np.pi, n)]
    )
    return Rotation.from_euler("ZYZ", angles).as_matrix()


def test_shapes_and_proper_rotations():
    rng = np.random.default_rng(0)
    R = random_rotations(500, rng)
    assert R.shape == (500, 3, 3) and R.dtype == np.float64
    np.testing.assert_allclose(
        R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), rtol=0, atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, rtol=0, atol=1e-14)
    assert random_rotation(rng).shape == (3, 3)
    assert random_rotations(0, rng).shape == (0, 3, 3)


def test_deterministic_given_seed():
    a = random_rotations(10, np.random.default_rng(42))
    b = random_rotations(10, np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, random_rotations(10, np.random.default_rng(43)))


def test_rotation_angle_follows_haar_density():
    R = random_rotations(N, np.random.default_rng(1))
    assert haar_angle_pvalue(R) > 1e-3


def test_rotated_vector_uniform_on_sphere():
    R = random_rotations(N, np.random.default_rng(2))
    v = R @ np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    # Standard error of the mean of a coordinate is sqrt(1/3 / N) ~ 0.004.
    np.testing.assert_allclose(v.mean(axis=0), 0.0, rtol=0, atol=0.02)
    np.testing.assert_allclose((v**2).mean(axis=0), 1.0 / 3.0, rtol=0, atol=0.02)
    assert sphere_pvalue(R) > 1e-3


def test_uniform_euler_angles_are_rejected():
    R = uniform_euler_rotations(N, np.random.default_rng(3))
    assert haar_angle_pvalue(R) < 1e-6
    assert sphere_pvalue(R) < 1e-6


def test_bad_arguments():
    with pytest.raises(TypeError, match="Generator"):
        random_rotations(3, np.random.RandomState(0))
    with pytest.raises(ValueError, match="non-negative"):
        random_rotations(-1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="non-negative"):
        random_rotations(2.5, np.random.default_rng(0))
