"""Breath-hold gate: the seed's section 2.3.5 protocol against a toy ventilator."""

import numpy as np
import pytest

from components.lung.gating import STATE_CODES, BreathHoldGate
from twin.core.component import ABORT_EVENT, ComponentContext
from twin.core.errors import ScenarioError

PERIOD_NS = 4_000_000
DT_S = PERIOD_NS / 1e9


class ToyLung:
    """15 breaths/min, I:E 1:2; a hold request makes the end of the current or next inspiration
    a hold that lasts while the request stays; a release starts an expiration at once (as the
    lung FMU's model description says)."""

    def __init__(self, cycle_s=4.0, ends_hold_after_s=None):
        self.inspiration_s = cycle_s / 3.0
        self.expiration_s = cycle_s - self.inspiration_s
        self.phase = 0
        self.time_in_phase_s = 0.0
        self.ends_hold_after_s = ends_hold_after_s
        self.self_released = False

    def step(self, breath_hold):
        self.time_in_phase_s += DT_S
        if self.phase == 2:
            ended = (
                self.ends_hold_after_s is not None
                and self.time_in_phase_s >= self.ends_hold_after_s
            )
            if breath_hold < 0.5 or ended:
                self.self_released = self.self_released or (ended and breath_hold >= 0.5)
                self._go(0)
        elif self.phase == 1 and self.time_in_phase_s >= self.inspiration_s:
            self._go(2 if breath_hold >= 0.5 and not self.self_released else 0)
        elif self.phase == 0 and self.time_in_phase_s >= self.expiration_s:
            self.self_released = False
            self._go(1)
        return self.phase

    def _go(self, phase):
        self.phase = phase
        self.time_in_phase_s = 0.0


def make(phases=("",), **params):
    ctx = ComponentContext("gate", 0)
    ctx.phase = phases[0]
    gate = BreathHoldGate("gate", PERIOD_NS, params, ctx)
    gate.initialize(0)
    return gate


def simulate(
    gate,
    seconds,
    lung=None,
    speed_mm_per_s=5.0,
    count_every_s=None,
    finish_at_s=None,
    plan_ready_at_s=None,
):
    """Step gate, toy lung and a toy controller that inserts while enabled; return the trace
    (one row per step: lung phase, breath_hold, steer_enable, gate_state, insertion) and the
    events as (time s, name, data)."""
    lung = lung or ToyLung()
    insertion = 0.0
    count = 0.0
    enabled_s = 0.0
    breath_hold = 0.0
    rows, events = [], []
    for k in range(round(seconds / DT_S)):
        phase = lung.step(breath_hold)
        finished = 1.0 if finish_at_s is not None and k * DT_S >= finish_at_s else 0.0
        ready = 1.0 if plan_ready_at_s is None or k * DT_S >= plan_ready_at_s else 0.0
        out = gate.step(
            k * PERIOD_NS,
            {
                "lung_phase": np.array([float(phase)]),
                "insertion_mm": np.array([insertion]),
                "segments_done": np.array([count]),
                "steer_finished": np.array([finished]),
                "plan_ready": np.array([ready]),
            },
        )
        breath_hold = out["breath_hold"][0]
        enable = out["steer_enable"][0]
        rows.append(
            (phase, breath_hold, enable, out["gate_state"][0], insertion, out["plan_window"][0])
        )
        events += [(k * DT_S, name, data) for name, data in gate.ctx.drain_events()]
        if enable:
            insertion += speed_mm_per_s * DT_S
            enabled_s += DT_S
            if count_every_s is not None and enabled_s >= count_every_s - 1e-9:
                count += 1.0
                enabled_s = 0.0
    return np.array(rows), events


def names(events):
    return [name for _, name, _ in events]


