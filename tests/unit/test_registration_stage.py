"""RegistrationStage and TwoFrameTargetingMonitor on their own (no scheduler)."""

from __future__ import annotations

import numpy as np
import pytest

from components.planning.workspace import in_reachable_workspace
from components.registration import RegistrationStage
from components.registration.targeting import TwoFrameTargetingMonitor
from twin.core.component import ComponentContext
from twin.core.errors import ScenarioError

PERIOD_NS = 25_000_000


def stage(seed=1, **params):
    st = RegistrationStage(
        "registration", PERIOD_NS, params, ComponentContext("registration", seed)
    )
    return st, st.initialize(0)


def test_reachable_target_and_registration_errors():
    st, out = stage(seed=3)
    true = out["target_true"]
    registered = out["target_registered"]
    assert in_reachable_workspace(true, (45.0, 55.0), 200.0)
    m = st.metrics()
    assert 1.5 < m["fre_mm"] < 6.0
    assert m["icp_rms_after_mm"] < m["icp_rms_before_mm"]
    assert m["tre_true_mm"] == pytest.approx(np.linalg.norm(registered - true))
    assert 0.0 < m["tre_true_mm"] < 5.0
    np.testing.assert_allclose(st.step(PERIOD_NS, {})["target_true"], true)


def test_repeats_with_the_seed_and_differs_between_seeds():
    _, a = stage(seed=4)
    _, b = stage(seed=4)
    _, c = stage(seed=5)
    np.testing.assert_array_equal(a["target_registered"], b["target_registered"])
    assert not np.allclose(a["target_true"], c["target_true"])


def test_point_mode_uses_the_given_true_registration():
    st, out = stage(
        target_mode="point",
        target_ct_mm=[10.0, 0.0, -40.0],
        ct2em_translation_mm=[5.0, 0.0, 100.0],
        lung_motion=False,
    )
    np.testing.assert_allclose(out["target_true"], [15.0, 0.0, 60.0])
    assert st.metrics()["tre_true_mm"] < 5.0


def test_without_icp_aims_with_the_fiducial_registration():
    st, _ = stage(seed=2, use_icp=False)
    m = st.metrics()
    assert m["tre_true_mm"] == pytest.approx(m["tre_fiducial_mm"])


def test_bad_workspace_is_a_scenario_error():
    with pytest.raises(ScenarioError):
        stage(insertion_mm=[60.0, 40.0])


def monitor_step(mon, z_tip, registered, true, insertion):
    pose = np.array([0.0, 0.0, z_tip, 0.0, 0.0, 0.0, 1.0])
    return mon.step(
        0,
        {
            "tip2em": pose,
            "target_registered": np.asarray(registered, dtype=float),
            "target_true": np.asarray(true, dtype=float),
            "insertion_mm": np.array([insertion]),
        },
    )


def test_monitor_stops_at_the_registered_plane_and_scores_both_frames():
    ctx = ComponentContext("monitor", 1)
    mon = TwoFrameTargetingMonitor("monitor", 4_000_000, {}, ctx)
    mon.initialize(0)
    registered, true = [1.0, 0.0, 50.0], [1.0, 2.0, 51.0]
    monitor_step(mon, 0.0, registered, true, 0.0)
    monitor_step(mon, 49.9, registered, true, 49.9)
    assert not mon.finished
    monitor_step(mon, 50.0, registered, true, 50.0)
    assert mon.finished
    m = mon.metrics()
    assert m["targeting_error_mm"] == pytest.approx(1.0)
    assert m["targeting_error_tracker_mm"] == pytest.approx(1.0)
    assert m["targeting_error_ct_mm"] == pytest.approx(np.sqrt(1.0 + 4.0 + 1.0))
    assert m["trajectory_length_mm"] == pytest.approx(50.0)
    events = ctx.drain_events()
    assert [name for name, _ in events] == ["steer_finished"]
    monitor_step(mon, 60.0, registered, true, 60.0)
    assert ctx.drain_events() == []


def test_monitor_stops_at_max_insertion():
    mon = TwoFrameTargetingMonitor(
        "monitor", 4_000_000, {"max_insertion_mm": 30.0}, ComponentContext("monitor", 1)
    )
    mon.initialize(0)
    monitor_step(mon, 30.0, [0.0, 0.0, 50.0], [0.0, 0.0, 50.0], 30.0)
    assert mon.finished and mon.reason == "maximum insertion"
    assert mon.metrics()["targeting_error_ct_mm"] == pytest.approx(20.0)


