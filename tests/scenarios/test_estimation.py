"""End to end: the EKF steers (5DOF, 3DOF), scored beside its baselines."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from twin.runner.run import RunOptions, run_scenario

ROOT = Path(__file__).resolve().parents[2]
FIVE_DOF = ROOT / "scenarios" / "gelatin-5dof-ekf.yaml"
THREE_DOF = ROOT / "scenarios" / "gelatin-3dof-ekf.yaml"
MONITORS = ("ekf_error", "rigid_error", "lookup_error")


def angular(result, monitor):
    return result.metrics[f"{monitor}.mean_angular_error_deg"]


def test_5dof_ekf_steer_completes_and_reports_the_angular_error(tmp_path):
    result = run_scenario(FIVE_DOF, RunOptions(seed=1, out_dir=tmp_path, record=False))
    assert result.status == "completed"
    assert result.reason == "stop.steer_finished"
    out = result.to_json()
    assert out["mean_angular_error_deg"] == angular(result, "ekf_error")
    assert out["targeting_error_mm"] is not None
    for monitor in MONITORS:
        assert math.isfinite(angular(result, monitor))
        assert result.metrics[f"{monitor}.samples"] > 100
    # Under the stick_slip truth, with the deadband both take from the calibration bench, the
    # lookup is as good as the EKF (seeds 1-10: EKF 5.57, lookup 5.65 deg on average; EKF minus
    # lookup from -2.5 to +0.9 deg; seed 1: 6.11 and 5.95); both beat the rigid baseline by far
    # (EKF / rigid at most 0.27 over seeds 1-10).
    assert angular(result, "ekf_error") < angular(result, "lookup_error") + 1.0
    assert angular(result, "ekf_error") < 0.5 * angular(result, "rigid_error")


def test_control_run_static_deadband_truth_ekf_beats_rigid(tmp_path):
    """The issue's control run: the truth is the static deadband the EKF models (2C = 30 deg)."""
    model = {"deadband": "static", "deadband_deg": 30.0}
    overrides = {
        "torsion": {"model": "deadband", "deadband_deg": 30.0},
        "ekf": model,
        "lookup": model,
    }
    result = run_scenario(
        FIVE_DOF, RunOptions(seed=2, out_dir=tmp_path, record=False, overrides=overrides)
    )
    assert result.status == "completed"
    assert angular(result, "ekf_error") < 4.5
    assert angular(result, "ekf_error") < 0.5 * angular(result, "rigid_error")


def test_3dof_ekf_steer_completes(tmp_path):
    result = run_scenario(THREE_DOF, RunOptions(seed=1, out_dir=tmp_path, record=False))
    assert result.status == "completed"
    for monitor in (*MONITORS, "fd10_error"):
        assert math.isfinite(angular(result, monitor))
    assert result.to_json()["mean_angular_error_deg"] == pytest.approx(angular(result, "ekf_error"))
