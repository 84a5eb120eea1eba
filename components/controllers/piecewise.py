"""Piece-wise sliding-mode control through a torsional deadband (seed section 2.3.3).

Instead of rotating and inserting at once, the needle inserts in pure-insertion segments of
``segment_length_mm`` (10 mm in the seed). Only between segments does the controller rotate: it
takes the sliding-mode error vector (the target in the tip frame), computes the tip roll that
points the bevel's bending direction (``-y_tip``) at the target, and turns the base so that the
tip lands there *through the deadband*, finishing with the base at the middle of the deadband so
that the tip sits at its equilibrium and the shaft releases little torsion while the next segment
inserts. The seed's needle has an asymmetric deadband ``C_l = 217 deg``, ``C_r = 29 deg``, and the
method gets under 4 mm over about 50 mm.

Deadband (backlash) model, the torsion FMU's convention (``fmus/torsion/README.md``): the twist
``base - tip`` stays in ``[-C_l, +C_r]``; a base turning right (positive) drags the tip ``C_r``
behind, one turning left drags it ``C_l`` behind::

    tip <- clamp(tip, base - C_r, base + C_l)

``none`` is ``C_l = C_r = 0`` (tip = base), ``static`` the symmetric ``C_l = C_r = deadband/2``.
The middle of the deadband is the twist ``(C_r - C_l) / 2`` (-94 deg for the seed's needle).

Moving the tip by ``delta`` (the roll that brings the target's direction in the tip's x-y plane
to ``-y``: ``delta = wrap(atan2(e_y, e_x) + pi/2)``, since rolling by ``+delta`` turns that
direction by ``-delta``) from tip ``t`` takes two base waypoints::

    delta > 0:  base -> t + delta + C_r   (push right: the tip follows once the twist is C_r)
    delta < 0:  base -> t + delta - C_l   (push left)
    then        base -> t + delta + (C_r - C_l) / 2   (back to the middle; the tip stays)

Of ``delta`` and ``delta -+ 2 pi`` the controller takes the one with less base travel (a left
push costs up to C_l + C_r = 246 deg more than a right one). The tip estimate ``t`` is the
controller's own hysteresis memory: the backlash above run on the commanded base roll history
(the setpoint generator's ``base_roll_rad``), starting at ``initial_twist_deg``. It resynchronises
by itself: after any push that moved the real tip, the real twist is at the band's edge, where the
memory puts it too; an error of the start twist only misplaces the first reorientation.

State machine (one transition per 40 Hz step unless stated)::

    idle ----(active phase)----> plan
    plan: compute delta and waypoints --------------------------> rotate   (same step)
    rotate: turn toward the waypoint, zero insertion; on it ----> next waypoint, or settle
    settle: hold still for settle_s; then, if the bevel is still off by more than
            correction_tolerance_deg and corrections are left ----> plan
            else ------------------------------------------------> insert
    insert: pure insertion at insertion_speed_mm_per_s until segment_length_mm has been
            commanded ------------------------------------------> plan   (next step)
    any:    target behind the tip (e_z <= 0) -------------------> done (zero command for ever)

The rotation toward a waypoint commands ``min(omega_max, approach_gain |remaining| / period)``
with ``approach_gain < 1``: the setpoint generator integrates a command over 6 or 7 of its 4 ms
steps per 25 ms period, so full-gain steps would overshoot, and an overshoot of a push moves the
tip past its goal for good (reversing only walks back into the band).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from components.controllers.smc import COMMAND_FIELDS
from components.rotations import POINT_FIELDS, POSE_FIELDS, POSE_IDENTITY, point_in_frame
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

DEADBAND_MODELS = ("none", "static", "asymmetric")
STATES = ("idle", "plan", "rotate", "settle", "insert", "done")


def wrap_angle(angle_rad: float) -> float:
    """The angle in ``(-pi, pi]``, rad."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def bevel_roll_error(tip2em: np.ndarray, target_em: np.ndarray) -> float:
    """Tip roll, rad in ``(-pi, pi]``, that turns the bending direction ``-y_tip`` to the target.

    The target's direction in the tip's x-y plane is at ``atan2(e_y, e_x)``; a roll of the tip by
    ``delta`` about ``+z_tip`` turns it by ``-delta`` (as in :func:`sliding_mode_command`), and
    ``-y`` is at ``-pi/2``.
    """
    e_x, e_y, _ = point_in_frame(tip2em, target_em)
    return wrap_angle(math.atan2(e_y, e_x) + 0.5 * math.pi)


