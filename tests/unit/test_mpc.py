"""Model-predictive controller: the terminal-arc cost, one solve, determinism, a closed loop.

The closed loop runs the controller (40 Hz) and the setpoint generator (250 Hz) against exact
constant-curvature arcs (r = 100 mm, SE(3) exponential), as tests/unit/test_smc.py does for the
sliding-mode controller.
"""

import math

import arc_plant
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.controllers import MPCController, NeedleMPC
from components.controllers.mpc import arc_miss_squared
from components.needle.model import NeedleModel
from components.needle.setpoint import SetpointGenerator
from components.planning import TargetSource
from twin.core.component import ComponentContext
from twin.core.errors import ScenarioError

CONTROL_PERIOD_NS = 25_000_000
LINK_PERIOD_NS = 4_000_000
TICK_NS = 1_000_000
RADIUS_MM = 100.0
IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def make(cls, name, period_ns, seed=0, **params):
    return cls(name, period_ns, params, ComponentContext(name, seed))


@pytest.mark.parametrize("kappa", [0.0, 0.004, 0.01, 0.05])
@pytest.mark.parametrize("point", [(3.0, -4.0, 30.0), (-1.0, 2.0, 10.0), (0.0, -20.0, 50.0)])
def test_arc_miss_is_the_squared_distance_to_the_arc(kappa, point):
    s = np.linspace(0.0, 120.0, 200001)
    if kappa == 0.0:
        arc = np.column_stack([0 * s, 0 * s, s])
    else:
        arc = np.column_stack([0 * s, -(1 - np.cos(kappa * s)) / kappa, np.sin(kappa * s) / kappa])
    nearest = np.min(np.sum((arc - np.asarray(point)) ** 2, axis=1))
    assert arc_miss_squared(point, kappa) == pytest.approx(nearest, rel=1e-6, abs=1e-8)


def test_one_solve_is_bounded_and_turns_the_bevel_toward_the_target():
    """A target at +x: the bending direction -y reaches it rolling positively (see the SMC)."""
    mpc = NeedleMPC(NeedleModel("unicycle", radius_mm=RADIUS_MM))
    step = mpc.solve(IDENTITY, np.array([8.0, 0.0, 50.0]))
    assert step.success
    assert 0.0 <= step.insertion_speed_mm_per_s <= 5.0
    assert 0.0 < step.rotation_speed_rad_per_s <= 2.0 * math.pi
    mirrored = NeedleMPC(NeedleModel("unicycle", radius_mm=RADIUS_MM))
    assert mirrored.solve(IDENTITY, np.array([-8.0, 0.0, 50.0])).rotation_speed_rad_per_s < 0.0
    assert step.solve_ms > 0.0


def test_a_target_on_the_bending_side_needs_no_rotation():
    mpc = NeedleMPC(NeedleModel("unicycle", radius_mm=RADIUS_MM))
    # on the r = 100 mm arc: y = -(1 - cos(0.5)) 100, z = 100 sin(0.5)
    target = np.array([0.0, -100 * (1 - math.cos(0.5)), 100 * math.sin(0.5)])
    step = mpc.solve(IDENTITY, target)
    assert step.insertion_speed_mm_per_s == pytest.approx(5.0, abs=0.05)
    assert abs(step.rotation_speed_rad_per_s) < 0.05


def test_flexure_prediction_model_solves():
    mpc = NeedleMPC(NeedleModel("flexure"), steps=5, arc_radius_mm=120.0, substeps=2)
    step = mpc.solve(IDENTITY, np.array([6.0, 3.0, 45.0]))
    assert np.isfinite([step.insertion_speed_mm_per_s, step.rotation_speed_rad_per_s]).all()
    assert abs(step.rotation_speed_rad_per_s) <= 2.0 * math.pi


