"""SE(3) and SO(3) helpers shared by every module.

Conventions
-----------
Poses
    A pose is a ``(4, 4)`` float64 homogeneous matrix named ``T_a_b``: the pose of
    frame ``b`` expressed in frame ``a``, so that ``p_a = T_a_b @ p_b`` for
    homogeneous points. Composition chains frames: ``T_a_c = T_a_b @ T_b_c``.
Batches
    Every function that takes a pose or rotation also accepts a batch with any
    number of leading dimensions, ``(..., 4, 4)`` / ``(..., 3, 3)``, typically
    ``(n, 4, 4)``, and returns results with the same leading dimensions. All batch
    work is vectorised numpy (no Python loop over the batch).
Quaternions
    ``(x, y, z, w)``, scalar **last** (the order used by pybullet and
    ``scipy.spatial.transform.Rotation``). Quaternions returned by this module are
    unit norm with the canonical sign ``w >= 0``.
Rotation vectors
    ``omega = theta * axis`` (axis-angle), radians, ``theta`` in ``[0, pi]`` when
    produced by :func:`so3_log`.
Twists
    ``xi = (v, omega)`` with the **translation part first**: ``xi[..., :3]`` is the
    linear part ``v`` and ``xi[..., 3:]`` the rotation vector ``omega``;
    :func:`se3_exp` maps it to a pose and :func:`se3_log` inverts it. A left
    perturbation ``se3_exp(xi) @ T`` applies ``xi`` in the parent frame, a right
    perturbation ``T @ se3_exp(xi)`` in the body frame.

Shapes are validated at the public boundary; a wrong shape raises ``ValueError``
naming the expected and the received shape.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = [
    "compose",
    "invert_transform",
    "look_at",
    "make_transform",
    "quaternion_from_rotation",
    "rotation_about_axis",
    "rotation_angle",
    "rotation_from_quaternion",
    "se3_exp",
    "se3_log",
    "skew",
    "so3_exp",
    "so3_log",
    "transform_from_quaternion",
    "transform_from_rotvec",
    "transform_points",
    "transform_to_quaternion",
    "transform_to_rotvec",
    "transform_vectors",
    "translation_distance",
]

# Below this angle (radians) the trigonometric coefficients of the exponential and
# logarithm maps are evaluated with their Taylor series to avoid cancellation.
_SMALL_ANGLE = 1e-3


# --------------------------------------------------------------------------- validation


def _as_batch(x: object, name: str, trailing: tuple[int, ...]) -> np.ndarray:
    """Convert ``x`` to float64 and check it has shape ``trailing`` or ``(..., *trailing)``.

    Parameters
    ----------
    x : array_like
        Input array.
    name : str
        Name used in the error message.
    trailing : tuple of int
        Required trailing dimensions, e.g. ``(4, 4)``.

    Returns
    -------
    numpy.ndarray
        ``x`` as a float64 array.

    Raises
    ------
    ValueError
        If the trailing dimensions do not match.

    """
    arr = np.asarray(x, dtype=np.float64)
    k = len(trailing)
    if arr.ndim < k or arr.shape[arr.ndim - k :] != trailing:
        batched = "(n, " + ", ".join(str(s) for s in trailing) + ")"
        raise ValueError(f"{name} must have shape {trailing} or {batched}, got {arr.shape}")
    return arr


def _as_points(x: object, name: str) -> np.ndarray:
    """Convert ``x`` to float64 and check it has shape ``(3,)`` or ``(n, 3)``."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim not in (1, 2) or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (3,) or (n, 3), got {arr.shape}")
    return arr


