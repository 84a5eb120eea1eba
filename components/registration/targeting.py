"""The steer's referee when the target comes from a registration: the error in two frames."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from components.needle.monitor import SteerMonitor
from components.rotations import POINT_FIELDS, POSE_FIELDS, POSE_IDENTITY, rotate_vector
from twin.core.component import PortSpec


class TwoFrameTargetingMonitor(SteerMonitor):
    """Scores the steer in two frames when the system stops it (a scorer, as SteerMonitor).

    At the first step where ``stop`` is 1 (the system's stop rule, on its estimated tip and
    the registered target), the TRUE tip is scored against both targets:

    - tracker frame, ``targeting_error_mm`` = ``targeting_error_tracker_mm``: true tip to the
      registered target, what the seed measures (the tracker sees the tip and the planned target
      in EM; the registration's own error is invisible to it), and ``stop_depth_mm`` along the
      true tip axis (positive: stopped before that target's plane);
    - CT frame, ``targeting_error_ct_mm``: true tip to the target's true position (the anatomy
      now: registration error and the tissue's motion since the registration included), and
      ``stop_depth_ct_mm``; ``registration_offset_mm`` is the distance between the two targets
      then.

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
    stop : Scalar (flag,)
        The stop rule's ``stop``.

    Outputs
    -------
    progress : SteerProgress (distance_to_target_mm, depth_to_target_plane_mm)
        Distance to the registered target and its depth along the true tip axis, mm.

    Rate
    ----
    250 Hz (period 4 ms, set by the scenario).
    """

    INPUTS = (
        PortSpec("tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true tip pose, EM frame"),
        PortSpec("target_registered", POINT_FIELDS, "Point", None, "registered target, EM"),
        PortSpec("target_true", POINT_FIELDS, "Point", None, "true target, EM"),
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "needle insertion, mm"),
        PortSpec("stop", ("flag",), "Scalar", (0.0,), "the stop rule's stop flag"),
    )

    def _reset(self) -> None:
        super()._reset()
        self.targeting_error_ct_mm = float("nan")
        self.stop_depth_ct_mm = float("nan")
        self.registration_offset_mm = float("nan")

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        return super().step(t_ns, {**inputs, "target": inputs["target_registered"]})

    def on_stop(
        self, inputs: Mapping[str, np.ndarray], position: np.ndarray, quat: np.ndarray
    ) -> None:
        true = np.asarray(inputs["target_true"], dtype=float)
        registered = np.asarray(inputs["target_registered"], dtype=float)
        self.targeting_error_ct_mm = float(np.linalg.norm(true - position))
        self.stop_depth_ct_mm = float(
            (true - position) @ rotate_vector(quat, np.array([0, 0, 1.0]))
        )
        self.registration_offset_mm = float(np.linalg.norm(true - registered))

    def metrics(self) -> dict[str, float]:
        """Both targeting errors and stop depths (NaN until the steer stopped), inserted length."""
        return {
            "steer_finished": 1.0 if self.finished else 0.0,
            "targeting_error_mm": self.targeting_error_mm,
            "targeting_error_tracker_mm": self.targeting_error_mm,
            "targeting_error_ct_mm": self.targeting_error_ct_mm,
            "stop_depth_mm": self.stop_depth_mm,
            "stop_depth_ct_mm": self.stop_depth_ct_mm,
            "registration_offset_mm": self.registration_offset_mm,
            "trajectory_length_mm": self.insertion_mm,
        }
