"""Piece-wise sliding-mode controller: the deadband plan, and its state machine in a closed loop.

The closed loop runs the controller (40 Hz) and the setpoint generator (250 Hz) against a small
pure-Python plant: exact constant-curvature arcs (r = 100 mm, SE(3) exponential) driven through a
backlash of the seed's widths (C_l 217 deg, C_r 29 deg), written here independently of
:class:`components.controllers.Deadband`.
"""

import math

import arc_plant
import numpy as np
import pytest

from components.controllers import Deadband, PiecewiseSlidingModeController
from components.controllers.piecewise import bevel_roll_error
from components.needle.setpoint import SetpointGenerator
from components.planning import TargetSource
from twin.core.component import ComponentContext

CONTROL_PERIOD_NS = 25_000_000
LINK_PERIOD_NS = 4_000_000
TICK_NS = 1_000_000
RADIUS_MM = 100.0
LEFT_DEG, RIGHT_DEG = 217.0, 29.0
MIDDLE_DEG = (RIGHT_DEG - LEFT_DEG) / 2.0


def make(cls, name, period_ns, seed=0, **params):
    return cls(name, period_ns, params, ComponentContext(name, seed))


# --- the deadband plan -----------------------------------------------------------------------


def run_backlash(tip, base, waypoints, left, right):
    """The plant's backlash, independent of Deadband: twist base - tip in [-left, right]."""
    for point in waypoints:
        base = point
        tip = min(max(tip, base - right), base + left)
    return tip, base


@pytest.mark.parametrize("delta_deg", [-170.0, -90.0, -5.0, 0.0, 5.0, 90.0, 175.0])
@pytest.mark.parametrize("twist_deg", [-LEFT_DEG, MIDDLE_DEG, 0.0, RIGHT_DEG])
def test_asymmetric_plan_turns_the_tip_by_delta_and_ends_mid_band(delta_deg, twist_deg):
    band = Deadband.from_parameters("asymmetric", 30.0, LEFT_DEG, RIGHT_DEG)
    tip, base = 1.0, 1.0 + math.radians(twist_deg)
    plan = band.waypoints(base, tip, math.radians(delta_deg))
    tip_end, base_end = run_backlash(
        tip, base, plan, math.radians(LEFT_DEG), math.radians(RIGHT_DEG)
    )
    turned = math.degrees(tip_end - tip)
    assert math.remainder(turned - delta_deg, 360.0) == pytest.approx(0.0, abs=1e-9)
    assert math.degrees(base_end - tip_end) == pytest.approx(MIDDLE_DEG, abs=1e-9)


def test_asymmetric_widths_set_the_push_waypoints():
    band = Deadband.from_parameters("asymmetric", 30.0, LEFT_DEG, RIGHT_DEG)
    mid = math.radians(MIDDLE_DEG)
    right = band.waypoints(mid, 0.0, math.radians(40.0))
    assert np.degrees(right) == pytest.approx([40.0 + RIGHT_DEG, 40.0 + MIDDLE_DEG])
    # a small left turn: a left push costs C_l, the right way round costs 320 deg of tip turn
    left = band.waypoints(mid, 0.0, math.radians(-40.0))
    assert np.degrees(left) == pytest.approx([-40.0 - LEFT_DEG, -40.0 + MIDDLE_DEG])


def test_plan_takes_the_shorter_way_round_through_an_asymmetric_band():
    """At the right edge, -170 deg (a left push: 246 deg of band first) costs more base travel
    than +190 deg; from mid-band both edges are 123 deg away and the smaller turn wins."""
    band = Deadband.from_parameters("asymmetric", 30.0, LEFT_DEG, RIGHT_DEG)
    at_right = band.waypoints(math.radians(RIGHT_DEG), 0.0, math.radians(-170.0))
    assert np.degrees(at_right) == pytest.approx([190.0 + RIGHT_DEG, 190.0 + MIDDLE_DEG])
    at_middle = band.waypoints(math.radians(MIDDLE_DEG), 0.0, math.radians(-170.0))
    assert np.degrees(at_middle) == pytest.approx([-170.0 - LEFT_DEG, -170.0 + MIDDLE_DEG])