def registered_target(seed=1, **params):
    from components.registration import RegisteredTarget

    rt = RegisteredTarget("registered", 4_000_000, params, ComponentContext("registered", seed))
    return rt, rt.initialize(0)


def test_registered_target_carries_a_fixed_rigid_error_along_the_moving_target():
    from components.registration.transforms import invert_transform, transform_points

    rt, out = registered_target(seed=3)
    m = rt.metrics()
    assert 1.5 < m["fre_mm"] < 6.0
    assert m["icp_rms_after_mm"] < m["icp_rms_before_mm"]
    # at initialize the target is where the true registration placed it
    np.testing.assert_allclose(out["target_true"], [5.0, -4.0, 60.0])
    assert m["tre_true_mm"] == pytest.approx(
        np.linalg.norm(out["target_registered"] - out["target_true"])
    )
    assert 0.0 < m["tre_true_mm"] < 3.0
    error = rt.ct2em_estimated @ invert_transform(rt.ct2em_true)
    np.testing.assert_allclose(rt.error_em, error)
    # the target moves (breathing): the registered one follows, through the same E
    for moved in ([5.0, -4.0, 62.0], [6.5, -3.0, 58.0]):
        step = rt.step(4_000_000, {"target_true": np.array(moved)})
        np.testing.assert_allclose(step["target_true"], moved)
        np.testing.assert_allclose(step["target_registered"], transform_points(error, moved))
        assert np.linalg.norm(step["target_registered"] - moved) < 5.0
    assert rt.metrics()["offset_max_mm"] > 0.0


def test_registered_target_repeats_with_the_seed_and_without_icp_is_the_fiducial_one():
    a, _ = registered_target(seed=4)
    b, _ = registered_target(seed=4)
    c, _ = registered_target(seed=5)
    np.testing.assert_array_equal(a.error_em, b.error_em)
    assert not np.allclose(a.error_em, c.error_em)
    f, _ = registered_target(seed=2, use_icp=False, target_mode="point")
    assert f.metrics()["tre_true_mm"] == pytest.approx(f.metrics()["tre_fiducial_mm"])


def test_registered_target_registers_when_told_with_the_same_draws():
    from components.registration import RegisteredTarget

    at_start, _ = registered_target(seed=6)
    later = RegisteredTarget("registered", 4_000_000, {}, ComponentContext("registered", 6))
    later.set_initial_inputs({"register": np.array([0.0])})
    out = later.initialize(0)
    assert not later.registered
    # before the registration the registered target is the true one, and nothing is counted
    moved = np.array([5.0, -4.0, 61.0])
    out = later.step(0, {"target_true": moved, "register": np.array([0.0])})
    np.testing.assert_allclose(out["target_registered"], moved)
    assert "offset_max_mm" not in later.metrics()
    out = later.step(4_000_000, {"target_true": moved, "register": np.array([1.0])})
    assert later.registered
    events = later.ctx.drain_events()
    assert [name for name, _ in events] == ["registered"]
    assert events[0][1]["fre_mm"] == pytest.approx(at_start.metrics()["fre_mm"])
    np.testing.assert_array_equal(later.error_em, at_start.error_em)
    # a later high input does not register again
    error = later.error_em.copy()
    later.step(8_000_000, {"target_true": moved, "register": np.array([1.0])})
    np.testing.assert_array_equal(later.error_em, error)


def test_registered_target_is_placed_by_the_placement_input():
    from components.registration import RegisteredTarget

    rt = RegisteredTarget("registered", 4_000_000, {}, ComponentContext("registered", 2))
    rt.set_initial_inputs({"target_placement": np.array([-3.0, 7.0, 45.0])})
    out = rt.initialize(0)
    np.testing.assert_allclose(out["target_true"], [-3.0, 7.0, 45.0])
    assert rt.metrics()["tre_true_mm"] == pytest.approx(
        np.linalg.norm(out["target_registered"] - out["target_true"])
    )
    # NaN (the unconnected default) keeps the parameter
    nan = RegisteredTarget("registered", 4_000_000, {}, ComponentContext("registered", 2))
    nan.set_initial_inputs({"target_placement": np.full(3, np.nan)})
    np.testing.assert_allclose(nan.initialize(0)["target_true"], [5.0, -4.0, 60.0])