def test_same_inputs_give_the_same_commands():
    inputs = [
        {"tip2em": IDENTITY, "target": np.array([5.0, 4.0, 45.0])},
        {"tip2em": np.r_[0.1, 0.0, 0.2, 0.0, 0.0, 0.0087, 0.99996], "target": [5.0, 4.0, 45.0]},
        {"tip2em": np.r_[0.2, -0.1, 0.4, 0.0, 0.0, 0.0175, 0.99985], "target": [5.0, 4.0, 45.0]},
    ]
    runs = []
    for _ in range(2):
        controller = make(MPCController, "controller", CONTROL_PERIOD_NS)
        controller.initialize(0)
        runs.append(
            [controller.step(k * CONTROL_PERIOD_NS, i)["command"] for k, i in enumerate(inputs)]
        )
    assert np.array_equal(np.array(runs[0]), np.array(runs[1]))


def test_target_behind_the_tip_stops():
    controller = make(MPCController, "controller", CONTROL_PERIOD_NS)
    command = controller.step(0, {"tip2em": IDENTITY, "target": [3.0, 0.0, -1.0]})["command"]
    assert list(command) == [0.0, 0.0]


def test_bad_model_parameters_are_reported():
    with pytest.raises(ScenarioError, match="model_parameters"):
        make(MPCController, "controller", CONTROL_PERIOD_NS, model_parameters={"kink": 3.0})


def arc_step(transform, insertion_mm, roll_rad):
    return arc_plant.arc_step(transform, insertion_mm, roll_rad, RADIUS_MM)


pose_of = arc_plant.pose_of_transform


def steer(seed, duration_s=30.0):
    source = make(
        TargetSource,
        "target",
        CONTROL_PERIOD_NS,
        seed,
        mode="reachable_cone",
        insertion_mm=[40, 50],
    )
    target = np.asarray(source.initialize(0)["target"])
    controller = make(MPCController, "controller", CONTROL_PERIOD_NS, seed)
    setpoints = make(SetpointGenerator, "setpoints", LINK_PERIOD_NS, seed)
    controller.initialize(0)
    setpoints.initialize(0)
    transform, command = np.eye(4), np.zeros(2)
    insertion = roll = 0.0
    for tick in range(int(duration_s * 1e9) // TICK_NS):
        t = tick * TICK_NS
        if t % CONTROL_PERIOD_NS == 0:
            pose = pose_of(transform)
            if Rotation.from_quat(pose[3:]).inv().apply(target - pose[:3])[2] <= 0.0:
                return np.linalg.norm(pose[:3] - target), controller.metrics()
            command = controller.step(t, {"tip2em": pose, "target": target})["command"]
        if t % LINK_PERIOD_NS == 0:
            out = setpoints.step(t, {"command": command})
            new_insertion, new_roll = out["insertion_mm"][0], out["base_roll_rad"][0]
            transform = arc_step(transform, new_insertion - insertion, new_roll - roll)
            insertion, roll = new_insertion, new_roll
    raise AssertionError(f"seed {seed}: the steer did not finish in {duration_s} s")


def test_closed_loop_reaches_a_sampled_target_within_a_millimetre():
    error_mm, metrics = steer(0)
    assert error_mm < 1.0, error_mm
    # measured, not asserted: the machine's load decides
    assert metrics["solves"] > 0 and np.isfinite(metrics["solve_ms_mean"])


def test_a_warm_start_saved_for_another_horizon_restores_cold_and_solves():
    # twin fork --set controller.steps=15 restores the 10-step solver's warm start into a
    # 15-step solver: the warm start is dropped (a cold start), the rest restored
    inputs = {"tip2em": IDENTITY, "target": np.array([5.0, 4.0, 45.0])}
    saved_by = make(MPCController, "controller", CONTROL_PERIOD_NS)
    saved_by.initialize(0)
    saved_by.step(0, inputs)
    saved = saved_by.save_state()
    forked = make(MPCController, "controller", CONTROL_PERIOD_NS, steps=15)
    forked.initialize(0)
    forked.restore_state(saved)
    assert forked.mpc._guess.shape == (31,) and forked._solve_ms == saved_by._solve_ms
    cold = make(MPCController, "controller", CONTROL_PERIOD_NS, steps=15)
    cold.initialize(0)
    cold.mpc.last_rotation_rad_per_s = saved_by.mpc.last_rotation_rad_per_s
    expected = cold.step(CONTROL_PERIOD_NS, inputs)["command"]
    assert np.array_equal(forked.step(CONTROL_PERIOD_NS, inputs)["command"], expected)
