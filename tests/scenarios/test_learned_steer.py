"""End to end: the learned estimators steer as bus services with the shipped models."""

from __future__ import annotations

import math
from pathlib import Path

from twin.recording.reader import open_recording
from twin.runner.run import RunOptions, run_scenario
from twin.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
SHORT = {"target": {"insertion_mm": [40.0, 45.0]}}


def test_axangnet_steers_as_a_bus_service_and_beats_the_ekf(tmp_path):
    """The shipped ensemble, a bus service (its own zenoh session and loop), drives the SMC; under
    the stick_slip truth its mean angular error is below the 5DOF EKF's on the same target."""
    result = run_scenario(
        SCENARIOS / "gelatin-5dof-axangnet.yaml",
        RunOptions(seed=1, out_dir=tmp_path, overrides=SHORT),
    )
    assert result.status == "completed", result.reason
    out = result.to_json()
    assert out["mean_angular_error_deg"] == result.metrics["axangnet_error.mean_angular_error_deg"]
    assert result.metrics["axangnet_error.samples"] > 250
    ekf = run_scenario(
        SCENARIOS / "gelatin-5dof-ekf.yaml", RunOptions(seed=1, record=False, overrides=SHORT)
    )
    assert out["mean_angular_error_deg"] < ekf.to_json()["mean_angular_error_deg"]
    # this target, seed 1: 0.177 mm; seeds 1-10 of the scenario: sd 0.058 mm: + 2 sd
    assert out["targeting_error_mm"] < 0.29
    # The uncertainty is published and recorded at 40 Hz beside the pose.
    recording = open_recording(out["mcap"])
    stds = [m["roll_std_deg"] for _, _, m in recording.decoded_messages(["axangnet/uncertainty"])]
    assert len(stds) > 300 and max(stds) > 0.0


def test_quatnet3d_steers_with_3dof_positions(tmp_path):
    result = run_scenario(
        SCENARIOS / "gelatin-3dof-quatnet3d.yaml",
        RunOptions(seed=2, record=False, overrides=SHORT),
    )
    assert result.status == "completed", result.reason
    assert math.isfinite(result.to_json()["mean_angular_error_deg"])
    # this target, seed 2: 0.767 mm; seeds 1-10 of the scenario: sd 0.884 mm: + 2 sd
    assert result.targeting_error_mm < 2.54


def test_fd_scenario_validates_with_both_windows():
    for window in (10, 20):
        scenario = load_scenario(
            SCENARIOS / "gelatin-3dof-fd.yaml", overrides={"fd": {"window": window}}
        )
        assert next(d for d in scenario.components if d.name == "fd").params["window"] == window
