"""Quaternion and pose helpers on plain arrays, Hamilton convention, scalar-last ``[x, y, z, w]``.

The layout is that of :class:`scipy.spatial.transform.Rotation` (``as_quat()``) and of Foxglove,
and the functions are tested against scipy. A quaternion ``q_a2b`` rotates vectors given in frame
``a`` into frame ``b``: ``v_b = rotate_vector(q_a2b, v_a)``. Every function accepts a single
quaternion of shape ``(4,)`` or a stack of shape ``(..., 4)`` and broadcasts.

A pose travels on a port as the 7-vector :data:`POSE_FIELDS` (position in mm, then the
quaternion); :func:`split_pose` and :func:`join_pose` convert it.
"""

from __future__ import annotations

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


def quat_normalize(q: ArrayLike) -> np.ndarray:
    """Unit quaternion(s) of the same direction; shape ``(..., 4)``.

    Raises
    ------
    ValueError
        If a quaternion has zero (or non-finite) norm.
    """
    array = _quat(q)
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
    return np.where(array[..., 3:4] < 0.0, -array, array)


def quat_conjugate(q: ArrayLike) -> np.ndarray:
    """Conjugate ``[-x, -y, -z, w]``: the inverse rotation of a unit quaternion."""
    array = _quat(q)
    return np.concatenate([-array[..., :3], array[..., 3:]], axis=-1)


def quat_multiply(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Hamilton product ``a * b``: the rotation ``b`` first, then ``a``.

    As matrices ``R(a * b) = R(a) @ R(b)``; with poses, ``q_a2c = quat_multiply(q_b2c, q_a2b)``.
    """
    qa, qb = np.broadcast_arrays(_quat(a), _quat(b))
    va, wa = qa[..., :3], qa[..., 3:]
    vb, wb = qb[..., :3], qb[..., 3:]
    vector = wa * vb + wb * va + _cross(va, vb)
    scalar = wa * wb - np.sum(va * vb, axis=-1, keepdims=True)
    return np.concatenate([vector, scalar], axis=-1)


def rotate_vector(q: ArrayLike, v: ArrayLike) -> np.ndarray:
    """Rotate vector(s) ``v`` (shape ``(..., 3)``) by unit quaternion(s) ``q``: ``R(q) @ v``."""
    quat = _quat(q)
    vec = _vec3(v)
    u, w = quat[..., :3], quat[..., 3:]
    t = 2.0 * _cross(u, vec)
    return vec + w * t + _cross(u, t)


def quat_to_matrix(q: ArrayLike) -> np.ndarray:
    """Rotation matrix/matrices of unit quaternion(s); shape ``(..., 3, 3)``."""
    quat = _quat(q)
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
    angle = np.linalg.norm(vec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle, with its Taylor series near zero where the quotient loses precision.
    small = angle < 1e-6
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([vec * scale, np.cos(half)], axis=-1)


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
    sin_half = np.linalg.norm(relative[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(sin_half, np.abs(relative[..., 3]))
    return float(angle) if np.ndim(angle) == 0 else angle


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
    distance = np.linalg.norm(p_est - p_true, axis=-1)
    position_error = float(distance) if np.ndim(distance) == 0 else distance
    return position_error, quat_angle_between(q_true, q_est)


def quat_about_z(angle_rad: ArrayLike) -> np.ndarray:
    """Unit quaternion(s) of a rotation by ``angle_rad`` about the z axis; shape ``(..., 4)``."""
    half = 0.5 * np.asarray(angle_rad, dtype=float)[..., None]
    zeros = np.zeros_like(half)
    return np.concatenate([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def quat_z_axis(q: ArrayLike) -> np.ndarray:
    """The frame's z axis in the reference frame: ``R(q) @ e_z``, shape ``(..., 3)``.

    The third column of :func:`quat_to_matrix`, without building the matrix.
    """
    quat = _quat(q)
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
