"""The dissertation's central finding on torsion, in the realistic twin (sections 2.3.3, 3.1.2,
3.8.3): on the helical needle in gelatin, continuous SMC with the model-based EKF is worse than
piece-wise SMC with the same EKF, and the learned 5DOF estimator (AxangNet) beats the EKF in its
place in closed loop.

The full figures are the validation's (``python tools/validate_against_seed.py --only
gelatin-5dof-continuous,gelatin-5dof-piecewise,gelatin-axangnet,gelatin-5dof-ekf-ch3``, 20 seeds
each): continuous 2.88 mm against piece-wise 2.16 mm (ratio of the means 1.34, short of the
issue's 1.5; continuous worse on 18 of the 20 paired seeds, per-seed ratios 0.77-3.17, their mean
1.40); AxangNet 0.27 mm against the EKF's 3.51 mm (better on all 20 paired seeds). This test pins
the small seeded case, seed 1 (ratio 1.51; AxangNet 0.11 against 4.83 mm): four steers, run once
for the module (about 10 s here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from twin.runner.run import RunOptions, run_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = {
    "continuous": ROOT / "scenarios" / "realistic-gelatin-5dof-ekf.yaml",
    "piecewise": ROOT / "scenarios" / "realistic-gelatin-5dof-ekf-piecewise.yaml",
    "axangnet": ROOT / "scenarios" / "realistic-gelatin-5dof-axangnet.yaml",
    "ekf_ch3": ROOT / "scenarios" / "realistic-gelatin-5dof-ekf-ch3.yaml",
}
MEASURED = "scorer.measured_error_mm"


@pytest.fixture(scope="module")
def steers():
    options = RunOptions(seed=1, record=False)
    return {name: run_scenario(path, options) for name, path in SCENARIOS.items()}


def test_both_steers_of_the_finding_end_on_the_stop_rule(steers):
    for result in steers.values():
        assert result.status == "completed"
        assert result.reason == "stop.steer_finished"
        assert result.metrics["stop.stopped_on_plane"] == 1.0


def test_continuous_smc_with_the_ekf_is_worse_than_piecewise_on_the_helical_needle(
    steers,
):
    continuous = steers["continuous"].metrics[MEASURED]
    piecewise = steers["piecewise"].metrics[MEASURED]
    # seed 1: 2.19 against 1.45 mm (the twin's figures, pinned within 15 %)
    assert continuous == pytest.approx(2.19, rel=0.15)
    assert piecewise == pytest.approx(1.45, rel=0.15)
    assert continuous >= 1.3 * piecewise
    # the seed's piece-wise figure: "usually under 4 mm" over about 50 mm (section 2.3.3)
    assert piecewise < 4.0


def test_the_learned_5dof_estimator_beats_the_ekf_in_closed_loop(steers):
    learned = steers["axangnet"].metrics[MEASURED]
    ekf = steers["ekf_ch3"].metrics[MEASURED]
    # seed 1: 0.11 against 4.83 mm (20 seeds: 0.27 against 3.51 mm, better on every seed)
    assert learned == pytest.approx(0.11, abs=0.05)
    assert ekf == pytest.approx(4.83, rel=0.15)
    assert learned < 0.5 * ekf
