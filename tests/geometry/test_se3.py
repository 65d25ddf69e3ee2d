import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from lifelong_manip.geometry import se3
from lifelong_manip.geometry.se3 import (
    compose,
    invert_transform,
    look_at,
    make_transform,
    quaternion_from_rotation,
    rotation_about_axis,
    rotation_angle,
    rotation_from_quaternion,
    se3_exp,
    se3_log,
    skew,
    so3_exp,
    so3_log,
    transform_from_quaternion,
    transform_from_rotvec,
    transform_points,
    transform_to_quaternion,
    transform_to_rotvec,
    transform_vectors,
    translation_distance,
)


def random_unit(rng, n):
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_poses(rng, n):
    R = Rotation.random(n, random_state=rng).as_matrix()
    return make_transform(R, rng.uniform(-1, 1, (n, 3)))


def hard_rotvecs(rng):
    """Rotation vectors near the identity, around the series threshold, and near pi."""
    axes = random_unit(rng, 12)
    angles = np.array(
        [0.0, 1e-12, 1e-8, 1e-5, 9.99e-4, 1.001e-3, 0.5, 2.0, np.pi - 1e-3, np.pi - 1e-6]
        + [np.pi - 1e-9, np.pi]
    )
    return axes * angles[:, None]


def test_skew_is_cross_product():
    rng = np.random.default_rng(0)
    v, u = rng.standard_normal((2, 5, 3))
    K = skew(v)
    assert K.shape == (5, 3, 3)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", K, u), np.cross(v, u), rtol=0, atol=1e-15)


def test_make_transform_broadcasts():
    R = Rotation.random(4, random_state=1).as_matrix()
    T = make_transform(R, np.array([1.0, 2.0, 3.0]))
    assert T.shape == (4, 4, 4)
    np.testing.assert_array_equal(T[:, :3, 3], np.tile([1.0, 2.0, 3.0], (4, 1)))
    np.testing.assert_array_equal(T[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (4, 1)))


def test_invert_matches_linalg_inv_and_composes_to_identity():
    rng = np.random.default_rng(1)
    T = random_poses(rng, 50)
    T_inv = invert_transform(T)
    np.testing.assert_allclose(T_inv, np.linalg.inv(T), rtol=0, atol=1e-12)
    eye = np.broadcast_to(np.eye(4), T.shape)
    np.testing.assert_allclose(compose(T, T_inv), eye, rtol=0, atol=1e-12)
    np.testing.assert_allclose(compose(T_inv, T), eye, rtol=0, atol=1e-12)
    np.testing.assert_allclose(invert_transform(T[3]), T_inv[3], rtol=0, atol=0)


def test_compose_is_left_to_right_and_broadcasts():
    rng = np.random.default_rng(2)
    A, B, C = random_poses(rng, 3)
    np.testing.assert_allclose(compose(A, B, C), A @ B @ C, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(compose(A), A)
    batch = random_poses(rng, 6)
    out = compose(A, batch, C)
    assert out.shape == (6, 4, 4)
    for i in range(6):
        np.testing.assert_allclose(out[i], A @ batch[i] @ C, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="got 0"):
        compose()


def test_transform_points_single_batched_and_vectors():
    rng = np.random.default_rng(3)
    T = random_poses(rng, 4)
    pts = rng.standard_normal((7, 3))
    homog = np.c_[pts, np.ones(7)]
    single = transform_points(T[0], pts)
    assert single.shape == (7, 3)
    np.testing.assert_allclose(single, (homog @ T[0].T)[:, :3], rtol=0, atol=1e-14)
    batched = transform_points(T, pts)
    assert batched.shape == (4, 7, 3)
    for i in range(4):
        np.testing.assert_allclose(batched[i], transform_points(T[i], pts), rtol=0, atol=1e-14)
    assert transform_points(T[0], pts[0]).shape == (3,)
    assert transform_points(T, pts[0]).shape == (4, 3)
    vecs = transform_vectors(T[0], pts)
    np.testing.assert_allclose(vecs, pts @ T[0, :3, :3].T, rtol=0, atol=1e-14)
    assert transform_vectors(T, pts).shape == (4, 7, 3)
    # Frame convention: p_a = T_a_b @ p_b, and T_b_a maps back.
    back = transform_points(invert_transform(T[0]), single)
    np.testing.assert_allclose(back, pts, rtol=0, atol=1e-13)


def test_quaternion_convention_is_scalar_last():
    q = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # 90 deg about z
    R = rotation_from_quaternion(q)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], rtol=0, atol=1e-15)
    rng = np.random.default_rng(4)
    qs = rng.standard_normal((100, 4))
    np.testing.assert_allclose(
        rotation_from_quaternion(qs), Rotation.from_quat(qs).as_matrix(), rtol=0, atol=1e-14
    )


