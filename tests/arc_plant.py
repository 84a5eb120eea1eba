"""The exact constant-curvature plant of the controller tests: one step's SE(3) exponential in
closed form (scipy's ``expm`` of a 4x4 costs about 50 times more, and the closed loops take tens
of thousands of steps), and the pose of a transform."""

from __future__ import annotations

import math

import numpy as np

from components.rotations import quat_from_matrix


def arc_step(transform: np.ndarray, insertion_mm: float, roll_rad: float, radius_mm: float):
    """``transform @ expm(twist)`` of one step with constant insertion and roll increments: the
    twist turns about ``[s / r, 0, roll]`` while it moves ``s`` along z (Rodrigues' formula and
    its translation, with Taylor series where the closed form loses precision)."""
    wx, wz = insertion_mm / radius_mm, roll_rad
    theta2 = wx * wx + wz * wz
    theta = math.sqrt(theta2)
    if theta < 1e-3:
        a = 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0  # sin(t) / t
        b = 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0  # (1 - cos(t)) / t^2
        c = 1.0 / 6.0 - theta2 / 120.0 + theta2 * theta2 / 5040.0  # (t - sin(t)) / t^3
    else:
        a = math.sin(theta) / theta
        b = (1.0 - math.cos(theta)) / theta2
        c = (theta - math.sin(theta)) / (theta2 * theta)
    w = np.array([[0.0, -wz, 0.0], [wz, 0.0, -wx], [0.0, wx, 0.0]])  # skew([wx, 0, wz])
    w2 = w @ w
    step = np.eye(4)
    step[:3, :3] += a * w + b * w2
    step[:3, 3] = (np.eye(3) + b * w + c * w2) @ np.array([0.0, 0.0, insertion_mm])
    return transform @ step


def pose_of_transform(transform: np.ndarray) -> np.ndarray:
    """``[x, y, z, qx, qy, qz, qw]`` of a rigid transform (scipy's quaternion, the same bits)."""
    return np.concatenate([transform[:3, 3], quat_from_matrix(transform[:3, :3])])
