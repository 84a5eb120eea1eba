"""The steer's stop rule, on what the system knows: its own tip estimate and its own target."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.rotations import POINT_FIELDS, POSE_FIELDS, POSE_IDENTITY, rotate_vector, split_pose
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

REASON_PLANE = "estimated tip reached the target plane"
REASON_MAX_INSERTION = "maximum insertion"


class StopRule(Component):
    """Ends the steer when the ESTIMATED tip passes the plane of the target the system aims at.

    DESIGN's stopping rule, decided by the robot: the tip pose is the one the system believes
    (a 6DOF measurement, or an estimator's output), the target is the one it knows (a target
    set in the tracker frame, or the registered one), never the truth. Between two estimates
    (40 Hz) the rule dead-reckons along the estimated axis with the insertion commanded since
    the estimate: ``depth = (p_target - p_tip) . z_tip - (insertion - insertion_at_estimate)``,
    so that it decides at the setpoint rate (4 ms) and the stop does not wait up to 25 ms
    (0.125 mm at 5 mm/s) for the next estimate. A new estimate is one whose value changed.

    The steer ends at the first step where, having once been positive, the depth is <= 0 with
    the estimated tip within ``near_mm`` of the target, or where the commanded insertion reaches
    ``max_insertion_mm``. The distance gate keeps an estimate whose axis is not known yet (a
    finite-difference axis over a chord of noise at the first millimetres) from ending the steer
    at its start: far from the target the plane means nothing; the rule then raises
    ``steer_finished`` once (data ``reason``, ``insertion_mm``, ``estimated_depth_mm``) and
    holds ``stop`` at 1. The scenario ends the steer phase on that event; the monitor scores
    the true tip at that instant. While ``enable`` is below 0.5 (outside a breath hold) nothing
    is decided: the needle is not inserted then and the tissue moves the tip.

    Inputs
    ------
    tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The tip as the system estimates it, EM frame.
    target : Point (x_mm, y_mm, z_mm)
        The target the system aims at, EM frame, mm.
    insertion_mm : Scalar (insertion_mm,)
        Commanded cumulative insertion (the setpoint generator's), mm.
    enable : Scalar (enable,), optional
        Below 0.5 the rule waits (1 when unconnected).

    Outputs
    -------
    stop : Scalar (flag,)
        1 from the step the steer ended on, else 0.
    estimated_depth_mm : Scalar (depth_mm,)
        The target's depth along the estimated axis, dead-reckoned, mm (positive: ahead).

    Rate
    ----
    250 Hz (4 ms, the setpoint generator's), set by the scenario.

    Parameters
    ----------
    max_insertion_mm : float
        Commanded insertion at which the steer ends, mm (default 120).
    dead_reckoning : bool
        Advance the depth by the insertion commanded since the estimate (default true).
    near_mm : float
        The plane rule applies only with the estimated tip this close to the target, mm
        (default 10).
    """

    INPUTS = (
        PortSpec("tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "estimated tip pose, EM frame"),
        PortSpec(
            "target",
            POINT_FIELDS,
            "Point",
            None,
            "the system's target, EM frame, mm (NaN: not known yet)",
            nan_means_unknown=True,
        ),
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "commanded insertion, mm"),
        PortSpec("enable", ("enable",), "Scalar", (1.0,), "below 0.5: wait"),
    )
    OUTPUTS = (
        PortSpec("stop", ("flag",), "Scalar", None, "1 once the steer ended"),
        PortSpec(
            "estimated_depth_mm",
            ("depth_mm",),
            "Scalar",
            None,
            "target depth along the estimated axis, mm (NaN: no target yet)",
            nan_means_unknown=True,
        ),
    )
    PARAMETERS = (
        ParamSpec("max_insertion_mm", 120.0, "float", "mm", "insertion limit", minimum=0.0),
        ParamSpec(
            "dead_reckoning", True, "bool", "", "advance by the insertion since the estimate"
        ),
        ParamSpec("near_mm", 10.0, "float", "mm", "plane rule only this close", minimum=0.0),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self._reset()

    def _reset(self) -> None:
        self.stopped = False
        self.reason = ""
        self.target_was_ahead = False
        self._estimate: np.ndarray | None = None
        self._insertion_at_estimate = 0.0
        self.insertion_mm = float("nan")
        self.depth_mm = float("nan")

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset()
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        tip2em = np.asarray(inputs["tip2em"], dtype=float)
        target = np.asarray(inputs["target"], dtype=float)
        insertion = float(np.asarray(inputs["insertion_mm"], dtype=float).reshape(-1)[0])
        if self._estimate is None or not np.array_equal(tip2em, self._estimate):
            self._estimate = tip2em.copy()
            self._insertion_at_estimate = insertion
        position, quat = split_pose(tip2em)
        near = bool(np.linalg.norm(target - position) <= self.params["near_mm"])
        depth = float((target - position) @ rotate_vector(quat, np.array([0.0, 0.0, 1.0])))
        if self.params["dead_reckoning"]:
            depth -= insertion - self._insertion_at_estimate
        enabled = float(np.asarray(inputs["enable"]).reshape(-1)[0]) >= 0.5
        if not self.stopped and enabled:
            self.insertion_mm = insertion
            self.depth_mm = depth
            behind = self.target_was_ahead and depth <= 0.0 and near
            self.target_was_ahead = self.target_was_ahead or depth > 0.0
            if behind or insertion >= self.params["max_insertion_mm"]:
                self.stopped = True
                self.reason = REASON_PLANE if behind else REASON_MAX_INSERTION
                self.ctx.raise_event(
                    "steer_finished",
                    reason=self.reason,
                    insertion_mm=insertion,
                    estimated_depth_mm=depth,
                )
        return {"stop": [1.0 if self.stopped else 0.0], "estimated_depth_mm": [depth]}

    def metrics(self) -> dict[str, float]:
        """Whether the steer ended, the commanded insertion and the estimated depth then."""
        return {
            "stopped": 1.0 if self.stopped else 0.0,
            "stopped_on_plane": 1.0 if self.reason == REASON_PLANE else 0.0,
            "stop_insertion_mm": self.insertion_mm,
            "estimated_depth_at_stop_mm": self.depth_mm,
        }
