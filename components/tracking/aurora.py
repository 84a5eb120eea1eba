"""An NDI Aurora-like electromagnetic tracker: the true sensor pose plus Gaussian noise."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.rotations import (
    POSE_FIELDS,
    POSE_IDENTITY,
    join_pose,
    quat_canonical,
    quat_from_rotvec,
    quat_multiply,
    quat_normalize,
    split_pose,
)
from twin.component import Component, ComponentContext, ParamSpec, PortSpec, resolve_parameters
from twin.errors import Problem, ScenarioError


class AuroraTracker(Component):
    """A 6DOF NDI Aurora sensor embedded in the needle tip.

    Each step reports the true pose with noise: the position gets independent Gaussian noise per
    axis, the orientation is composed in the sensor's own frame with a small rotation whose
    rotation vector has independent Gaussian components, ``R_measured = R_true @ exp([n]x)``.
    Six standard normals are drawn from ``ctx.rng`` every step whatever the standard deviations,
    so two runs that differ only in noise level see the same scaled noise (common random numbers).

    A standard deviation of 0 turns that noise off exactly: the value passes through untouched.
    The reported quaternion has the canonical sign ``w >= 0`` (an exact negation when the truth's
    ``w`` is negative, so with all noise off the output equals the truth or its exact negation).

    Inputs
    ------
    true_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        True pose of the sensor (needle tip) in the field generator frame.

    Outputs
    -------
    measured_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Measured pose, unit quaternion with ``qw >= 0``.
    status : TrackerStatus (rms_mm, visible)
        The Aurora's per-sample RMS error indicator (here the position noise std, mm) and the
        visibility flag (1.0: the sensor is in the field volume).

    Rate
    ----
    40 Hz (period 25 ms, set by the scenario), the Aurora's update rate.

    Parameters
    ----------
    sensor : str
        Sensor kind; ``"6dof"`` (the only one for now).
    noise_std_mm : float
        Position noise standard deviation per axis, mm (default 0.1, the seed's filter design).
    noise_std_deg : float
        Standard deviation of each component of the rotation-noise vector, deg (default 0.2).
    """

    INPUTS = (
        PortSpec(
            "true_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true sensor pose in the EM frame"
        ),
    )
    OUTPUTS = (
        PortSpec(
            "measured_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "measured sensor pose, EM frame"
        ),
        PortSpec(
            "status",
            ("rms_mm", "visible"),
            "TrackerStatus",
            (0.0, 1.0),
            "per-sample RMS error indicator (mm) and visibility flag",
        ),
    )
    PARAMETERS = (
        ParamSpec("sensor", "6dof", "str", "", "sensor kind", choices=("6dof",)),
        ParamSpec("noise_std_mm", 0.1, "float", "mm", "position noise std per axis"),
        ParamSpec("noise_std_deg", 0.2, "float", "deg", "rotation-vector noise std per axis"),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        resolved, problems = resolve_parameters(self.describe(), params, name)
        for key in ("noise_std_mm", "noise_std_deg"):
            if key in resolved and not resolved[key] >= 0.0:
                problems.append(f"{name}.{key}: expected a number >= 0, got {resolved[key]!r}")
        if problems:
            raise ScenarioError(f"component {name}", [Problem(p) for p in problems])
        super().__init__(name, period_ns, resolved, ctx)
        self.noise_std_mm = float(resolved["noise_std_mm"])
        self.noise_std_rad = float(np.deg2rad(resolved["noise_std_deg"]))

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        return {"status": np.array([self.noise_std_mm, 1.0])}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        position, quat = split_pose(inputs["true_tip2em"])
        normals = self.ctx.rng.standard_normal(6)
        if self.noise_std_mm > 0.0:
            position = position + self.noise_std_mm * normals[:3]
        if self.noise_std_rad > 0.0:
            noise = quat_from_rotvec(self.noise_std_rad * normals[3:])
            quat = quat_normalize(quat_multiply(quat_normalize(quat), noise))
        return {
            "measured_tip2em": join_pose(position, quat_canonical(quat)),
            "status": np.array([self.noise_std_mm, 1.0]),
        }