@dataclass(frozen=True)
class Deadband:
    """A backlash between base and tip roll: the twist ``base - tip`` stays in
    ``[-left_rad, +right_rad]`` (module docstring)."""

    left_rad: float = 0.0
    right_rad: float = 0.0

    @classmethod
    def from_parameters(
        cls, model: str, deadband_deg: float, left_deg: float, right_deg: float
    ) -> Deadband:
        """``none``; ``static`` of full width ``deadband_deg`` (2C); ``asymmetric`` C_l, C_r."""
        if model == "none":
            return cls()
        if model == "static":
            half = math.radians(deadband_deg) / 2.0
            return cls(half, half)
        if model == "asymmetric":
            return cls(math.radians(left_deg), math.radians(right_deg))
        raise ValueError(f"Expected a deadband model in {DEADBAND_MODELS}, got {model!r}")

    @property
    def middle_twist_rad(self) -> float:
        """The twist at the middle of the band, rad."""
        return 0.5 * (self.right_rad - self.left_rad)

    def tip_after(self, tip_rad: float, base_rad: float) -> float:
        """The tip roll after the base moved (monotonically) to ``base_rad``."""
        return min(max(tip_rad, base_rad - self.right_rad), base_rad + self.left_rad)

    def waypoints(self, base_rad: float, tip_rad: float, delta_rad: float) -> list[float]:
        """Base rolls that turn the tip by ``delta_rad`` and end mid-band (module docstring).

        ``delta_rad`` and ``delta_rad -+ 2 pi`` are compared and the one with less base travel
        is planned. Consecutive equal waypoints (a band of zero width) are merged.
        """
        options = [delta_rad, delta_rad - math.copysign(2.0 * math.pi, delta_rad)]
        best: list[float] = []
        best_travel = math.inf
        for delta in options:
            plan = self._plan(tip_rad, delta)
            travel, at = 0.0, base_rad
            for point in plan:
                travel += abs(point - at)
                at = point
            if travel < best_travel - 1e-12:
                best, best_travel = plan, travel
        merged: list[float] = []
        for point in best:
            if not merged or abs(point - merged[-1]) > 1e-12:
                merged.append(point)
        return merged

    def _plan(self, tip_rad: float, delta_rad: float) -> list[float]:
        final = tip_rad + delta_rad
        middle = final + self.middle_twist_rad
        if delta_rad > 0.0:
            return [final + self.right_rad, middle]
        if delta_rad < 0.0:
            return [final - self.left_rad, middle]
        return [middle]


