"""TipEKF alone: Jacobians, convergence, the deadband control run, measurement invariances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from components.estimators import RigidRollEstimator, TipEKF
from components.estimators.deadband import DeadbandModel
from components.estimators.ekf import axis_residual
from components.needle.model import NeedleModel
from components.rotations import (
    join_pose,
    quat_about_z,
    quat_angle_between,
    quat_conjugate,
    quat_from_rotvec,
    quat_from_z_axis,
    quat_multiply,
    quat_normalize,
    quat_to_rotvec,
    quat_z_axis,
)
from twin.core.component import ComponentContext

PERIOD_NS = 25_000_000
H_S = PERIOD_NS / 1e9


def make_ekf(**params) -> TipEKF:
    return TipEKF("ekf", PERIOD_NS, params, ComponentContext("ekf", 0))


def error_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Error state [dp, dtheta, dr] taking mean a to mean b (dtheta in a's tip frame)."""
    dtheta = quat_to_rotvec(quat_multiply(quat_conjugate(a[3:7]), b[3:7]))
    return np.concatenate([b[0:3] - a[0:3], dtheta, [b[7] - a[7]]])


def perturb(state: np.ndarray, dx: np.ndarray) -> np.ndarray:
    quat = quat_normalize(quat_multiply(state[3:7], quat_from_rotvec(dx[3:6])))
    return np.concatenate([state[0:3] + dx[0:3], quat, [state[7] + dx[6]]])


@pytest.mark.parametrize(
    ("r_deg", "base_increment_deg", "slope"),
    [(0.0, 5.0, 1.0), (-10.0, 9.0, 0.0), (12.0, -9.0, 0.0)],
    ids=["inside-band", "dragged-right", "dragged-left"],
)
def test_transition_jacobian_matches_finite_differences(r_deg, base_increment_deg, slope):
    ekf = make_ekf(sensor="5dof", deadband="static", deadband_deg=30.0)
    quat = quat_normalize(np.array([0.1, -0.2, 0.3, 0.9]))
    state = np.concatenate([[1.0, -2.0, 30.0], quat, [math.radians(r_deg)]])
    ds, db = 0.125, math.radians(base_increment_deg)
    nominal, f = ekf.transition(state, ds, db)
    assert f[6, 6] == slope
    eps = 1e-6
    numeric = np.empty((7, 7))
    for i in range(7):
        dx = np.zeros(7)
        dx[i] = eps
        plus = ekf.transition(perturb(state, dx), ds, db)[0]
        minus = ekf.transition(perturb(state, -dx), ds, db)[0]
        numeric[:, i] = (error_between(nominal, plus) - error_between(nominal, minus)) / (2 * eps)
    np.testing.assert_allclose(f, numeric, atol=1e-6)
    if slope == 0.0:
        assert np.abs(f[3:6, 6]).max() > 0.5  # a dragged tip couples the roll to r


