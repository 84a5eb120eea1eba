"""The planner in the loop, the true vessels and their clearance: plan once in the plan window
around the vessels the system was told, hand over waypoints; the truth places and scores."""

import math

import numpy as np
import pytest

from components.planning.planner import check_trajectory
from components.planning.stage import PlanningStage
from components.planning.vessels import (
    NO_VESSELS,
    ClearanceMonitor,
    VesselAnatomy,
    crossing_vessels,
    vessels_from_vector,
    vessels_to_vector,
)
from components.rotations import POSE_IDENTITY
from twin.core.component import ABORT_EVENT, ComponentContext
from twin.core.errors import ScenarioError

PERIOD_NS = 25_000_000
LAUNCH = np.asarray(POSE_IDENTITY, dtype=float)
TARGET = np.array([4.0, -3.0, 60.0])


def anatomy(seed=1, **params):
    params = {"margin_mm": 1.0, **params}
    vessels = VesselAnatomy("vessels", PERIOD_NS, params, ComponentContext("vessels", seed))
    vessels.set_initial_inputs({"target": TARGET})
    return vessels, vessels.initialize(0)["vessels"]


def make(seed=1, **params):
    stage = PlanningStage("planner", PERIOD_NS, params, ComponentContext("planner", seed))
    stage.initialize(0)
    return stage


def step(stage, window, tip=LAUNCH, target=TARGET, vessels=NO_VESSELS, k=0):
    return stage.step(
        k * PERIOD_NS,
        {
            "plan_window": np.array([window]),
            "target": np.asarray(target, dtype=float),
            "launch2em": np.asarray(tip, dtype=float),
            "vessels": np.asarray(vessels, dtype=float),
        },
    )


def test_vessel_ports_round_trip_and_empty_slots_are_nan():
    _, value = anatomy(seed=3)
    capsules = vessels_from_vector(value)
    assert len(capsules) == 2
    np.testing.assert_array_equal(vessels_to_vector(capsules), value)
    assert len(vessels_from_vector(NO_VESSELS)) == 0


@pytest.mark.parametrize("seed", [1, 3, 5, 6])
def test_the_true_vessels_cross_the_straight_path_and_leave_a_plan(seed):
    truth, value = anatomy(seed=seed)
    scene = vessels_from_vector(value)
    assert len(scene) >= 1 and truth.metrics()["scenes_drawn"] >= 1
    stage = make(seed=seed)
    out = step(stage, 1.0, vessels=value)
    assert out["plan_ready"] == [1.0]
    trajectory = stage.result.trajectory
    check = check_trajectory(trajectory, scene.signed_distance, stage.limits, check_step_mm=0.1)
    assert check.ok, check.problem
    assert trajectory.max_curvature_per_mm <= 1.0 / 100.0 + 1e-12
    np.testing.assert_allclose(trajectory.positions_mm[-1], TARGET, atol=1e-6)
    # a straight needle would not keep the plan's clearance from them
    chord = np.linspace(0.0, 1.0, 400)[:, None] * TARGET
    assert scene.signed_distance(chord).min() < stage.limits.required_clearance_mm


def test_waits_for_the_window_then_plans_once_and_reports_ready():
    _, value = anatomy()
    stage = make()
    out = step(stage, 0.0, vessels=value)
    assert out["plan_ready"] == [0.0]
    np.testing.assert_allclose(out["waypoint"], TARGET)
    out = step(stage, 1.0, vessels=value, k=1)
    assert out["plan_ready"] == [1.0]
    assert [name for name, _ in stage.ctx.drain_events()] == ["planned"]
    first = stage.result
    step(stage, 1.0, vessels=value, k=2)  # a later window does not plan again
    assert stage.result is first
    metrics = stage.metrics()
    assert metrics["planned"] == 1.0 and metrics["vessels"] == 2.0
    assert metrics["plan_attempts"] >= 1.0


