"""Flexure-tip calibration: csaps scaling, offsets, recovery, O_G, Cohen's d, MCAP, CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from components.calibration.flexure import GROUND_TRUTH, CalibrationOptions, calibrate
from components.calibration.identifiability import (
    cohens_d,
    design_inputs_at_samples,
    stacked_observability,
)
from components.calibration.recorded import read_steer, write_steer
from components.calibration.splines import csaps_lam, smoothing_spline
from components.calibration.steers import (
    ModelFrameSamples,
    SensorOffsets,
    calibrate_offsets,
    design_steers,
    model_inputs,
    sense,
    simulate_deflection_test,
    simulate_steer,
)
from components.needle.model import FLEXURE_DEFAULTS, NeedleModel
from twin.cli import main as twin_main

OFFSETS = SensorOffsets()


@cache
def _short_steers(constant_speed: bool) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Ground-truth states and sample inputs of three 20 mm steers (0, 1, 2 flips)."""
    model = NeedleModel("flexure")
    designs = design_steers(3, constant_speed=constant_speed, min_depth_mm=20, max_depth_mm=20)
    out = []
    for design in designs:
        states = simulate_steer(design, model)
        out.append((states, design_inputs_at_samples(design, len(states))))
    return tuple(out)


def _csaps_direct(x: np.ndarray, y: np.ndarray, p: float) -> np.ndarray:
    """Values at ``x`` of the minimiser of ``p sum (y - f)^2 + (1 - p) int f''^2`` (MATLAB csaps),
    by the Reinsch normal equations of the natural cubic spline."""
    n, h = len(x), np.diff(x)
    q = np.zeros((n, n - 2))
    r = np.zeros((n - 2, n - 2))
    for j in range(1, n - 1):
        q[j - 1, j - 1], q[j, j - 1], q[j + 1, j - 1] = (
            1 / h[j - 1],
            -1 / h[j - 1] - 1 / h[j],
            1 / h[j],
        )
        r[j - 1, j - 1] = (h[j - 1] + h[j]) / 3
        if j < n - 2:
            r[j - 1, j] = r[j, j - 1] = h[j] / 6
    roughness = q @ np.linalg.solve(r, q.T)
    return np.linalg.solve(p * np.eye(n) + (1 - p) * roughness, p * y)


def test_csaps_p_matches_a_direct_minimisation_on_non_unit_spacing():
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.02, 0.03, 60))
    y = np.sin(4 * t) + 0.05 * rng.standard_normal(60)
    for p in (0.5, 0.88):
        seconds = smoothing_spline(t, y, p, "seconds")(t)
        np.testing.assert_allclose(seconds, _csaps_direct(t, y, p), atol=1e-9)
        # p chosen for unit spacing: csaps on the sample index, the same spline in seconds.
        dt = float(np.mean(np.diff(t)))
        samples = smoothing_spline(t, y, p, "samples")(t)
        np.testing.assert_allclose(samples, _csaps_direct(t / dt, y, p), atol=1e-9)
    assert csaps_lam(0.5, "samples", 0.025) == pytest.approx(0.025**3)
    assert csaps_lam(0.88, "seconds") == pytest.approx(0.12 / 0.88)
    with pytest.raises(ValueError, match="csaps p in"):
        csaps_lam(0.0)


def test_offset_calibration_recovers_the_mounting_without_noise():
    offsets = SensorOffsets(base_mm=8.4, tip_mm=2.6, base_roll_deg=-150.0)
    found = calibrate_offsets(simulate_deflection_test(offsets, None))
    assert found.base_mm == pytest.approx(8.4, abs=1e-9)
    assert found.tip_mm == pytest.approx(2.6, abs=1e-9)
    assert found.base_roll_deg == pytest.approx(-150.0, abs=1e-6)


def test_calibration_recovers_the_ground_truth_on_a_noise_free_problem():
    records = [sense(s, OFFSETS, None, f"s{i}") for i, (s, _) in enumerate(_short_steers(False))]
    options = CalibrationOptions(
        start={n: 1.3 * v if n != "c_p" else 0.5 for n, v in GROUND_TRUTH.items()},
        max_substep_s=0.0125,
        jit=False,
    )
    result = calibrate(records, OFFSETS, options)
    errors = result.relative_errors(GROUND_TRUTH)
    assert max(errors.values()) < 0.02, errors
    assert result.rms_position_mm < 0.02


