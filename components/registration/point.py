"""Rigid point-based registration (seed eq 2.1) and its error statistics (eqs 2.5-2.7).

The solver is the closed-form SVD solution of Arun, Huang and Blostein (1987) with the reflection
guard of Umeyama (1991), i.e. Horn's absolute orientation problem: the rotation ``R`` and
translation ``t`` that minimise ``sum_i w_i^2 |R m_i + t - s_i|^2`` over proper rotations. Model
points ``m`` are in the model frame (e.g. CT), scene points ``s`` in the scene frame (e.g. EM), so
the result is ``model2scene`` (e.g. ``ct2em``).

The error statistics follow Fitzpatrick, West and Maurer (1998), the seed's reference [33]:
FRE (eq 2.5), the FLE estimate from FRE (eq 2.6) and the expected TRE at a target from the
principal axes of the fiducial configuration (eq 2.7). Eqs 2.6-2.7 assume independent,
identically distributed, isotropic localization errors; :mod:`components.registration.study`
shows how far they miss when errors are shared by groups of points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from components.registration.transforms import RegistrationError, make_transform, transform_points


def _points(points: ArrayLike, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3:
        raise RegistrationError(f"Expected {name} of shape (N, 3), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise RegistrationError(f"Expected finite {name}, got NaN or inf")
    return array


def _weights(weights: ArrayLike | None, n: int) -> np.ndarray:
    if weights is None:
        return np.ones(n)
    array = np.asarray(weights, dtype=float)
    if array.shape != (n,):
        raise RegistrationError(f"Expected weights of shape ({n},), got {array.shape}")
    if np.any(array < 0.0) or not np.any(array > 0.0) or not np.all(np.isfinite(array)):
        raise RegistrationError(
            f"Expected finite non-negative weights, not all zero, got {array.tolist()}"
        )
    return array


def register_points(
    points_model: ArrayLike, points_scene: ArrayLike, weights: ArrayLike | None = None
) -> np.ndarray:
    """Least-squares rigid transform between corresponding point sets (seed eq 2.1).

    Parameters
    ----------
    points_model : array_like, shape (N, 3)
        Points in the model frame (e.g. sphere centres segmented in CT), mm.
    points_scene : array_like, shape (N, 3)
        The corresponding points in the scene frame (e.g. the same centres in EM), mm.
    weights : array_like, shape (N,), optional
        Point weights ``w_i`` of eq 2.5; the solver minimises ``sum_i w_i^2 |T m_i - s_i|^2``,
        so FRE as eq 2.5 defines it is the root of the minimised objective over ``N``. Default 1.

    Returns
    -------
    ndarray, shape (4, 4)
        ``model2scene``: ``s ~ R m + t``. A proper rotation (det +1) even when the unconstrained
        orthogonal fit would be a reflection (coplanar or very noisy points).

    Raises
    ------
    RegistrationError
        On shape mismatches, fewer than 3 points with non-zero weight, or a collinear
        configuration (the rotation about the line is then undetermined).
    """
    model = _points(points_model, "points_model")
    scene = _points(points_scene, "points_scene")
    if model.shape != scene.shape:
        raise RegistrationError(
            f"Expected points_scene of the shape of points_model {model.shape}, got {scene.shape}"
        )
    w2 = _weights(weights, len(model)) ** 2
    if np.count_nonzero(w2) < 3:
        raise RegistrationError(
            f"Expected at least 3 points with non-zero weight, got {np.count_nonzero(w2)}"
        )
    w2 = w2 / w2.sum()
    centroid_model = w2 @ model
    centroid_scene = w2 @ scene
    centred_model = model - centroid_model
    centred_scene = scene - centroid_scene
    covariance = (centred_model * w2[:, None]).T @ centred_scene
    u, singular, vt = np.linalg.svd(covariance)
    # The sum of the two largest singular values is the fit's figure of merit; a collinear model
    # leaves only one non-zero and the rotation about the line undetermined.
    spread = np.linalg.svd(centred_model * np.sqrt(w2)[:, None], compute_uv=False)
    if spread[1] <= 1e-9 * max(spread[0], 1e-300):
        raise RegistrationError("Expected non-collinear model points, got a collinear set")
    guard = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T)) or 1.0])
    rotation = vt.T @ guard @ u.T
    return make_transform(rotation, centroid_scene - rotation @ centroid_model)


def fre_per_point_mm(
    model2scene: ArrayLike, points_model: ArrayLike, points_scene: ArrayLike
) -> np.ndarray:
    """Misalignment ``|T m_i - s_i|`` of each fiducial after registration (FRE_i), (N,), mm."""
    model = _points(points_model, "points_model")
    scene = _points(points_scene, "points_scene")
    if model.shape != scene.shape:
        raise RegistrationError(
            f"Expected points_scene of the shape of points_model {model.shape}, got {scene.shape}"
        )
    return np.linalg.norm(transform_points(model2scene, model) - scene, axis=1)


def fiducial_registration_error_mm(
    model2scene: ArrayLike,
    points_model: ArrayLike,
    points_scene: ArrayLike,
    weights: ArrayLike | None = None,
) -> float:
    """FRE of seed eq 2.5: ``sqrt(1/N sum_i w_i^2 FRE_i^2)``, mm.

    Parameters
    ----------
    model2scene : array_like, shape (4, 4)
        The registration.
    points_model, points_scene : array_like, shape (N, 3)
        Corresponding fiducial points, mm.
    weights : array_like, shape (N,), optional
        ``w_i`` of eq 2.5 (default 1).
    """
    per_point = fre_per_point_mm(model2scene, points_model, points_scene)
    w = _weights(weights, len(per_point))
    return float(np.sqrt(np.mean((w * per_point) ** 2)))


def fle_sq_from_fre_sq(fre_sq_mm2: float, n_points: int) -> float:
    """Expected squared FLE from expected squared FRE (seed eq 2.6): ``<FRE^2> / (1 - 2/N)``, mm^2.

    ``FLE`` here is the total localization error of a point pair, both frames together: with
    isotropic per-axis stds ``sigma_model`` and ``sigma_scene``,
    ``<FLE^2> = 3 (sigma_model^2 + sigma_scene^2)``.
    """
    if n_points <= 2:
        raise RegistrationError(f"Expected more than 2 fiducials for eq 2.6, got {n_points}")
    if fre_sq_mm2 < 0.0:
        raise RegistrationError(f"Expected a non-negative squared FRE, got {fre_sq_mm2}")
    return float(fre_sq_mm2) / (1.0 - 2.0 / n_points)


@dataclass(frozen=True)
class PrincipalAxes:
    """Principal axes of a fiducial configuration (the frame of eq 2.7).

    Attributes
    ----------
    centroid_mm : ndarray, shape (3,)
        Centroid of the fiducials.
    axes : ndarray, shape (3, 3)
        Unit principal axes as columns, largest spread first.
    rms_distance_mm : ndarray, shape (3,)
        ``f_k``: RMS distance of the fiducials from axis ``k`` (the line through the centroid).
    """

    centroid_mm: np.ndarray
    axes: np.ndarray
    rms_distance_mm: np.ndarray


def principal_axes(points: ArrayLike) -> PrincipalAxes:
    """Principal axes and the ``f_k`` of eq 2.7 of a fiducial configuration ``(N, 3)``, mm."""
    array = _points(points, "points")
    if len(array) < 3:
        raise RegistrationError(f"Expected at least 3 fiducials, got {len(array)}")
    centroid = array.mean(axis=0)
    centred = array - centroid
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    axes = vt.T
    along = centred @ axes
    sq_norm = np.sum(centred**2, axis=1)
    f_sq = np.mean(sq_norm[:, None] - along**2, axis=0)
    if np.any(f_sq <= 0.0):
        raise RegistrationError("Expected non-collinear fiducials, got a collinear set")
    return PrincipalAxes(centroid, axes, np.sqrt(f_sq))


def predicted_tre_sq_mm2(
    points_model: ArrayLike, target_model_mm: ArrayLike, fle_sq_mm2: float
) -> np.ndarray | float:
    """Expected squared TRE at target(s) (seed eq 2.7), mm^2.

    ``<TRE^2> ~ <FLE^2>/N (1 + 1/3 sum_k d_k^2 / f_k^2)`` with ``d_k`` the target's distance from
    principal axis ``k`` of the fiducials and ``f_k`` the fiducials' RMS distance from it.

    Parameters
    ----------
    points_model : array_like, shape (N, 3)
        The fiducial configuration, mm.
    target_model_mm : array_like, shape (..., 3)
        Target point(s) in the same frame, mm.
    fle_sq_mm2 : float
        ``<FLE^2>``, mm^2 (e.g. from :func:`fle_sq_from_fre_sq`).

    Returns
    -------
    float or ndarray, shape (...)
        ``<TRE^2>`` at each target, mm^2.
    """
    frame = principal_axes(points_model)
    target = np.asarray(target_model_mm, dtype=float)
    if target.shape[-1:] != (3,):
        raise RegistrationError(f"Expected target(s) of shape (..., 3), got {target.shape}")
    offset = target - frame.centroid_mm
    along = offset @ frame.axes
    d_sq = np.sum(offset**2, axis=-1)[..., None] - along**2
    n = len(np.asarray(points_model))
    value = fle_sq_mm2 / n * (1.0 + np.sum(d_sq / frame.rms_distance_mm**2, axis=-1) / 3.0)
    return float(value) if np.ndim(value) == 0 else value
