"""The unfiltered estimators, the AngularErrorMonitor and the deadband calibration, alone."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.estimators import (
    AngularErrorMonitor,
    DeadbandLookupEstimator,
    FiniteDifferenceAxis,
    RigidRollEstimator,
    angular_error_deg,
    calibrate_deadband,
    finite_difference_axis,
)
from components.estimators.baselines import pose_from_axis_and_roll
from components.estimators.deadband import DeadbandModel
from components.rotations import join_pose, quat_about_z, quat_from_rotvec, quat_multiply
from twin.core.component import ComponentContext

PERIOD_NS = 25_000_000
TORSION_FMU = Path(__file__).resolve().parents[2] / "fmus" / "build" / "torsion.fmu"


def make(cls, **params):
    component = cls("est", PERIOD_NS, params, ComponentContext("est", 0))
    component.initialize(0)
    return component


def inputs(pose, base_roll=0.0, insertion=0.0, visible=1.0, dof=5.0):
    return {
        "measured_tip2em": np.asarray(pose, dtype=float),
        "status": np.array([0.1, visible, dof]),
        "insertion_mm": np.array([insertion]),
        "base_roll_rad": np.array([base_roll]),
    }


def arc(radius_mm, step_mm, n):
    """Positions on a planar arc from the origin along +z, curving toward -y (unicycle)."""
    s = np.arange(n) * step_mm
    phi = s / radius_mm
    positions = np.column_stack(
        [np.zeros(n), radius_mm * (np.cos(phi) - 1.0), radius_mm * np.sin(phi)]
    )
    tangents = np.column_stack([np.zeros(n), -np.sin(phi), np.cos(phi)])
    return s, positions, tangents


@pytest.mark.parametrize("window", [10, 20])
def test_finite_difference_axis_on_an_arc(window):
    radius, step = 100.0, 0.125
    s, positions, tangents = arc(radius, step, 60)
    axis = finite_difference_axis(positions, window)
    # The chord is the tangent at its midpoint, and lags the end's tangent by n step / (2 r).
    mid = 0.5 * (s[-1] + s[-1 - window]) / radius
    np.testing.assert_allclose(axis, [0.0, -math.sin(mid), math.cos(mid)], atol=1e-12)
    lag = math.degrees(math.acos(float(axis @ tangents[-1])))
    assert lag == pytest.approx(math.degrees(window * step / (2 * radius)), rel=1e-6)
    assert finite_difference_axis(positions[:window], window) is None

    component = make(FiniteDifferenceAxis, window=window)
    for k, p in enumerate(positions):
        out = component.step(k * PERIOD_NS, inputs(join_pose(p, [0, 0, 0, 1.0]), 0.3, s[k], dof=3))
    np.testing.assert_allclose(out["axis"], axis, atol=1e-12)
    expected = pose_from_axis_and_roll(positions[-1], axis, 0.3)
    np.testing.assert_allclose(out["estimated_tip2em"], expected, atol=1e-12)


def test_finite_difference_axis_holds_while_not_inserting():
    component = make(FiniteDifferenceAxis, window=10)
    rng = np.random.default_rng(0)
    for k in range(30):
        noisy = join_pose(0.5 * rng.standard_normal(3), [0, 0, 0, 1.0])
        out = component.step(k * PERIOD_NS, inputs(noisy, dof=3))
    np.testing.assert_array_equal(out["axis"], [0.0, 0.0, 1.0])


def test_pose_from_axis_and_roll_is_exact_on_a_planar_arc():
    roll = 0.8
    truth = quat_multiply(quat_about_z(roll), quat_from_rotvec([0.3, 0.0, 0.0]))
    axis = Rotation.from_quat(truth).apply([0.0, 0.0, 1.0])
    estimate = pose_from_axis_and_roll(np.zeros(3), axis, roll)
    assert angular_error_deg(estimate[3:7], truth) < 1e-9


def test_rigid_roll_uses_the_base_roll_and_never_the_measured_roll():
    component = make(RigidRollEstimator, roll_offset_deg=10.0)
    q = quat_from_rotvec([0.1, -0.2, 0.0])
    out = component.step(0, inputs(join_pose([1.0, 2.0, 3.0], q), base_roll=0.5))
    rolled = quat_multiply(q, quat_about_z(1.3))
    again = make(RigidRollEstimator, roll_offset_deg=10.0).step(
        0, inputs(join_pose([1.0, 2.0, 3.0], rolled), base_roll=0.5)
    )
    np.testing.assert_array_equal(out["estimated_tip2em"], again["estimated_tip2em"])
    axis = Rotation.from_quat(q).apply([0.0, 0.0, 1.0])
    expected = pose_from_axis_and_roll(np.array([1.0, 2.0, 3.0]), axis, 0.5 + math.radians(10))
    np.testing.assert_allclose(out["estimated_tip2em"], expected, atol=1e-7)


def test_deadband_lookup_carries_the_hysteresis_state():
    component = make(DeadbandLookupEstimator, deadband="static", deadband_deg=30.0)
    pose = join_pose(np.zeros(3), [0, 0, 0, 1.0])
    rolls = []
    for k, base_deg in enumerate([0.0, 10.0, 40.0, 30.0, 20.0, 0.0, -20.0]):
        out = component.step(k * PERIOD_NS, inputs(pose, math.radians(base_deg)))
        rolls.append(
            math.degrees(2 * math.atan2(out["estimated_tip2em"][5], out["estimated_tip2em"][6]))
        )
    # Starts at the right edge (tip 15 deg behind); reversing waits the full 30 deg.
    np.testing.assert_allclose(rolls, [-15.0, -5.0, 25.0, 25.0, 25.0, 15.0, -5.0], atol=1e-9)


def test_deadband_model_edges():
    asym = DeadbandModel.from_params(
        {"deadband": "asymmetric", "left_deg": 217.0, "right_deg": 29.0}
    )
    r, dtip, slope = asym.step(0.0, math.radians(100.0))
    assert math.degrees(r) == pytest.approx(-29.0) and slope == 0.0
    assert math.degrees(dtip) == pytest.approx(71.0)
    r, dtip, slope = asym.step(r, math.radians(-200.0))
    assert math.degrees(r) == pytest.approx(171.0) and dtip == 0.0 and slope == 1.0


def test_angular_error_is_eq_3_13_and_sign_invariant():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b = Rotation.random(2, random_state=rng).as_quat()
        d_r = Rotation.from_quat(a).as_matrix() @ Rotation.from_quat(b).as_matrix().T
        eq_3_13 = math.degrees(math.acos(np.clip((np.trace(d_r) - 1.0) / 2.0, -1.0, 1.0)))
        assert angular_error_deg(a, b) == pytest.approx(eq_3_13, abs=1e-6)
        assert angular_error_deg(-a, b) == pytest.approx(eq_3_13, abs=1e-6)
    tiny = quat_from_rotvec([0.0, 0.0, 1e-9])
    assert angular_error_deg(tiny, [0, 0, 0, 1.0]) == pytest.approx(math.degrees(1e-9), rel=1e-6)


def test_angular_error_monitor_metrics_and_phases():
    monitor = AngularErrorMonitor(
        "ekf_error", PERIOD_NS, {"active_phases": ["steer"]}, ComponentContext("ekf_error", 0)
    )
    monitor.initialize(0)
    truth = join_pose(np.zeros(3), [0, 0, 0, 1.0])
    assert math.isnan(monitor.metrics()["mean_angular_error_deg"])
    monitor.ctx.phase = "homing"
    monitor.step(
        0, {"true_tip2em": truth, "estimated_tip2em": join_pose([0, 0, 5.0], quat_about_z(1.0))}
    )
    monitor.ctx.phase = "steer"
    for k, deg in enumerate([2.0, 4.0, 9.0]):
        estimate = join_pose([0.0, 0.3, 0.0], -quat_about_z(math.radians(deg)))
        out = monitor.step(k * PERIOD_NS, {"true_tip2em": truth, "estimated_tip2em": estimate})
    assert out["angular_error"][0] == pytest.approx(9.0)
    metrics = monitor.metrics()
    assert metrics["mean_angular_error_deg"] == pytest.approx(5.0)
    assert metrics["max_angular_error_deg"] == pytest.approx(9.0)
    assert metrics["mean_position_error_mm"] == pytest.approx(0.3)
    assert metrics["samples"] == 3.0


@pytest.mark.parametrize(
    ("model", "params", "left", "right"),
    [
        ("deadband", {"deadband_deg": 30.0}, 15.0, 15.0),
        ("asymmetric", {"asymmetric.left_deg": 217.0, "asymmetric.right_deg": 29.0}, 217.0, 29.0),
    ],
)
def test_calibration_recovers_the_known_models_from_their_loops(
    built_fmus, model, params, left, right
):
    cal = calibrate_deadband(TORSION_FMU, 20.0, model=model, fmu_params=params)
    assert cal.left_deg == pytest.approx(left, abs=0.05)
    assert cal.right_deg == pytest.approx(right, abs=0.05)
    assert cal.plateau_widths_deg == pytest.approx([left + right] * 4, abs=0.5)


def test_calibration_of_the_truth_model_widens_with_insertion(built_fmus):
    shallow = calibrate_deadband(TORSION_FMU, 0.0)
    deep = calibrate_deadband(TORSION_FMU, 75.0)
    assert 70.0 < shallow.deadband_deg < 85.0 and 75.0 < np.mean(shallow.plateau_widths_deg) < 85.0
    assert 135.0 < deep.deadband_deg < 155.0
    assert shallow.params()["deadband"] == "static"
