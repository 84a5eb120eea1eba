"""End to end: the piece-wise SMC and MPC scenarios on the real parts."""

from __future__ import annotations

from pathlib import Path

from twin.recording.reader import open_recording
from twin.runner.run import RunOptions, run_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def test_piecewise_smc_with_the_5dof_ekf_reaches_its_target(tmp_path):
    result = run_scenario(
        SCENARIOS / "gelatin-5dof-ekf-piecewise.yaml", RunOptions(seed=2, out_dir=tmp_path)
    )
    assert result.status == "completed" and result.reason == "stop.steer_finished"
    # seed 2: 0.491 mm; seeds 1-10 0.397 mm mean, sd 0.230: seed 2 + 2 sd
    assert result.targeting_error_mm < 0.95
    assert result.metrics["controller.segments"] >= 4
    # between segments the base turns with the insertion stopped: never both at once
    commands = [
        m for _, _, m in open_recording(result.mcap).decoded_messages(["controller/command"])
    ]
    assert not any(
        c["insertion_speed_mm_per_s"] > 0 and c["rotation_speed_rad_per_s"] != 0 for c in commands
    )


def test_mpc_steers_with_bounded_commands_and_reports_solve_times(tmp_path):
    result = run_scenario(SCENARIOS / "gelatin-6dof-mpc.yaml", RunOptions(seed=2, out_dir=tmp_path))
    # seed 2: 0.112 mm; seeds 1-10 0.132 mm mean, sd 0.029: seed 2 + 2 sd
    assert result.status == "completed" and result.targeting_error_mm < 0.17
    assert result.metrics["controller.solves"] > 100
    assert result.metrics["controller.solve_ms_mean"] > 0
    commands = [
        m for _, _, m in open_recording(result.mcap).decoded_messages(["controller/command"])
    ]
    assert all(0.0 <= c["insertion_speed_mm_per_s"] <= 5.0 for c in commands)
    assert all(abs(c["rotation_speed_rad_per_s"]) <= 6.2832 for c in commands)
