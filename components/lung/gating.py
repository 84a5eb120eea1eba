"""Breath-hold gating of the steer (seed section 2.3.5): steer only while the lung is held.

In the seed's in vivo trials the ventilator held the lung at the end of an inspiration; during
each hold the controller executed one 10 mm segment and corrected the tip orientation through the
torsional deadband, then paused with zero input while the observer kept receiving measurements;
the hold was released, the animal breathed two cycles ("demarcated by 1 inspiratory peak", Fig.
2.23), and the next hold began. The ventilator leaks after about 10 s of hold, and one 10 s hold
sufficed for one segment.

State machine (codes on ``gate_state``; each entry raises an event named after the state)::

    idle (0) --(first step in an active phase)----------------------> breathe
    breathe (1): breath_hold 0, steer_enable 0; count the lung's inspiration starts (phase
                 entering 1); after `initial_breathe_cycles` (first time) or `breathe_cycles`
                 (after a release) of them ----------------------------> hold_request
    hold_request (2): breath_hold 1; the lung holds at the end of the current or next
                 inspiration; when it reports phase 2 (plateau) -----> steer
                 (no plateau within max_request_s: abort, wiring or ventilator fault)
    steer (3):   breath_hold 1, steer_enable 1: the controller may run ONE segment; when the
                 segment is done (see below) -------------------------> pause
    pause (4):   breath_hold 1, steer_enable 0 (zero input; the tracker and the observer keep
                 running) for pause_s -----------------------------> release
    release (5): breath_hold 0; when the lung leaves phase 2 --------> breathe
    done (6):    breath_hold 0, steer_enable 0 for ever: the steer_finished input rose, or the
                 run left the active phases after having entered them
    free (7):    gating off: breath_hold 0 and steer_enable 1 always (steering through the
                 breathing, for comparison); entered at the first step, or, with plan_hold,
                 when the plan hold is released (the registration and the plan are made in a
                 breath hold either way)
    plan (8):    with plan_hold, the first hold: breath_hold 1, steer_enable 0, plan_window 1
                 (register and replan before deployment, seed section 2.3.5); when the
                 plan_ready input rises, plan_min_s after entry at the earliest --> release
                 (hold_limit and hold_lost as in steer; the next hold plans again)

    steer, pause: the hold lasted max_hold_s (counted from the plateau)  -> event hold_limit,
                  then release (on_max_hold: release) or abort the run (on_max_hold: abort)
    steer, pause: the lung left phase 2 by itself (a ventilator ending the hold) -> event
                  hold_lost, then release

With ``breathe_cycles`` 2 the next hold request goes out at the start of the second inspiration
after the release, so the lung holds at the end of that inspiration: expiration, inspiration
(the one free peak), expiration, inspiration, hold - two breathing cycles between holds.

A segment is done, with ``segment_source``

- ``insertion`` (default): when the insertion setpoint (``setpoint.insertion_mm``) has advanced
  ``segment_length_mm`` (less ``segment_tolerance_mm``, for the sample-and-hold of a 40 Hz
  command on the 250 Hz link) past the previous segment's nominal end; the first segment starts
  at the insertion of the first steer window. With the piece-wise controller (plan, rotate,
  settle, insert) a window then holds "reorient, insert": the seed's "insert, correct, pause"
  shifted by half a cycle, the reorientation done at the start of the next hold at the same held
  volume. A window cut short by max_hold_s leaves the segment's end where it was: the next window
  finishes it.
- ``count``: when the ``segments_done`` input (a controller's count of completed segments,
  correction included) exceeds its value at the end of the previous segment.

Each event's data holds ``segment`` (segments done), ``insertion_mm``, ``lung_phase`` and, where
it applies, ``hold_s`` (since the plateau) or ``cycles`` (counted in the breathe state).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

STATES = ("idle", "breathe", "hold_request", "steer", "pause", "release", "done", "free", "plan")
STATE_CODES = {state: code for code, state in enumerate(STATES)}
"""``gate_state`` value of each state."""

LUNG_EXPIRATION, LUNG_INSPIRATION, LUNG_HOLD = 0, 1, 2
"""The lung FMU's ``phase`` output codes."""

SEGMENT_SOURCES = ("insertion", "count")
ON_MAX_HOLD = ("release", "abort")


def _seconds_to_ns(seconds: float) -> int:
    return round(seconds * 1e9)