def _normalize(v: np.ndarray, name: str) -> np.ndarray:
    """Return ``v / |v|`` along the last axis; raise ``ValueError`` for zero vectors."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(~np.isfinite(norm)) or np.any(norm < 1e-12):
        raise ValueError(f"{name} must be finite and non-zero")
    return v / norm


# --------------------------------------------------------------------------- basic poses


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric (cross-product) matrix of a vector.

    Parameters
    ----------
    v : (..., 3) float64
        Vector(s).

    Returns
    -------
    (..., 3, 3) float64
        ``K`` with ``K @ u == np.cross(v, u)``.

    """
    v = _as_batch(v, "v", (3,))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = np.zeros_like(x)
    rows = [
        np.stack([zero, -z, y], axis=-1),
        np.stack([z, zero, -x], axis=-1),
        np.stack([-y, x, zero], axis=-1),
    ]
    return np.stack(rows, axis=-2)


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build homogeneous transforms from rotations and translations.

    Parameters
    ----------
    R : (..., 3, 3) float64
        Rotation(s) ``R_a_b``.
    t : (..., 3) float64
        Translation(s) ``t_a_b`` (origin of frame b in frame a), metres. Leading
        dimensions broadcast against those of ``R``.

    Returns
    -------
    (..., 4, 4) float64
        ``T_a_b`` with ``R`` in the upper-left block and ``t`` in the last column.

    """
    R = _as_batch(R, "R", (3, 3))
    t = _as_batch(t, "t", (3,))
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Invert rigid transforms in closed form.

    Parameters
    ----------
    T : (..., 4, 4) float64
        Rigid transform(s) ``T_a_b``.

    Returns
    -------
    (..., 4, 4) float64
        ``T_b_a = [R^T, -R^T t]``. Assumes the rotation block is orthonormal; no
        general matrix inverse is computed.

    """
    T = _as_batch(T, "T", (4, 4))
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    t = T[..., :3, 3]
    return make_transform(R_t, -np.einsum("...ij,...j->...i", R_t, t))


def compose(*Ts: np.ndarray) -> np.ndarray:
    """Compose transforms left to right: ``compose(A, B, C) == A @ B @ C``.

    Parameters
    ----------
    *Ts : (..., 4, 4) float64
        One or more transforms, e.g. ``compose(T_a_b, T_b_c) -> T_a_c``. Batch
        dimensions broadcast (a single pose composes with every pose of a batch).

    Returns
    -------
    (..., 4, 4) float64
        The product.

    """
    if not Ts:
        raise ValueError("compose needs at least one transform, got 0")
    mats = [_as_batch(T, f"Ts[{i}]", (4, 4)) for i, T in enumerate(Ts)]
    return functools.reduce(np.matmul, mats)


def _apply(T: np.ndarray, points: np.ndarray, with_translation: bool) -> np.ndarray:
    """Apply transforms to points or vectors; shared body of the two public helpers."""
    single = points.ndim == 1
    pts = np.atleast_2d(points)
    out = np.einsum("...ij,nj->...ni", T[..., :3, :3], pts)
    if with_translation:
        out = out + T[..., None, :3, 3]
    return out[..., 0, :] if single else out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points from frame b to frame a: ``p_a = R p_b + t``.

    Parameters
    ----------
    T : (4, 4) or (m, 4, 4) float64
        Transform(s) ``T_a_b`` (any leading batch dimensions are accepted).
    points : (n, 3) or (3,) float64
        Points in frame b, metres.

    Returns
    -------
    float64
        ``(n, 3)`` for a single ``T``; ``(m, n, 3)`` for a batch, where
        ``out[i]`` is the cloud mapped by ``T[i]``. A single ``(3,)`` point gives
        ``(3,)`` / ``(m, 3)``.

    """
    T = _as_batch(T, "T", (4, 4))
    points = _as_points(points, "points")
    return _apply(T, points, with_translation=True)


def transform_vectors(T: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate direction vectors from frame b to frame a (translation ignored).

    Parameters
    ----------
    T : (4, 4) or (m, 4, 4) float64
        Transform(s) ``T_a_b``.
    vectors : (n, 3) or (3,) float64
        Directions in frame b.

    Returns
    -------
    float64
        Same shapes as :func:`transform_points`.

    """
    T = _as_batch(T, "T", (4, 4))
    vectors = _as_points(vectors, "vectors")
    return _apply(T, vectors, with_translation=False)