def simulate_truth(n_steps, deadband_deg, seed, base_rate_rad_per_s=math.pi / 2):
    """A unicycle steer with a static-deadband truth: insertion 5 mm/s, the base turning in
    segments of alternating direction (1 s left, 1.5 s right, ...)."""
    model = NeedleModel("unicycle", radius_mm=100.0)
    band = DeadbandModel.from_params({"deadband": "static", "deadband_deg": deadband_deg})
    x = model.initial_state()
    r = band.initial_state("right_edge")
    x[3:7] = quat_about_z(r)
    insertion = base = 0.0
    rows = []
    for k in range(n_steps):
        direction = 1.0 if (k // 50) % 2 else -1.0
        db = direction * base_rate_rad_per_s * H_S * (1.0 if k % 7 else -1.0)
        ds = 5.0 * H_S
        r, dtip, _ = band.step(r, db)
        x = model.advance(x, np.array([ds / H_S, dtip / H_S]), H_S)
        insertion += ds
        base += db
        rows.append((x.copy(), insertion, base))
    return rows


def measure(x, sensor, rng, std_mm=0.1, std_deg=0.2):
    p = x[0:3] + std_mm * rng.standard_normal(3)
    q = x[3:7]
    if sensor == "6dof":
        q = quat_multiply(q, quat_from_rotvec(math.radians(std_deg) * rng.standard_normal(3)))
    elif sensor == "5dof":
        tilt = math.radians(std_deg) * np.array([*rng.standard_normal(2), 0.0])
        q = quat_from_z_axis(quat_z_axis(quat_multiply(q, quat_from_rotvec(tilt))))
    return join_pose(p, q)


def run_filter(component, rows, sensor, seed):
    rng = np.random.default_rng(seed)
    component.initialize(0)
    errors = []
    dof = {"6dof": 6.0, "5dof": 5.0, "3dof": 3.0}[sensor]
    for k, (x, insertion, base) in enumerate(rows):
        out = component.step(
            k * PERIOD_NS,
            {
                "measured_tip2em": measure(x, sensor, rng),
                "status": np.array([0.1, 1.0, dof]),
                "insertion_mm": np.array([insertion]),
                "base_roll_rad": np.array([base]),
            },
        )
        errors.append(math.degrees(quat_angle_between(out["estimated_tip2em"][3:7], x[3:7])))
    return np.array(errors), out


def test_6dof_ekf_converges_from_a_wrong_start():
    rows = simulate_truth(240, 0.0, seed=1)
    ekf = make_ekf(sensor="6dof")
    rng = np.random.default_rng(5)
    ekf.initialize(0)
    x0, ins0, base0 = rows[0]
    inputs = {
        "measured_tip2em": measure(x0, "6dof", rng),
        "status": np.array([0.1, 1.0, 6.0]),
        "insertion_mm": np.array([ins0]),
        "base_roll_rad": np.array([base0]),
    }
    ekf.step(0, inputs)
    ekf.position = ekf.position + np.array([1.5, -1.0, 0.5])
    ekf.quat = quat_multiply(ekf.quat, quat_from_rotvec(np.radians([8.0, -5.0, 20.0])))
    ekf.cov = np.diag([4.0] * 3 + [math.radians(30.0) ** 2] * 3 + [0.0])
    for k, (x, insertion, base) in enumerate(rows[1:], start=1):
        inputs = {
            "measured_tip2em": measure(x, "6dof", rng),
            "status": np.array([0.1, 1.0, 6.0]),
            "insertion_mm": np.array([insertion]),
            "base_roll_rad": np.array([base]),
        }
        out = ekf.step(k * PERIOD_NS, inputs)
    estimate = out["estimated_tip2em"]
    assert np.linalg.norm(estimate[0:3] - x[0:3]) < 0.1
    assert math.degrees(quat_angle_between(estimate[3:7], x[3:7])) < 0.3
    assert out["uncertainty"][0] < 0.1 and out["uncertainty"][2] < 0.3


def test_5dof_ekf_recovers_the_roll_through_the_deadband_and_beats_rigid():
    """The control run: static-deadband truth (2C = 30 deg), the EKF models it."""
    rows = simulate_truth(400, 30.0, seed=2)
    ekf = make_ekf(sensor="5dof", deadband="static", deadband_deg=30.0)
    rigid = RigidRollEstimator("rigid", PERIOD_NS, {}, ComponentContext("rigid", 0))
    ekf_errors, out = run_filter(ekf, rows, "5dof", seed=3)
    rigid_errors, _ = run_filter(rigid, rows, "5dof", seed=3)
    assert ekf_errors.mean() < 2.0
    assert rigid_errors.mean() > 8.0
    assert ekf_errors.mean() < 0.25 * rigid_errors.mean()
    assert out["uncertainty"][2] < 5.0


def test_5dof_ekf_with_a_wrong_prior_roll_converges():
    rows = simulate_truth(400, 30.0, seed=4)
    ekf = make_ekf(
        sensor="5dof",
        deadband="static",
        deadband_deg=30.0,
        initial_hysteresis="left_edge",
        initial_hysteresis_std_deg=20.0,
    )
    errors, _ = run_filter(ekf, rows, "5dof", seed=5)
    assert errors[0] > 25.0
    assert errors[-80:].mean() < 3.0


def test_3dof_ekf_tracks_a_steer():
    rows = simulate_truth(400, 30.0, seed=6)
    ekf = make_ekf(sensor="3dof", deadband="static", deadband_deg=30.0, measurement_std_mm=0.1)
    errors, out = run_filter(ekf, rows, "3dof", seed=7)
    assert errors.mean() < 5.0


def started_ekf(sensor):
    ekf = make_ekf(sensor=sensor, deadband="static", deadband_deg=30.0)
    ekf.initialize(0)
    q = quat_normalize(np.array([0.05, -0.1, 0.3, 0.95]))
    inputs = {
        "measured_tip2em": join_pose(np.array([0.1, 0.2, 0.3]), q),
        "status": np.array([0.1, 1.0, 6.0]),
        "insertion_mm": np.array([0.0]),
        "base_roll_rad": np.array([0.0]),
    }
    ekf.step(0, inputs)
    inputs["insertion_mm"] = np.array([0.125])
    inputs["base_roll_rad"] = np.array([0.05])
    ekf.predict(0.125, 0.05)
    return ekf


def snapshot(ekf):
    return ekf.state().copy(), ekf.cov.copy()


@pytest.mark.parametrize("sensor", ["6dof", "5dof"])
def test_q_and_minus_q_give_the_same_update(sensor):
    position = np.array([0.2, 0.1, 0.5])
    q = quat_normalize(np.array([0.06, -0.09, 0.32, 0.94]))
    results = []
    for sign in (1.0, -1.0):
        ekf = started_ekf(sensor)
        ekf.update(position, sign * q)
        results.append(snapshot(ekf))
    np.testing.assert_allclose(results[0][0], results[1][0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(results[0][1], results[1][1], rtol=0, atol=1e-15)
    assert not np.allclose(results[0][0], started_ekf(sensor).state())


def test_5dof_measurement_never_uses_the_roll():
    position = np.array([0.2, 0.1, 0.5])
    q = quat_normalize(np.array([0.06, -0.09, 0.32, 0.94]))
    ekf = started_ekf("5dof")
    ekf.update(position, q)
    reference = snapshot(ekf)
    for roll_deg in (1.0, 37.0, -120.0, 180.0):
        rolled = quat_multiply(q, quat_about_z(math.radians(roll_deg)))
        ekf = started_ekf("5dof")
        ekf.update(position, rolled)
        state, cov = snapshot(ekf)
        assert np.array_equal(state, reference[0]) and np.array_equal(cov, reference[1])


def test_axis_residual_is_the_tilt_in_the_tip_frame():
    q = quat_normalize(np.array([0.2, -0.1, 0.4, 0.9]))
    tilt = np.array([0.01, -0.02, 0.0])
    measured = quat_z_axis(quat_multiply(q, quat_from_rotvec(tilt)))
    np.testing.assert_allclose(axis_residual(q, measured), tilt[0:2], atol=1e-12)
    rolled = quat_multiply(q, quat_about_z(0.7))
    c, s = math.cos(0.7), math.sin(0.7)
    in_rolled_frame = np.array([c * tilt[0] + s * tilt[1], -s * tilt[0] + c * tilt[1]])
    np.testing.assert_allclose(axis_residual(rolled, measured), in_rolled_frame, atol=1e-12)


def test_invisible_samples_are_skipped_and_wrong_tracker_aborts():
    ekf = started_ekf("5dof")
    before = snapshot(ekf)
    out = ekf.step(
        PERIOD_NS,
        {
            "measured_tip2em": join_pose(np.array([9.0, 9.0, 9.0]), np.array([0, 0, 0, 1.0])),
            "status": np.array([0.1, 0.0, 5.0]),
            "insertion_mm": np.array([0.0]),
            "base_roll_rad": np.array([0.0]),
        },
    )
    assert np.linalg.norm(out["estimated_tip2em"][0:3] - before[0][0:3]) < 0.2
    assert np.trace(ekf.cov) > np.trace(before[1])
    six = make_ekf(sensor="6dof")
    six.initialize(0)
    six.step(
        0,
        {
            "measured_tip2em": join_pose(np.zeros(3), np.array([0, 0, 0, 1.0])),
            "status": np.array([0.1, 1.0, 5.0]),
            "insertion_mm": np.array([0.0]),
            "base_roll_rad": np.array([0.0]),
        },
    )
    events = six.ctx.drain_events()
    assert events and events[0][0] == "abort"
    assert "expects a tracker of at least 6 DOF, got status.dof 5" in events[0][1]["reason"]


def test_free_motion_noise_applies_only_while_not_steering():
    """Outside the gate's steer windows the tissue carries the tip: the filter widens its
    position uncertainty by free_process_std_mm; while steering it keeps the normal noise."""

    def position_std_after(enable):
        ekf = make_ekf(sensor="5dof", free_process_std_mm=0.1)
        ekf.initialize(0)
        inputs = {
            "measured_tip2em": join_pose(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])),
            "status": np.array([0.1, 1.0, 5.0]),  # visible once: the filter starts
            "insertion_mm": np.array([0.0]),
            "base_roll_rad": np.array([0.0]),
            "steer_enable": np.array([enable]),
        }
        out = ekf.step(0, inputs)
        inputs["status"] = np.array([0.1, 0.0, 5.0])  # then prediction only
        for n in range(1, 21):
            out = ekf.step(n * PERIOD_NS, inputs)
        return out["uncertainty"][0]

    assert position_std_after(0.0) > 2 * position_std_after(1.0)
    default = make_ekf(sensor="5dof")
    assert default.params["free_process_std_mm"] == 0.0


def test_free_consider_roll_keeps_roll_and_hysteresis_out_of_free_updates():
    """Outside steer windows with free_consider_roll, a measurement moves position and tilt
    but not the roll or the hysteresis state; the covariance stays symmetric and positive."""

    def run(consider, enable):
        ekf = make_ekf(sensor="5dof", free_process_std_mm=0.1, free_consider_roll=consider)
        ekf.initialize(0)
        tilted = quat_from_rotvec(np.array([0.05, -0.03, 0.0]))
        inputs = {
            "measured_tip2em": join_pose(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])),
            "status": np.array([0.1, 1.0, 5.0]),
            "insertion_mm": np.array([0.0]),
            "base_roll_rad": np.array([0.0]),
            "steer_enable": np.array([1.0]),
        }
        ekf.step(0, inputs)
        # insert while steering: roll becomes correlated with position and tilt
        for n in range(1, 41):
            inputs["insertion_mm"] = np.array([0.125 * n])
            inputs["measured_tip2em"] = join_pose(np.array([0.0, 0.0, 0.125 * n]), tilted)
            ekf.step(n * PERIOD_NS, inputs)
        roll_before = quat_to_rotvec(ekf.quat)[2]
        hysteresis_before = ekf.hysteresis_rad
        inputs["steer_enable"] = np.array([enable])
        inputs["measured_tip2em"] = join_pose(np.array([1.5, -1.0, 6.0]), np.array([0, 0, 0, 1.0]))
        for n in range(41, 61):
            ekf.step(n * PERIOD_NS, inputs)
        np.testing.assert_allclose(ekf.cov, ekf.cov.T, atol=1e-15)
        assert np.linalg.eigvalsh(ekf.cov).min() >= -1e-15
        return quat_to_rotvec(ekf.quat)[2] - roll_before, ekf.hysteresis_rad - hysteresis_before

    roll_change, hysteresis_change = run(consider=True, enable=0.0)
    assert abs(roll_change) < 1e-3 and hysteresis_change == pytest.approx(0.0, abs=1e-12)
    # without it (or while steering) the same measurements do move the roll
    full_roll_change, _ = run(consider=False, enable=0.0)
    assert abs(full_roll_change) > 10 * max(abs(roll_change), 1e-6)