class PiecewiseSlidingModeController(Component):
    """Piece-wise sliding-mode controller through a torsional deadband (seed section 2.3.3).

    Pure-insertion segments, and between them a reorientation of the base that accounts for the
    deadband and ends at its middle; the state machine and the deadband model are in the module
    docstring. It keeps the deadband's state (its hysteresis memory) from the commanded base roll
    it reads back from the setpoint generator, and the segment's progress from the insertion it
    commanded. The tip pose may come from a 6DOF tracker or an estimator (5DOF EKF).

    Inputs
    ------
    tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Measured (or estimated) tip pose in the tracker frame.
    target : Point (x_mm, y_mm, z_mm)
        Target in the tracker frame, mm.
    base_roll_rad : Scalar (roll_rad,)
        The commanded cumulative base roll (``setpoint.base_roll_rad``), rad.
    enable : Scalar (enable,)
        Below 0.5 the controller commands zero and its state machine waits, e.g. outside a
        breath hold (``BreathHoldGate.steer_enable``); 1 when unconnected.

    Outputs
    -------
    command : NeedleCommand (insertion_speed_mm_per_s, rotation_speed_rad_per_s)
        Insertion speed (mm/s) and base rotation rate (rad/s); never both non-zero.

    Rate
    ----
    40 Hz (period 25 ms, set by the scenario).

    Parameters
    ----------
    segment_length_mm : float
        Length of each pure-insertion segment, mm (default 10).
    insertion_speed_mm_per_s : float
        Insertion speed within a segment, mm/s (default 5).
    rotation_speed_rad_per_s : float
        Largest base rotation rate while reorienting, rad/s (default 2 pi).
    deadband_model : str
        ``none``, ``static`` or ``asymmetric`` (default).
    deadband_deg : float
        Full width 2C of the static band, deg (default 30, the seed's solid-shaft needle).
    left_deg, right_deg : float
        C_l and C_r of the asymmetric band, deg (defaults 217 and 29, section 2.3.3).
    initial_twist_deg : float
        The twist ``base - tip`` when control starts, deg (default 0).
    roll_tolerance_deg : float
        A waypoint is reached when the commanded roll is this close, deg (default 0.2).
    approach_gain : float
        Fraction of the remaining roll commanded per period near a waypoint, in (0, 1)
        (default 0.8; above about 0.89 a 7-step period overshoots).
    settle_s : float
        Hold after a reorientation before inserting or checking, s (default 0.1).
    max_corrections : int
        Extra reorientations per segment when the measured bevel error after one still exceeds
        ``correction_tolerance_deg`` (default 1; 0 trusts the deadband model alone).
    correction_tolerance_deg : float
        Bevel error that triggers a correction, deg (default 10).
    active_phases : list of str
        Phases in which it controls (empty, the default: every phase); outside them it commands
        zero and waits.
    """

    INPUTS = (
        PortSpec("tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "measured tip pose, EM frame"),
        PortSpec("target", POINT_FIELDS, "Point", None, "target point, EM frame"),
        PortSpec("base_roll_rad", ("roll_rad",), "Scalar", None, "commanded base roll, rad"),
        PortSpec("enable", ("enable",), "Scalar", (1.0,), "below 0.5: hold still (gating)"),
    )
    OUTPUTS = (
        PortSpec(
            "command", COMMAND_FIELDS, "NeedleCommand", None, "insertion speed and rotation rate"
        ),
    )
    PARAMETERS = (
        ParamSpec("segment_length_mm", 10.0, "float", "mm", "pure-insertion segment", minimum=0),
        ParamSpec("insertion_speed_mm_per_s", 5.0, "float", "mm/s", "insertion speed", minimum=0.0),
        ParamSpec(
            "rotation_speed_rad_per_s", 2.0 * math.pi, "float", "rad/s", "rotation rate", minimum=0
        ),
        ParamSpec("deadband_model", "asymmetric", "str", "", "deadband model", DEADBAND_MODELS),
        ParamSpec("deadband_deg", 30.0, "float", "deg", "static band full width", minimum=0.0),
        ParamSpec("left_deg", 217.0, "float", "deg", "asymmetric C_l", minimum=0.0),
        ParamSpec("right_deg", 29.0, "float", "deg", "asymmetric C_r", minimum=0.0),
        ParamSpec("initial_twist_deg", 0.0, "float", "deg", "twist base - tip at the start"),
        ParamSpec("roll_tolerance_deg", 0.2, "float", "deg", "waypoint tolerance", minimum=0.0),
        ParamSpec("approach_gain", 0.8, "float", "", "share of the remaining roll per period"),
        ParamSpec("settle_s", 0.1, "float", "s", "hold after a reorientation", minimum=0.0),
        ParamSpec("max_corrections", 1, "int", "", "extra reorientations per segment", minimum=0),
        ParamSpec(
            "correction_tolerance_deg",
            10.0,
            "float",
            "deg",
            "bevel error for a correction",
            minimum=0,
        ),
        ParamSpec("active_phases", [], "names", "", "phases in which it controls"),
    )

    STATIC = ("deadband", "dt_s")
    # built from the parameters: not saved in checkpoints (twin.state)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        p = self.params
        self.deadband = Deadband.from_parameters(
            p["deadband_model"], p["deadband_deg"], p["left_deg"], p["right_deg"]
        )
        self.dt_s = period_ns / 1e9
        self._reset()

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = []
        if not 0.0 < params["approach_gain"] < 1.0:
            problems.append(
                f"approach_gain: expected a number in (0, 1), got {params['approach_gain']!r}"
            )
        if not params["segment_length_mm"] > 0.0:
            problems.append(
                "segment_length_mm: expected a number > 0 (mm), "
                f"got {params['segment_length_mm']!r}"
            )
        return problems

    def _reset(self) -> None:
        self.state = "idle"
        self.tip_estimate_rad: float | None = None
        self.waypoints: list[float] = []
        self.segment_progress_mm = 0.0
        self.settle_left_s = 0.0
        self.corrections_left = self.params["max_corrections"]
        self.segments = 0
        self.reorientations = 0
        self.corrections = 0
        self.base_travel_rad = 0.0
        self._last_base_rad: float | None = None

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset()
        return {}

    @property
    def twist_estimate_rad(self) -> float | None:
        """The hysteresis memory's twist ``base - tip``, rad (None before control starts)."""
        if self.tip_estimate_rad is None or self._last_base_rad is None:
            return None
        return self._last_base_rad - self.tip_estimate_rad

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        active = self.params["active_phases"]
        if active and self.ctx.phase not in active:
            return {"command": np.zeros(2)}
        enable = inputs.get("enable")
        if enable is not None and enable[0] < 0.5:
            # Gated (e.g. the lung is not in a breath hold): zero command, state machine frozen.
            return {"command": np.zeros(2)}
        tip2em = np.asarray(inputs["tip2em"], dtype=float)
        target = np.asarray(inputs["target"], dtype=float)
        base = float(np.asarray(inputs["base_roll_rad"], dtype=float).reshape(-1)[0])
        self._remember(base)
        if self.state == "done" or not point_in_frame(tip2em, target)[2] > 0.0:
            self.state = "done"
            return {"command": np.zeros(2)}
        if self.state == "idle":
            self.state = "plan"
        if self.state == "insert":
            return {"command": self._insert()}
        if self.state == "settle":
            self.settle_left_s -= self.dt_s
            if self.settle_left_s > 1e-9:
                return {"command": np.zeros(2)}
            error = abs(bevel_roll_error(tip2em, target))
            if self.corrections_left > 0 and error > math.radians(
                self.params["correction_tolerance_deg"]
            ):
                self.corrections_left -= 1
                self.corrections += 1
                self.state = "plan"
            else:
                self.state = "insert"
                self.segment_progress_mm = 0.0
                self.segments += 1
                return {"command": self._insert()}
        if self.state == "plan":
            self._plan(base, bevel_roll_error(tip2em, target))
        return {"command": self._rotate(base)}

    def _remember(self, base: float) -> None:
        """Run the deadband memory on the commanded base roll (monotone within a period)."""
        if self.tip_estimate_rad is None:
            self.tip_estimate_rad = base - math.radians(self.params["initial_twist_deg"])
        else:
            self.base_travel_rad += abs(base - self._last_base_rad)
        self.tip_estimate_rad = self.deadband.tip_after(self.tip_estimate_rad, base)
        self._last_base_rad = base

    def _plan(self, base: float, delta_rad: float) -> None:
        self.waypoints = self.deadband.waypoints(base, self.tip_estimate_rad, delta_rad)
        self.reorientations += 1
        self.state = "rotate"
        self.ctx.raise_event(
            "reorientation",
            segment=self.segments,
            delta_deg=math.degrees(delta_rad),
            twist_deg=math.degrees(base - self.tip_estimate_rad),
            waypoints_deg=[math.degrees(w) for w in self.waypoints],
        )

    def _rotate(self, base: float) -> np.ndarray:
        tolerance = math.radians(self.params["roll_tolerance_deg"])
        while self.waypoints and abs(self.waypoints[0] - base) <= tolerance:
            self.waypoints.pop(0)
        if not self.waypoints:
            self.state = "settle"
            self.settle_left_s = self.params["settle_s"]
            return np.zeros(2)
        remaining = self.waypoints[0] - base
        rate = min(
            self.params["rotation_speed_rad_per_s"],
            self.params["approach_gain"] * abs(remaining) / self.dt_s,
        )
        return np.array([0.0, math.copysign(rate, remaining)])

    def _insert(self) -> np.ndarray:
        left_mm = self.params["segment_length_mm"] - self.segment_progress_mm
        speed = min(self.params["insertion_speed_mm_per_s"], max(left_mm, 0.0) / self.dt_s)
        self.segment_progress_mm += speed * self.dt_s
        if self.segment_progress_mm >= self.params["segment_length_mm"] - 1e-9:
            self.state = "plan"
            self.corrections_left = self.params["max_corrections"]
        return np.array([speed, 0.0])

    def metrics(self) -> dict[str, float]:
        return {
            "segments": float(self.segments),
            "reorientations": float(self.reorientations),
            "corrections": float(self.corrections),
            "base_travel_rad": self.base_travel_rad,
        }