def test_quaternion_round_trips_are_canonical():
    rng = np.random.default_rng(5)
    rotvecs = np.concatenate([hard_rotvecs(rng), rng.uniform(-2, 2, (200, 3))])
    R = so3_exp(rotvecs)
    q = quaternion_from_rotation(R)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-14)
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(rotation_from_quaternion(q), R, rtol=0, atol=1e-13)
    # q -> R -> q recovers q up to the sign chosen by the canonical form.
    q_in = rng.standard_normal((300, 4))
    q_in /= np.linalg.norm(q_in, axis=1, keepdims=True)
    q_in[q_in[:, 3] < 0] *= -1
    np.testing.assert_allclose(
        quaternion_from_rotation(rotation_from_quaternion(q_in)), q_in, rtol=0, atol=1e-13
    )
    np.testing.assert_allclose(quaternion_from_rotation(R[7]), q[7], rtol=0, atol=0)


def test_transform_quaternion_and_rotvec_round_trips():
    rng = np.random.default_rng(6)
    T = random_poses(rng, 30)
    q, t = transform_to_quaternion(T)
    np.testing.assert_allclose(transform_from_quaternion(q, t), T, rtol=0, atol=1e-13)
    rv, t2 = transform_to_rotvec(T)
    np.testing.assert_allclose(transform_from_rotvec(rv, t2), T, rtol=0, atol=1e-13)
    np.testing.assert_allclose(
        rv, Rotation.from_matrix(T[:, :3, :3]).as_rotvec(), rtol=0, atol=1e-12
    )
    q1, t1 = transform_to_quaternion(T[0])
    assert q1.shape == (4,) and t1.shape == (3,)
    np.testing.assert_array_equal(transform_from_rotvec(rv[0])[:3, 3], np.zeros(3))
    assert transform_from_quaternion(q).shape == (30, 4, 4)


def test_so3_exp_log_round_trip_near_identity_and_pi():
    rng = np.random.default_rng(7)
    rotvecs = hard_rotvecs(rng)
    R = so3_exp(rotvecs)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), rtol=0, atol=1e-14
    )
    np.testing.assert_allclose(R, Rotation.from_rotvec(rotvecs).as_matrix(), rtol=0, atol=1e-14)
    back = so3_log(R)
    np.testing.assert_allclose(so3_exp(back), R, rtol=0, atol=1e-13)
    # Away from pi the log is unique, so the vector itself is recovered, with relative
    # accuracy even for tiny angles.
    not_pi = np.linalg.norm(rotvecs, axis=1) < np.pi - 1e-4
    np.testing.assert_allclose(back[not_pi], rotvecs[not_pi], rtol=1e-9, atol=1e-20)
    # Near pi, the recovered vector is +-(the input), with angle in [0, pi].
    angles = np.linalg.norm(back, axis=1)
    assert np.all(angles <= np.pi + 1e-15)
    for got, want in zip(back[~not_pi], rotvecs[~not_pi], strict=True):
        assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 1e-7


