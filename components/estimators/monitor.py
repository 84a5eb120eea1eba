"""The estimators' referee: angular error of an estimated tip pose against the truth."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.rotations import POSE_FIELDS, POSE_IDENTITY, pose_error
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec


def angular_error_deg(estimate_quat: np.ndarray, truth_quat: np.ndarray) -> float:
    """Eqs 3.13-3.14: ``e = acos((tr(dR) - 1) / 2)``, ``dR = R_pred R_gt^T``, in deg.

    Computed from the relative quaternion with ``atan2`` (sign-invariant: ``q`` and ``-q`` give
    the same error; accurate for small angles, where ``acos`` of the trace is not).
    """
    pose_e = np.concatenate([np.zeros(3), estimate_quat])
    pose_t = np.concatenate([np.zeros(3), truth_quat])
    return math.degrees(float(pose_error(pose_e, pose_t)[1]))


class AngularErrorMonitor(Component):
    """Scores one estimator: the angle between its tip orientation and the true one, each step.

    Runs in the master (it reads the truth). Several monitors can watch several estimators in one
    scenario (``ekf_error``, ``rigid_error``, ...); ``twin run --json`` lifts the first one's
    ``mean_angular_error_deg`` to the top, all appear under ``metrics.<name>.``.

    Inputs
    ------
    true_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        True tip pose (from the needle), EM frame.
    estimated_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The estimator's tip pose, EM frame.

    Outputs
    -------
    angular_error : AngularError (deg,)
        Eq 3.13's angle this step, deg.

    Rate
    ----
    40 Hz (25 ms, set by the scenario), the estimators' rate.

    Parameters
    ----------
    active_phases : list of str
        Phases whose steps are scored (empty, the default: every phase).

    Metrics: ``mean_angular_error_deg``, ``max_angular_error_deg``, ``final_angular_error_deg``,
    ``mean_position_error_mm``, ``max_position_error_mm`` and ``samples`` over the scored steps
    (NaN when none was scored).
    """

    ROLE = "scorer"
    INPUTS = (
        PortSpec("true_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true tip pose, EM frame"),
        PortSpec(
            "estimated_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "estimated tip pose, EM frame"
        ),
    )
    OUTPUTS = (PortSpec("angular_error", ("deg",), "AngularError", None, "eq 3.13 angle, deg"),)
    PARAMETERS = (ParamSpec("active_phases", [], "names", "", "phases that are scored"),)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self._reset()

    def _reset(self) -> None:
        self.angles_deg: list[float] = []
        self.distances_mm: list[float] = []

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset()
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        truth = np.asarray(inputs["true_tip2em"], dtype=float)
        estimate = np.asarray(inputs["estimated_tip2em"], dtype=float)
        distance, _ = pose_error(estimate, truth)
        angle = angular_error_deg(estimate[3:7], truth[3:7])
        active = self.params["active_phases"]
        if not active or self.ctx.phase in active:
            self.angles_deg.append(angle)
            self.distances_mm.append(float(distance))
        return {"angular_error": [angle]}

    def metrics(self) -> dict[str, float]:
        if not self.angles_deg:
            nan = float("nan")
            return {
                "mean_angular_error_deg": nan,
                "max_angular_error_deg": nan,
                "final_angular_error_deg": nan,
                "mean_position_error_mm": nan,
                "max_position_error_mm": nan,
                "samples": 0.0,
            }
        return {
            "mean_angular_error_deg": float(np.mean(self.angles_deg)),
            "max_angular_error_deg": float(np.max(self.angles_deg)),
            "final_angular_error_deg": self.angles_deg[-1],
            "mean_position_error_mm": float(np.mean(self.distances_mm)),
            "max_position_error_mm": float(np.max(self.distances_mm)),
            "samples": float(len(self.angles_deg)),
        }