# --------------------------------------------------------------------------- quaternions


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from quaternions ``(x, y, z, w)`` (scalar last).

    Parameters
    ----------
    q : (..., 4) float64
        Quaternion(s), scalar last. They are normalised first, so need not be unit.

    Returns
    -------
    (..., 3, 3) float64
        Rotation matrices.

    Raises
    ------
    ValueError
        If a quaternion is zero or not finite.

    """
    q = _normalize(_as_batch(q, "q", (4,)), "q")
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ]
    return np.stack(rows, axis=-2)


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """Quaternions ``(x, y, z, w)`` (scalar last) from rotation matrices.

    Uses Shepperd's method (divide by the largest of the four quaternion components),
    which is accurate for every rotation, including angles near 0 and pi.

    Parameters
    ----------
    R : (..., 3, 3) float64
        Rotation matrices.

    Returns
    -------
    (..., 4) float64
        Unit quaternions with the canonical sign ``w >= 0``.

    """
    R = _as_batch(R, "R", (3, 3))
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # 4 * q_i^2 for i = x, y, z, w.
    diag = np.stack(
        [1 + r00 - r11 - r22, 1 - r00 + r11 - r22, 1 - r00 - r11 + r22, 1 + r00 + r11 + r22],
        axis=-1,
    )
    s_x = R[..., 2, 1] - R[..., 1, 2]  # 4 w x
    s_y = R[..., 0, 2] - R[..., 2, 0]  # 4 w y
    s_z = R[..., 1, 0] - R[..., 0, 1]  # 4 w z
    a_xy = R[..., 0, 1] + R[..., 1, 0]  # 4 x y
    a_xz = R[..., 0, 2] + R[..., 2, 0]  # 4 x z
    a_yz = R[..., 1, 2] + R[..., 2, 1]  # 4 y z
    # Row k holds 4 q_k * q (unnormalised candidate from the k-th component).
    candidates = np.stack(
        [
            np.stack([diag[..., 0], a_xy, a_xz, s_x], axis=-1),
            np.stack([a_xy, diag[..., 1], a_yz, s_y], axis=-1),
            np.stack([a_xz, a_yz, diag[..., 2], s_z], axis=-1),
            np.stack([s_x, s_y, s_z, diag[..., 3]], axis=-1),
        ],
        axis=-2,
    )
    best = np.argmax(diag, axis=-1)[..., None, None]
    q = np.take_along_axis(candidates, best, axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def transform_from_quaternion(q: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    """Build transforms from quaternions ``(x, y, z, w)`` and translations.

    Parameters
    ----------
    q : (..., 4) float64
        Quaternion(s), scalar last.
    t : (..., 3) float64, optional
        Translation(s), metres; zero if omitted.

    Returns
    -------
    (..., 4, 4) float64
        Transforms.

    """
    R = rotation_from_quaternion(q)
    return make_transform(R, np.zeros(3) if t is None else t)


def transform_to_quaternion(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split transforms into quaternions ``(x, y, z, w)`` and translations.

    Parameters
    ----------
    T : (..., 4, 4) float64
        Transforms.

    Returns
    -------
    q : (..., 4) float64
        Unit quaternions, scalar last, ``w >= 0``.
    t : (..., 3) float64
        Translations, metres.

    """
    T = _as_batch(T, "T", (4, 4))
    return quaternion_from_rotation(T[..., :3, :3]), T[..., :3, 3].copy()


# --------------------------------------------------------------------------- exp / log


def _half_angle_ratio(sin_half: np.ndarray, cos_half: np.ndarray) -> np.ndarray:
    """``theta / sin(theta / 2)`` for ``theta = 2 atan2(sin_half, cos_half)``, safe at 0.

    ``sin_half`` and ``cos_half`` are the vector norm and scalar part of a unit
    quaternion with ``cos_half >= 0``.
    """
    small = sin_half < _SMALL_ANGLE
    safe = np.where(small, 1.0, sin_half)
    # 2 asin(s) / s = 2 (1 + s^2 / 6 + 3 s^4 / 40 + ...)
    s2 = sin_half**2
    series = 2.0 * (1.0 + s2 / 6.0 + 3.0 * s2**2 / 40.0)
    return np.where(small, series, 2.0 * np.arctan2(sin_half, cos_half) / safe)