def test_runs_hold_steer_pause_release_breathe_with_an_event_at_each_transition():
    gate = make()
    trace, events = simulate(gate, 40.0)
    cycle = ["hold_request", "steer", "pause", "release", "breathe"]
    assert names(events)[:11] == ["breathe", *cycle, *cycle]
    for _, _, data in events:
        assert {"segment", "insertion_mm", "lung_phase"} <= set(data)
    steers = [data for _, name, data in events if name == "steer"]
    assert [d["segment"] for d in steers[:3]] == [0, 1, 2]
    assert [d["insertion_mm"] for d in steers[:3]] == pytest.approx([0.0, 10.0, 20.0], abs=0.05)
    assert gate.metrics()["segments"] >= 3


def test_steers_only_inside_a_lung_hold_and_holds_only_when_requested():
    trace, _ = simulate(make(), 40.0)
    phase, hold, enable, state = trace[:, 0], trace[:, 1], trace[:, 2], trace[:, 3]
    assert np.all(phase[enable == 1.0] == 2)
    assert np.all(state[enable == 1.0] == STATE_CODES["steer"])
    # the lung answers a request within one step, so every hold step follows a request
    assert np.all(hold[np.flatnonzero(phase == 2) - 1] == 1.0)
    assert np.all(hold[state == STATE_CODES["breathe"]] == 0.0)


def test_each_steer_window_inserts_one_segment_then_pauses_with_zero_input():
    gate = make(pause_s=0.5)
    trace, events = simulate(gate, 40.0)
    pauses = [t for t, name, _ in events if name == "pause"]
    releases = [t for t, name, _ in events if name == "release"]
    assert len(pauses) >= 3
    for t_pause, t_release in zip(pauses, releases, strict=False):
        assert t_release - t_pause == pytest.approx(0.5, abs=DT_S / 2)
    in_pause = trace[:, 3] == STATE_CODES["pause"]
    assert np.all(trace[in_pause, 1] == 1.0)
    assert np.all(trace[in_pause, 2] == 0.0)
    assert np.all(trace[in_pause, 0] == 2)
    inserted = [d["insertion_mm"] for _, name, d in events if name == "pause"]
    assert np.diff(inserted) == pytest.approx(np.full(len(inserted) - 1, 10.0), abs=0.05)


def test_two_breathing_cycles_are_counted_between_holds():
    trace, events = simulate(make(), 40.0)
    phase = trace[:, 0]
    inspiration_starts = np.flatnonzero((phase[1:] == 1) & (phase[:-1] != 1)) + 1
    times = {name: [t for t, n, _ in events if n == name] for name in ("release", "steer")}
    assert len(times["release"]) >= 3
    for t_release in times["release"]:
        t_next = min((t for t in times["steer"] if t > t_release), default=None)
        if t_next is None:
            continue
        k0, k1 = round(t_release / DT_S), round(t_next / DT_S)
        assert np.count_nonzero((inspiration_starts > k0) & (inspiration_starts <= k1)) == 2
    breathes = [d for _, name, d in events if name == "breathe"]
    assert breathes[0]["cycles_needed"] == 0
    assert all(d["cycles_needed"] == 2 for d in breathes[1:])


def test_breathe_cycles_and_initial_cycles_are_parameters():
    trace, events = simulate(make(breathe_cycles=1, initial_breathe_cycles=2), 30.0)
    phase = trace[:, 0]
    starts = np.flatnonzero((phase[1:] == 1) & (phase[:-1] != 1)) + 1
    t_first_request = next(t for t, name, _ in events if name == "hold_request")
    assert np.count_nonzero(starts <= round(t_first_request / DT_S)) == 2


def test_gating_off_steers_always_and_never_holds():
    gate = make(gating=False)
    trace, events = simulate(gate, 20.0)
    assert np.all(trace[:, 2] == 1.0)
    assert np.all(trace[:, 1] == 0.0)
    assert np.all(trace[:, 3] == STATE_CODES["free"])
    assert names(events) == ["free"]
    assert not np.any(trace[:, 0] == 2)


