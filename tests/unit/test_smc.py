"""Sliding-mode controller: the sign of the switching law, and a closed loop in pure Python.

The closed loop runs the controller (40 Hz) and the setpoint generator (250 Hz) with a local,
exact constant-curvature plant (r = 100 mm) and the steer monitor, on targets sampled uniformly in
the seed's reachable workspace: it validates the controller design that the scenarios use.
"""

import arc_plant
import numpy as np
import pytest
from arc_plant import pose_of_transform
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from components.controllers import SlidingModeController, sliding_mode_command
from components.needle.monitor import SteerMonitor
from components.needle.setpoint import SetpointGenerator
from components.needle.stop import StopRule
from components.planning import TargetSource, in_reachable_workspace
from components.tracking import AuroraTracker
from twin.core.component import ComponentContext

CONTROL_PERIOD_NS = 25_000_000
LINK_PERIOD_NS = 4_000_000
TICK_NS = 1_000_000
RADIUS_MM = 100.0


def make(cls, name, period_ns, seed=0, **params):
    return cls(name, period_ns, params, ComponentContext(name, seed))


def pose_of(rotation, position):
    return np.concatenate([position, rotation.as_quat()])


def target_angle_in_tip(pose, target):
    """Angle of the target in the tip's x-y plane, and its tip-frame coordinates."""
    rotation = Rotation.from_quat(pose[3:])
    e = rotation.inv().apply(np.asarray(target) - pose[:3])
    return np.arctan2(e[1], e[0]), e


def roll_only(pose, target, steps=200, dt_s=0.025):
    """Apply the controller's rotation command as a pure roll about the tip's z axis."""
    controller = make(SlidingModeController, "controller", CONTROL_PERIOD_NS)
    rotation = Rotation.from_quat(pose[3:])
    for k in range(steps):
        command = controller.step(k * CONTROL_PERIOD_NS, {"tip2em": pose, "target": target})
        rotation = rotation * Rotation.from_rotvec([0.0, 0.0, command["command"][1] * dt_s])
        pose = pose_of(rotation, pose[:3])
    return pose


# --- the sign of the switching law -----------------------------------------------------------


def test_plant_convention_bends_toward_minus_y_and_rolls_positively():
    """The convention the law is derived from: body angular velocity [v/r, 0, omega]."""
    twist = np.zeros((4, 4))
    twist[:3, :3] = skew([1.0 / RADIUS_MM, 0.0, 0.0])
    twist[2, 3] = 1.0
    moved = expm(10.0 * twist)
    assert moved[1, 3] < 0.0 and moved[1, 2] < 0.0  # tip moved and points toward -y
    rolled = Rotation.from_rotvec([0.0, 0.0, 0.1])  # omega > 0 turns x toward +y
    assert rolled.apply([1.0, 0.0, 0.0])[1] > 0.0


def test_target_on_plus_x_rolls_positive_and_ends_on_minus_y():
    start = pose_of(Rotation.identity(), np.zeros(3))
    target = np.array([10.0, 0.0, 50.0])
    v, omega = sliding_mode_command(start, target, 5.0, 2 * np.pi)
    assert v == 5.0 and omega == pytest.approx(2 * np.pi)
    angle, e = target_angle_in_tip(roll_only(start, target), target)
    # Chattering about -y by at most one control step of rotation (2 pi / 40 rad).
    assert abs(angle + np.pi / 2) <= 2 * np.pi * 0.025 + 1e-9
    assert e[1] < -9.0


@pytest.mark.parametrize("target_xy", [(-10.0, 0.0), (0.0, 10.0), (7.0, 7.0), (-3.0, 8.0)])
def test_any_side_converges_to_minus_y(target_xy):
    start = pose_of(Rotation.identity(), np.zeros(3))
    target = np.array([*target_xy, 50.0])
    if target_xy[0] < 0:
        assert sliding_mode_command(start, target, 5.0, 2 * np.pi)[1] < 0.0
    angle, _ = target_angle_in_tip(roll_only(start, target), target)
    assert abs(angle + np.pi / 2) <= 2 * np.pi * 0.025 + 1e-9


def test_converges_from_arbitrary_tip_poses():
    rng = np.random.default_rng(3)
    for _ in range(20):
        start = pose_of(Rotation.random(random_state=rng), rng.normal(scale=20.0, size=3))
        target = rng.normal(scale=30.0, size=3)
        if target_angle_in_tip(start, target)[1][2] <= 0.0:
            continue
        angle, _ = target_angle_in_tip(roll_only(start, target), target)
        assert abs(angle + np.pi / 2) <= 2 * np.pi * 0.025 + 1e-9


def test_target_on_minus_y_holds_still():
    start = pose_of(Rotation.identity(), np.zeros(3))
    assert sliding_mode_command(start, np.array([0.0, -10.0, 50.0]), 5.0, 2 * np.pi) == (5.0, 0.0)


def test_target_behind_or_in_plane_stops_rotating_and_inserts_straight():
    start = pose_of(Rotation.from_rotvec([0.3, -0.2, 1.0]), np.array([1.0, 2.0, 3.0]))
    z_tip = Rotation.from_quat(start[3:]).apply([0.0, 0.0, 1.0])
    x_tip = Rotation.from_quat(start[3:]).apply([1.0, 0.0, 0.0])
    controller = make(SlidingModeController, "controller", CONTROL_PERIOD_NS)
    for target in (start[:3] - 5.0 * z_tip + 4.0 * x_tip, start[:3] + 4.0 * x_tip):
        out = controller.step(0, {"tip2em": start, "target": target})
        assert list(out["command"]) == [5.0, 0.0]