class BreathHoldGate(Component):
    """Breath-hold gating of the steer, seed section 2.3.5 (state machine in the module doc).

    Inputs
    ------
    lung_phase : Scalar (phase,)
        The lung FMU's ``phase``: 0 expiration, 1 inspiration, 2 breath hold.
    insertion_mm : Scalar (insertion_mm,)
        Insertion setpoint (``setpoint.insertion_mm``), mm; segment progress with
        ``segment_source: insertion``.
    segments_done : Scalar (count,)
        Completed segments reported by the controller; used with ``segment_source: count``.
    plan_ready : Scalar (flag,)
        With ``plan_hold``: the plan hold ends when it rises (``PlanningStage.plan_ready``);
        unconnected it is 1 and the plan hold is a plain hold.
    steer_finished : Scalar (flag,)
        >= 0.5 ends the protocol (state done, hold released); unconnected it stays 0.

    Outputs
    -------
    breath_hold : Scalar (breath_hold,)
        Breath-hold request to the lung FMU, 0 or 1.
    steer_enable : Scalar (enable,)
        1 while the controller may steer, else 0 (zero input).
    gate_state : Scalar (code,)
        The state's code (:data:`STATE_CODES`).
    plan_window : Scalar (enable,)
        1 in the plan state (to ``PlanningStage.plan_window``,
        ``RegistrationMeasurements.register``), and in the free state (gating off without a plan
        hold: register and plan at once).

    Rate
    ----
    250 Hz (4 ms, the lung FMU's step) or 40 Hz (25 ms); timers count whole periods of it.

    Parameters
    ----------
    gating : bool
        True (default) runs the protocol; False passes steer_enable = 1 and holds only for the
        plan (with ``plan_hold``).
    segment_source : str
        ``insertion`` (default) or ``count``: how the end of a segment is detected.
    segment_length_mm : float
        Insertion per steer window, mm (default 10, the seed's segment).
    segment_tolerance_mm : float
        The segment is done this much short of its nominal end, mm (default 0.05).
    pause_s : float
        Zero-input pause after a segment, before the release, s (default 1).
    breathe_cycles : int
        Breathing cycles between a release and the next hold (default 2, the seed's).
    initial_breathe_cycles : int
        Breathing cycles before the first hold (default 0: request the first hold at once).
    max_hold_s : float
        Longest hold, counted from the plateau, s (default 20, the seed's longest holds).
    on_max_hold : str
        ``release`` (default: event hold_limit, then release) or ``abort`` (end the run).
    max_request_s : float
        Longest wait for the lung to reach a hold after a request, or to leave it after a
        release; longer aborts the run (default 15 s, several breaths at 15 per minute).
    plan_hold : bool
        Make the first hold the plan hold (state plan): register and replan before deployment
        (default false).
    plan_min_s : float
        Shortest plan hold, s: the time the procedure takes to localize the fiducials and
        replan, which the twin's computation does not take (default 0).
    active_phases : list of str
        Phases in which the protocol runs (empty, the default: every phase); before them the
        gate idles (no hold, steer_enable 0), after them it is done.
    """

    INPUTS = (
        PortSpec("lung_phase", ("phase",), "Scalar", None, "lung phase: 0 exp, 1 insp, 2 hold"),
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "insertion setpoint, mm"),
        PortSpec("segments_done", ("count",), "Scalar", None, "segments completed (count mode)"),
        PortSpec("steer_finished", ("flag",), "Scalar", None, ">= 0.5: the steer is finished"),
        PortSpec("plan_ready", ("flag",), "Scalar", (1.0,), ">= 0.5: the plan exists (plan_hold)"),
    )
    OUTPUTS = (
        PortSpec("breath_hold", ("breath_hold",), "Scalar", None, "breath-hold request, 0/1"),
        PortSpec("steer_enable", ("enable",), "Scalar", None, "1 while steering is allowed"),
        PortSpec("gate_state", ("code",), "Scalar", None, "gate state code"),
        PortSpec("plan_window", ("enable",), "Scalar", None, "1 while holding for the plan"),
    )
    PARAMETERS = (
        ParamSpec("gating", True, "bool", "", "run the breath-hold protocol"),
        ParamSpec(
            "segment_source", "insertion", "str", "", "segment end detection", SEGMENT_SOURCES
        ),
        ParamSpec("segment_length_mm", 10.0, "float", "mm", "insertion per window", minimum=0.0),
        ParamSpec(
            "segment_tolerance_mm", 0.05, "float", "mm", "segment done this short", minimum=0.0
        ),
        ParamSpec("pause_s", 1.0, "float", "s", "zero-input pause before release", minimum=0.0),
        ParamSpec("breathe_cycles", 2, "int", "", "cycles between holds", minimum=0),
        ParamSpec("initial_breathe_cycles", 0, "int", "", "cycles before 1st hold", minimum=0),
        ParamSpec("max_hold_s", 20.0, "float", "s", "longest hold from the plateau", minimum=0.0),
        ParamSpec("on_max_hold", "release", "str", "", "at max_hold_s", ON_MAX_HOLD),
        ParamSpec("max_request_s", 15.0, "float", "s", "longest wait for the lung", minimum=0.0),
        ParamSpec("active_phases", [], "names", "", "phases in which the protocol runs"),
        ParamSpec("plan_hold", False, "bool", "", "first hold registers and replans"),
        ParamSpec("plan_min_s", 0.0, "float", "s", "shortest plan hold", minimum=0.0),
    )

    STATIC = ("pause_ns", "max_hold_ns", "max_request_ns", "plan_min_ns")
    # built from the parameters: not saved in checkpoints (twin.state)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        p = self.params
        self.pause_ns = _seconds_to_ns(p["pause_s"])
        self.max_hold_ns = _seconds_to_ns(p["max_hold_s"])
        self.max_request_ns = _seconds_to_ns(p["max_request_s"])
        self.plan_min_ns = _seconds_to_ns(p["plan_min_s"])
        self._reset()

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = []
        if params["segment_source"] == "insertion" and not (
            params["segment_tolerance_mm"] < params["segment_length_mm"]
        ):
            problems.append(
                "segment_tolerance_mm: expected less than segment_length_mm "
                f"({params['segment_length_mm']!r}), got {params['segment_tolerance_mm']!r}"
            )
        return problems

    def _reset(self) -> None:
        self.state = "idle"
        self.entered_ns = 0
        self.hold_started_ns: int | None = None
        self.cycles = 0
        self.cycles_needed = self.params["initial_breathe_cycles"]
        self.segments = 0
        self.segment_end_mm: float | None = None
        self.count_at_segment_start: float | None = None
        self.holds = 0
        self.planned = False
        self.hold_limits = 0
        self.holds_lost = 0
        self.longest_hold_ns = 0
        self._last_lung_phase: int | None = None
        self._lung_phase = LUNG_EXPIRATION
        self._insertion_mm = 0.0

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset()
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        self._lung_phase = int(round(float(inputs["lung_phase"][0])))
        self._insertion_mm = float(inputs["insertion_mm"][0])
        inspiration_started = (
            self._lung_phase == LUNG_INSPIRATION and self._last_lung_phase != LUNG_INSPIRATION
        )
        self._last_lung_phase = self._lung_phase
        gating, plan_hold = self.params["gating"], self.params["plan_hold"]
        if not gating and (not plan_hold or self.planned and self.state != "release"):
            if self.state != "free":
                self._enter("free", t_ns)
            return self._outputs()
        active = self.params["active_phases"]
        if active and self.ctx.phase not in active:
            if self.state not in ("idle", "done"):
                self._enter("done", t_ns, reason="phase ended")
            return self._outputs()
        if self.state != "done" and float(inputs["steer_finished"][0]) >= 0.5:
            self._enter("done", t_ns, reason="steer finished")
            return self._outputs()
        if self.state == "idle":
            self._enter("breathe", t_ns)
        if self.state == "breathe":
            if inspiration_started:
                self.cycles += 1
            if self.cycles >= self.cycles_needed:
                self._enter("hold_request", t_ns)
        if self.state == "hold_request":
            self._hold_request(t_ns)
        elif self.state in ("steer", "pause", "plan"):
            self._holding(t_ns, inputs)
        elif self.state == "release":
            if self._lung_phase != LUNG_HOLD and not gating:
                self._enter("free", t_ns)
            elif self._lung_phase != LUNG_HOLD:
                self.cycles = 0
                self.cycles_needed = self.params["breathe_cycles"]
                self._enter("breathe", t_ns)
            elif t_ns - self.entered_ns >= self.max_request_ns:
                self._abort(
                    t_ns,
                    f"{self.name}: expected the lung to leave its hold within "
                    f"{self.params['max_request_s']:g} s of the release, it did not",
                )
        return self._outputs()

    def _hold_request(self, t_ns: int) -> None:
        if self._lung_phase == LUNG_HOLD:
            self.hold_started_ns = t_ns
            self.holds += 1
            planning = self.params["plan_hold"] and not self.planned
            self._enter("plan" if planning else "steer", t_ns, hold_s=0.0)
        elif t_ns - self.entered_ns >= self.max_request_ns:
            self._abort(
                t_ns,
                f"{self.name}: expected the lung to reach a breath hold (phase 2) within "
                f"{self.params['max_request_s']:g} s of the request, got phase {self._lung_phase}",
            )

    def _holding(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> None:
        assert self.hold_started_ns is not None
        hold_ns = t_ns - self.hold_started_ns
        self.longest_hold_ns = max(self.longest_hold_ns, hold_ns)
        if self._lung_phase != LUNG_HOLD:
            self.holds_lost += 1
            self._event("hold_lost", hold_s=hold_ns / 1e9)
            self._enter("release", t_ns, hold_s=hold_ns / 1e9)
            return
        if hold_ns >= self.max_hold_ns:
            self.hold_limits += 1
            self._event("hold_limit", hold_s=hold_ns / 1e9, max_hold_s=self.params["max_hold_s"])
            if self.params["on_max_hold"] == "abort":
                self._abort(
                    t_ns,
                    f"{self.name}: breath hold lasted {hold_ns / 1e9:g} s, longer than "
                    f"max_hold_s {self.params['max_hold_s']:g} s",
                )
                return
            self._enter("release", t_ns, hold_s=hold_ns / 1e9)
            return
        if self.state == "plan":
            planned_long_enough = t_ns - self.entered_ns >= self.plan_min_ns
            if planned_long_enough and float(inputs["plan_ready"][0]) >= 0.5:
                self.planned = True
                self._enter("release", t_ns, hold_s=hold_ns / 1e9)
        elif self.state == "steer":
            if self._segment_done(inputs):
                self.segments += 1
                self._enter("pause", t_ns, hold_s=hold_ns / 1e9)
        elif t_ns - self.entered_ns >= self.pause_ns:
            self._enter("release", t_ns, hold_s=hold_ns / 1e9)

    def _segment_done(self, inputs: Mapping[str, np.ndarray]) -> bool:
        if self.params["segment_source"] == "count":
            count = float(inputs["segments_done"][0])
            if self.count_at_segment_start is None:
                self.count_at_segment_start = count
            if count > self.count_at_segment_start + 0.5:
                self.count_at_segment_start = count
                return True
            return False
        length = self.params["segment_length_mm"]
        if self.segment_end_mm is None:
            self.segment_end_mm = self._insertion_mm + length
        if self._insertion_mm >= self.segment_end_mm - self.params["segment_tolerance_mm"]:
            self.segment_end_mm += length
            return True
        return False

    def _abort(self, t_ns: int, reason: str) -> None:
        """Abort the run; stepped on regardless (alone, in a test), the gate is done."""
        self.ctx.abort(reason)
        self._enter("done", t_ns, reason=reason)

    def _enter(self, state: str, t_ns: int, **data: Any) -> None:
        self.state = state
        self.entered_ns = t_ns
        if state == "breathe":
            data["cycles_needed"] = self.cycles_needed
        self._event(state, **data)

    def _event(self, name: str, **data: Any) -> None:
        self.ctx.raise_event(
            name,
            segment=self.segments,
            insertion_mm=self._insertion_mm,
            lung_phase=self._lung_phase,
            **data,
        )

    def _outputs(self) -> dict[str, list[float]]:
        hold = self.state in ("hold_request", "steer", "pause", "plan")
        enable = self.state in ("steer", "free")
        return {
            "breath_hold": [1.0 if hold else 0.0],
            "steer_enable": [1.0 if enable else 0.0],
            "gate_state": [float(STATE_CODES[self.state])],
            "plan_window": [1.0 if self.state in ("plan", "free") else 0.0],
        }

    def metrics(self) -> dict[str, float]:
        return {
            "holds": float(self.holds),
            "breath_holds": float(self.holds),  # holds entered (plateau reached); headline metric
            "segments": float(self.segments),
            "hold_limits": float(self.hold_limits),
            "holds_lost": float(self.holds_lost),
            "longest_hold_s": self.longest_hold_ns / 1e9,
        }
