"""The targeting error as the dissertation measured it: the tracked tip against the target.

Every targeting error the seed reports is "defined in the EM tracker frame": the distance between
the final needle tip position *as the EM sensor reports it* and the intended target (sections
2.3.1-2.3.5, 3.8.3-3.8.5). The twin's monitors score the true tip; the real team had only the
measurement, so the figure to compare with theirs is the measured one. It differs from the true
one by the tracker's error at the tip (the static field error and the jitter of one sample).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from components.rotations import POINT_FIELDS, POSE_FIELDS, POSE_IDENTITY
from components.tracking.aurora import STATUS_FIELDS
from twin.core.component import Component, PortSpec


class MeasuredTargetingScorer(Component):
    """The last visible tracked tip position against the target the robot aims at (a scorer).

    Inputs
    ------
    measured_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The tip sensor's measurement (``tracker.measured_tip2em``), EM frame.
    status : TrackerStatus (rms_mm, visible, dof)
        The tracker's status; samples with ``visible < 0.5`` are skipped.
    target : Point (x_mm, y_mm, z_mm)
        The target the robot aims at, EM frame (the registered target in the lung; the drawn
        target in gelatin).

    Outputs
    -------
    measured_error : Scalar (value,)
        Distance of the latest visible measured tip position from the target, mm (0 and held
        until the first visible sample with a target: the registered target is NaN, not known,
        before the registration).

    Rate
    ----
    The tracker's (25 ms).

    Metrics
    -------
    ``measured_error_mm``: the distance at the run's last step (NaN before the first visible
    sample), what the seed reports as the targeting error.
    """

    ROLE = "scorer"

    INPUTS = (
        PortSpec("measured_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "tracked tip, EM frame"),
        PortSpec("status", STATUS_FIELDS, "TrackerStatus", (0.0, 1.0, 6.0), "tracker status"),
        PortSpec("target", POINT_FIELDS, "Point", None, "target the robot aims at, EM"),
    )
    OUTPUTS = (PortSpec("measured_error", ("value",), "Scalar", (0.0,), "tracked error, mm"),)

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.error_mm = math.nan
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        target = np.asarray(inputs["target"], dtype=float)
        if inputs["status"][1] < 0.5 or not np.all(np.isfinite(target)):
            return {}  # not visible, or no target yet (the lung's before its registration)
        tip = np.asarray(inputs["measured_tip2em"][:3], dtype=float)
        self.error_mm = float(np.linalg.norm(tip - target))
        return {"measured_error": np.array([self.error_mm])}

    def metrics(self) -> dict[str, float]:
        return {"measured_error_mm": getattr(self, "error_mm", math.nan)}  # a run that never began
