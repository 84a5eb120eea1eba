"""Master-side helpers of the learned estimators: the dataset probe and the warm-up timer."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.rotations import POSE_FIELDS, POSE_IDENTITY
from components.tracking.aurora import STATUS_FIELDS
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

PROBE_FIELDS: tuple[str, ...] = (
    "phase",
    *(f"true_{f}" for f in POSE_FIELDS),
    *(f"m5_{f}" for f in POSE_FIELDS),
    *(f"s5_{f}" for f in STATUS_FIELDS),
    *(f"m3_{f}" for f in POSE_FIELDS),
    *(f"s3_{f}" for f in STATUS_FIELDS),
    "insertion_mm",
    "base_roll_rad",
)
"""The probe's ``sample`` vector: ``i + 1`` in the ``i``-th of the active phases (0 outside them:
1 warm-up, 2 steer by default), the true pose, the 5DOF tracker's pose
and status, the 3DOF tracker's pose and status, the commanded insertion and base roll."""


class DatasetProbe(Component):
    """Samples, at the estimators' rate, exactly what an estimator service would read, with the
    truth beside it: one ``sample`` vector per step for a dataset (``twin dataset``).

    It runs in the master (it reads the truth) and reads each input the way a service does (the
    latest value stamped at or before the step), so a dataset row is the input an estimator gets
    in closed loop at that instant.

    Inputs
    ------
    true_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        True tip pose, EM frame.
    measured5_tip2em, status5 : Pose, TrackerStatus
        The 5DOF tracker's measurement and status.
    measured3_tip2em, status3 : Pose, TrackerStatus
        The 3DOF tracker's measurement and status.
    insertion_mm : Scalar (insertion_mm,)
        Commanded cumulative insertion, mm.
    base_roll_rad : Scalar (roll_rad,)
        Commanded cumulative base roll, rad.

    Outputs
    -------
    sample : DatasetSample (:data:`PROBE_FIELDS`)
        ``phase`` is ``i + 1`` in ``active_phases[i]``, 0 in any other phase.

    Rate
    ----
    40 Hz (25 ms, set by the scenario), the estimators' rate.

    Parameters
    ----------
    active_phases : list of str
        Phases whose samples belong to the dataset (default: warmup, steer).
    """

    ROLE = "scorer"
    INPUTS = (
        PortSpec("true_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true tip pose, EM frame"),
        PortSpec("measured5_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "5DOF tracker pose"),
        PortSpec("status5", STATUS_FIELDS, "TrackerStatus", (0.0, 1.0, 5.0), "5DOF status"),
        PortSpec("measured3_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "3DOF tracker pose"),
        PortSpec("status3", STATUS_FIELDS, "TrackerStatus", (0.0, 1.0, 3.0), "3DOF status"),
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "commanded insertion, mm"),
        PortSpec("base_roll_rad", ("roll_rad",), "Scalar", None, "commanded base roll, rad"),
    )
    OUTPUTS = (PortSpec("sample", PROBE_FIELDS, "DatasetSample", None, "one dataset row"),)
    PARAMETERS = (
        ParamSpec(
            "active_phases", ["warmup", "steer"], "names", "", "phases that go into the dataset"
        ),
    )

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        phases = self.params["active_phases"]
        phase = phases.index(self.ctx.phase) + 1.0 if self.ctx.phase in phases else 0.0
        parts = [np.array([phase])]
        for port in self.INPUTS:
            parts.append(np.asarray(inputs[port.name], dtype=float).reshape(-1))
        return {"sample": np.concatenate(parts)}


class WarmupTimer(Component):
    """Ends a rest phase after a fixed number of steps (QuatNet3D's 50-step warm-up, section
    3.7.1): the estimators see the needle at rest before the controller commands anything.

    Inputs
    ------
    none

    Outputs
    -------
    steps : Scalar (steps,)
        Steps counted so far in ``phase``.

    Rate
    ----
    40 Hz (25 ms, set by the scenario).

    Parameters
    ----------
    phase : str
        The phase whose steps are counted (default ``warmup``).
    steps : int
        After this many steps in ``phase`` the timer raises ``warmup_done`` (default 50).
    """

    OUTPUTS = (PortSpec("steps", ("steps",), "Scalar", None, "steps counted in the phase"),)
    PARAMETERS = (
        ParamSpec("phase", "warmup", "str", "", "phase whose steps are counted"),
        ParamSpec("steps", 50, "int", "steps", "steps before warmup_done", minimum=1),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.count = 0

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.count = 0
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        if self.ctx.phase == self.params["phase"]:
            self.count += 1
            if self.count == self.params["steps"]:
                self.ctx.raise_event("warmup_done", steps=self.count)
        return {"steps": [float(self.count)]}