def test_a_hold_longer_than_max_hold_is_released_with_an_event():
    gate = make(max_hold_s=3.0)
    trace, events = simulate(gate, 30.0, speed_mm_per_s=2.0)
    assert names(events)[:5] == ["breathe", "hold_request", "steer", "hold_limit", "release"]
    t_steer, t_limit = (t for t, name, _ in events[2:4])
    assert t_limit - t_steer == pytest.approx(3.0, abs=DT_S / 2)
    limit = events[3][2]
    assert limit["hold_s"] == pytest.approx(3.0)
    assert limit["segment"] == 0
    assert gate.metrics()["hold_limits"] >= 1
    # the cut segment (6 mm in 3 s) is finished in the next window: the first pause at 10 mm
    pauses = [d["insertion_mm"] for _, name, d in events if name == "pause"]
    assert pauses[0] == pytest.approx(10.0, abs=0.05)
    assert np.all(trace[:, 0][trace[:, 2] == 1.0] == 2)


def test_max_hold_can_abort_the_run():
    gate = make(max_hold_s=3.0, on_max_hold="abort")
    trace, events = simulate(gate, 10.0, speed_mm_per_s=1.0)
    aborts = [d for _, name, d in events if name == ABORT_EVENT]
    assert "hold_limit" in names(events)
    assert len(aborts) == 1
    assert "longer than max_hold_s 3 s" in aborts[0]["reason"]
    assert names(events)[-2:] == [ABORT_EVENT, "done"]
    assert trace[-1, 1] == 0.0


def test_a_hold_the_ventilator_ends_by_itself_is_released():
    gate = make()
    _, events = simulate(gate, 12.0, lung=ToyLung(ends_hold_after_s=0.5))
    assert names(events)[:5] == ["breathe", "hold_request", "steer", "hold_lost", "release"]
    assert gate.metrics()["holds_lost"] >= 1


def test_no_plateau_within_max_request_aborts():
    class StuckLung(ToyLung):
        def step(self, breath_hold):
            return 0

    _, events = simulate(make(max_request_s=2.0), 3.0, lung=StuckLung())
    aborts = [d["reason"] for _, name, d in events if name == ABORT_EVENT]
    assert aborts == [
        "gate: expected the lung to reach a breath hold (phase 2) within 2 s of the request, "
        "got phase 0"
    ]


def test_count_mode_ends_a_window_when_the_controller_reports_a_segment():
    gate = make(segment_source="count")
    _, events = simulate(gate, 30.0, count_every_s=0.7)
    t_steers = [t for t, name, _ in events if name == "steer"]
    t_pauses = [t for t, name, _ in events if name == "pause"]
    assert len(t_pauses) >= 3
    for t_steer, t_pause in zip(t_steers, t_pauses, strict=False):
        assert t_pause - t_steer == pytest.approx(0.7, abs=2 * DT_S)


def test_steer_finished_releases_and_ends_the_protocol():
    gate = make()
    trace, events = simulate(gate, 20.0, finish_at_s=1.0)
    done = [d for _, name, d in events if name == "done"]
    assert done[0]["reason"] == "steer finished"
    after = trace[round(1.0 / DT_S) :]
    assert np.all(after[:, 1:3] == 0.0)
    assert np.all(after[:, 3] == STATE_CODES["done"])
    assert names(events)[-1] == "done"


def test_idles_outside_the_active_phases_and_is_done_after_them():
    gate = make(phases=("homing",), active_phases=["steer"])
    trace, events = simulate(gate, 1.0)
    assert events == []
    assert np.all(trace[:, 3] == STATE_CODES["idle"])
    assert np.all(trace[:, 1:3] == 0.0)
    gate.ctx.phase = "steer"
    _, events = simulate(gate, 1.0)
    assert names(events)[:2] == ["breathe", "hold_request"]
    gate.ctx.phase = "withdraw"
    trace, events = simulate(gate, 0.1)
    assert names(events) == ["done"]
    assert events[0][2]["reason"] == "phase ended"
    assert np.all(trace[:, 1:3] == 0.0)


