"""The planner in the loop: plan in a breath hold from the actual launch pose, then hand the
controller one waypoint at a time.

Seed section 2.3.5 registers and replans in a breath hold before the needle is deployed: the
launch pose the robot actually reached differs from the planned one, so the needle stage is
planned again from it. :class:`PlanningStage` does that in the twin. While its ``plan_window``
input is high (``BreathHoldGate`` with ``plan_hold: true`` holds the lung for it) it plans once,
with :class:`~components.planning.planner.NeedlePlanner`, from the estimated tip pose (the
actual launch pose as the tracker and the observer see it) to the registered target, among the
vessels the system knows (the CT's vessels mapped into EM by the registration,
``RegistrationFit.vessels_registered``), and raises ``plan_ready``; the gate then releases and
the steer begins. It reads no truth: the true vessels, which breathe and which the
registration's error displaces, are scored by ``ClearanceMonitor``. A search without a plan is
tried again (``plan_attempts``), then the run aborts naming the target.

Waypoints (pure pursuit). The plan is a chain of constant-curvature arcs; the controller aims
at one point. Until the estimated tip passes the plan's last joint (the start of its last arc:
from there on the plan is one arc to the target, which aiming at the target reproduces) it is
given the point of the plan ``lookahead_mm`` of arc length beyond the plan point nearest the tip
(never moving back along the plan); then, and for a single-arc plan from the start, the
registered target itself. Aiming at the joints instead let the piece-wise controller cut the
corners into the vessels (2 of 10 seeds); pursuing the plan to its end left too little
insertion to take out the lateral error at the target (seed 1: 1.74 mm at 10 mm lookahead).
The plan is fixed in the EM frame, as the registered target is: the breath holds bring the
tissue back near the registration's state, and what they do not is the procedure's error.

Inputs
------
plan_window : Scalar (enable,)
    Above 0.5: a hold for planning (``BreathHoldGate.plan_window``); plans on its first step.
target : Point (x_mm, y_mm, z_mm)
    The registered target, EM frame, mm.
launch2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
    The estimated tip pose (``ekf.estimated_tip2em``): the launch pose at the plan.
vessels : Vessels (components.planning.vessels.VESSEL_FIELDS), optional
    The vessels the system knows, EM frame (unconnected: none, the plan is the single arc).

Outputs
-------
plan_ready : Scalar (flag,)
    1 once a plan exists (to ``BreathHoldGate.plan_ready``).
waypoint : Point (x_mm, y_mm, z_mm)
    What the controller aims at: the pursuit point of the plan, or the target.

Rate
----
That of the controller (25 ms).

Parameters
----------
min_radius_mm : float
    The needle's radius of curvature for planning, mm (default 100; the scenario takes the
    calibrated one).
max_insertion_mm : float
    Longest plan, mm (default 100).
needle_radius_mm, margin_mm : float
    Clearance the plan keeps: needle radius plus margin, mm (defaults 0.6 and 1).
follow_plan : bool
    Hand the controller the pursuit point (default true); false: always the target.
lookahead_mm : float
    Arc length from the tip's nearest plan point to the pursuit point, mm (default 20: two
    segments of the piece-wise controller; at 10 the tip reached the last joint with a lateral
    error the last arc could not take out, seed 1: 1.99 mm against 0.13 mm).
max_iterations : int
    RRT iterations per search (default 1500).
plan_attempts : int
    Searches before the run aborts (default 4).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.planning.planner import (
    NeedleLimits,
    NeedlePlanner,
    PlannerConfig,
    PlanResult,
)
from components.planning.vessels import EMPTY, NO_VESSELS, VESSEL_FIELDS, vessels_from_vector
from components.rotations import POINT_FIELDS, POSE_FIELDS, POSE_IDENTITY
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec


class PlanningStage(Component):
    """Plans in a breath hold from the actual launch pose; feeds the controller waypoints."""

    INPUTS = (
        PortSpec("plan_window", ("enable",), "Scalar", None, "above 0.5: plan now"),
        PortSpec(
            "target",
            POINT_FIELDS,
            "Point",
            None,
            "registered target, EM, mm (NaN: not registered yet)",
            nan_means_unknown=True,
        ),
        PortSpec("launch2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "estimated tip pose"),
        PortSpec(
            "vessels",
            VESSEL_FIELDS,
            "Vessels",
            NO_VESSELS,
            "known vessels, EM, mm",
            nan_means_unknown=True,
        ),
    )
    OUTPUTS = (
        PortSpec("plan_ready", ("flag",), "Scalar", None, "1 once planned"),
        PortSpec(
            "waypoint",
            POINT_FIELDS,
            "Point",
            None,
            "the controller's target, EM, mm (NaN: no plan yet)",
            nan_means_unknown=True,
        ),
    )
    PARAMETERS = (
        ParamSpec("min_radius_mm", 100.0, "float", "mm", "needle radius of curvature"),
        ParamSpec("max_insertion_mm", 100.0, "float", "mm", "longest plan"),
        ParamSpec("needle_radius_mm", 0.6, "float", "mm", "needle radius", minimum=0.0),
        ParamSpec("margin_mm", 1.0, "float", "mm", "clearance margin", minimum=0.0),
        ParamSpec("follow_plan", True, "bool", "", "pursue the plan (false: the target)"),
        ParamSpec("lookahead_mm", 20.0, "float", "mm", "pursuit lookahead", minimum=0.0),
        ParamSpec("max_iterations", 1500, "int", "", "RRT iterations per search", minimum=1),
        ParamSpec("plan_attempts", 4, "int", "", "searches before aborting", minimum=1),
    )

    STATIC = ("limits",)
    # built from the parameters: not saved in checkpoints (twin.state)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        p = self.params
        self.limits = NeedleLimits(
            min_radius_mm=p["min_radius_mm"],
            max_insertion_mm=p["max_insertion_mm"],
            needle_radius_mm=p["needle_radius_mm"],
            margin_mm=p["margin_mm"],
        )
        self.result: PlanResult | None = None
        self.scene = EMPTY
        self.attempts = 0
        self.search_time_s = 0.0
        self.progress_index = 0
        self.last_joint_s = 0.0

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = []
        for key in ("min_radius_mm", "max_insertion_mm"):
            if not params[key] > 0.0:
                problems.append(f"{key}: expected a number > 0 (mm), got {params[key]!r}")
        return problems

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        target = np.asarray(inputs["target"], dtype=float)
        if self.result is None and float(inputs["plan_window"][0]) >= 0.5:
            scene = vessels_from_vector(inputs["vessels"])
            self._plan(np.asarray(inputs["launch2em"], dtype=float), target, scene)
            if self.result is None:
                return {}
        if self.result is None:
            return {"plan_ready": [0.0], "waypoint": target}
        return {"plan_ready": [1.0], "waypoint": self._waypoint(inputs, target)}

    def _plan(self, launch2em: np.ndarray, target: np.ndarray, scene: Any) -> None:
        p = self.params
        rng = self.ctx.rng
        planner = NeedlePlanner(
            scene.signed_distance, self.limits, PlannerConfig(max_iterations=p["max_iterations"])
        )
        while True:
            self.attempts += 1
            result = planner.plan(launch2em, target, rng)
            self.search_time_s += result.planning_time_s
            if result.success or self.attempts >= p["plan_attempts"]:
                break
        if not result.success or result.trajectory is None:
            self.ctx.abort(
                f"no plan from the launch pose to the target ({np.round(target, 2).tolist()} mm, "
                f"EM) among {len(scene)} vessels in {self.attempts} searches: {result.reason}"
            )
            return
        self.result = result
        self.scene = scene
        trajectory = result.trajectory
        self.last_joint_s = trajectory.length_mm - trajectory.segments[-1].length_mm
        self.ctx.raise_event(
            "planned",
            method=result.method,
            arcs=len(trajectory.segments),
            length_mm=trajectory.length_mm,
            min_clearance_mm=trajectory.min_clearance_mm,
            max_curvature_per_mm=trajectory.max_curvature_per_mm,
            vessels=len(scene),
            attempts=self.attempts,
        )

    def _waypoint(self, inputs: Mapping[str, np.ndarray], target: np.ndarray) -> np.ndarray:
        assert self.result is not None and self.result.trajectory is not None
        if not self.params["follow_plan"]:
            return target
        trajectory = self.result.trajectory
        tip = np.asarray(inputs["launch2em"], dtype=float)[:3]
        positions = trajectory.positions_mm
        ahead = positions[self.progress_index :]
        nearest = self.progress_index + int(np.argmin(np.linalg.norm(ahead - tip, axis=1)))
        self.progress_index = nearest
        progress_s = trajectory.arc_length_mm[nearest]
        goal_s = progress_s + self.params["lookahead_mm"]
        if progress_s >= self.last_joint_s or goal_s >= trajectory.length_mm:
            return target
        index = int(np.searchsorted(trajectory.arc_length_mm, goal_s))
        return positions[index]

    def scene_shapes(self, frame: str) -> list[Any]:
        """The plan and the vessels it avoided (as the system knows them) for 3D views
        (:mod:`twin.recording.foxglove`), EM frame, mm, once planned (nothing before);
        ``frame`` is the view's scene frame (the tracker's, ``em``)."""
        if self.result is None or self.result.trajectory is None:
            return []
        from twin.recording.foxglove import Lines

        shapes: list[Any] = [
            Lines("plan", frame, self.result.trajectory.positions_mm.tolist(), (0.1, 0.8, 0.3, 1.0))
        ]
        for i, (a, b, r) in enumerate(
            zip(self.scene.starts, self.scene.ends, self.scene.radii, strict=True)
        ):
            shapes.append(
                Lines(f"vessel-{i}", frame, [a.tolist(), b.tolist()], (0.8, 0.1, 0.1, 0.7), 2 * r)
            )
        return shapes

    def metrics(self) -> dict[str, float]:
        """Plan figures. ``planning_time_s`` is the wall time of the query that found the plan,
        ``search_time_s`` that of every search (those without a plan included); wall times
        are measured, never recorded as messages."""
        if self.result is None or self.result.trajectory is None:
            return {"planned": 0.0}
        trajectory = self.result.trajectory
        out = {
            "planned": 1.0,
            "planning_time_s": self.result.planning_time_s,
            "plan_arcs": float(len(trajectory.segments)),
            "plan_length_mm": trajectory.length_mm,
            "plan_min_clearance_mm": trajectory.min_clearance_mm,
            "vessels": float(len(self.scene)),
            "plan_attempts": float(self.attempts),
            "search_time_s": self.search_time_s,
        }
        return out
