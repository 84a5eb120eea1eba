"""Homogeneous rigid transforms on plain arrays, named by direction.

A transform ``a2b`` of shape ``(4, 4)`` is the pose of frame ``a`` in frame ``b``: it maps
coordinates given in ``a`` into ``b`` (``p_b = a2b @ [p_a, 1]``), and ``a2c = b2c @ a2b``.
Lengths are mm. Poses on ports use the 7-vector of :data:`components.rotations.POSE_FIELDS`
(Hamilton quaternion, scalar-last); :func:`transform_from_pose` and :func:`pose_from_transform`
convert.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from components.rotations import join_pose, quat_canonical, quat_to_matrix, split_pose
from twin.core.errors import TwinError


class RegistrationError(TwinError, ValueError):
    """A registration input has the wrong shape or a degenerate configuration, or a solve failed.

    It is also a :class:`ValueError`, so callers that catch bad arguments generically still do.
    """


def as_transform(a2b: ArrayLike) -> np.ndarray:
    """Check and return a rigid transform as a float array of shape ``(4, 4)``.

    Raises
    ------
    RegistrationError
        If the shape is not ``(4, 4)``, the last row is not ``[0, 0, 0, 1]`` or the rotation block
        is not a proper rotation (orthonormal, determinant +1) to 1e-6.
    """
    matrix = np.asarray(a2b, dtype=float)
    if matrix.shape != (4, 4):
        raise RegistrationError(f"Expected a rigid transform of shape (4, 4), got {matrix.shape}")
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise RegistrationError(f"Expected a last row [0, 0, 0, 1], got {matrix[3].tolist()}")
    rotation = matrix[:3, :3]
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
        raise RegistrationError(
            "Expected a proper rotation block (orthonormal, det +1), "
            f"got det {np.linalg.det(rotation):.6g}"
        )
    return matrix


def make_transform(rotation: ArrayLike, translation_mm: ArrayLike) -> np.ndarray:
    """Transform ``(4, 4)`` from a rotation matrix ``(3, 3)`` and a translation ``(3,)`` (mm)."""
    rot = np.asarray(rotation, dtype=float)
    trans = np.asarray(translation_mm, dtype=float)
    if rot.shape != (3, 3):
        raise RegistrationError(f"Expected a rotation matrix of shape (3, 3), got {rot.shape}")
    if trans.shape != (3,):
        raise RegistrationError(f"Expected a translation of shape (3,), got {trans.shape}")
    matrix = np.eye(4)
    matrix[:3, :3] = rot
    matrix[:3, 3] = trans
    return matrix


def invert_transform(a2b: ArrayLike) -> np.ndarray:
    """The inverse ``b2a`` of a rigid transform ``a2b`` (exact form ``[R^T, -R^T t]``)."""
    matrix = as_transform(a2b)
    rot_t = matrix[:3, :3].T
    return make_transform(rot_t, -rot_t @ matrix[:3, 3])


def transform_points(a2b: ArrayLike, points_a: ArrayLike) -> np.ndarray:
    """Map points given in frame ``a`` into frame ``b``.

    Parameters
    ----------
    a2b : array_like, shape (4, 4)
        Pose of ``a`` in ``b``.
    points_a : array_like, shape (..., 3)
        Points in ``a``, mm.

    Returns
    -------
    ndarray, shape (..., 3)
        The same points in ``b``, mm.
    """
    matrix = as_transform(a2b)
    points = np.asarray(points_a, dtype=float)
    if points.shape[-1:] != (3,):
        raise RegistrationError(f"Expected points of shape (..., 3), got {points.shape}")
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def transform_from_pose(pose: ArrayLike) -> np.ndarray:
    """Transform ``(4, 4)`` of a pose 7-vector ``[x_mm, y_mm, z_mm, qx, qy, qz, qw]``."""
    position, quat = split_pose(pose)
    if position.shape != (3,):
        raise RegistrationError(f"Expected a single pose of shape (7,), got {np.shape(pose)}")
    quat = quat / np.linalg.norm(quat)
    return make_transform(quat_to_matrix(quat), position)


def pose_from_transform(a2b: ArrayLike) -> np.ndarray:
    """Pose 7-vector (position mm, quaternion scalar-last with ``qw >= 0``) of a transform."""
    matrix = as_transform(a2b)
    quat = quat_canonical(Rotation.from_matrix(matrix[:3, :3]).as_quat())
    return join_pose(matrix[:3, 3], quat)