def test_tolerance_must_be_shorter_than_the_segment():
    with pytest.raises(ScenarioError, match="segment_tolerance_mm: expected less than"):
        make(segment_length_mm=0.01, segment_tolerance_mm=0.05)


def test_plan_hold_comes_first_and_ends_when_the_plan_is_ready():
    gate = make(plan_hold=True)
    trace, events = simulate(gate, 40.0, plan_ready_at_s=2.0)
    cycle = ["hold_request", "steer", "pause", "release", "breathe"]
    assert names(events)[:10] == ["breathe", "hold_request", "plan", "release", "breathe", *cycle]
    t_plan = next(t for t, name, _ in events if name == "plan")
    t_release = next(t for t, name, _ in events if name == "release")
    # released at the step after the plan became ready (or after the plan state was entered)
    assert t_release == pytest.approx(max(t_plan, 2.0) + DT_S, abs=DT_S / 2)
    phase, hold, enable, state, window = (
        trace[:, 0],
        trace[:, 1],
        trace[:, 2],
        trace[:, 3],
        trace[:, 5],
    )
    planning = state == STATE_CODES["plan"]
    assert planning.any()
    # the plan hold is a hold with zero input, and the only time plan_window is high
    assert np.all(hold[planning] == 1.0) and np.all(enable[planning] == 0.0)
    assert np.all(phase[planning] == 2)
    np.testing.assert_array_equal(window == 1.0, planning)
    # no insertion before the plan: the first steer window starts at 0 mm
    steers = [d for _, name, d in events if name == "steer"]
    assert steers[0]["insertion_mm"] == pytest.approx(0.0)
    # the plan hold counts as a breath hold
    assert gate.metrics()["breath_holds"] == names(events).count("plan") + len(steers)


def test_the_plan_hold_lasts_at_least_plan_min_s():
    gate = make(plan_hold=True, plan_min_s=3.0)
    _, events = simulate(gate, 20.0, plan_ready_at_s=0.0)
    t_plan = next(t for t, name, _ in events if name == "plan")
    t_release = next(t for t, name, _ in events if name == "release")
    assert t_release - t_plan == pytest.approx(3.0, abs=DT_S)


def test_a_plan_that_never_comes_is_held_at_most_max_hold_then_tried_again():
    gate = make(plan_hold=True, max_hold_s=3.0)
    _, events = simulate(gate, 30.0, plan_ready_at_s=1e9)
    assert "steer" not in names(events)
    assert names(events).count("plan") >= 2
    assert "hold_limit" in names(events)


def test_without_gating_the_plan_is_still_made_in_a_hold_then_it_steers_through_breathing():
    """The registration is made in a breath hold either way: gating off drops only the holds of
    the steer, not the plan hold."""
    gate = make(gating=False, plan_hold=True)
    trace, events = simulate(gate, 20.0, plan_ready_at_s=2.0)
    assert names(events)[:4] == ["breathe", "hold_request", "plan", "release"]
    assert names(events)[4] == "free" and "steer" not in names(events)
    state, enable, window = trace[:, 3], trace[:, 2], trace[:, 5]
    planning = state == STATE_CODES["plan"]
    assert planning.any() and np.all(trace[planning, 0] == 2)
    free = state == STATE_CODES["free"]
    assert np.all(enable[free] == 1.0) and np.all(enable[~free] == 0.0)
    assert np.all(trace[free, 1] == 0.0)  # no hold once free
    assert np.all(window[planning] == 1.0)


def test_without_gating_or_plan_hold_it_steers_at_once():
    gate = make(gating=False)
    trace, _ = simulate(gate, 1.0)
    assert np.all(trace[:, 2] == 1.0) and np.all(trace[:, 5] == 1.0)
