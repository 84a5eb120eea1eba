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


def test_the_scenario_declares_roles_and_measured_ports(tmp_path):
    base = BASE.replace(
        'robot: {class: "toys:AddOne", period: 4 ms}',
        'robot: {class: "toys:AddOne", period: 4 ms, role: sensor}',
    )
    assert load_scenario(write(tmp_path, "  - world.state -> robot.x\n", base=base))
    base = BASE.replace(
        'world: {class: "toys:World", period: 4 ms}',
        'world: {class: "toys:World", period: 4 ms, measured: [state]}',
    )
    assert load_scenario(write(tmp_path, "  - world.state -> robot.x\n", base=base))
    base = BASE.replace(
        'gauge: {class: "toys:Gauge", period: 4 ms}',
        'gauge: {class: "toys:Gauge", period: 4 ms, truth: [measured]}',
    )
    (p,) = problems_of(write(tmp_path, "  - gauge.measured -> robot.x\n", base=base))
    assert "gauge.measured is truth (gauge is a sensor)" in p.message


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
