"""twin fork on the shipped scenarios: a fork with nothing changed records every message of its
parent again (so no shipped component forgets state), in every service mode; a fork with a
swap names its parent and reports side by side; what cannot be forked says why."""

import json
import re
from pathlib import Path

import pytest

from twin.recording.checkpoints import read_checkpoints
from twin.recording.reader import open_recording
from twin.replay.fork import ForkError, fork
from twin.replay.resimulate import compare_messages
from twin.runner.run import Runner, RunOptions
from twin.scenario.checkpoints import CheckpointPolicy
from twin.scenario.load import load_scenario_text

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted(p.name for p in (ROOT / "scenarios").glob("*.yaml") if "-hil" not in p.name)
PARENT_S = 2.0  # each shipped scenario, cut to its first 2 s: homing, then steering or planning
FORK_AT = "1.5 s"  # between two of the parent's checkpoints (every second): restore, then run on


def short_run(name, folder, services="inprocess", duration_s=PARENT_S, **options):
    """The scenario cut to ``duration_s``, run and recorded (paths still resolve beside it)."""
    path = ROOT / "scenarios" / name
    text = re.sub(r"(?m)^duration: .*$", f"duration: {duration_s} s", path.read_text())
    scenario = load_scenario_text(text, path)
    policy = CheckpointPolicy(every_ns=1_000_000_000)
    runner = Runner(scenario, RunOptions(services=services, checkpoints=policy, **options))
    runner.mcap_path = (folder / f"{path.stem}.mcap").resolve()
    result = runner.run()
    assert result.status == "completed", result.reason
    STEPS[runner.mcap_path] = result.steps
    return runner.mcap_path


STEPS: dict[Path, int] = {}  # each short run's step count, by its recording


@pytest.mark.parametrize("name", SCENARIOS)
def test_a_fork_with_nothing_changed_records_every_message_of_its_parent(tmp_path, name):
    parent = short_run(name, tmp_path)
    assert "time 1 s" in [c.label for c in read_checkpoints(parent)]
    result = fork(parent, FORK_AT, out_path=tmp_path / "fork.mcap")
    assert result.identical, result.first_difference
    assert result.result.steps == STEPS[parent]  # the prefix's steps counted
    assert result.checkpoint_label == "time 1 s" and result.caught_up_s > 0.4
    messages = open_recording(tmp_path / "fork.mcap").message_count
    assert messages == open_recording(parent).message_count > 1000


INVIVO = "invivo-lung-breathhold.yaml"


@pytest.fixture(scope="module")
def invivo_parent(tmp_path_factory):
    """The in vivo run through its plan hold (registration and planning at 1.3 s, the release at
    5.3 s) and into the breathing before the first steer hold."""
    return short_run(INVIVO, tmp_path_factory.mktemp("invivo"), duration_s=7.0)


@pytest.mark.parametrize("services", ["inprocess", "thread", "process"])
def test_the_in_vivo_run_forked_after_its_plan_hold_continues_identically_in_every_mode(
    invivo_parent, tmp_path, services
):
    out = tmp_path / f"fork-{services}.mcap"
    result = fork(invivo_parent, "gate.release#1", out_path=out, services=services)
    assert result.point.t_ns == 5_336_000_000
    assert result.identical, result.first_difference


def test_a_fork_with_another_controller_names_its_parent_and_reports_both(tmp_path):
    from twin.replay.report import write_report

    parent = short_run("gelatin-6dof-smc.yaml", tmp_path, duration_s=1.6)
    out = tmp_path / "mpc.mcap"
    result = fork(parent, "steer", swaps={"controller": "MPCController"}, out_path=out)
    assert result.identical is None and result.swaps == (
        "controller -> components.controllers:MPCController",
    )
    recording = open_recording(out)
    metadata = recording.metadata["twin.fork"]
    assert metadata["parent_run_id"] == open_recording(parent).metadata["twin.run"]["run_id"]
    assert (metadata["at"], metadata["at_ns"]) == ("phase steer", "860000000")
    assert "MPCController" in recording.metadata["twin.run"]["scenario_text"]
    # up to the fork the file is the parent's, message for message (and until the new
    # controller's first command)
    identical, first, _, _ = compare_messages(open_recording(parent), recording)
    assert not identical
    assert int(first.split()[1].rstrip(":")) >= read_checkpoints(parent)[0].messages
    report = write_report([out], tmp_path / "report")
    assert [m["status"].split(":")[0] for m in report.metrics] == ["completed", "completed"]
    page = report.html_path.read_text()
    assert f"fork of {parent.stem} at phase steer" in page and parent.name in page


def test_twin_fork_prints_the_run_contract_and_its_parent_as_json(tmp_path, capsys):
    from twin.cli import main
    from twin.runner.run import RESULT_KEYS

    parent = short_run("gelatin-6dof-smc.yaml", tmp_path, duration_s=1.5)
    argv = ["fork", str(parent), "--at", "1 s", "--out", str(tmp_path / "cli"), "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert set(RESULT_KEYS) <= set(out)
    assert out["fork"]["identical_to_parent"] is True
    assert out["fork"]["at"] == "time 1 s" and out["fork"]["checkpoint"] == "phase steer"
    assert out["parent"]["mcap"] == str(parent) and Path(out["mcap"]).is_file()


def test_what_cannot_be_forked_says_why(tmp_path):
    parent = short_run("gelatin-6dof-smc.yaml", tmp_path, duration_s=1.5)
    with pytest.raises(ForkError, match=r"--at 'homing': the first phase starts the run"):
        fork(parent, "homing")
    with pytest.raises(ForkError, match=r"--at 'gate.steer': no such phase or event; phases: "):
        fork(parent, "gate.steer")
    with pytest.raises(ForkError, match=r"--at '9 s': the recording ends at 1.5 s"):
        fork(parent, "9 s")
    with pytest.raises(ForkError, match="--set needle...: an FMU's parameters are part of its"):
        fork(parent, "1 s", overrides={"needle": {"radius_mm": 50.0}})


def test_a_set_on_a_forked_component_takes_effect_from_the_fork(tmp_path, capsys):
    parent = short_run("gelatin-6dof-smc.yaml", tmp_path, duration_s=3.0)
    slow = fork(
        parent,
        "steer",
        overrides={"controller": {"insertion_speed_mm_per_s": 2.5}},
        out_path=tmp_path / "slow.mcap",
    )
    assert slow.result.status == "completed"
    parent_end = json.loads(json.dumps(open_recording(parent).metadata["twin.result"]))
    assert float(slow.result.metrics["setpoint.insertion_mm"]) < 0.6 * float(
        parent_end["setpoint.insertion_mm"]
    )
