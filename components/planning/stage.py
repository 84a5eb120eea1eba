"""The planner in the loop: plan in a breath hold from the actual launch pose, then hand the
controller one waypoint at a time.

Seed section 2.3.5 registers and replans in a breath hold before the needle is deployed: the
launch pose the robot actually reached differs from the planned one, so the needle stage is
planned again from it. :class:`PlanningStage` does that in the twin. While its ``plan_window``
input is high (``BreathHoldGate`` with ``plan_hold: true`` holds the lung for it) it plans once,
with :class:`~components.planning.planner.NeedlePlanner`, from the estimated tip pose (the
actual launch pose as the tracker and the observer see it) to the registered target, among the
obstacles of the scene, and raises ``plan_ready``; the gate then releases and the steer begins.

Scene. ``obstacles: vessels`` (default) places ``n_vessels`` vessels (capsules of radius
``vessel_radius_mm``) across the straight segment from the launch point to the target, as
:func:`~components.planning.anatomy.make_synthetic_lung` does for its crossing vessels: each
crosses at a random depth, perpendicular to the segment, its surface ``0 - crossing_gap_mm`` from
it, so a straight needle aimed at the target would not keep the plan's clearance (needle radius
plus margin, 1.6 mm by default) from it; none comes within ``keep_clear_mm`` of the launch point
or the target. A scene with no plan is drawn again, with one vessel fewer after every 4 such
scenes (a short or nearly straight path has no room to pass some vessels at the needle's
curvature); only a target with no plan in free space aborts the run. The number of vessels and
of scenes drawn are metrics. ``obstacles: none`` plans in free space (the single arc).

Waypoints (pure pursuit). The plan is a chain of constant-curvature arcs; the controller aims
at one point. Until the estimated tip passes the plan's last joint (the start of its last arc:
from there on the plan is one arc to the target, which aiming at the target reproduces) it is
given the point of the plan ``lookahead_mm`` of arc length beyond the plan point nearest the tip
(never moving back along the plan); then, and for a single-arc plan from the start, the
registered target itself. Aiming at the joints instead let the piece-wise controller cut the
corners into the vessels (2 of 10 seeds); pursuing the plan to its end left too little
insertion to take out the lateral error at the target (seed 1: 1.74 mm at 10 mm lookahead).
The plan is fixed in tissue: its points move with the registered target's displacement since
the plan (a translation: the breathing field is smooth over the few centimetres of a plan).

Inputs
------
plan_window : Scalar (enable,)
    Above 0.5: a hold for planning (``BreathHoldGate.plan_window``); plans on its first step.
target : Point (x_mm, y_mm, z_mm)
    The registered target, EM frame, mm.
launch2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
    The estimated tip pose (``ekf.estimated_tip2em``): the launch pose at the plan.
true_tip2em : Pose, optional
    The true tip pose, for the clearance of the path actually steered (a figure of merit only).

Outputs
-------
plan_ready : Scalar (flag,)
    1 once a plan exists (to ``BreathHoldGate.plan_ready``).
waypoint : Point (x_mm, y_mm, z_mm)
    What the controller aims at: the current joint of the plan, or the target.

Rate
----
That of the controller (25 ms).

Parameters
----------
obstacles : str
    ``vessels`` (default) or ``none``.
n_vessels : int
    Crossing vessels (default 2).
vessel_radius_mm : list of 2 floats
    Range of vessel radii, mm (default [1, 2]).
crossing_gap_mm : float
    Largest distance of a vessel's surface from the straight segment, mm (default 1.5).
keep_clear_mm : float
    No vessel within this distance of the launch point or the target, mm (default 8).
min_radius_mm : float
    The needle's radius of curvature for planning, mm (default 100, the scenario's needle).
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
    RRT iterations before a scene counts as having no plan (default 1500).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.planning.anatomy import Capsules
from components.planning.planner import (
    NeedleLimits,
    NeedlePlanner,
    PlannerConfig,
    PlanResult,
)
from components.rotations import POINT_FIELDS, POSE_FIELDS, POSE_IDENTITY
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

OBSTACLE_MODES = ("vessels", "none")
SCENES_PER_COUNT = 4
"""Scenes drawn with one number of vessels before trying one vessel fewer."""


def _perpendicular_pair(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def crossing_vessels(
    rng: np.random.Generator,
    start_mm: np.ndarray,
    target_mm: np.ndarray,
    n: int,
    radius_range_mm: Sequence[float],
    crossing_gap_mm: float,
    keep_clear_mm: float,
    length_mm: float = 40.0,
) -> Capsules:
    """``n`` straight vessels across the segment ``start -> target`` (module docstring)."""
    chord = np.asarray(target_mm, dtype=float) - np.asarray(start_mm, dtype=float)
    distance = float(np.linalg.norm(chord))
    axis = chord / distance
    u, v = _perpendicular_pair(axis)
    starts, ends, radii = [], [], []
    for _ in range(n):
        radius = float(rng.uniform(*radius_range_mm))
        lo = keep_clear_mm + radius
        hi = distance - keep_clear_mm - radius
        if hi <= lo:
            break
        depth = float(rng.uniform(lo, hi))
        side = float(rng.uniform(0.0, 2.0 * math.pi))
        offset_dir = math.cos(side) * u + math.sin(side) * v
        # the vessel runs perpendicular to both the segment and its offset direction
        run = np.cross(axis, offset_dir)
        centre = start_mm + depth * axis + (radius + rng.uniform(0.0, crossing_gap_mm)) * offset_dir
        starts.append(centre - 0.5 * length_mm * run)
        ends.append(centre + 0.5 * length_mm * run)
        radii.append(radius)
    return Capsules(
        np.array(starts).reshape(-1, 3),
        np.array(ends).reshape(-1, 3),
        np.array(radii),
        ("vessel",) * len(radii),
    )


class PlanningStage(Component):
    """Plans in a breath hold from the actual launch pose; feeds the controller waypoints."""

    INPUTS = (
        PortSpec("plan_window", ("enable",), "Scalar", None, "above 0.5: plan now"),
        PortSpec("target", POINT_FIELDS, "Point", None, "registered target, EM, mm"),
        PortSpec("launch2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "estimated tip pose"),
        PortSpec("true_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true tip (scoring only)"),
    )
    OUTPUTS = (
        PortSpec("plan_ready", ("flag",), "Scalar", None, "1 once planned"),
        PortSpec("waypoint", POINT_FIELDS, "Point", None, "the controller's target, EM, mm"),
    )
    PARAMETERS = (
        ParamSpec("obstacles", "vessels", "str", "", "scene", choices=OBSTACLE_MODES),
        ParamSpec("n_vessels", 2, "int", "", "crossing vessels", minimum=0),
        ParamSpec("vessel_radius_mm", [1.0, 2.0], "list", "mm", "vessel radius range", size=2),
        ParamSpec("crossing_gap_mm", 1.5, "float", "mm", "vessel surface to the chord", minimum=0),
        ParamSpec("keep_clear_mm", 8.0, "float", "mm", "clear of launch and target", minimum=0),
        ParamSpec("min_radius_mm", 100.0, "float", "mm", "needle radius of curvature"),
        ParamSpec("max_insertion_mm", 100.0, "float", "mm", "longest plan"),
        ParamSpec("needle_radius_mm", 0.6, "float", "mm", "needle radius", minimum=0.0),
        ParamSpec("margin_mm", 1.0, "float", "mm", "clearance margin", minimum=0.0),
        ParamSpec("follow_plan", True, "bool", "", "pursue the plan (false: the target)"),
        ParamSpec("lookahead_mm", 20.0, "float", "mm", "pursuit lookahead", minimum=0.0),
        ParamSpec("max_iterations", 1500, "int", "", "RRT iterations per scene", minimum=1),
    )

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
        self.scene = Capsules(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), ())
        self.scenes_drawn = 0
        self.search_time_s = 0.0
        self.progress_index = 0
        self.last_joint_s = 0.0
        self.target_at_plan = np.zeros(3)
        self.min_true_clearance_mm = math.inf

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = []
        lo, hi = params["vessel_radius_mm"]
        if not 0.0 < lo <= hi:
            problems.append(
                f"vessel_radius_mm: expected 0 < low <= high, got {params['vessel_radius_mm']!r}"
            )
        for key in ("min_radius_mm", "max_insertion_mm"):
            if not params[key] > 0.0:
                problems.append(f"{key}: expected a number > 0 (mm), got {params[key]!r}")
        return problems

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        target = np.asarray(inputs["target"], dtype=float)
        if self.result is None and float(inputs["plan_window"][0]) >= 0.5:
            self._plan(np.asarray(inputs["launch2em"], dtype=float), target)
            if self.result is None:
                return {}
        if self.result is None:
            return {"plan_ready": [0.0], "waypoint": target}
        if len(self.scene):
            true_tip = np.asarray(inputs["true_tip2em"], dtype=float)[:3]
            clearance = float(self.scene.signed_distance(true_tip)) - self.limits.needle_radius_mm
            self.min_true_clearance_mm = min(self.min_true_clearance_mm, clearance)
        return {"plan_ready": [1.0], "waypoint": self._waypoint(inputs, target)}

    def _plan(self, launch2em: np.ndarray, target: np.ndarray) -> None:
        p = self.params
        rng = self.ctx.rng
        empty = Capsules(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), ())
        n_vessels = p["n_vessels"] if p["obstacles"] == "vessels" else 0
        while True:
            self.scenes_drawn += 1
            if n_vessels > 0:
                scene = crossing_vessels(
                    rng,
                    launch2em[:3],
                    target,
                    n_vessels,
                    p["vessel_radius_mm"],
                    p["crossing_gap_mm"],
                    p["keep_clear_mm"],
                )
            else:
                scene = empty
            planner = NeedlePlanner(
                scene.signed_distance,
                self.limits,
                PlannerConfig(max_iterations=p["max_iterations"]),
            )
            result = planner.plan(launch2em, target, rng)
            self.search_time_s += result.planning_time_s
            if result.success or n_vessels == 0:
                break
            if self.scenes_drawn % SCENES_PER_COUNT == 0:
                n_vessels -= 1
        if not result.success or result.trajectory is None:
            self.ctx.abort(
                f"no plan from the launch pose to the target "
                f"({np.round(target, 2).tolist()} mm, EM) even without vessels: {result.reason}"
            )
            return
        self.result = result
        self.scene = scene
        trajectory = result.trajectory
        self.target_at_plan = target.copy()
        self.last_joint_s = trajectory.length_mm - trajectory.segments[-1].length_mm
        self.ctx.raise_event(
            "planned",
            method=result.method,
            arcs=len(trajectory.segments),
            length_mm=trajectory.length_mm,
            min_clearance_mm=trajectory.min_clearance_mm,
            max_curvature_per_mm=trajectory.max_curvature_per_mm,
            vessels=len(scene),
            scenes=self.scenes_drawn,
        )

    def _waypoint(self, inputs: Mapping[str, np.ndarray], target: np.ndarray) -> np.ndarray:
        assert self.result is not None and self.result.trajectory is not None
        if not self.params["follow_plan"]:
            return target
        trajectory = self.result.trajectory
        shift = target - self.target_at_plan
        tip = np.asarray(inputs["launch2em"], dtype=float)[:3] - shift
        positions = trajectory.positions_mm
        ahead = positions[self.progress_index :]
        nearest = self.progress_index + int(np.argmin(np.linalg.norm(ahead - tip, axis=1)))
        self.progress_index = nearest
        progress_s = trajectory.arc_length_mm[nearest]
        goal_s = progress_s + self.params["lookahead_mm"]
        if progress_s >= self.last_joint_s or goal_s >= trajectory.length_mm:
            return target
        index = int(np.searchsorted(trajectory.arc_length_mm, goal_s))
        return positions[index] + shift

    def scene_shapes(self, frame: str) -> list[Any]:
        """The plan and its vessels for 3D views (:mod:`twin.recording.foxglove`), EM frame, mm,
        once
        planned (nothing before); ``frame`` is the view's scene frame (the tracker's, ``em``)."""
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
        ``search_time_s`` that of every scene drawn (those without a plan included); wall times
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
            "scenes_drawn": float(self.scenes_drawn),
            "search_time_s": self.search_time_s,
        }
        if math.isfinite(self.min_true_clearance_mm):
            out["steered_min_clearance_mm"] = self.min_true_clearance_mm
        return out