def test_the_waypoint_pursues_the_plan_to_its_last_joint_fixed_in_em():
    _, value = anatomy(seed=5)
    stage = make(seed=5, lookahead_mm=10.0)
    step(stage, 1.0, vessels=value)
    trajectory = stage.result.trajectory
    assert len(trajectory.segments) > 1
    s = trajectory.arc_length_mm
    last_joint = trajectory.segments[-1].start_arc_length_mm
    assert last_joint > 10.0
    expected = trajectory.positions_mm[np.searchsorted(s, 10.0)]
    np.testing.assert_allclose(step(stage, 0.0, k=1)["waypoint"], expected)
    # the tip partway to the last joint: the pursuit point is 10 mm further along
    partway = int(np.searchsorted(s, 0.5 * last_joint))
    out = step(stage, 0.0, tip=trajectory.poses[partway], k=3)
    pursued = trajectory.positions_mm[np.searchsorted(s, s[partway] + 10.0)]
    np.testing.assert_allclose(out["waypoint"], pursued)
    # it never moves back along the plan
    np.testing.assert_allclose(step(stage, 0.0, tip=LAUNCH, k=4)["waypoint"], pursued)
    # past the last joint the plan is one arc to the target: the waypoint is the target
    beyond = trajectory.poses[int(np.searchsorted(s, last_joint + 0.5))]
    np.testing.assert_allclose(step(stage, 0.0, tip=beyond, k=5)["waypoint"], TARGET)
    # without following, the waypoint is the target all along
    plain = make(seed=5, follow_plan=False)
    step(plain, 1.0, vessels=value)
    np.testing.assert_allclose(step(plain, 0.0, k=1)["waypoint"], TARGET)


def test_free_space_plans_one_arc_and_hands_over_the_target():
    stage = make()
    out = step(stage, 1.0)
    assert len(stage.result.trajectory.segments) == 1
    np.testing.assert_allclose(out["waypoint"], TARGET)


def test_an_unreachable_target_aborts_with_a_reason():
    stage = make(plan_attempts=2)
    out = step(stage, 1.0, target=[60.0, 0.0, 5.0])
    events = stage.ctx.drain_events()
    assert out == {} and stage.result is None
    assert events[0][0] == ABORT_EVENT
    assert "no plan from the launch pose to the target" in events[0][1]["reason"]
    assert "in 2 searches" in events[0][1]["reason"]


def test_crossing_vessels_keep_clear_of_the_ends():
    rng = np.random.default_rng(0)
    vessels = crossing_vessels(rng, np.zeros(3), TARGET, 4, (1.0, 2.0), 1.5, 8.0)
    assert len(vessels) == 4
    assert vessels.signed_distance(np.zeros(3)) > 8.0 - 1e-9
    assert vessels.signed_distance(TARGET) > 8.0 - 1e-9


def test_clearance_is_scored_against_the_true_vessels():
    _, value = anatomy(seed=3)
    scene = vessels_from_vector(value)
    monitor = ClearanceMonitor("clearance", PERIOD_NS, {}, ComponentContext("clearance", 0))
    monitor.initialize(0)
    centre = 0.5 * (scene.starts[0] + scene.ends[0])
    far = np.array([*(centre + [0.0, 0.0, 30.0]), 0.0, 0.0, 0.0, 1.0])
    out = monitor.step(0, {"tip2em": far, "vessels": value})
    assert out["clearance_mm"][0] > 0.0
    inside = np.array([*centre, 0.0, 0.0, 0.0, 1.0])
    out = monitor.step(PERIOD_NS, {"tip2em": inside, "vessels": value})
    m = monitor.metrics()
    assert m["steered_min_clearance_mm"] == pytest.approx(out["clearance_mm"][0])
    assert m["steered_min_clearance_mm"] < 0.0 and m["vessel_touched"] == 1.0
    assert ClearanceMonitor.ROLE == "scorer" and VesselAnatomy.ROLE == "model"


def test_bad_parameters_are_scenario_errors():
    with pytest.raises(ScenarioError, match="vessel_radius_mm"):
        anatomy(vessel_radius_mm=[2.0, 1.0])
    with pytest.raises(ScenarioError, match="n_vessels"):
        anatomy(n_vessels=5)
    with pytest.raises(ScenarioError, match="min_radius_mm"):
        make(min_radius_mm=-1.0)
    assert math.isfinite(make().limits.required_clearance_mm)


def test_scene_shapes_draw_the_plan_and_the_vessels_it_avoided_once_planned():
    _, value = anatomy(seed=3)
    stage = make(seed=3)
    assert stage.scene_shapes("em") == []
    step(stage, 1.0, vessels=value)
    shapes = stage.scene_shapes("em")
    names = [s.name for s in shapes]
    assert names[0] == "plan" and len(names) == 1 + len(stage.scene)
    np.testing.assert_allclose(shapes[0].points_mm[-1], TARGET, atol=1e-6)
    assert shapes[1].width_mm == 2 * stage.scene.radii[0]
