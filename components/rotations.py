"""Quaternion and pose helpers on plain arrays, Hamilton convention, scalar-last ``[x, y, z, w]``.

The layout is that of :class:`scipy.spatial.transform.Rotation` (``as_quat()``) and of Foxglove,
and the functions are tested against scipy. A quaternion ``q_a2b`` rotates vectors given in frame
``a`` into frame ``b``: ``v_b = rotate_vector(q_a2b, v_a)``. Every function accepts a single
quaternion of shape ``(4,)`` or a stack of shape ``(..., 4)`` and broadcasts.

A pose travels on a port as the 7-vector :data:`POSE_FIELDS` (position in mm, then the
quaternion); :func:`split_pose` and :func:`join_pose` convert it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

POSE_FIELDS: tuple[str, ...] = ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw")
"""Fields of a ``Pose`` port: the frame's origin (mm) and orientation in the reference frame."""

POSE_IDENTITY: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
"""The identity pose, initial value of every ``Pose`` port."""

POINT_FIELDS: tuple[str, ...] = ("x_mm", "y_mm", "z_mm")
"""Fields of a ``Point`` port (mm)."""


def _quat(q: ArrayLike) -> np.ndarray:
    array = np.asarray(q, dtype=float)
    if array.shape[-1:] != (4,):
        raise ValueError(f"Expected a quaternion [x, y, z, w] of shape (..., 4), got {array.shape}")
    return array


