"""The steer's referee: watches the true tip and scores it when the system stops the steer."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.rotations import (
    POINT_FIELDS,
    POSE_FIELDS,
    POSE_IDENTITY,
    dot3,
    rotate_vector,
    split_pose,
)
from twin.core.component import Component, ComponentContext, PortSpec

_E_Z = np.array([0.0, 0.0, 1.0])  # the tip's axis in its own frame (read only)


class SteerMonitor(Component):
    """Scores the steer: the true tip against the target at the instant the steer stops.

    A scorer (it reads the truth, :mod:`twin.core.truth`): it decides nothing. The steer is ended by
    the system's own stop rule (:class:`~components.needle.stop.StopRule`, on the estimated
    tip), whose ``stop`` output the monitor reads; at the first step where ``stop`` is 1 it
    takes the TRUE tip and scores:

    - ``targeting_error_mm``: the distance from the true tip to the target;
    - ``stop_depth_mm``: the target's depth along the true tip axis, ``(p_target - p_tip) .
      z_tip``: positive, the steer stopped before the target plane; negative, after it.

    Nothing is interpolated: at 250 Hz and 5 mm/s the tip moves 0.02 mm between steps. Until
    the stop (or when the steer never stops) the errors are NaN.

    Inputs
    ------
    tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        True tip pose in the tracker frame.
    target : Point (x_mm, y_mm, z_mm)
        Target in the tracker frame, mm.
    insertion_mm : Scalar (insertion_mm,)
        Needle insertion, mm (reported).
    stop : Scalar (flag,), optional
        The stop rule's ``stop``: the steer ended (0 when unconnected: nothing is scored).

    Outputs
    -------
    progress : SteerProgress (distance_to_target_mm, depth_to_target_plane_mm)
        Distance from the true tip to the target, and the target's depth along the true tip
        axis (positive: still ahead), mm. Truth, like everything a scorer outputs.

    Rate
    ----
    250 Hz (period 4 ms, set by the scenario), the plant's communication step: the stop rule's.
    """

    ROLE = "scorer"
    INPUTS = (
        PortSpec("tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true tip pose, EM frame"),
        PortSpec("target", POINT_FIELDS, "Point", None, "target point, EM frame"),
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "needle insertion, mm"),
        PortSpec("stop", ("flag",), "Scalar", (0.0,), "the stop rule's stop flag"),
    )
    OUTPUTS = (
        PortSpec(
            "progress",
            ("distance_to_target_mm", "depth_to_target_plane_mm"),
            "SteerProgress",
            None,
            "distance to the target and its depth along the tip axis, mm (NaN: no target yet)",
            nan_means_unknown=True,
        ),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self._reset()

    def _reset(self) -> None:
        self.finished = False
        self.targeting_error_mm = float("nan")
        self.stop_depth_mm = float("nan")
        self.insertion_mm = float("nan")
        self.tip_mm = np.full(3, np.nan)

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset()
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        position, quat = split_pose(np.asarray(inputs["tip2em"], dtype=float))
        target = np.asarray(inputs["target"], dtype=float)
        offset = target - position
        distance = math.sqrt(dot3(offset, offset))  # np.linalg.norm of a vector
        depth = dot3(offset, rotate_vector(quat, _E_Z))
        if not self.finished:
            self.insertion_mm = float(np.asarray(inputs["insertion_mm"]).reshape(-1)[0])
            self.tip_mm = position.copy()
            if float(np.asarray(inputs["stop"]).reshape(-1)[0]) >= 0.5:
                self.finished = True
                self.targeting_error_mm = distance
                self.stop_depth_mm = depth
                self.on_stop(inputs, position, quat)
        return {"progress": [distance, depth]}

    def on_stop(
        self, inputs: Mapping[str, np.ndarray], position: np.ndarray, quat: np.ndarray
    ) -> None:
        """Further scores at the stop (subclasses)."""

    def metrics(self) -> dict[str, float]:
        """Targeting error and stop depth (NaN until the steer stopped), insertion and tip then.

        Before the stop, ``insertion_mm`` and the tip are the latest seen; ``steer_finished``
        is 1.0 or 0.0.
        """
        x, y, z = self.tip_mm.tolist()
        return {
            "steer_finished": 1.0 if self.finished else 0.0,
            "targeting_error_mm": self.targeting_error_mm,
            "stop_depth_mm": self.stop_depth_mm,
            "insertion_mm": self.insertion_mm,
            "final_tip_x_mm": x,
            "final_tip_y_mm": y,
            "final_tip_z_mm": z,
        }