def test_static_and_none_bands():
    static = Deadband.from_parameters("static", 30.0, LEFT_DEG, RIGHT_DEG)
    assert static.middle_twist_rad == 0.0
    assert np.degrees(static.waypoints(0.0, 0.0, math.radians(20.0))) == pytest.approx([35.0, 20.0])
    none = Deadband.from_parameters("none", 30.0, LEFT_DEG, RIGHT_DEG)
    assert np.degrees(none.waypoints(0.0, 0.0, math.radians(-20.0))) == pytest.approx([-20.0])


def test_bevel_roll_error_points_minus_y_at_the_target():
    pose = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    assert bevel_roll_error(pose, [0.0, -5.0, 30.0]) == pytest.approx(0.0)
    assert bevel_roll_error(pose, [5.0, 0.0, 30.0]) == pytest.approx(math.pi / 2)
    assert bevel_roll_error(pose, [-5.0, 0.0, 30.0]) == pytest.approx(-math.pi / 2)


def test_rejects_an_approach_gain_that_overshoots():
    with pytest.raises(Exception, match="approach_gain: expected a number in"):
        make(PiecewiseSlidingModeController, "controller", CONTROL_PERIOD_NS, approach_gain=1.0)


def test_outside_its_active_phases_it_commands_nothing():
    controller = make(
        PiecewiseSlidingModeController, "controller", CONTROL_PERIOD_NS, active_phases=["steer"]
    )
    controller.ctx.phase = "homing"
    inputs = {"tip2em": np.r_[0, 0, 0, 0, 0, 0, 1.0], "target": [5, 0, 40.0], "base_roll_rad": [0]}
    assert list(controller.step(0, inputs)["command"]) == [0.0, 0.0]
    assert controller.state == "idle"


# --- closed loop against arcs and a backlash -------------------------------------------------


def arc_step(transform, insertion_mm, roll_rad):
    """Exact motion of one step; closed form for the pure roll or pure insertion it commands."""
    if insertion_mm == 0.0:
        c, s = math.cos(roll_rad), math.sin(roll_rad)
        step = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        return transform @ step
    if roll_rad == 0.0:
        angle = insertion_mm / RADIUS_MM
        c, s = math.cos(angle), math.sin(angle)
        step = np.array(
            [[1, 0, 0, 0], [0, c, -s, -RADIUS_MM * (1 - c)], [0, s, c, RADIUS_MM * s], [0, 0, 0, 1]]
        )
        return transform @ step
    return arc_plant.arc_step(transform, insertion_mm, roll_rad, RADIUS_MM)


pose_of = arc_plant.pose_of_transform


