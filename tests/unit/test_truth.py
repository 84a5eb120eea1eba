"""The truth firewall (twin.core.truth): no decision reads the truth unless a scenario says so."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from twin.cli import info
from twin.cli import main as twin_main
from twin.core.errors import ScenarioError
from twin.core.truth import read_fmu_firewall
from twin.fmu.wrapper import FmuComponent
from twin.recording.reader import open_recording
from twin.runner.run import Runner, RunOptions
from twin.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[2]
BASE = """\
name: firewall
duration: 100 ms
seed: 1
components:
  world: {class: "toys:World", period: 4 ms}
  gauge: {class: "toys:Gauge", period: 4 ms}
  referee: {class: "toys:Referee", period: 4 ms}
  robot: {class: "toys:AddOne", period: 4 ms}
connections:
  - world.state -> gauge.x
  - world.state -> referee.x
"""


def write(tmp_path, extra, name="s.yaml", base=BASE):
    path = tmp_path / name
    path.write_text(base + extra)
    return path


def problems_of(path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    return info.value.problems


def test_truth_into_a_decision_is_refused_with_its_line_and_both_ports(tmp_path):
    (p,) = problems_of(write(tmp_path, "  - world.state -> robot.x\n"))
    assert p.line == 12
    assert p.where == "world.state -> robot.x"
    assert "world.state is truth (world is a model)" in p.message
    assert "robot.x is an input of robot, a decision" in p.message
    assert "oracle: true" in p.message


def test_through_a_sensor_or_a_measured_port_the_truth_is_allowed(tmp_path):
    scenario = load_scenario(write(tmp_path, "  - gauge.measured -> robot.x\n"))
    assert scenario.oracle_connections == ()
    assert load_scenario(write(tmp_path, "  - world.reading -> robot.x\n", "m.yaml"))


def test_a_scorers_outputs_are_truth(tmp_path):
    (p,) = problems_of(write(tmp_path, "  - referee.score -> robot.x\n"))
    assert "referee.score is truth (referee is a scorer)" in p.message


def test_an_oracle_connection_validates_and_every_summary_names_it(tmp_path, capsys):
    path = write(tmp_path, "  - world.state -> robot.x: {oracle: true}\n")
    scenario = load_scenario(path)
    assert scenario.oracle_connections == ("world.state -> robot.x",)
    result = Runner(scenario, RunOptions(out_dir=tmp_path, foxglove=False)).run()
    assert result.oracle_connections == ("world.state -> robot.x",)
    assert result.to_json()["oracle_connections"] == ["world.state -> robot.x"]
    meta = open_recording(result.mcap).metadata["twin.run"]
    assert json.loads(meta["oracle_connections"]) == ["world.state -> robot.x"]
    described = info.describe(open_recording(result.mcap))
    assert described["run"]["oracle_connections"] == ["world.state -> robot.x"]
    assert "ORACLE" in info.render_text(described)
    assert twin_main(["run", str(path), "--out", str(tmp_path), "--no-foxglove"]) == 0
    summary = capsys.readouterr().out
    assert "ORACLE     the truth feeds a decision on purpose (1): world.state -> robot.x" in summary
    assert twin_main(["validate", str(path)]) == 0
    assert "ORACLE: the truth feeds a decision on purpose (1): world.state -> robot.x" in (
        capsys.readouterr().out
    )


def test_a_clean_run_says_it_has_no_oracle(tmp_path):
    scenario = load_scenario(write(tmp_path, "  - gauge.measured -> robot.x\n"))
    result = Runner(scenario, RunOptions(record=False)).run()
    assert result.to_json()["oracle_connections"] == []


def test_oracle_where_no_truth_reaches_a_decision_is_refused(tmp_path):
    (p,) = problems_of(write(tmp_path, "  - gauge.measured -> robot.x: {oracle: true}\n"))
    assert p.message.startswith("oracle: true, but this connection carries no truth")
    (p,) = problems_of(write(tmp_path, "  - gauge.measured -> robot.x: {oracle: yes please}\n"))
    assert "oracle: expected true or false" in p.message


def test_a_phase_ending_on_a_scorers_event_is_refused_unless_oracle(tmp_path):
    phases = "phases:\n  - {name: steer, until: referee.over}\n"
    (p,) = problems_of(write(tmp_path, "  - gauge.measured -> robot.x\n" + phases))
    assert p.line == 14
    assert "phase 'steer' ends on referee.over, an event of a scorer" in p.message
    assert "it is the last phase, so the truth would decide when the run ends" in p.message
    scenario = load_scenario(
        write(
            tmp_path,
            "  - gauge.measured -> robot.x\nphases:\n"
            "  - {name: steer, until: referee.over, oracle: true}\n",
        )  # fmt: skip
    )
    assert scenario.oracle_connections == ("phase steer until referee.over",)
    signal = 'phases:\n  - {name: steer, until: "world.state >= 0.05"}\n'
    (p,) = problems_of(write(tmp_path, signal))
    assert "a condition on world.state, which is truth" in p.message
    # an earlier phase may end on the truth (a protocol), listed but not refused
    protocol = "phases:\n  - {name: spin_up, until: referee.over}\n  - {name: loaded}\n"
    timed = load_scenario(write(tmp_path, protocol))
    assert timed.oracle_connections == ()
    assert timed.truth_timed_phases == (
        "phase spin_up until referee.over: referee.over, an event of a scorer (it reads the truth)",
    )
    assert load_scenario(write(tmp_path, 'phases:\n  - {name: s, until: "gauge.measured >= 1"}\n'))


def declare(component, block, base=BASE):
    """BASE with ``block`` added to ``component``'s line (world, gauge, referee or robot)."""
    classes = {"world": "World", "gauge": "Gauge", "referee": "Referee", "robot": "AddOne"}
    line = f'{component}: {{class: "toys:{classes[component]}", period: 4 ms'
    assert line in base
    return base.replace(line, f"{line}, {block}")