def _vec3(v: ArrayLike) -> np.ndarray:
    array = np.asarray(v, dtype=float)
    if array.shape[-1:] != (3,):
        raise ValueError(f"Expected a vector of shape (..., 3), got {array.shape}")
    return array


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross moves axes and checks shapes: several times slower on the single vectors that
    # 250 Hz components pass. Those take Python floats (the same IEEE products and differences,
    # so the same bits), without np.stack.
    if a.shape == (3,) and b.shape == (3,) and a.dtype == b.dtype == np.float64:
        x0, x1, x2 = a.tolist()
        y0, y1, y2 = b.tolist()
        return np.array([x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0])
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def dot3(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` of two 3-vectors summed in order from +0.0, on Python floats: what numpy's
    ``a @ b`` (OpenBLAS's ``ddot``) gives on this project's x86-64 machines, bit for bit, at a
    fraction of a 250 Hz component's cost."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return 0.0 + a0 * b0 + a1 * b1 + a2 * b2


def quat_normalize(q: ArrayLike) -> np.ndarray:
    """Unit quaternion(s) of the same direction; shape ``(..., 4)``.

    Raises
    ------
    ValueError
        If a quaternion has zero (or non-finite) norm.
    """
    array = _quat(q)
    if array.shape == (4,):
        # one quaternion (the 250 Hz components' case) through Python floats: the same IEEE
        # operations as the stack path below (the norm's sum in numpy's order), the same bits
        x, y, z, w = array.tolist()
        norm1 = math.sqrt(x * x + y * y + z * z + w * w)
        if math.isfinite(norm1) and norm1 != 0.0:
            return np.array([x / norm1, y / norm1, z / norm1, w / norm1])
    norm = np.linalg.norm(array, axis=-1, keepdims=True)
    if not np.all(np.isfinite(norm)) or np.any(norm == 0.0):
        raise ValueError(f"Expected quaternions with a finite non-zero norm, got {array!r}")
    return array / norm


def quat_canonical(q: ArrayLike) -> np.ndarray:
    """The same rotation(s) with ``w >= 0``: ``q`` and ``-q`` are one rotation.

    Negation is exact in floating point, so a quaternion that already has ``w >= 0`` comes back
    bit for bit.
    """
    array = _quat(q)
    if array.shape == (4,):
        x, y, z, w = array.tolist()
        return np.array([-x, -y, -z, -w] if w < 0.0 else [x, y, z, w])
    return np.where(array[..., 3:4] < 0.0, -array, array)


def quat_conjugate(q: ArrayLike) -> np.ndarray:
    """Conjugate ``[-x, -y, -z, w]``: the inverse rotation of a unit quaternion."""
    array = _quat(q)
    if array.shape == (4,):
        x, y, z, w = array.tolist()
        return np.array([-x, -y, -z, w])
    return np.concatenate([-array[..., :3], array[..., 3:]], axis=-1)


def quat_multiply(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Hamilton product ``a * b``: the rotation ``b`` first, then ``a``.

    As matrices ``R(a * b) = R(a) @ R(b)``; with poses, ``q_a2c = quat_multiply(q_b2c, q_a2b)``.
    """
    qa, qb = _quat(a), _quat(b)
    if qa.shape == qb.shape == (4,):
        # the stack path's operations in its order, on Python floats (the same bits)
        ax, ay, az, aw = qa.tolist()
        bx, by, bz, bw = qb.tolist()
        return np.array(
            [
                aw * bx + bw * ax + (ay * bz - az * by),
                aw * by + bw * ay + (az * bx - ax * bz),
                aw * bz + bw * az + (ax * by - ay * bx),
                aw * bw - (0.0 + ax * bx + ay * by + az * bz),  # numpy's sum starts at +0
            ]
        )
    qa, qb = np.broadcast_arrays(qa, qb)
    va, wa = qa[..., :3], qa[..., 3:]
    vb, wb = qb[..., :3], qb[..., 3:]
    vector = wa * vb + wb * va + _cross(va, vb)
    scalar = wa * wb - np.sum(va * vb, axis=-1, keepdims=True)
    return np.concatenate([vector, scalar], axis=-1)


def rotate_vector(q: ArrayLike, v: ArrayLike) -> np.ndarray:
    """Rotate vector(s) ``v`` (shape ``(..., 3)``) by unit quaternion(s) ``q``: ``R(q) @ v``."""
    quat = _quat(q)
    vec = _vec3(v)
    if quat.shape == (4,) and vec.shape == (3,):
        # the stack path's operations in its order, on Python floats (the same bits)
        ux, uy, uz, w1 = quat.tolist()
        vx, vy, vz = vec.tolist()
        tx = 2.0 * (uy * vz - uz * vy)
        ty = 2.0 * (uz * vx - ux * vz)
        tz = 2.0 * (ux * vy - uy * vx)
        return np.array(
            [
                vx + w1 * tx + (uy * tz - uz * ty),
                vy + w1 * ty + (uz * tx - ux * tz),
                vz + w1 * tz + (ux * ty - uy * tx),
            ]
        )
    u, w = quat[..., :3], quat[..., 3:]
    t = 2.0 * _cross(u, vec)
    return vec + w * t + _cross(u, t)


def quat_to_matrix(q: ArrayLike) -> np.ndarray:
    """Rotation matrix/matrices of unit quaternion(s); shape ``(..., 3, 3)``."""
    quat = _quat(q)
    if quat.shape == (4,):
        x, y, z, w = quat.tolist()
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
    x, y, z, w = (quat[..., i] for i in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_from_rotvec(rotvec: ArrayLike) -> np.ndarray:
    """Unit quaternion(s) of rotation vector(s) (axis times angle, rad); shape ``(..., 4)``."""
    vec = _vec3(rotvec)
    if vec.shape == (3,):
        x, y, z = vec.tolist()
        angle1 = math.sqrt(x * x + y * y + z * z)
        half1 = np.array([0.5 * angle1])  # sin and cos on (1,) arrays, as the stack path
        if angle1 < 1e-6:
            scale1 = 0.5 - angle1 * angle1 / 48.0  # numpy's angle**2 is angle * angle
        else:
            scale1 = float(np.sin(half1)[0]) / angle1
        return np.array([x * scale1, y * scale1, z * scale1, float(np.cos(half1)[0])])
    angle = np.linalg.norm(vec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle, with its Taylor series near zero where the quotient loses precision.
    small = angle < 1e-6
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([vec * scale, np.cos(half)], axis=-1)


def quat_from_matrix(matrix: ArrayLike) -> np.ndarray:
    """The unit quaternion of a proper rotation matrix ``(3, 3)``: scipy's
    ``Rotation.from_matrix(matrix).as_quat()``, the same bits.

    A matrix that is orthonormal to 5e-13 with determinant +1 (a rotation made by an SVD, say)
    takes Markley's method on Python floats, as scipy's compiled path does for such a matrix;
    any other goes to scipy itself (which orthogonalizes it, or raises ``ValueError`` for a
    determinant <= 0).
    """
    m = np.asarray(matrix, dtype=float)
    if m.shape == (3, 3):
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m.tolist()
        gram = (
            m00 * m00 + m01 * m01 + m02 * m02 - 1.0,
            m10 * m10 + m11 * m11 + m12 * m12 - 1.0,
            m20 * m20 + m21 * m21 + m22 * m22 - 1.0,
            m00 * m10 + m01 * m11 + m02 * m12,
            m00 * m20 + m01 * m21 + m02 * m22,
            m10 * m20 + m11 * m21 + m12 * m22,
        )
        det = m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20)
        det += m02 * (m10 * m21 - m11 * m20)
        if det > 0.5 and all(abs(g) <= 5e-13 for g in gram):
            trace = m00 + m11 + m22
            if m00 >= m11 and m00 >= m22 and m00 >= trace:
                q = (1 - trace + 2 * m00, m10 + m01, m20 + m02, m21 - m12)
            elif m11 >= m22 and m11 >= trace:
                q = (m10 + m01, 1 - trace + 2 * m11, m21 + m12, m02 - m20)
            elif m22 >= trace:
                q = (m20 + m02, m21 + m12, 1 - trace + 2 * m22, m10 - m01)
            else:
                q = (m21 - m12, m02 - m20, m10 - m01, 1 + trace)
            norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
            return np.array([q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm])
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(m).as_quat()


def quat_to_rotvec(q: ArrayLike) -> np.ndarray:
    """Rotation vector(s) (rad) of unit quaternion(s), angle in ``[0, pi]``; shape ``(..., 3)``."""
    quat = quat_canonical(_quat(q))
    vec, w = quat[..., :3], quat[..., 3:]
    sin_half = np.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(sin_half, w)
    small = sin_half < 1e-12
    scale = np.where(
        small, 2.0 / np.where(w == 0.0, 1.0, w), angle / np.where(small, 1.0, sin_half)
    )
    return vec * scale


def quat_angle_between(a: ArrayLike, b: ArrayLike) -> np.ndarray | float:
    """Angle (rad, in ``[0, pi]``) of the rotation that takes ``a`` to ``b``.

    Sign-invariant: ``q`` and ``-q`` are the same rotation, at angle 0. Computed from the relative
    quaternion with ``atan2``, which keeps precision for small angles where ``arccos`` does not.
    """
    relative = quat_multiply(quat_conjugate(a), b)
    if relative.shape == (4,):
        x, y, z, w = relative.tolist()
        # arctan2 of 0-d arrays, as the stack path calls it for one pair
        return 2.0 * float(np.arctan2(np.array(math.sqrt(x * x + y * y + z * z)), abs(w)))
    sin_half = np.linalg.norm(relative[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(sin_half, np.abs(relative[..., 3]))
    return float(angle) if np.ndim(angle) == 0 else angle


def quat_mean(quats: ArrayLike) -> np.ndarray:
    """The average rotation of a stack of quaternions ``(N, 4)``: the principal eigenvector of
    ``sum q q^T`` over the normalized ``q`` (sign-invariant: ``q`` and ``-q`` count alike),
    returned with the sign of the first, shape ``(4,)``."""
    q = quat_normalize(np.asarray(quats, dtype=float).reshape(-1, 4))
    _, vectors = np.linalg.eigh(q.T @ q)
    mean = vectors[:, -1]
    return mean if mean @ q[0] >= 0.0 else -mean


def split_pose(pose: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Split pose vector(s) laid out as :data:`POSE_FIELDS` into position (mm) and quaternion."""
    array = np.asarray(pose, dtype=float)
    if array.shape[-1:] != (7,):
        raise ValueError(
            f"Expected a pose ({', '.join(POSE_FIELDS)}) of shape (..., 7), got {array.shape}"
        )
    return array[..., :3], array[..., 3:]


def join_pose(position_mm: ArrayLike, quat: ArrayLike) -> np.ndarray:
    """Pose vector(s) laid out as :data:`POSE_FIELDS` from position (mm) and quaternion."""
    position = _vec3(position_mm)
    rotation = _quat(quat)
    if position.shape == (3,) and rotation.shape == (4,):
        return np.concatenate((position, rotation))
    shape = np.broadcast_shapes(position.shape[:-1], rotation.shape[:-1])
    return np.concatenate(
        [np.broadcast_to(position, (*shape, 3)), np.broadcast_to(rotation, (*shape, 4))], axis=-1
    )


def point_in_frame(frame2ref: ArrayLike, point_ref: ArrayLike) -> np.ndarray:
    """Coordinates in a frame of a point given in the reference frame: ``R^T (p_ref - t)``.

    Parameters
    ----------
    frame2ref : array_like, shape (..., 7)
        Pose of the frame in the reference frame (e.g. ``tip2em``), laid out as :data:`POSE_FIELDS`.
    point_ref : array_like, shape (..., 3)
        The point in the reference frame, mm.

    Returns
    -------
    ndarray, shape (..., 3)
        The point in the frame, mm (for ``tip2em``: the target seen from the tip).
    """
    position, quat = split_pose(frame2ref)
    return rotate_vector(quat_conjugate(quat), _vec3(point_ref) - position)


def pose_error(
    estimate: ArrayLike, truth: ArrayLike
) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Position error (mm, Euclidean) and orientation error (rad, sign-invariant) of pose(s).

    Parameters
    ----------
    estimate, truth : array_like, shape (..., 7)
        Poses laid out as :data:`POSE_FIELDS`, of the same frame in the same reference frame.

    Returns
    -------
    position_error_mm : float or ndarray
        ``|p_estimate - p_truth|``.
    angle_error_rad : float or ndarray
        Angle of the rotation between the two orientations, in ``[0, pi]``.
    """
    p_est, q_est = split_pose(estimate)
    p_true, q_true = split_pose(truth)
    if p_est.shape == p_true.shape == (3,):
        dx, dy, dz = (p_est - p_true).tolist()
        return math.sqrt(dx * dx + dy * dy + dz * dz), quat_angle_between(q_true, q_est)
    distance = np.linalg.norm(p_est - p_true, axis=-1)
    position_error = float(distance) if np.ndim(distance) == 0 else distance
    return position_error, quat_angle_between(q_true, q_est)


def quat_about_z(angle_rad: ArrayLike) -> np.ndarray:
    """Unit quaternion(s) of a rotation by ``angle_rad`` about the z axis; shape ``(..., 4)``."""
    angle = np.asarray(angle_rad, dtype=float)
    if angle.shape == ():
        half1 = np.array([0.5 * float(angle)])  # a (1,) array, as the stack path makes
        return np.array([0.0, 0.0, float(np.sin(half1)[0]), float(np.cos(half1)[0])])
    half = 0.5 * angle[..., None]
    zeros = np.zeros_like(half)
    return np.concatenate([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def quat_z_axis(q: ArrayLike) -> np.ndarray:
    """The frame's z axis in the reference frame: ``R(q) @ e_z``, shape ``(..., 3)``.

    The third column of :func:`quat_to_matrix`, without building the matrix.
    """
    quat = _quat(q)
    if quat.shape == (4,):
        x, y, z, w = quat.tolist()
        return np.array([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)])
    x, y, z, w = (quat[..., i] for i in range(4))
    return np.stack([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)], axis=-1)


def quat_from_z_axis(axis: ArrayLike) -> np.ndarray:
    """The minimal rotation taking ``e_z`` onto the direction ``axis``; shape ``(..., 4)``.

    A pure function of the direction (the input is normalized first). The rotation turns about
    ``e_z x axis``, which lies in the xy plane, so the result has ``qz = 0`` and ``qw >= 0``:
    ``q = normalize([-a_y, a_x, 0, 1 + a_z])``. Where ``a_z < 0``, ``1 + a_z`` is computed as
    ``(a_x^2 + a_y^2) / (1 - a_z)`` to keep precision near the antipode. The antipode itself
    (``axis`` along ``-e_z``), where the minimal rotation is not unique, gets the half turn about
    the x axis, ``[1, 0, 0, 0]``.

    Raises
    ------
    ValueError
        If an axis has zero (or non-finite) length.
    """
    vec = _vec3(axis)
    if vec.shape == (3,):
        x, y, z = vec.tolist()
        length1 = math.sqrt(x * x + y * y + z * z)
        if math.isfinite(length1) and length1 != 0.0:
            ax, ay, az = x / length1, y / length1, z / length1
            below = (ax * ax + ay * ay) / (1.0 - min(az, 0.0)) if az < 0.0 else 0.0
            one_plus_z1 = 1.0 + az if az >= 0.0 else below
            norm1 = math.sqrt(ay * ay + ax * ax + 0.0 + one_plus_z1 * one_plus_z1)
            if norm1 == 0.0:
                return np.array([1.0, 0.0, 0.0, 0.0])
            return np.array([-ay / norm1, ax / norm1, 0.0 / norm1, one_plus_z1 / norm1])
    length = np.linalg.norm(vec, axis=-1, keepdims=True)
    if not np.all(np.isfinite(length)) or np.any(length == 0.0):
        raise ValueError(f"Expected axes with a finite non-zero length, got {vec!r}")
    a = vec / length
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    one_plus_z = np.where(az >= 0.0, 1.0 + az, (ax * ax + ay * ay) / (1.0 - np.minimum(az, 0.0)))
    quat = np.stack([-ay, ax, np.zeros_like(ax), one_plus_z], axis=-1)
    norm = np.linalg.norm(quat, axis=-1, keepdims=True)
    antipode = norm == 0.0
    half_turn_about_x = np.array([1.0, 0.0, 0.0, 0.0])
    return np.where(antipode, half_turn_about_x, quat / np.where(antipode, 1.0, norm))
