"""Golden schedule traces of the master: exact instants, sample and hold, order, delays, events."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from twin.core.component import ComponentContext
from twin.master.scheduler import Master
from twin.runner.run import _instantiate
from twin.scenario.load import load_scenario


class ListSink:
    def __init__(self):
        self.topics: list[str] = []
        self.messages: list[tuple[str, int, dict]] = []

    def add_channel(self, topic, schema_name, schema):
        self.topics.append(topic)
        return len(self.topics) - 1

    def write(self, channel_id, log_time_ns, payload):
        self.messages.append((self.topics[channel_id], log_time_ns, json.loads(payload)))

    def on(self, topic):
        return [(t, m) for top, t, m in self.messages if top == topic]


def build(tmp_path, body: str, seed: int = 0):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(body))
    scenario = load_scenario(path, seed=seed)
    comps = {d.name: _instantiate(d, scenario.seed) for d in scenario.components}
    sink = ListSink()
    return Master(scenario, comps, sink=sink), sink


TWO_RATES = """
    name: two-rates
    duration: 60 ms
    components:
      slow: {class: "toys:AddOne", period: 25 ms}
      fast: {class: "toys:Counter", period: 4 ms}
    connections:
      - fast.count -> slow.x
"""


def test_instants_are_exact_and_inputs_sample_and_hold(tmp_path):
    master, sink = build(tmp_path, TWO_RATES)
    master.initialize(0)
    outcome = master.run(0)
    assert outcome.status == "completed"
    fast = sink.on("fast/count")
    assert [t for t, _ in fast] == list(range(0, 60_000_000, 4_000_000))
    slow = sink.on("slow/y")
    assert [t for t, _ in slow] == [0, 25_000_000, 50_000_000]
    # fast steps before slow within an instant (topological order), so slow at 0 sees count 1;
    # at 25 ms the latest count was published at 24 ms (the 7th step); at 50 ms, at 48 ms.
    assert [m["value"] for _, m in slow] == [2.0, 8.0, 14.0]


def test_delay_reads_the_value_published_at_or_before_t_minus_delay(tmp_path):
    body = TWO_RATES.replace("fast.count -> slow.x", "fast.count -> slow.x: {delay: 2 ms}")
    master, sink = build(tmp_path, body)
    master.initialize(0)
    master.run(0)
    # at 0 nothing was published at or before -2 ms: the port's initial value (0) is used;
    # at 25 ms the latest at or before 23 ms is from 20 ms (count 6); at 50 ms, from 48 ms (13)
    assert [m["value"] for _, m in sink.on("slow/y")] == [1.0, 7.0, 14.0]


def test_declaration_order_does_not_change_the_step_order(tmp_path):
    body = """
        name: reordered
        duration: 10 ms
        components:
          b: {class: "toys:AddOne", period: 5 ms}
          a: {class: "toys:AddOne", period: 5 ms}
          src: {class: "toys:Counter", period: 5 ms}
        connections:
          - a.y -> b.x
          - src.count -> a.x
    """
    master, sink = build(tmp_path, body)
    assert master.scenario.order == ("src", "a", "b")
    master.initialize(0)
    master.run(0)
    order = [topic for topic, t, _ in sink.messages if t == 0 and topic != "runner/phase"]
    assert order == ["src/count", "a/y", "b/y"]
    assert [m["value"] for _, m in sink.on("b/y")] == [3.0, 4.0]


def test_same_seed_same_trace_other_seed_other_trace(tmp_path):
    body = """
        name: rng
        duration: 20 ms
        components:
          n1: {class: "toys:Noise", period: 1 ms}
          n2: {class: "toys:Noise", period: 1 ms}
    """
    traces = []
    for seed in (5, 5, 6):
        master, sink = build(tmp_path, body, seed=seed)
        master.initialize(0)
        master.run(0)
        traces.append(sink.messages)
    assert traces[0] == traces[1]
    assert traces[0] != traces[2]
    # two components of one run draw independent streams
    by_topic = {
        name: [m["value"] for top, _, m in traces[0] if top == f"{name}/sample"]
        for name in ("n1", "n2")
    }
    assert len(by_topic["n1"]) == 20
    assert by_topic["n1"] != by_topic["n2"]


def test_phase_event_ends_the_run_and_abort_aborts(tmp_path):
    body = """
        name: events
        duration: 1 s
        components:
          src: {class: "toys:Counter", period: 10 ms}
          fin: {class: "toys:FinishAt", period: 10 ms, parameters: {threshold: 5}}
        connections:
          - src.count -> fin.x
        phases:
          - {name: approach}
          - {name: steer, until: fin.done}
    """
    body = body.replace("- {name: approach}", "- {name: approach, until: fin.done}")
    master, sink = build(tmp_path, body)
    master.initialize(0)
    outcome = master.run(0)
    # first 'done' at 40 ms (count 5) ends 'approach'; the next at 50 ms ends 'steer' and the run
    assert outcome.status == "completed"
    assert outcome.reason == "fin.done"
    assert outcome.end_ns == 50_000_000
    phases = [(t, m["phase"], m["reason"]) for t, m in sink.on("runner/phase")]
    assert phases == [(0, "approach", "start"), (40_000_000, "steer", "fin.done")]
    assert [t for t, _ in sink.on("events")] == [40_000_000, 50_000_000]

    master, sink = build(tmp_path, body.replace("threshold: 5", "threshold: 5, abort: true"))
    master.initialize(0)
    outcome = master.run(0)
    assert outcome.status == "aborted"
    assert outcome.reason == "fin: threshold crossed"
    assert sink.on("events")[-1][1]["name"] == "abort"


def test_component_context_streams_are_stable_across_processes():
    a = ComponentContext("tracker", 7).rng.normal(size=3)
    b = ComponentContext("tracker", 7).rng.normal(size=3)
    c = ComponentContext("tracker2", 7).rng.normal(size=3)
    assert a.tolist() == b.tolist()
    assert a.tolist() != c.tolist()
    # pinned: the stream depends only on (seed, sha256(name)), never on Python's hash()
    assert a[0] == pytest.approx(ComponentContext("tracker", 7).rng.normal(), abs=0)


def test_signal_condition_moves_to_the_next_phase(tmp_path):
    body = """
        name: signal-phase
        duration: 1 s
        components:
          src: {class: "toys:Counter", period: 10 ms}
        phases:
          - {name: warmup, until: "src.count >= 3"}
          - {name: work, until: "src.count > 6"}
    """
    master, sink = build(tmp_path, body)
    master.initialize(0)
    outcome = master.run(0)
    phases = [(t, m["phase"], m["reason"]) for t, m in sink.on("runner/phase")]
    assert phases == [(0, "warmup", "start"), (20_000_000, "work", "src.count >= 3")]
    assert outcome.reason == "src.count > 6" and outcome.end_ns == 60_000_000


def test_signal_condition_names_unknown_port(tmp_path):
    from twin.core.errors import ScenarioError

    body = """
        name: signal-phase
        duration: 1 s
        components:
          src: {class: "toys:Counter", period: 10 ms}
        phases:
          - {name: warmup, until: "src.nope >= 3"}
    """
    with pytest.raises(
        ScenarioError,
        match=r"line 7: 'src.nope >= 3': phase until: src has no "
        r"output 'nope' \(outputs: count\)",
    ):
        build(tmp_path, body)


def test_components_are_told_what_their_producers_start_at(tmp_path):
    body = """
        name: initial-inputs
        duration: 10 ms
        components:
          late: {class: "toys:StartsAt", period: 10 ms}
          never: {class: "toys:StartsAt", period: 10 ms}
          src: {class: "toys:Preset", period: 10 ms, parameters: {value: 41}}
          inc: {class: "toys:AddOne", period: 10 ms}
        connections:
          - src.value -> late.x
          - inc.y -> never.x
    """
    master, sink = build(tmp_path, body)
    master.initialize(0)
    master.run(0)
    # src initializes first (step order) and reports 41, which 'late' is told; inc has not
    # stepped at initialization, so 'never' is told inc.y's port initial (0)
    assert [m["value"] for _, m in sink.on("late/start")] == [41.0]
    assert [m["value"] for _, m in sink.on("never/start")] == [0.0]


def test_an_interrupt_is_recorded_at_the_instant_it_stopped(tmp_path):
    master, sink = build(tmp_path, TWO_RATES)
    master.initialize(0)

    def stop_at_40ms(t_ns):
        if t_ns >= 40_000_000:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        master.run(0, progress=stop_at_40ms, progress_every_ns=1)
    outcome = master.interrupted("interrupted (Ctrl-C)")
    assert outcome.status == "aborted" and outcome.end_ns == 40_000_000
    assert sink.on("events")[-1] == (
        40_000_000,
        {
            "stamp_ns": 40_000_000,
            "source": "master",
            "name": "abort",
            "data": {"reason": "interrupted (Ctrl-C)"},
        },
    )


FMU_LOOP = """
    name: fmu-loop
    duration: 400 ms
    components:
      src: {{class: "toys:Counter", period: 4 ms}}
      torsion: {{fmu: {fmu}, period: 4 ms, parameters: {{model: deadband}}}}
      reader: {{class: "toys:AddOne", period: 4 ms}}
    connections:
      - src.count -> torsion.base_roll_rad
      - torsion.tip_roll_rad -> reader.x: {{oracle: true}}  # a scheduling test, not a decision