def test_the_scenario_may_make_a_component_stricter(tmp_path):
    # a decision declared a model or a scorer: it may read the truth, and all it outputs is truth
    for role in ("model", "scorer"):
        base = declare("robot", f"role: {role}")
        scenario = load_scenario(write(tmp_path, "  - world.state -> robot.x\n", base=base))
        assert scenario.oracle_connections == ()
        assert scenario.components[3].firewall.truth_outputs == {"y"}
    # a sensor's output declared truth: it no longer reaches a decision
    base = declare("gauge", "truth: [measured]")
    (p,) = problems_of(write(tmp_path, "  - gauge.measured -> robot.x\n", base=base))
    assert "gauge.measured is truth (gauge is a sensor)" in p.message
    # a sensor declared a decision: it may no longer read the truth
    base = declare("gauge", "role: decision")
    (p,) = problems_of(write(tmp_path, "", base=base))
    assert "world.state is truth (world is a model) and gauge.x is an input of gauge" in p.message


@pytest.mark.parametrize(
    ("component", "block", "key_line", "expected"),
    [
        ("robot", "role: sensor", 8, "robot: role sensor where it is declared a decision: it "
         "would read the truth and output measurements"),
        ("world", "measured: [state]", 5, "world: measured state, truth in its own declaration"),
        ("world", "role: sensor", 5, "world: role sensor where it is declared a model: its "
         "events and its outputs state would no longer be truth"),
        ("world", "role: decision", 5, "world: role decision where it is declared a model"),
        ("referee", "role: sensor", 7, "referee: role sensor where it is declared a scorer"),
        ("robot", "role: model, measured: [y]", 8, "robot: role model where it is declared a "
         "decision: it would read the truth and output measurements"),
    ],
)  # fmt: skip
def test_a_scenario_that_loosens_a_component_is_refused_with_its_line(
    tmp_path, component, block, key_line, expected
):
    base = declare(component, block)
    problems = problems_of(write(tmp_path, "  - world.state -> robot.x\n", base=base))
    loose = [p for p in problems if "loosens the truth firewall" in p.message]
    assert len(loose) == 1, [p.message for p in problems]
    assert loose[0].line == key_line
    assert expected in loose[0].message
    assert "mark the component `oracle: true` for an ablation" in loose[0].message


