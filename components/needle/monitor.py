"""The steer's referee: watches the true tip, applies the stopping rule, scores the steer."""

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
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

REASON_PLANE = "target reached plane"
_E_Z = np.array([0.0, 0.0, 1.0])  # the tip's axis in its own frame (read only)
REASON_MAX_INSERTION = "maximum insertion"


class SteerMonitor(Component):
    """Ends the steer by the DESIGN stopping rule and reports the targeting error.

    It watches the TRUE tip pose (not the measured one): the steer ends at the first step where
    the target is behind the tip, ``(p_target - p_tip) . z_tip <= 0`` (the tip reached the plane
    through the target normal to its axis), or where the insertion reaches ``max_insertion_mm``.
    Nothing is interpolated: the targeting error is the distance from the tip position at that
    step to the target. The monitor then raises one event ``steer_finished`` with data
    ``reason`` ("target reached plane", or "maximum insertion" when only the limit holds),
    ``targeting_error_mm`` and ``insertion_mm``; later steps raise nothing more. At 250 Hz and
    5 mm/s the tip moves 0.02 mm between steps, the bound on what the missing interpolation costs.

    The plane rule applies only once the monitor has seen the target ahead of the tip (depth > 0)
    at some step: the tip must *pass* the plane. Otherwise a target port still holding its
    initial zeros at the first instant (the tip at the origin, depth 0) would end the steer at
    once with a perfect, fake score.

    Inputs
    ------
    tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        True tip pose in the tracker frame.
    target : Point (x_mm, y_mm, z_mm)
        Target in the tracker frame, mm.
    insertion_mm : Scalar (insertion_mm,)
        Insertion setpoint from the setpoint generator, mm.

    Outputs
    -------
    progress : SteerProgress (distance_to_target_mm, depth_to_target_plane_mm)
        Distance from the tip to the target, and the target's depth along the tip axis
        (positive: still ahead), mm.

    Rate
    ----
    250 Hz (period 4 ms, set by the scenario), the plant's communication step.

    Parameters
    ----------
    max_insertion_mm : float
        Insertion at which the steer ends, mm (default 120, the setpoint generator's limit).
    """

    INPUTS = (
        PortSpec("tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true tip pose, EM frame"),
        PortSpec("target", POINT_FIELDS, "Point", None, "target point, EM frame"),
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "insertion setpoint, mm"),
    )
    OUTPUTS = (
        PortSpec(
            "progress",
            ("distance_to_target_mm", "depth_to_target_plane_mm"),
            "SteerProgress",
            None,
            "distance to the target and its depth along the tip axis, mm",
        ),
    )
    PARAMETERS = (
        ParamSpec("max_insertion_mm", 120.0, "float", "mm", "insertion limit", minimum=0.0),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self._reset()

    def _reset(self) -> None:
        self.finished = False
        self.reason = ""
        self.targeting_error_mm = float("nan")
        self.insertion_mm = float("nan")
        self.tip_mm = np.full(3, np.nan)
        self.target_was_ahead = False

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset()
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        position, quat = split_pose(np.asarray(inputs["tip2em"], dtype=float))
        target = np.asarray(inputs["target"], dtype=float)
        insertion = float(np.asarray(inputs["insertion_mm"], dtype=float).reshape(-1)[0])
        offset = target - position
        distance = math.sqrt(dot3(offset, offset))  # np.linalg.norm of a vector
        depth = dot3(offset, rotate_vector(quat, _E_Z))
        if not self.finished:
            self.insertion_mm = insertion
            self.tip_mm = position.copy()
            behind = self.target_was_ahead and depth <= 0.0
            self.target_was_ahead = self.target_was_ahead or depth > 0.0
            if behind or insertion >= self.params["max_insertion_mm"]:
                self.finished = True
                self.reason = REASON_PLANE if behind else REASON_MAX_INSERTION
                self.targeting_error_mm = distance
                self.ctx.raise_event(
                    "steer_finished",
                    reason=self.reason,
                    targeting_error_mm=distance,
                    insertion_mm=insertion,
                )
        return {"progress": [distance, depth]}

    def metrics(self) -> dict[str, float]:
        """Targeting error (NaN until the steer finished), insertion and tip at the end, mm.

        Before the steer finished, ``insertion_mm`` and the tip are the latest seen;
        ``steer_finished`` is 1.0 or 0.0.
        """
        x, y, z = self.tip_mm.tolist()
        return {
            "steer_finished": 1.0 if self.finished else 0.0,
            "targeting_error_mm": self.targeting_error_mm,
            "insertion_mm": self.insertion_mm,
            "final_tip_x_mm": x,
            "final_tip_y_mm": y,
            "final_tip_z_mm": z,
        }
