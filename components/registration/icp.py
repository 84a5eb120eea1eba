"""Iterative closest point registration (seed eq 2.2), trimmed, with k-d tree correspondences.

The model is the airway skeleton in CT, the scene the probe cloud in EM; the result is
``model2scene`` (``ct2em``). Each iteration maps the scene into the model frame with the current
estimate, pairs each scene point with its nearest model point (the correspondence matrix ``C`` of
eq 2.2, one 1 per row), rejects pairs farther than ``max_distance_mm`` and keeps the
``trim_fraction`` closest (trimmed ICP: probe points outside the segmented tree or on unprobed
branches must not pull the fit), and re-solves eq 2.1 on the kept pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from components.registration.point import register_points
from components.registration.transforms import (
    RegistrationError,
    as_transform,
    invert_transform,
    transform_points,
)


@dataclass(frozen=True)
class IcpResult:
    """Outcome of :func:`icp`.

    Attributes
    ----------
    model2scene : ndarray, shape (4, 4)
        The refined registration.
    rms_history_mm : ndarray, shape (n_iterations + 1,)
        RMS nearest-neighbour distance of ALL scene points to the model, before each iteration
        and after the last (the "RMS point cloud error" of Fig 2.12), mm.
    trimmed_rms_history_mm : ndarray, shape (n_iterations + 1,)
        The same over the kept pairs only, mm.
    n_iterations : int
        Iterations run.
    converged : bool
        Whether the trimmed RMS changed by less than ``tolerance_mm`` before ``max_iterations``.
    inliers : ndarray of bool, shape (N_s,)
        Scene points kept in the last iteration.
    """

    model2scene: np.ndarray
    rms_history_mm: np.ndarray
    trimmed_rms_history_mm: np.ndarray
    n_iterations: int
    converged: bool
    inliers: np.ndarray

    @property
    def rms_before_mm(self) -> float:
        return float(self.rms_history_mm[0])

    @property
    def rms_after_mm(self) -> float:
        return float(self.rms_history_mm[-1])


def cloud_rms_mm(model2scene: ArrayLike, points_scene: ArrayLike, model_tree: cKDTree) -> float:
    """RMS distance (mm) of scene points, mapped into the model frame, to the model."""
    mapped = transform_points(invert_transform(model2scene), points_scene)
    distance, _ = model_tree.query(mapped)
    return float(np.sqrt(np.mean(distance**2)))


def icp(
    points_scene: ArrayLike,
    points_model: ArrayLike,
    model2scene_init: ArrayLike,
    max_iterations: int = 100,
    tolerance_mm: float = 1e-5,
    trim_fraction: float = 0.9,
    max_distance_mm: float | None = 20.0,
) -> IcpResult:
    """Register a scene cloud to a model cloud without known correspondences (seed eq 2.2).

    Parameters
    ----------
    points_scene : array_like, shape (N_s, 3)
        Scene points (the probe cloud in EM), mm.
    points_model : array_like, shape (N_m, 3)
        Model points (the skeleton in CT), mm.
    model2scene_init : array_like, shape (4, 4)
        Initial estimate (the fiducial registration).
    max_iterations : int
        Iteration cap (>= 1).
    tolerance_mm : float
        Stop when the trimmed RMS changes by less than this between iterations, mm.
    trim_fraction : float
        Fraction of the closest pairs kept each iteration, in ``(0, 1]``.
    max_distance_mm : float or None
        Pairs farther apart are rejected before trimming, mm; ``None`` keeps all.

    Returns
    -------
    IcpResult

    Raises
    ------
    RegistrationError
        On bad shapes or options, or when fewer than 3 pairs survive rejection.
    """
    scene = np.asarray(points_scene, dtype=float)
    model = np.asarray(points_model, dtype=float)
    for name, array in (("points_scene", scene), ("points_model", model)):
        if array.ndim != 2 or array.shape[1] != 3 or len(array) < 3:
            raise RegistrationError(f"Expected {name} of shape (N, 3), N >= 3, got {array.shape}")
    if max_iterations < 1:
        raise RegistrationError(f"Expected max_iterations >= 1, got {max_iterations}")
    if not 0.0 < trim_fraction <= 1.0:
        raise RegistrationError(f"Expected trim_fraction in (0, 1], got {trim_fraction}")
    if tolerance_mm < 0.0:
        raise RegistrationError(f"Expected tolerance_mm >= 0, got {tolerance_mm}")
    estimate = as_transform(model2scene_init).copy()
    tree = cKDTree(model)
    n_keep = max(int(np.ceil(trim_fraction * len(scene))), 3)
    rms_history, trimmed_history = [], []
    previous = np.inf
    converged = False
    inliers = np.ones(len(scene), dtype=bool)
    n_iterations = 0
    while n_iterations < max_iterations:
        n_iterations += 1
        mapped = transform_points(invert_transform(estimate), scene)
        distance, nearest = tree.query(mapped)
        rms_history.append(float(np.sqrt(np.mean(distance**2))))
        order = np.argsort(distance, kind="stable")[:n_keep]
        if max_distance_mm is not None:
            order = order[distance[order] <= max_distance_mm]
        if len(order) < 3:
            raise RegistrationError(
                f"Expected at least 3 pairs within max_distance_mm={max_distance_mm}, "
                f"got {len(order)}"
            )
        inliers = np.zeros(len(scene), dtype=bool)
        inliers[order] = True
        trimmed = float(np.sqrt(np.mean(distance[order] ** 2)))
        trimmed_history.append(trimmed)
        estimate = register_points(model[nearest[order]], scene[order])
        if abs(previous - trimmed) < tolerance_mm:
            converged = True
            break
        previous = trimmed
    mapped = transform_points(invert_transform(estimate), scene)
    distance, _ = tree.query(mapped)
    rms_history.append(float(np.sqrt(np.mean(distance**2))))
    kept = np.sort(distance)[:n_keep]
    trimmed_history.append(float(np.sqrt(np.mean(kept**2))))
    return IcpResult(
        model2scene=estimate,
        rms_history_mm=np.asarray(rms_history),
        trimmed_rms_history_mm=np.asarray(trimmed_history),
        n_iterations=n_iterations,
        converged=converged,
        inliers=inliers,
    )