def test_controller_is_a_pure_function_of_its_inputs():
    inputs = {"tip2em": pose_of(Rotation.identity(), np.zeros(3)), "target": [1.0, 2.0, 60.0]}
    first = make(SlidingModeController, "a", CONTROL_PERIOD_NS, insertion_speed_mm_per_s=3.0)
    second = make(SlidingModeController, "b", CONTROL_PERIOD_NS, insertion_speed_mm_per_s=3.0)
    outputs = [first.step(t, inputs)["command"] for t in (0, 25_000_000)]
    outputs.append(second.step(0, inputs)["command"])
    assert all(np.array_equal(o, [3.0, 2 * np.pi]) for o in outputs)


# --- closed loop -----------------------------------------------------------------------------


def skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def arc_step(transform, insertion_mm, roll_rad):
    """Exact motion over one step with constant insertion and roll increments (SE(3) exp)."""
    return arc_plant.arc_step(transform, insertion_mm, roll_rad, RADIUS_MM)


@pytest.mark.parametrize(
    ("insertion_mm", "roll_rad"), [(0.02, 0.025), (1e-6, 1e-5), (0.0, 0.5), (3.0, 0.0), (5.0, -2.0)]
)
def test_the_closed_form_arc_step_is_scipys_exponential_of_the_twist(insertion_mm, roll_rad):
    """The plant the closed loops step against (tests/arc_plant.py) is expm of the twist."""
    twist = np.zeros((4, 4))
    twist[:3, :3] = skew([insertion_mm / RADIUS_MM, 0.0, roll_rad])
    twist[2, 3] = insertion_mm
    start = np.eye(4)
    start[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix()
    start[:3, 3] = [1.0, -2.0, 30.0]
    np.testing.assert_allclose(
        arc_step(start, insertion_mm, roll_rad), start @ expm(twist), rtol=0, atol=1e-12
    )


def steer(seed, noise_std_mm=0.0, noise_std_deg=0.0, duration_s=40.0):
    """One steer, stopped by the stop rule on the MEASURED tip; returns the stop rule's event
    data, the target and the monitor's metrics (the true tip scored at the stop)."""
    source = make(TargetSource, "target", CONTROL_PERIOD_NS, seed, mode="reachable_cone")
    target = np.asarray(source.initialize(0)["target"])
    tracker = make(
        AuroraTracker,
        "tracker",
        CONTROL_PERIOD_NS,
        seed,
        noise_std_mm=noise_std_mm,
        noise_std_deg=noise_std_deg,
    )
    controller = make(SlidingModeController, "controller", CONTROL_PERIOD_NS, seed)
    setpoints = make(SetpointGenerator, "setpoints", LINK_PERIOD_NS, seed)
    monitor = make(SteerMonitor, "monitor", LINK_PERIOD_NS, seed)
    stop = make(StopRule, "stop", LINK_PERIOD_NS, seed)
    for component in (tracker, controller, setpoints, monitor, stop):
        component.initialize(0)
    transform = np.eye(4)
    true_pose = pose_of_transform(transform)
    command = np.zeros(2)
    measured = true_pose
    insertion, roll = 0.0, 0.0
    # Exact instants of both rates (25 ms is not a multiple of 4 ms), in schedule order: the
    # controller's command at t reaches the setpoint generator at t; the plant's pose at t + h
    # comes from its step at t.
    for tick in range(int(duration_s * 1e9) // TICK_NS):
        t = tick * TICK_NS
        if t % CONTROL_PERIOD_NS == 0:
            measured = tracker.step(t, {"true_tip2em": true_pose})["measured_tip2em"]
            command = controller.step(t, {"tip2em": measured, "target": target})["command"]
        if t % LINK_PERIOD_NS == 0:
            out = setpoints.step(t, {"command": command})
            new_insertion, new_roll = out["insertion_mm"][0], out["base_roll_rad"][0]
            stopped = stop.step(
                t,
                {
                    "tip2em": measured,
                    "target": target,
                    "insertion_mm": [new_insertion],
                    "enable": [1.0],
                },  # fmt: skip
            )["stop"]
            monitor.step(
                t,
                {
                    "tip2em": true_pose,
                    "target": target,
                    "insertion_mm": [insertion],
                    "stop": stopped,
                },  # fmt: skip
            )
            events = stop.ctx.drain_events()
            if events:
                assert [name for name, _ in events] == ["steer_finished"]
                return events[0][1], target, monitor.metrics()
            transform = arc_step(transform, new_insertion - insertion, new_roll - roll)
            true_pose = pose_of_transform(transform)
            insertion, roll = new_insertion, new_roll
    raise AssertionError(f"seed {seed}: the steer did not finish in {duration_s} s")


def test_closed_loop_reaches_sampled_targets_noise_free():
    errors = []
    for seed in range(10):
        finish, target, metrics = steer(seed)
        assert in_reachable_workspace(target)
        assert finish["reason"] == "estimated tip reached the target plane"
        assert finish["insertion_mm"] >= target[2]
        errors.append(metrics["targeting_error_mm"])
    assert np.mean(errors) < 0.5, errors
    assert np.max(errors) < 1.0, errors


def test_closed_loop_with_6dof_noise_stays_under_a_millimetre():
    """The seed's figure: continuous SMC with 6DOF feedback, under 1 mm (section 3.8.1)."""
    errors = [steer(seed, 0.1, 0.2)[2]["targeting_error_mm"] for seed in range(5)]
    assert np.mean(errors) < 1.0, errors