def _so3_coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``A = sin t / t``, ``B = (1 - cos t) / t^2``, ``C = (t - sin t) / t^3``."""
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta**2
    a = np.where(small, 1 - t2 / 6 + t2**2 / 120, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24 + t2**2 / 720, (1 - np.cos(t)) / t**2)
    c = np.where(small, 1 / 6 - t2 / 120 + t2**2 / 5040, (t - np.sin(t)) / t**3)
    return a, b, c


def so3_exp(omega: np.ndarray) -> np.ndarray:
    """Exponential map from rotation vectors to rotation matrices (Rodrigues).

    Parameters
    ----------
    omega : (..., 3) float64
        Rotation vector(s) ``theta * axis``, radians.

    Returns
    -------
    (..., 3, 3) float64
        Rotation matrices; accurate near the identity (series expansion).

    """
    omega = _as_batch(omega, "omega", (3,))
    theta = np.linalg.norm(omega, axis=-1)
    a, b, _ = _so3_coefficients(theta)
    K = skew(omega)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Logarithm map from rotation matrices to rotation vectors.

    Computed through the canonical quaternion (``w >= 0``), which is well
    conditioned both near the identity and near a half turn.

    Parameters
    ----------
    R : (..., 3, 3) float64
        Rotation matrices.

    Returns
    -------
    (..., 3) float64
        Rotation vectors ``theta * axis`` with ``theta`` in ``[0, pi]``. For an exact
        half turn either of the two equivalent axes may be returned.

    """
    q = quaternion_from_rotation(R)
    v, w = q[..., :3], q[..., 3]
    sin_half = np.linalg.norm(v, axis=-1)
    return _half_angle_ratio(sin_half, w)[..., None] * v


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Exponential map from twists ``xi = (v, omega)`` to poses.

    Parameters
    ----------
    xi : (..., 6) float64
        Twists, **translation part first**: ``xi[..., :3] = v`` (metres),
        ``xi[..., 3:] = omega`` (rotation vector, radians).

    Returns
    -------
    (..., 4, 4) float64
        ``[[exp(omega^), V v], [0, 1]]`` with ``V`` the left Jacobian of SO(3).

    """
    xi = _as_batch(xi, "xi", (6,))
    v, omega = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(omega, axis=-1)
    a, b, c = _so3_coefficients(theta)
    K = skew(omega)
    K2 = K @ K
    eye = np.eye(3)
    R = eye + a[..., None, None] * K + b[..., None, None] * K2
    V = eye + b[..., None, None] * K + c[..., None, None] * K2
    return make_transform(R, np.einsum("...ij,...j->...i", V, v))


def se3_log(T: np.ndarray) -> np.ndarray:
    """Logarithm map from poses to twists ``xi = (v, omega)``.

    Parameters
    ----------
    T : (..., 4, 4) float64
        Rigid transforms.

    Returns
    -------
    (..., 6) float64
        Twists, translation part first, with ``se3_exp(se3_log(T)) == T`` and the
        rotation angle in ``[0, pi]``.

    """
    T = _as_batch(T, "T", (4, 4))
    omega = so3_log(T[..., :3, :3])
    theta = np.linalg.norm(omega, axis=-1)
    small = theta < _SMALL_ANGLE
    half = np.where(small, 1.0, theta / 2)
    t2 = theta**2
    # D = (1 - (theta/2) cot(theta/2)) / theta^2, finite on [0, pi].
    direct = (1 - half * np.cos(half) / np.sin(half)) / (4 * half**2)
    d = np.where(small, 1 / 12 + t2 / 720 + t2**2 / 30240, direct)
    K = skew(omega)
    V_inv = np.eye(3) - 0.5 * K + d[..., None, None] * (K @ K)
    v = np.einsum("...ij,...j->...i", V_inv, T[..., :3, 3])
    return np.concatenate([v, omega], axis=-1)


def transform_from_rotvec(rotvec: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    """Build transforms from rotation vectors and translations.

    Parameters
    ----------
    rotvec : (..., 3) float64
        Rotation vector(s) ``theta * axis``, radians.
    t : (..., 3) float64, optional
        Translation(s), metres; zero if omitted.

    Returns
    -------
    (..., 4, 4) float64
        Transforms. (Unlike :func:`se3_exp`, ``t`` is used as the translation as is.)

    """
    return make_transform(so3_exp(rotvec), np.zeros(3) if t is None else t)


def transform_to_rotvec(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split transforms into rotation vectors and translations.

    Parameters
    ----------
    T : (..., 4, 4) float64
        Transforms.

    Returns
    -------
    rotvec : (..., 3) float64
        Rotation vectors, angle in ``[0, pi]``.
    t : (..., 3) float64
        Translations, metres.

    """
    T = _as_batch(T, "T", (4, 4))
    return so3_log(T[..., :3, :3]), T[..., :3, 3].copy()