def test_negative_control_loses_k_y_and_trades_c_t_for_k_x():
    full = stacked_observability(list(_short_steers(False)), FLEXURE_DEFAULTS, OFFSETS)
    control = stacked_observability(list(_short_steers(True)), FLEXURE_DEFAULTS, OFFSETS)
    assert full.rank == 17
    assert control.rank == 15
    directions = [set(v) for v in control.null_vectors]
    assert {"log k_y"} in directions
    assert {"log c_t", "log k_x"} in directions
    trade = next(v for v in control.null_vectors if "log c_t" in v)
    # The null direction keeps v c_t - k_x: d(log k_x) / d(log c_t) = v c_t / k_x at 5 mm/s.
    ratio = trade["log k_x"] / trade["log c_t"]
    assert ratio == pytest.approx(5e-3 * GROUND_TRUTH["c_t"] / GROUND_TRUTH["k_x"], rel=1e-3)


def test_cohens_d_is_eq_4_49_as_printed():
    a = np.array([1.0, 3.0])  # mean 2, population variance 1
    b = np.array([4.0, 4.0, 8.0, 8.0])  # mean 6, population variance 4
    assert cohens_d(a, b) == pytest.approx(4.0 / (math.sqrt(5.0) / 2.0))
    assert cohens_d(b, a) == cohens_d(a, b)


def test_a_steer_round_trips_through_mcap(tmp_path):
    states, _ = _short_steers(False)[1]
    record = sense(states, OFFSETS, np.random.default_rng(5), "steer")
    back = read_steer(write_steer(tmp_path / "steer.mcap", record))
    np.testing.assert_array_equal(back.times_ns, record.times_ns)
    np.testing.assert_array_equal(back.base2em, record.base2em)
    np.testing.assert_array_equal(back.tip2em, record.tip2em)


def test_twin_calibrate_fits_a_recorded_steer(tmp_path, capsys):
    steer = tmp_path / "steer.mcap"
    test = tmp_path / "offsets.mcap"
    write_steer(steer, sense(_short_steers(False)[2][0], OFFSETS, None, "steer"))
    write_steer(test, simulate_deflection_test(OFFSETS, None))
    argv = ["calibrate", str(steer), "--offsets-from", str(test), "--free", "c_b,c_n"]
    argv += ["--start", "c_b=120", "--start", "c_n=60", "--no-jit", "--max-substep-s", "0.0125"]
    assert twin_main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["params"]["c_b"] == pytest.approx(GROUND_TRUTH["c_b"], rel=5e-3)
    assert report["params"]["c_n"] == pytest.approx(GROUND_TRUTH["c_n"], rel=5e-3)
    assert report["offsets"]["base_mm"] == pytest.approx(OFFSETS.base_mm, abs=1e-9)


def test_twin_calibrate_names_a_missing_topic(tmp_path, capsys):
    steer = tmp_path / "steer.mcap"
    write_steer(steer, sense(_short_steers(False)[0][0], OFFSETS, None, "steer"))
    assert twin_main(["calibrate", str(steer), "--tip-topic", "nope/pose"]) == 1
    assert "has no channel 'nope/pose'" in capsys.readouterr().err


def test_calibration_options_reject_unknown_parameters():
    with pytest.raises(Exception, match="Expected free parameters among"):
        replace(CalibrationOptions(), free=("c_z",))


def test_speed_input_integrates_to_the_insertion_from_the_rest_mean():
    # Straight insertion along z: 1 s rest, 2 s at 5 mm/s, a 1 s pause, 2 s at 5 mm/s, 1 s rest.
    t = np.arange(0.0, 7.0, 0.025)
    s = 5.0 * (np.clip(t - 1.0, 0.0, 2.0) + np.clip(t - 4.0, 0.0, 2.0))
    quat = np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(t), 4))
    fine = np.arange(0.0, t[-1], 0.001) + 0.0005
    for seed in range(5):
        hinge = np.stack([np.zeros_like(t), np.zeros_like(t), s], axis=1)
        hinge = hinge + 0.1 * np.random.default_rng(seed).standard_normal(hinge.shape)
        frames = ModelFrameSamples(t, hinge, quat, quat[:, 0:3], np.zeros_like(t))
        errors = {}
        for anchor in (True, False):
            insertion = np.cumsum(model_inputs(frames, anchor_start=anchor)(fine)[0]) * 0.001
            errors[anchor] = insertion - np.interp(fine + 0.0005, t, s)
        # From the rest mean (where the model starts) only the smoothed noise of the current
        # sample is left; from the first sample, that sample's noise offsets the whole steer.
        assert np.sqrt(np.mean(errors[True] ** 2)) < 0.06
        assert abs(np.mean(errors[True][fine > 6.2])) < 0.03
        if seed == 4:
            assert abs(np.mean(errors[False][fine > 6.2])) > 0.1
