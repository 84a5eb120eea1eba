"""The planner in the loop: plan once in the plan window, hand over waypoints, score clearance."""

import math

import numpy as np
import pytest

from components.planning.planner import check_trajectory
from components.planning.stage import PlanningStage, crossing_vessels
from components.rotations import POSE_IDENTITY
from twin.core.component import ABORT_EVENT, ComponentContext
from twin.core.errors import ScenarioError

PERIOD_NS = 25_000_000
LAUNCH = np.asarray(POSE_IDENTITY, dtype=float)
TARGET = np.array([4.0, -3.0, 60.0])


def make(seed=1, **params):
    stage = PlanningStage("planner", PERIOD_NS, params, ComponentContext("planner", seed))
    stage.initialize(0)
    return stage


def step(stage, window, tip=LAUNCH, target=TARGET, k=0):
    return stage.step(
        k * PERIOD_NS,
        {
            "plan_window": np.array([window]),
            "target": np.asarray(target, dtype=float),
            "launch2em": np.asarray(tip, dtype=float),
            "true_tip2em": np.asarray(tip, dtype=float),
        },
    )


def test_waits_for_the_window_then_plans_once_and_reports_ready():
    stage = make()
    out = step(stage, 0.0)
    assert out["plan_ready"] == [0.0]
    np.testing.assert_allclose(out["waypoint"], TARGET)
    assert stage.result is None
    out = step(stage, 1.0, k=1)
    assert out["plan_ready"] == [1.0]
    events = stage.ctx.drain_events()
    assert [name for name, _ in events] == ["planned"]
    first = stage.result
    step(stage, 1.0, k=2)  # a later window does not plan again
    assert stage.result is first
    metrics = stage.metrics()
    assert metrics["planned"] == 1.0 and metrics["planning_time_s"] > 0.0
    assert metrics["vessels"] == 2.0


@pytest.mark.parametrize("seed", [1, 2, 5, 6, 7, 8])
def test_every_plan_respects_the_curvature_limit_and_clears_the_vessels(seed):
    stage = make(seed=seed)
    step(stage, 1.0)
    trajectory = stage.result.trajectory
    check = check_trajectory(
        trajectory, stage.scene.signed_distance, stage.limits, check_step_mm=0.1
    )
    assert check.ok, check.problem
    assert trajectory.max_curvature_per_mm <= 1.0 / 100.0 + 1e-12
    np.testing.assert_allclose(trajectory.positions_mm[-1], TARGET, atol=1e-6)
    # the vessels do cross the straight segment: a straight needle would not keep its clearance
    chord = np.linspace(0.0, 1.0, 400)[:, None] * TARGET
    assert stage.scene.signed_distance(chord).min() < stage.limits.required_clearance_mm


def test_the_waypoint_pursues_the_plan_to_its_last_joint_and_moves_with_the_target():
    stage = make(seed=2, lookahead_mm=10.0)
    step(stage, 1.0)
    trajectory = stage.result.trajectory
    assert len(trajectory.segments) > 1
    s = trajectory.arc_length_mm
    last_joint = trajectory.segments[-1].start_arc_length_mm
    assert last_joint > 10.0
    out = step(stage, 0.0, k=1)
    expected = trajectory.positions_mm[np.searchsorted(s, 10.0)]
    np.testing.assert_allclose(out["waypoint"], expected)
    # the target moved 2 mm (breathing): the plan moves with it
    moved = TARGET + [0.0, 2.0, 0.0]
    out = step(stage, 0.0, target=moved, k=2)
    np.testing.assert_allclose(out["waypoint"], expected + [0.0, 2.0, 0.0])
    # the tip partway to the last joint: the pursuit point is 10 mm further along
    partway = int(np.searchsorted(s, 0.5 * last_joint))
    out = step(stage, 0.0, tip=trajectory.poses[partway], k=3)
    pursued = trajectory.positions_mm[np.searchsorted(s, s[partway] + 10.0)]
    np.testing.assert_allclose(out["waypoint"], pursued)
    # it never moves back along the plan
    out = step(stage, 0.0, tip=LAUNCH, k=4)
    np.testing.assert_allclose(out["waypoint"], pursued)
    # past the last joint the plan is one arc to the target: the waypoint is the target
    beyond = trajectory.poses[int(np.searchsorted(s, last_joint + 0.5))]
    out = step(stage, 0.0, tip=beyond, k=5)
    np.testing.assert_allclose(out["waypoint"], TARGET)
    # without following, the waypoint is the target all along
    plain = make(seed=2, follow_plan=False)
    step(plain, 1.0)
    np.testing.assert_allclose(step(plain, 0.0, k=1)["waypoint"], TARGET)


def test_free_space_plans_one_arc_and_hands_over_the_target():
    stage = make(obstacles="none")
    out = step(stage, 1.0)
    trajectory = stage.result.trajectory
    assert len(trajectory.segments) == 1
    np.testing.assert_allclose(trajectory.positions_mm[-1], TARGET, atol=1e-6)
    np.testing.assert_allclose(out["waypoint"], TARGET)
    assert "steered_min_clearance_mm" not in stage.metrics()


def test_an_unreachable_target_aborts_with_a_reason():
    stage = make(obstacles="none")
    out = step(stage, 1.0, target=[60.0, 0.0, 5.0])
    events = stage.ctx.drain_events()
    assert out == {} and stage.result is None
    assert events[0][0] == ABORT_EVENT
    assert "no plan from the launch pose to the target" in events[0][1]["reason"]


def test_crossing_vessels_keep_clear_of_the_ends():
    rng = np.random.default_rng(0)
    vessels = crossing_vessels(rng, np.zeros(3), TARGET, 5, (1.0, 2.0), 1.5, 8.0)
    assert len(vessels) == 5
    assert vessels.signed_distance(np.zeros(3)) > 8.0 - 1e-9
    assert vessels.signed_distance(TARGET) > 8.0 - 1e-9


def test_bad_parameters_are_scenario_errors():
    with pytest.raises(ScenarioError, match="vessel_radius_mm"):
        make(vessel_radius_mm=[2.0, 1.0])
    with pytest.raises(ScenarioError, match="min_radius_mm"):
        make(min_radius_mm=-1.0)
    assert math.isfinite(make().limits.required_clearance_mm)


def test_scene_shapes_draw_the_plan_and_its_vessels_once_planned():
    stage = make(seed=2)
    assert stage.scene_shapes("em") == []
    step(stage, 1.0)
    shapes = stage.scene_shapes("em")
    names = [s.name for s in shapes]
    assert names[0] == "plan" and names.count("plan") == 1
    assert len(names) == 1 + len(stage.scene)
    np.testing.assert_allclose(shapes[0].points_mm[-1], TARGET, atol=1e-6)
    assert shapes[1].width_mm == 2 * stage.scene.radii[0]