def test_so3_log_handles_slightly_non_orthonormal_input():
    rng = np.random.default_rng(8)
    R = so3_exp(rng.uniform(-3, 3, (50, 3))) + 1e-9 * rng.standard_normal((50, 3, 3))
    assert np.all(np.isfinite(so3_log(R)))


def test_se3_exp_matches_matrix_exponential():
    rng = np.random.default_rng(9)
    xi = np.concatenate([rng.uniform(-1, 1, (12, 3)), hard_rotvecs(rng)], axis=1)
    xi = np.concatenate([xi, rng.uniform(-2, 2, (20, 6))])
    T = se3_exp(xi)
    for x, T_i in zip(xi, T, strict=True):
        twist = np.zeros((4, 4))
        twist[:3, :3] = skew(x[3:])
        twist[:3, 3] = x[:3]  # translation part first
        np.testing.assert_allclose(T_i, expm(twist), rtol=0, atol=1e-12)


def test_se3_exp_log_round_trip_batched_and_single_agree():
    rng = np.random.default_rng(10)
    rot = np.concatenate([hard_rotvecs(rng), rng.uniform(-1.5, 1.5, (100, 3))])
    xi = np.concatenate([rng.uniform(-1, 1, (len(rot), 3)), rot], axis=1)
    T = se3_exp(xi)
    assert T.shape == (len(xi), 4, 4)
    log = se3_log(T)
    np.testing.assert_allclose(se3_exp(log), T, rtol=0, atol=1e-12)
    not_pi = np.linalg.norm(rot, axis=1) < np.pi - 1e-4
    np.testing.assert_allclose(log[not_pi], xi[not_pi], rtol=0, atol=1e-11)
    for i in (0, 3, 11, 50):
        np.testing.assert_allclose(se3_exp(xi[i]), T[i], rtol=0, atol=1e-15)
        np.testing.assert_allclose(se3_log(T[i]), log[i], rtol=0, atol=1e-15)
    # A pure translation twist is a pure translation.
    np.testing.assert_allclose(se3_exp([0.1, -0.2, 0.3, 0, 0, 0])[:3, 3], [0.1, -0.2, 0.3])
    # Random poses: log then exp is the identity map.
    P = random_poses(rng, 100)
    np.testing.assert_allclose(se3_exp(se3_log(P)), P, rtol=0, atol=1e-12)


def test_rotation_angle_accurate_and_batched():
    rng = np.random.default_rng(11)
    axes = random_unit(rng, 8)
    angles = np.array([0.0, 1e-9, 1e-6, 0.3, 1.0, 3.0, np.pi - 1e-7, np.pi])
    R = so3_exp(axes * angles[:, None])
    got = rotation_angle(np.eye(3), R)
    assert got.shape == (8,)
    np.testing.assert_allclose(got, angles, rtol=1e-7, atol=1e-15)
    base = Rotation.random(random_state=3).as_matrix()
    np.testing.assert_allclose(rotation_angle(base, base @ R), angles, rtol=1e-7, atol=1e-15)
    np.testing.assert_allclose(rotation_angle(R, np.eye(3)), angles, rtol=1e-7, atol=1e-15)
    T = make_transform(R, np.zeros(3))
    np.testing.assert_allclose(rotation_angle(T, np.eye(4)), angles, rtol=1e-7, atol=1e-15)
    assert isinstance(rotation_angle(np.eye(3), R[4]), float)


def test_translation_distance():
    T_a = make_transform(np.eye(3), [1.0, 2.0, 3.0])
    T_b = make_transform(np.eye(3), [1.0, 5.0, 7.0])
    assert translation_distance(T_a, T_b) == pytest.approx(5.0)
    batch = np.stack([T_a, T_b])
    np.testing.assert_allclose(translation_distance(batch, T_a), [0.0, 5.0])


