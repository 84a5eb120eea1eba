"""The steer's referee when the target comes from a registration: the error in two frames."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from components.needle.monitor import SteerMonitor
from components.rotations import POINT_FIELDS, POSE_FIELDS, POSE_IDENTITY
from twin.core.component import PortSpec


class TwoFrameTargetingMonitor(SteerMonitor):
    """Ends the steer by SteerMonitor's rule and scores it against both targets.

    The rule is :class:`~components.needle.monitor.SteerMonitor`'s, applied to the TRUE tip and
    the REGISTERED target (the one the controller aims at): the steer ends at the first step
    where, having once been ahead, the registered target is behind the tip
    (``(p_target - p_tip) . z_tip <= 0``), or where the insertion reaches ``max_insertion_mm``.
    It then raises ``steer_finished`` once (data ``reason``, ``targeting_error_mm``,
    ``insertion_mm``).

    Two errors at that step:

    - tracker frame, ``targeting_error_mm`` = ``targeting_error_tracker_mm``: true tip to the
      registered target, what the seed measures (the tracker sees the tip and the planned target
      in EM; the registration's own error is invisible to it);
    - CT frame, ``targeting_error_ct_mm``: true tip to the target's true position (the anatomy),
      registration error included; it differs from the tracker-frame one by at most the TRE.

    Inputs
    ------
    tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        True tip pose, EM frame.
    target_registered : Point (x_mm, y_mm, z_mm)
        Target mapped to EM by the estimated registration, mm.
    target_true : Point (x_mm, y_mm, z_mm)
        Target's true position in EM, mm.
    insertion_mm : Scalar (insertion_mm,)
        Needle insertion, mm.

    Outputs
    -------
    progress : SteerProgress (distance_to_target_mm, depth_to_target_plane_mm)
        Distance to the registered target and its depth along the tip axis, mm.

    Rate
    ----
    250 Hz (period 4 ms, set by the scenario).

    Parameters
    ----------
    max_insertion_mm : float
        Insertion at which the steer ends, mm (default 120).
    """

    INPUTS = (
        PortSpec("tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true tip pose, EM frame"),
        PortSpec("target_registered", POINT_FIELDS, "Point", None, "registered target, EM"),
        PortSpec("target_true", POINT_FIELDS, "Point", None, "true target, EM"),
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "needle insertion, mm"),
    )

    def _reset(self) -> None:
        super()._reset()
        self.targeting_error_ct_mm = float("nan")

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        was_finished = self.finished
        out = super().step(t_ns, {**inputs, "target": inputs["target_registered"]})
        if self.finished and not was_finished:
            true = np.asarray(inputs["target_true"], dtype=float)
            self.targeting_error_ct_mm = float(np.linalg.norm(true - self.tip_mm))
        return out

    def metrics(self) -> dict[str, float]:
        """Both targeting errors (NaN until the steer finished), inserted length, mm."""
        return {
            "steer_finished": 1.0 if self.finished else 0.0,
            "targeting_error_mm": self.targeting_error_mm,
            "targeting_error_tracker_mm": self.targeting_error_mm,
            "targeting_error_ct_mm": self.targeting_error_ct_mm,
            "trajectory_length_mm": self.insertion_mm,
        }
