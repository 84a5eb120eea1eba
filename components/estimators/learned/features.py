"""Feature layouts, targets and scaling of the learned estimators (eqs 3.1, 3.2, 3.5, 3.6).

AxangNet reads ``x_k = [p, eta, sin alpha, cos alpha]`` (eq 3.1) and predicts
``[sin theta, cos theta]`` (eq 3.2); QuatNet3D reads ``x_k = [p, sin alpha, cos alpha]`` (eq 3.5)
and predicts the tip quaternion (eq 3.6). ``p`` is the measured tip position (mm, EM frame), ``eta``
the tip axis (measured by a 5DOF coil or eq 3.4's finite difference), ``alpha`` the commanded
cumulative base roll (rad).

The roll ``theta`` is defined so that the axis and it give the whole orientation:
``q = quat_from_z_axis(eta) (x) rot_z(theta)``, the minimal rotation onto the axis turned about
it (the pose form of :func:`components.estimators.baselines.pose_from_axis_and_roll`). With the
true axis this is exact on any path, so the network learns the torsion and the path's geometric
roll together, and its estimate is a pure function of the measured axis and its inputs.

Positions are min-max scaled isotropically (one offset and one scale for x, y and z, from the
training split, seed section 3.5.1); the other features already lie in [-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from components.rotations import quat_conjugate, quat_from_z_axis, quat_multiply, quat_z_axis

AXANGNET_FEATURES: tuple[str, ...] = (
    "p_x_mm",
    "p_y_mm",
    "p_z_mm",
    "eta_x",
    "eta_y",
    "eta_z",
    "sin_alpha",
    "cos_alpha",
)
"""Eq 3.1, in this order."""

QUATNET3D_FEATURES: tuple[str, ...] = ("p_x_mm", "p_y_mm", "p_z_mm", "sin_alpha", "cos_alpha")
"""Eq 3.5, in this order."""

POSITION_FEATURES = 3
"""The first three features of both layouts are the position, scaled together."""


def roll_about_axis(quat: np.ndarray) -> np.ndarray:
    """``theta`` with ``quat = quat_from_z_axis(z axis of quat) (x) rot_z(theta)``, rad in
    (-pi, pi]; shape ``(...,)``."""
    quat = np.asarray(quat, dtype=float)
    rel = quat_multiply(quat_conjugate(quat_from_z_axis(quat_z_axis(quat))), quat)
    return np.arctan2(2.0 * rel[..., 2] * rel[..., 3], rel[..., 3] ** 2 - rel[..., 2] ** 2)


def axangnet_features(position_mm: np.ndarray, axis: np.ndarray, base_roll_rad: np.ndarray):
    """Eq 3.1 unscaled, shape ``(..., 8)``, from positions (..., 3), axes (..., 3) and base
    rolls (...,)."""
    alpha = np.asarray(base_roll_rad, dtype=float)[..., None]
    return np.concatenate(
        [np.asarray(position_mm, float), np.asarray(axis, float), np.sin(alpha), np.cos(alpha)],
        axis=-1,
    )


def quatnet3d_features(position_mm: np.ndarray, base_roll_rad: np.ndarray) -> np.ndarray:
    """Eq 3.5 unscaled, shape ``(..., 5)``."""
    alpha = np.asarray(base_roll_rad, dtype=float)[..., None]
    return np.concatenate([np.asarray(position_mm, float), np.sin(alpha), np.cos(alpha)], axis=-1)


@dataclass(frozen=True)
class Scaling:
    """``x_scaled = (x - offset) * scale`` per feature."""

    offset: tuple[float, ...]
    scale: tuple[float, ...]

    def apply(self, features: np.ndarray) -> np.ndarray:
        return (np.asarray(features, dtype=float) - np.asarray(self.offset)) * np.asarray(
            self.scale
        )

    @classmethod
    def fit(cls, features: np.ndarray, n_features: int) -> Scaling:
        """Min-max of the position columns of ``features`` (N, F) onto [-1, 1], isotropic;
        the other features unchanged."""
        position = np.asarray(features, dtype=float)[:, :POSITION_FEATURES]
        lo, hi = float(position.min()), float(position.max())
        span = hi - lo if hi > lo else 1.0
        offset = [0.5 * (lo + hi)] * POSITION_FEATURES + [0.0] * (n_features - POSITION_FEATURES)
        scale = [2.0 / span] * POSITION_FEATURES + [1.0] * (n_features - POSITION_FEATURES)
        return cls(tuple(offset), tuple(scale))