"""


def _fmu_master(tmp_path, fmu, sink):
    path = tmp_path / "fmu.yaml"
    path.write_text(textwrap.dedent(FMU_LOOP.format(fmu=fmu)))
    scenario = load_scenario(path)
    comps = {d.name: _instantiate(d, scenario.seed) for d in scenario.components}
    return Master(scenario, comps, sink=sink), comps


def test_fmu_outputs_nobody_reads_keep_only_their_newest_value(tmp_path, built_fmus):
    fmu = built_fmus["torsion"].path
    unrecorded, comps = _fmu_master(tmp_path, fmu, None)
    recorded, comps_rec = _fmu_master(tmp_path, fmu, ListSink())
    try:
        for master in (unrecorded, recorded):
            master.initialize(0)
            assert master.run(0).status == "completed"
        sink = recorded.sink
        twist = unrecorded.nodes["torsion"].outputs["twist_rad"]
        # not read, not recorded: one value, the last step's (stamped t + period)
        assert twist.stamps == [400_000_000]
        last = sink.on("torsion/twist_rad")[-1]
        assert last[0] == 400_000_000 and twist.values[-1].tolist() == [last[1]["value"]]
        # read: the history its reader may still ask for, bounded
        tip = unrecorded.nodes["torsion"].outputs["tip_roll_rad"]
        assert 2 <= len(tip.stamps) <= 65
        reader = [m["value"] for _, m in sink.on("reader/y")]
        tips = [m["value"] for _, m in sink.on("torsion/tip_roll_rad")]
        # the reader at t sees the tip stamped t (published by the step at t - 4 ms)
        assert reader == [t + 1.0 for t in tips[:-1]]
        assert len(sink.on("torsion/twist_rad")) == 101  # recorded: every step and the initial
    finally:
        for c, _ in (*comps.values(), *comps_rec.values()):
            c.terminate()


def test_fmu_stamp_before_the_previous_aborts(tmp_path, built_fmus):
    from twin.core.errors import RunAborted

    master, comps = _fmu_master(tmp_path, built_fmus["torsion"].path, None)
    try:
        master.initialize(0)
        master.run(0)
        node = master.nodes["torsion"]
        values = np.zeros(2)
        with pytest.raises(RunAborted, match=r"torsion.tip_roll_rad: stamp 4000000 ns is before"):
            master._publish_flat(node, 4_000_000, values)
    finally:
        for c, _ in comps.values():
            c.terminate()
