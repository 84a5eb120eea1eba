"""End to end: the ex vivo lung scenario (registration + 5DOF EKF + piece-wise SMC), one seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twin.runner.run import RunOptions, run_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "exvivo-lung-5dof-piecewise.yaml"


def component_metrics(result, component):
    prefix = f"{component}."
    return {k[len(prefix) :]: v for k, v in result.metrics.items() if k.startswith(prefix)}


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    return run_scenario(SCENARIO, RunOptions(seed=2, out_dir=tmp_path_factory.mktemp("exvivo")))


def test_completes_on_the_registered_target(result):
    assert result.status == "completed"
    assert result.reason == "stop.steer_finished"
    monitor = component_metrics(result, "monitor")
    assert monitor["targeting_error_mm"] == result.targeting_error_mm
    assert monitor["targeting_error_tracker_mm"] == monitor["targeting_error_mm"]
    # seed 2: 0.133 mm; seeds 1-10 0.376 mm mean, sd 0.241: seed 2 + 2 sd
    assert monitor["targeting_error_mm"] < 0.62
    assert 40.0 < monitor["trajectory_length_mm"] < 70.0


def test_ct_frame_error_differs_by_about_the_registration_error(result):
    monitor = component_metrics(result, "monitor")
    registration = component_metrics(result, "registration")
    tracker, ct = monitor["targeting_error_tracker_mm"], monitor["targeting_error_ct_mm"]
    tre = monitor["registration_offset_mm"]  # the scorer's: the fit cannot know it
    assert np.isfinite(ct)
    assert tre > 0.3
    assert abs(ct - tracker) <= tre + 1e-9  # triangle inequality
    assert ct != pytest.approx(tracker, abs=1e-3)
    # seed 2: 4.446 mm; seeds 1-10 2.42-4.45 mm, sd 0.63: seed 2 +- 2 sd
    assert 3.18 < registration["fre_mm"] < 5.71
    assert registration["icp_rms_after_mm"] < registration["icp_rms_before_mm"]
