"""End to end: the calibration bench makes every calibration file again, and finds the truth.

Each file in calibration/ says how it was made (``made_by``: the bench scenario, seed and
``--set``); the test runs that scenario, fits the recording with the command's own function and
finds the file's content exactly. The values are then checked against the truth they estimate
(read here from the truth components, which the fits never read).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from components.calibration.robot import BenchCalibrationError, run_fit
from components.cli.calibrate import bench_calibration
from components.estimators.deadband import calibrate_deadband
from twin.recording.reader import open_recording
from twin.runner.run import RunOptions, run_scenario
from twin.scenario.load import load_scenario, parse_overrides

ROOT = Path(__file__).resolve().parents[2]
FILES = sorted((ROOT / "calibration").glob("*.json"))


def made_by(path):
    content = json.loads(path.read_text())
    made = content["made_by"]
    scenario = (path.parent / made["scenario"]).resolve()
    return content, (scenario, made["seed"], tuple(made["set"]))


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """One bench run per distinct (scenario, seed, --set) among the files."""
    out = {}
    for path in FILES:
        _, key = made_by(path)
        if key not in out:
            scenario, seed, overrides = key
            folder = tmp_path_factory.mktemp("bench")
            result = run_scenario(
                scenario,
                RunOptions(
                    seed=seed,
                    overrides=parse_overrides(list(overrides)),
                    out_dir=folder,
                    foxglove=False,
                ),
            )
            assert result.status == "completed" and result.reason == "bench.schedule_done"
            out[key] = Path(result.mcap)
    return out


def test_there_are_calibration_files_for_every_kind():
    kinds = {json.loads(p.read_text())["calibration"] for p in FILES}
    assert kinds == {"tracker-noise", "needle-radius", "torsion"}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_each_calibration_file_is_made_again_from_its_recording(recordings, path):
    content, key = made_by(path)
    regenerated = bench_calibration(
        content["calibration"], recordings[key], path, content["made_by"].get("tracker")
    )
    assert regenerated == content


def truth_of(key, component):
    scenario, seed, overrides = key
    loaded = load_scenario(scenario, seed=seed, overrides=parse_overrides(list(overrides)))
    return loaded.component(component).params


def file_named(name):
    return made_by(ROOT / "calibration" / name)


def test_the_calibrated_values_are_near_the_truth_they_estimate(recordings):
    noise, key = file_named("tracker-noise.json")
    for tracker, dof in (("tracker", 6), ("tracker5", 5), ("tracker3", 3)):
        truth = truth_of(key, tracker)
        # a standard deviation pooled over 3 axes of n samples spreads by 1 / sqrt(2 * 3n)
        # (2.9 % for the bench's 200): the margin is two of that (the gaps are 0.9-4.5 %)
        rel = 2.0 / math.sqrt(6 * noise["fit"][tracker]["samples"])
        assert noise["parameters"][f"measurement_std_mm_{dof}dof"] == pytest.approx(
            truth["noise_std_mm"], rel=rel
        )
        if dof != 3:
            assert noise["parameters"][f"measurement_std_deg_{dof}dof"] == pytest.approx(
                truth["noise_std_deg"], rel=rel
            )
    radius, key = file_named("needle-radius.json")
    assert radius["parameters"]["radius_mm"] == pytest.approx(
        truth_of(key, "needle")["radius_mm"], rel=0.01
    )
    torsion, key = file_named("torsion-stick-slip.json")
    roll_offset = math.degrees(truth_of(key, "transmission")["start_offset_needle_roll"])
    params = torsion["parameters"]
    # the angles' gaps to the truth are 0.01-0.05 deg (the tip roll averaged over 200 samples
    # of 0.2 deg noise spreads by 0.014 deg): 0.3 deg is the margin
    assert params["roll_offset_deg"] == pytest.approx(roll_offset, abs=0.3)
    assert params["initial_twist_deg"] == pytest.approx(twist_at_rest_deg(recordings[key]), abs=0.3)
    plateau = calibrate_deadband(ROOT / "fmus/build/torsion.fmu", 35.0, model="stick_slip")
    # +3.1 deg: the roll carriage lags the commanded base at 180 deg/s (docs/calibration-bench.md)
    assert 2.5 < params["deadband_deg"] - plateau.deadband_deg < 3.7
    # the loop while inserting (the insert_sweep window: 35 mm on at 5 mm/s, 360 deg/s): each
    # edge lags by the carriage too, +3.7 deg left and +3.3 deg right of the FMU driven directly
    inserting = calibrate_deadband(
        ROOT / "fmus/build/torsion.fmu",
        35.0,
        model="stick_slip",
        insertion_speed_mm_per_s=5.0,
        rate_deg_per_s=360.0,
        amplitude_deg=180.0,
    )
    assert 3.0 < params["left_deg"] - inserting.left_deg < 4.4
    assert 2.6 < params["right_deg"] - inserting.right_deg < 4.0


def twist_at_rest_deg(mcap):
    """The truth torsion's twist (``torsion.twist_rad``) averaged over the bench's rest window."""
    recording = open_recording(mcap)
    window = {t: m["code"] for _, t, m in recording.decoded_messages(["bench/window"])}
    rest = [t for t, code in window.items() if code == 0]
    twist = [
        m["value"]
        for _, t, m in recording.decoded_messages(["torsion/twist_rad"])
        if rest[0] <= t <= rest[-1]
    ]
    return math.degrees(np.mean(twist))


def test_on_another_truth_the_same_command_gives_that_truths_parameters(recordings):
    """The asymmetric deadband (C_l 217, C_r 29 deg): a full width of about 246 deg and a
    band centred 94 deg from the untwisted roll."""
    asymmetric, key = file_named("torsion-asymmetric.json")
    truth = truth_of(key, "torsion")
    width = truth["asymmetric.left_deg"] + truth["asymmetric.right_deg"]
    params = asymmetric["parameters"]
    assert params["deadband_deg"] == pytest.approx(width, rel=0.03)
    roll_offset = math.degrees(truth_of(key, "transmission")["start_offset_needle_roll"])
    centre = roll_offset + (truth["asymmetric.left_deg"] - truth["asymmetric.right_deg"]) / 2
    assert params["roll_offset_deg"] == pytest.approx(centre, abs=0.3)  # 151.34 vs 151.30
    # the twist after the homing, from the untwisted roll (the band's centre is 94 deg from it):
    # 25.36 deg against the truth torsion's 25.36
    twist = params["initial_twist_deg"] - (params["roll_offset_deg"] - roll_offset)
    assert twist == pytest.approx(twist_at_rest_deg(recordings[key]), abs=0.3)
    stick_slip, _ = file_named("torsion-stick-slip.json")
    assert abs(params["deadband_deg"] - stick_slip["parameters"]["deadband_deg"]) > 100.0


@pytest.mark.parametrize("fit", ["torsion", "needle-radius"])
def test_a_fit_refuses_a_tracker_that_is_not_there_or_not_6dof(recordings, fit):
    _, key = file_named("torsion-stick-slip.json")
    with pytest.raises(BenchCalibrationError, match=r"--tracker tracker3: expected a 6DOF tracker"):
        run_fit(fit, recordings[key], "tracker3")
    listed = r"\(trackers: tracker \(6DOF\), tracker3 \(3DOF\), tracker5 \(5DOF\)\)"
    with pytest.raises(
        BenchCalibrationError, match=r"--tracker nosuch: no such tracker.*" + listed
    ):
        run_fit(fit, recordings[key], "nosuch")