def steer(seed, max_corrections=0, plant_twist_deg=0.0, duration_s=80.0):
    """One steer; returns the commands (t, v, omega), the plant twist trace and the final pose."""
    source = make(TargetSource, "target", CONTROL_PERIOD_NS, seed, mode="reachable_cone")
    target = np.asarray(source.initialize(0)["target"])
    controller = make(
        PiecewiseSlidingModeController,
        "controller",
        CONTROL_PERIOD_NS,
        seed,
        left_deg=LEFT_DEG,
        right_deg=RIGHT_DEG,
        max_corrections=max_corrections,
    )
    setpoints = make(SetpointGenerator, "setpoints", LINK_PERIOD_NS, seed)
    controller.initialize(0)
    setpoints.initialize(0)
    left, right = math.radians(LEFT_DEG), math.radians(RIGHT_DEG)
    transform = np.eye(4)
    command = np.zeros(2)
    insertion = base = 0.0
    tip = -math.radians(plant_twist_deg)
    commands, twists = [], []
    for tick in range(int(duration_s * 1e9) // TICK_NS):
        t = tick * TICK_NS
        if t % CONTROL_PERIOD_NS == 0:
            pose = pose_of(transform)
            command = controller.step(
                t, {"tip2em": pose, "target": target, "base_roll_rad": [base]}
            )["command"]
            commands.append((t, *command))
            if controller.state == "done":
                return np.array(commands), np.array(twists), pose, target, controller
        if t % LINK_PERIOD_NS == 0:
            out = setpoints.step(t, {"command": command})
            new_insertion, base = out["insertion_mm"][0], out["base_roll_rad"][0]
            new_tip = min(max(tip, base - right), base + left)
            transform = arc_step(transform, new_insertion - insertion, new_tip - tip)
            insertion, tip = new_insertion, new_tip
            twists.append((t, base - tip))
    raise AssertionError(f"seed {seed}: the steer did not finish in {duration_s} s")


@pytest.fixture(scope="module")
def steers():
    return [steer(seed) for seed in range(3)]


def test_it_never_rotates_while_inserting(steers):
    for commands, *_ in steers:
        assert np.all(commands[:, 1] * commands[:, 2] == 0.0)
        assert np.all(commands[:, 1] >= 0.0)


def test_segments_are_ten_millimetres_of_pure_insertion(steers):
    for commands, *_ in steers:
        inserting = commands[:, 1] > 0.0
        starts = np.flatnonzero(inserting & ~np.r_[False, inserting[:-1]])
        ends = np.flatnonzero(inserting & ~np.r_[inserting[1:], False])
        lengths = [commands[s : e + 1, 1].sum() * 0.025 for s, e in zip(starts, ends, strict=True)]
        assert len(lengths) >= 4
        # every segment but the last (cut short when the target passes behind the tip)
        assert lengths[:-1] == pytest.approx([10.0] * (len(lengths) - 1), abs=1e-9)
        assert 0.0 < lengths[-1] <= 10.0 + 1e-9


def test_each_reorientation_ends_mid_deadband(steers):
    """The plant's true twist while inserting is the band's middle, -94 deg."""
    for commands, twists, *_ in steers:
        inserting_times = commands[commands[:, 1] > 0.0, 0]
        twist_at = np.interp(inserting_times, twists[:, 0], twists[:, 1])
        assert np.degrees(twist_at) == pytest.approx(MIDDLE_DEG, abs=1.0)


def test_model_alone_points_the_bevel_and_reaches_the_targets(steers):
    """No correction: the deadband memory alone; the seed reports under 4 mm over ~50 mm."""
    for _, _, pose, target, controller in steers:
        assert np.linalg.norm(pose[:3] - target) < 1.0
        assert controller.corrections == 0
        assert controller.twist_estimate_rad == pytest.approx(math.radians(MIDDLE_DEG), abs=0.02)


def test_a_wrong_start_twist_is_corrected_by_the_tracker():
    """The memory assumes twist 0 at the start; the plant starts at the left edge."""
    commands, twists, pose, target, controller = steer(1, 1, plant_twist_deg=-LEFT_DEG)
    assert controller.corrections >= 1
    assert np.linalg.norm(pose[:3] - target) < 1.0
    assert controller.twist_estimate_rad == pytest.approx(twists[-1, 1], abs=0.02)


def test_disabled_controller_commands_zero_and_waits():
    controller = make(PiecewiseSlidingModeController, "controller", 25_000_000)
    inputs = {"tip2em": np.r_[0, 0, 0, 0, 0, 0, 1.0], "target": [5, 0, 40.0], "base_roll_rad": [0]}
    state = controller.state
    out = controller.step(0, {**inputs, "enable": np.array([0.0])})
    assert list(out["command"]) == [0.0, 0.0]
    assert controller.state == state
    assert list(controller.step(25_000_000, inputs)["command"]) != [0.0, 0.0]
