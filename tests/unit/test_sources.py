"""Per-component sources and real-time mode: validation with lines, replay, pacing, deadlines."""

from __future__ import annotations

import textwrap

import pytest

from twin.core.errors import ScenarioError
from twin.hardware.realtime import Pacer, RealtimeSpec
from twin.hardware.sources import SOURCES_METADATA
from twin.master.scheduler import Master
from twin.recording.reader import open_recording
from twin.runner.run import Runner, RunOptions, _instantiate
from twin.scenario.load import load_scenario

TOY = """\
name: toy
duration: 100 ms
seed: 3
components:
  src: {class: "toys:Noise", period: 4 ms}
  inc: {class: "toys:AddOne", period: 25 ms}
connections:
  - src.sample -> inc.x
"""


def write(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def problems(path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    return [(p.line, p.message) for p in info.value.problems]


def test_every_source_problem_is_reported_with_its_line(tmp_path):
    text = TOY.replace(
        'src: {class: "toys:Noise", period: 4 ms}',
        'src: {class: "toys:Noise", period: 4 ms, source: sim}',
    ).replace(
        'inc: {class: "toys:AddOne", period: 25 ms}',
        'inc: {class: "toys:AddOne", period: 25 ms, source: hardware}\n'
        '  rep: {class: "toys:Counter", period: 4 ms, source: replay}\n'
        '  fmu: {class: "toys:Counter", period: 4 ms, source: fmu}',
    )
    found = problems(write(tmp_path, text + "realtime: {factor: 0, policy: fast}\n"))
    assert found == [
        (5, "src.source: expected one of fmu, class, remote, hardware, replay, got 'sim'"),
        (
            6,
            "inc: source hardware needs 'hardware: {adapter: package.module:Class}' (the "
            "simulated component names no HARDWARE_ADAPTER)",
        ),
        (7, "rep: source replay needs 'replay: {path: run.mcap}'"),
        (8, "fmu: source fmu needs 'fmu:', got 'class:'"),
        (11, "realtime.factor: expected a number in [0.001, 1000], got 0"),
        (11, "realtime.policy: expected one of best_effort, hard_limit, got 'fast'"),
    ]


def test_hardware_needs_real_time_and_an_adapter_that_fits(tmp_path):
    text = textwrap.dedent(
        """\
        name: hw
        duration: 100 ms
        components:
          needle: {class: "toys:Counter", period: 4 ms}
          tracker:
            class: components.tracking:AuroraTracker
            source: hardware
            hardware: {emulate: yes}
            period: 25 ms
        realtime: false
        """
    )
    assert problems(write(tmp_path, text)) == [
        (10, "realtime: false, but tracker: source hardware runs in real time only"),
    ]
    bogus = text.replace("{emulate: yes}", "{emulate: yes, bogus: 1}")
    assert problems(write(tmp_path, bogus)) == [
        (8, "tracker.hardware: unknown key 'bogus' (expected: adapter, emulate, settings)"),
    ]


def test_hardware_turns_real_time_on_and_remote_becomes_a_service(tmp_path):
    text = textwrap.dedent(
        """\
        name: hw
        duration: 100 ms
        components:
          tracker:
            class: components.tracking:AuroraTracker
            source: hardware
            period: 25 ms
          inc: {class: "toys:AddOne", period: 25 ms, source: remote}
          robot: {class: "toys:Counter", period: 4 ms,
                  hardware: {adapter: components.hardware.aurora:AuroraAdapter}}
        """
    )
    scenario = load_scenario(write(tmp_path, text))
    tracker = scenario.component("tracker")
    assert tracker.origin.adapter == "components.hardware.aurora:AuroraAdapter"
    assert [p.name for p in tracker.interface.outputs] == ["measured_tip2em", "axis", "status"]
    assert scenario.component("inc").host == "service"
    # a hardware: block alone is the one-line swap
    assert scenario.component("robot").origin.origin == "hardware"
    assert scenario.realtime == RealtimeSpec(hard=("tracker", "inc", "robot"), auto=True)


def test_replay_reproduces_the_recorded_track_and_what_it_drives(tmp_path):
    original = Runner(load_scenario(write(tmp_path, TOY)), RunOptions(out_dir=tmp_path)).run()
    replayed_text = TOY.replace(
        'src: {class: "toys:Noise", period: 4 ms}',
        f'src: {{class: "toys:Noise", period: 4 ms, source: replay, '
        f"replay: {{path: {original.mcap}}}}}",
    )
    scenario = load_scenario(write(tmp_path, replayed_text, "replay.yaml"))
    out = tmp_path / "again"
    replayed = Runner(scenario, RunOptions(out_dir=out)).run()
    first, second = open_recording(original.mcap), open_recording(replayed.mcap)
    assert list(second.messages()) == list(first.messages())
    assert len(list(first.messages(["inc/y"]))) == 4
    assert second.metadata[SOURCES_METADATA]["src"] == f"replay: {original.mcap}"
    assert first.metadata[SOURCES_METADATA]["src"] == "class: toys:Noise"
    assert replayed.metrics["src.replayed_samples"] == 25.0


def test_replay_of_a_topic_the_recording_lacks_is_refused(tmp_path):
    original = Runner(load_scenario(write(tmp_path, TOY)), RunOptions(out_dir=tmp_path)).run()
    text = TOY.replace(
        'inc: {class: "toys:AddOne", period: 25 ms}',
        f'inc: {{class: "toys:AddOne", period: 25 ms, source: replay, '
        f"replay: {{path: {original.mcap}, topics: {{y: nothing/here}}}}}}",
    )
    assert problems(write(tmp_path, text, "bad.yaml")) == [
        (6, f"inc.replay: {original.mcap.split('/')[-1]} holds none of the topics y (nothing/here)")
    ]


class FakeClock:
    """A wall clock that moves only when slept or when a step 'takes' time."""

    def __init__(self):
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.slept.append(seconds)
        self.now += seconds


class SlowAt:
    """Makes the step of ``name`` at ``t_ns`` take ``seconds`` of fake wall time."""

    def __init__(self, clock, slow):
        self.clock, self.slow = clock, slow

    def wrap(self, name, component):
        original = component.step

        def step(t_ns, inputs):
            self.clock.now += self.slow.get((name, t_ns), 0.0)
            return original(t_ns, inputs)

        component.step = step


def paced(tmp_path, spec, slow):
    scenario = load_scenario(write(tmp_path, TOY))
    comps = {d.name: _instantiate(d, scenario.seed) for d in scenario.components}
    clock = FakeClock()
    slower = SlowAt(clock, slow)
    for name, (component, _) in comps.items():
        slower.wrap(name, component)
    periods = {d.name: d.period_ns for d in scenario.components}
    pacer = Pacer(spec, periods, clock=clock, sleep=clock.sleep)
    master = Master(scenario, comps, pacer=pacer)
    master.initialize(0)
    return master.run(0), pacer, clock


def test_pacing_sleeps_to_each_instant_and_counts_misses_best_effort(tmp_path):
    # factor 2: the instant t is due at 100 s + t / 2. A 30 ms step of inc at 50 ms (due at
    # 25 ms) ends at 55 ms, 17.5 ms after its deadline (the wall time of 75 ms, 37.5 ms); the
    # master then runs late without sleeping: inc at 75 ms ends 5 ms after its deadline (50 ms)
    # and every src step from 52 to 96 ms ends after its own (the wall time of t + 4 ms).
    slow = {("inc", 50_000_000): 0.030}
    outcome, pacer, clock = paced(tmp_path, RealtimeSpec(factor=2.0), slow)
    assert outcome.status == "completed"
    assert pacer.accounts["inc"].misses == 2
    assert pacer.accounts["src"].misses == 12
    metrics = pacer.metrics()
    assert metrics["realtime.inc.deadline_misses"] == 2.0
    assert metrics["realtime.inc.max_lateness_ms"] == pytest.approx(17.5)
    assert metrics["realtime.inc.step_wall_max_us"] == pytest.approx(30_000.0)
    assert metrics["realtime.hard_deadline_misses"] == 0.0
    assert clock.now == pytest.approx(100.055)
    # before the slow step it slept to each instant: 4 ms of sim time is 2 ms of wall time
    assert clock.slept[:3] == pytest.approx([0.002, 0.002, 0.002])


def test_hard_limit_aborts_after_the_allowed_misses(tmp_path):
    slow = {("inc", 25_000_000): 0.030, ("inc", 75_000_000): 0.030}
    spec = RealtimeSpec(policy="hard_limit", max_misses=1, hard=("inc",))
    outcome, pacer, _ = paced(tmp_path, spec, slow)
    assert outcome.status == "aborted"
    assert outcome.end_ns == 75_000_000
    assert outcome.reason == (
        "realtime: inc missed 2 hard deadlines (limit 1); the last at t=0.075 s, 5.00 ms late"
    )
