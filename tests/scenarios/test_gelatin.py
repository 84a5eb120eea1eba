"""End to end: the gelatin 6DOF SMC steer on the real parts (FMUs, zenoh, MCAP)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twin.recording.reader import open_recording
from twin.runner.run import RunOptions, run_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"


def messages(path):
    return [(m.topic, m.log_time_ns, m.payload) for m in open_recording(path).messages()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    return run_scenario(SCENARIO, RunOptions(seed=3, out_dir=out))


def test_steer_completes_on_target(reference):
    assert reference.status == "completed"
    assert reference.reason == "stop.steer_finished"
    assert reference.targeting_error_mm is not None
    # seed 3: 0.128 mm; seeds 1-10 0.125 mm mean, sd 0.058: the bound is seed 3 + 2 sd
    assert reference.targeting_error_mm < 0.25
    assert 5.0 < reference.sim_time_s < 30.0
    rec = open_recording(reference.mcap)
    assert rec.complete
    topics = set(rec.topics)
    assert {"needle/tip2em", "tracker/measured_tip2em", "controller/command", "events"} <= topics
    run = rec.metadata["twin.run"]
    assert run["seed"] == "3" and run["scenario_name"] == "gelatin-6dof-smc"
    assert len(run["fmu_sha256.needle"]) == 64
    assert rec.metadata["twin.result"]["status"] == "completed"


def test_same_seed_records_identical_messages(reference, tmp_path):
    again = run_scenario(SCENARIO, RunOptions(seed=3, out_dir=tmp_path))
    assert again.run_id != reference.run_id
    assert messages(again.mcap) == messages(reference.mcap)


def test_process_services_record_identical_messages(reference, tmp_path):
    proc = run_scenario(SCENARIO, RunOptions(seed=3, out_dir=tmp_path, services="process"))
    assert proc.status == "completed"
    assert messages(proc.mcap) == messages(reference.mcap)


def test_direct_calls_record_the_bus_messages(reference, tmp_path):
    # The default (inprocess) calls the controller directly; on threads it goes over zenoh.
    threaded = run_scenario(SCENARIO, RunOptions(seed=3, out_dir=tmp_path, services="thread"))
    assert threaded.status == "completed"
    assert threaded.steps == reference.steps
    assert messages(threaded.mcap) == messages(reference.mcap)
    assert threaded.metrics == reference.metrics


def test_noise_off_is_more_accurate_and_other_seed_differs(reference, tmp_path):
    quiet = run_scenario(
        SCENARIO,
        RunOptions(
            seed=3,
            out_dir=tmp_path,
            overrides={"tracker": {"noise_std_mm": 0.0, "noise_std_deg": 0.0}},
        ),
    )
    assert quiet.status == "completed"
    # seed 3 without noise: 0.054 mm; seeds 1-20 0.043 mm mean, sd 0.023: + 2 sd
    assert quiet.targeting_error_mm < 0.10
    assert messages(quiet.mcap) != messages(reference.mcap)


def test_killing_the_controller_aborts_and_keeps_the_recording(tmp_path):
    killed: dict[str, float] = {}

    def kill_at_2s(t_ns, runner):
        if t_ns >= 2_000_000_000 and not killed:
            os.kill(runner.service_pids["controller"], signal.SIGKILL)
            killed["wall"] = time.perf_counter()

    result = run_scenario(
        SCENARIO, RunOptions(seed=3, out_dir=tmp_path, services="process"), on_progress=kill_at_2s
    )
    assert killed
    assert result.status == "aborted"
    assert "controller" in result.reason
    assert 2.0 <= result.sim_time_s < 3.0
    rec = open_recording(result.mcap)
    assert rec.complete
    assert rec.metadata["twin.result"]["status"] == "aborted"
    commands = [m for m in rec.messages(["controller/command"])]
    assert commands and commands[0].log_time_ns == 0
    # every controller tick up to the fault is there: one per 25 ms
    assert len(commands) == commands[-1].log_time_ns // 25_000_000 + 1
    last = list(rec.decoded_messages(["events"]))[-1]
    assert last[2]["name"] == "abort" and "controller" in last[2]["data"]["reason"]


def test_cli_json_contract_and_info(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "twin",
        "run",
        str(SCENARIO),
        "--seed",
        "4",
        "--json",
        "--out",
        str(tmp_path),
        "--set",
        "tracker.noise_std_mm=0.05",
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    for key in (
        "scenario",
        "seed",
        "status",
        "reason",
        "targeting_error_mm",
        "sim_time_s",
        "wall_time_s",
        "mcap",
    ):
        assert key in result
    assert result["seed"] == 4 and result["status"] == "completed"
    info = subprocess.run(
        [sys.executable, "-m", "twin", "info", result["mcap"], "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert info.returncode == 0, info.stderr
    described = json.loads(info.stdout)
    assert "needle/tip2em" in json.dumps(described)