# --------------------------------------------------------------------------- metrics


def _rotation_block(M: np.ndarray, name: str) -> np.ndarray:
    """Return the rotation block of ``(..., 3, 3)`` rotations or ``(..., 4, 4)`` poses."""
    arr = np.asarray(M, dtype=np.float64)
    if arr.ndim >= 2 and arr.shape[-2:] == (4, 4):
        return arr[..., :3, :3]
    if arr.ndim >= 2 and arr.shape[-2:] == (3, 3):
        return arr
    raise ValueError(
        f"{name} must have shape (3, 3), (4, 4), (n, 3, 3) or (n, 4, 4), got {arr.shape}"
    )


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray | float:
    """Geodesic angle between rotations, radians in ``[0, pi]``.

    Parameters
    ----------
    R_a, R_b : (..., 3, 3) or (..., 4, 4) float64
        Rotations, or poses whose rotation blocks are compared. Batches broadcast.

    Returns
    -------
    float or (...,) float64
        Angle of ``R_a^T R_b``, computed with ``atan2`` so it is accurate near 0 and
        near pi.

    """
    R = np.swapaxes(_rotation_block(R_a, "R_a"), -1, -2) @ _rotation_block(R_b, "R_b")
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    axis2 = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin = np.linalg.norm(axis2, axis=-1) / 2.0
    angle = np.arctan2(sin, cos)
    return float(angle) if angle.ndim == 0 else angle


def translation_distance(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray | float:
    """Euclidean distance between the translations of two poses, metres.

    Parameters
    ----------
    T_a, T_b : (..., 4, 4) float64
        Poses in the same parent frame. Batches broadcast.

    Returns
    -------
    float or (...,) float64
        ``|t_a - t_b|``.

    """
    T_a = _as_batch(T_a, "T_a", (4, 4))
    T_b = _as_batch(T_b, "T_b", (4, 4))
    d = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    return float(d) if d.ndim == 0 else d


# --------------------------------------------------------------------------- constructors


def rotation_about_axis(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Rotation by ``angle`` about ``axis`` (right-hand rule).

    Parameters
    ----------
    axis : (..., 3) float64
        Rotation axis; normalised internally, must be non-zero.
    angle : float or (...,) float64
        Angle(s), radians. Broadcasts with the leading dimensions of ``axis``.

    Returns
    -------
    (..., 3, 3) float64
        Rotation matrices.

    """
    axis = _normalize(_as_batch(axis, "axis", (3,)), "axis")
    angle = np.asarray(angle, dtype=np.float64)
    return so3_exp(axis * angle[..., None])


def look_at(
    eye: np.ndarray,
    target: np.ndarray,
    up: np.ndarray = (0.0, 0.0, 1.0),
) -> np.ndarray:
    """Camera pose looking from ``eye`` at ``target``, with OpenCV camera axes.

    The camera frame has x to the image right, y to the image bottom and z forward
    along the viewing direction ``target - eye``. The world ``up`` vector maps to
    image-up, i.e. the camera's -y axis is the component of ``up`` orthogonal to the
    viewing direction.

    Parameters
    ----------
    eye : (..., 3) float64
        Camera centre in the world frame, metres.
    target : (..., 3) float64
        Point looked at, world frame, metres.
    up : (..., 3) float64, optional
        World direction that should appear upwards in the image; default +z.

    Returns
    -------
    (..., 4, 4) float64
        ``T_world_cam``.

    Raises
    ------
    ValueError
        If ``eye == target`` or ``up`` is parallel to the viewing direction.

    """
    eye = _as_batch(eye, "eye", (3,))
    target = _as_batch(target, "target", (3,))
    up = _as_batch(up, "up", (3,))
    z = _normalize(target - eye, "target - eye")
    x_raw = np.cross(z, up)
    if np.any(np.linalg.norm(x_raw, axis=-1) < 1e-9 * np.linalg.norm(up, axis=-1)):
        raise ValueError("up must not be parallel to the viewing direction target - eye")
    x = _normalize(x_raw, "cross(forward, up)")
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=-1)
    return make_transform(R, eye)