def test_rotation_about_axis():
    R = rotation_about_axis([0.0, 0.0, 2.0], np.pi / 2)  # axis need not be unit
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], rtol=0, atol=1e-15)
    Rs = rotation_about_axis([1.0, 0.0, 0.0], np.array([0.0, np.pi]))
    np.testing.assert_allclose(Rs[1] @ [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="non-zero"):
        rotation_about_axis([0.0, 0.0, 0.0], 1.0)


def test_look_at_opencv_axes():
    eye = np.array([1.0, -2.0, 0.5])
    target = np.array([0.2, 0.3, 0.1])
    up = np.array([0.0, 0.0, 1.0])
    T_world_cam = look_at(eye, target, up)
    R = T_world_cam[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(T_world_cam[:3, 3], eye)
    T_cam_world = invert_transform(T_world_cam)
    # The target is straight ahead on the optical (z) axis.
    p_cam = transform_points(T_cam_world, target)
    np.testing.assert_allclose(p_cam, [0.0, 0.0, np.linalg.norm(target - eye)], rtol=0, atol=1e-14)
    # A point above the target appears above the image centre (negative camera y).
    above = transform_points(T_cam_world, target + 0.1 * up)
    assert above[1] < 0 and abs(above[0]) < 1e-12
    # Camera x (image right) is horizontal and points right of the viewing direction.
    x_world = R[:, 0]
    assert abs(x_world @ up) < 1e-12
    forward = (target - eye) / np.linalg.norm(target - eye)
    assert np.cross(forward, x_world) @ up < 0  # right-hand: forward x right = down


def test_look_at_simple_case_and_degenerate():
    T = look_at([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    expected = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    np.testing.assert_allclose(T[:3, :3], expected, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="parallel"):
        look_at([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="non-zero"):
        look_at([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])


@pytest.mark.parametrize(
    ("func", "args", "bad_shape"),
    [
        (invert_transform, (np.eye(3),), (3, 3)),
        (compose, (np.eye(4), np.zeros((2, 3, 4))), (2, 3, 4)),
        (transform_points, (np.eye(3), np.zeros((5, 3))), (3, 3)),
        (transform_points, (np.eye(4), np.zeros((5, 2))), (5, 2)),
        (transform_vectors, (np.eye(4), np.zeros((2, 5, 3))), (2, 5, 3)),
        (make_transform, (np.eye(4), np.zeros(3)), (4, 4)),
        (make_transform, (np.eye(3), np.zeros(4)), (4,)),
        (rotation_from_quaternion, (np.zeros((5, 3)),), (5, 3)),
        (quaternion_from_rotation, (np.eye(4),), (4, 4)),
        (transform_from_quaternion, (np.zeros(3),), (3,)),
        (transform_to_quaternion, (np.eye(3),), (3, 3)),
        (transform_from_rotvec, (np.zeros(4),), (4,)),
        (transform_to_rotvec, (np.zeros((4, 3)),), (4, 3)),
        (so3_exp, (np.zeros((3, 2)),), (3, 2)),
        (so3_log, (np.eye(4),), (4, 4)),
        (se3_exp, (np.zeros(3),), (3,)),
        (se3_log, (np.eye(3),), (3, 3)),
        (rotation_angle, (np.eye(3), np.zeros((2, 3))), (2, 3)),
        (translation_distance, (np.eye(3), np.eye(4)), (3, 3)),
        (rotation_about_axis, (np.zeros(2), 1.0), (2,)),
        (look_at, (np.zeros(2), np.ones(3)), (2,)),
        (skew, (np.zeros(4),), (4,)),
    ],
)
def test_bad_shapes_raise_with_received_shape(func, args, bad_shape):
    with pytest.raises(ValueError, match="must have shape") as info:
        func(*args)
    assert str(bad_shape) in str(info.value)


def test_error_message_format():
    with pytest.raises(ValueError) as info:
        invert_transform(np.eye(3))
    assert str(info.value) == "T must have shape (4, 4) or (n, 4, 4), got (3, 3)"


def test_zero_quaternion_raises():
    with pytest.raises(ValueError, match="non-zero"):
        rotation_from_quaternion(np.zeros(4))


def test_public_names_exported():
    for name in se3.__all__:
        assert callable(getattr(se3, name))