def test_a_loosening_marked_oracle_validates_and_every_summary_names_it(tmp_path, capsys):
    base = declare("robot", "role: sensor, oracle: true")
    path = write(tmp_path, "  - world.state -> robot.x\n", base=base)
    text = (
        "component robot: role sensor where it is declared a decision: it would read the truth "
        "and output measurements"
    )
    scenario = load_scenario(path)
    assert scenario.oracle_connections == (text,)
    result = Runner(scenario, RunOptions(out_dir=tmp_path, foxglove=False)).run()
    assert result.to_json()["oracle_connections"] == [text]
    meta = open_recording(result.mcap).metadata["twin.run"]
    assert json.loads(meta["oracle_connections"]) == [text]
    assert twin_main(["run", str(path), "--out", str(tmp_path), "--no-foxglove"]) == 0
    assert (
        f"ORACLE     the truth feeds a decision on purpose (1): {text}" in capsys.readouterr().out
    )
    assert twin_main(["validate", str(path)]) == 0
    assert f"on purpose (1): {text}" in capsys.readouterr().out
    # a model's port declared measured, marked oracle: the truth then reaches robot unflagged
    base = declare("world", "measured: [state], oracle: true")
    measured = load_scenario(write(tmp_path, "  - world.state -> robot.x\n", base=base))
    assert measured.oracle_connections == (
        "component world: measured state, truth in its own declaration",
    )


def test_oracle_on_a_component_that_loosens_nothing_is_refused(tmp_path):
    base = declare("robot", "role: model, oracle: true")
    (p,) = problems_of(write(tmp_path, "", base=base))
    assert p.line == 8
    assert "robot.oracle: true, but its declaration loosens nothing" in p.message
    (p,) = problems_of(write(tmp_path, "", base=declare("robot", "oracle: maybe")))
    assert "robot.oracle: expected true or false, got 'maybe'" in p.message


@pytest.mark.parametrize(
    ("block", "expected"),
    [
        ("role: oracle", "world.role: expected one of model, sensor, scorer, decision"),
        ("measured: [nope]", "world.measured: world has no output 'nope' (outputs: state"),
        ("measured: state", "world.measured: expected a list of output port names"),
        ("measured: [state], truth: [state]", "state listed as both measured and truth"),
        ("role: scorer, measured: [state]", "a scorer's outputs are truth"),
    ],
)
def test_bad_firewall_declarations_name_the_component(tmp_path, block, expected):
    base = BASE.replace(
        'world: {class: "toys:World", period: 4 ms}',
        f'world: {{class: "toys:World", period: 4 ms, {block}}}',
    )
    (p,) = problems_of(write(tmp_path, "", base=base))
    assert p.line == 5
    assert expected in p.message


def test_fmus_are_truth_models_except_the_outputs_their_description_declares_measured(tmp_path):
    transmission = FmuComponent.describe(
        {"fmu": str(ROOT / "fmus/transmission/modelDescription.xml")}
    )
    assert transmission.role == "model"
    truth = {p.name: p.truth for p in transmission.outputs}
    assert truth["encoder"] is False and truth["homed"] is False
    assert truth["needle_insertion_mm"] is None  # the role's default: truth
    lung = read_fmu_firewall(ROOT / "fmus/lung/modelDescription.xml")
    assert set(lung.measured) == {"pressure_cmH2O", "phase", "hold_time_s"}
    assert read_fmu_firewall(ROOT / "fmus/torsion/modelDescription.xml").measured == ()
    bad = tmp_path / "modelDescription.xml"
    bad.write_text(
        (ROOT / "fmus/lung/modelDescription.xml")
        .read_text()
        .replace('measured="pressure_cmH2O', 'measured="airway_flow pressure_cmH2O')
    )
    with pytest.raises(Exception, match="names output port 'airway_flow', which the FMU does"):
        FmuComponent.describe({"fmu": str(bad)})


def test_validate_roles_lists_each_component_and_its_truth(capsys):
    assert twin_main(["validate", str(ROOT / "scenarios/gelatin-6dof-smc.yaml"), "--roles"]) == 0
    out = capsys.readouterr().out
    assert "truth firewall: no truth reaches a decision" in out
    assert "tracker       sensor    measured: measured_tip2em, axis, status" in out
    assert "monitor       scorer    truth: progress" in out
