"""The stop rule (the system's, on its estimated tip) and the steer monitor (scores the truth)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.needle.monitor import SteerMonitor
from components.needle.stop import StopRule
from twin.core.component import ComponentContext

PERIOD_NS = 4_000_000


def make_stop(**params):
    rule = StopRule("stop", PERIOD_NS, params, ComponentContext("stop", 0))
    rule.initialize(0)
    return rule


def make_monitor():
    monitor = SteerMonitor("monitor", PERIOD_NS, {}, ComponentContext("monitor", 0))
    monitor.initialize(0)
    return monitor


def pose(position, rotation=None):
    rotation = Rotation.identity() if rotation is None else rotation
    return np.concatenate([np.asarray(position, dtype=float), rotation.as_quat()])


def stop_step(rule, k, tip, target, insertion, enable=1.0):
    return rule.step(
        k * PERIOD_NS,
        {
            "tip2em": np.asarray(tip, dtype=float),
            "target": np.asarray(target, dtype=float),
            "insertion_mm": np.array([insertion]),
            "enable": np.array([enable]),
        },
    )


def test_stop_rule_fires_once_when_the_estimated_tip_reaches_the_target_plane():
    rule = make_stop(dead_reckoning=False)
    target = np.array([0.3, -0.4, 50.0])
    events = []
    for k in range(3000):
        z = 0.02 * k
        out = stop_step(rule, k, pose([0.0, 0.0, z]), target, z)
        events += [(k, name, data) for name, data in rule.ctx.drain_events()]
        if k == 0:
            assert out["estimated_depth_mm"] == [pytest.approx(50.0)]
    [(k, name, data)] = events
    assert name == "steer_finished"
    assert k == 2500  # first z with 50 - z <= 0
    assert data["reason"] == "estimated tip reached the target plane"
    assert data["insertion_mm"] == pytest.approx(50.0)
    assert rule.metrics()["stopped_on_plane"] == 1.0
    assert stop_step(rule, 3000, pose([0, 0, 60.0]), target, 60.0)["stop"] == [1.0]


def test_stop_rule_dead_reckons_between_estimates_on_the_commanded_insertion():
    """An estimate every 25 ms (0.125 mm at 5 mm/s), the rule every 4 ms: the depth advances by
    the insertion commanded since the estimate, so the stop comes within one 4 ms step."""
    rule = make_stop()
    target = np.array([0.0, 0.0, 50.0])
    stopped_at = None
    estimate = pose([0.0, 0.0, 0.0])
    for k in range(4000):
        t_ms = 4 * k
        insertion = 0.005 * t_ms  # 5 mm/s
        if t_ms % 25 == 0 or k == 0:
            estimate = pose([0.0, 0.0, insertion])
        out = stop_step(rule, k, estimate, target, insertion)
        if out["stop"] == [1.0]:
            stopped_at = insertion
            break
    assert stopped_at is not None and 50.0 <= stopped_at < 50.0 + 0.02 + 1e-9


def test_stop_rule_follows_the_estimated_axis_not_the_tracker_z():
    rule = make_stop(dead_reckoning=False)
    tilted = Rotation.from_rotvec([0.0, np.pi / 2, 0.0])  # tip z along tracker +x
    target = np.array([10.0, 0.0, 4.0])
    out = stop_step(rule, 0, pose([0.0, 0.0, 0.0], tilted), target, 40.0)
    assert out["estimated_depth_mm"] == [pytest.approx(10.0)]
    assert rule.ctx.drain_events() == []
    stop_step(rule, 1, pose([10.5, 0.0, 0.0], tilted), target, 50.0)
    [(name, data)] = rule.ctx.drain_events()
    assert data["estimated_depth_mm"] == pytest.approx(-0.5)


def test_stop_rule_ignores_the_plane_far_from_the_target():
    """An axis not known yet (here: pointing back) 50 mm from the target ends nothing."""
    rule = make_stop(dead_reckoning=False)
    backwards = Rotation.from_rotvec([np.pi, 0.0, 0.0])
    stop_step(rule, 0, pose([0, 0, 0.0]), [0, 0, 50.0], 0.0)
    stop_step(rule, 1, pose([0, 0, 0.5], backwards), [0, 0, 50.0], 0.5)
    assert rule.ctx.drain_events() == [] and not rule.stopped
    stop_step(rule, 2, pose([0, 0, 49.0]), [0, 0, 50.0], 49.0)
    stop_step(rule, 3, pose([0, 0, 50.1]), [0, 0, 50.0], 50.1)
    [(name, _)] = rule.ctx.drain_events()
    assert name == "steer_finished"


def test_stop_rule_fires_at_maximum_insertion():
    rule = make_stop(max_insertion_mm=30.0, dead_reckoning=False)
    fired = []
    for k in range(200):
        stop_step(rule, k, pose([0, 0, k * 0.2]), [0.0, 0.0, 100.0], k * 0.2)
        fired += rule.ctx.drain_events()
    [(name, data)] = fired
    assert name == "steer_finished" and data["reason"] == "maximum insertion"
    assert data["insertion_mm"] == pytest.approx(30.0)


def test_stop_rule_waits_while_disabled_and_needs_the_target_ahead_first():
    """Outside a breath hold nothing is decided; a target still at zeros (depth 0) never counts."""
    rule = make_stop(dead_reckoning=False)
    stop_step(rule, 0, pose([0, 0, 0.0]), np.zeros(3), 0.0)
    stop_step(rule, 1, pose([0, 0, 60.0]), [0, 0, 50.0], 60.0, enable=0.0)
    assert rule.ctx.drain_events() == [] and not rule.stopped
    stop_step(rule, 2, pose([0, 0, 10.0]), [0, 0, 50.0], 10.0)
    stop_step(rule, 3, pose([0, 0, 51.0]), [0, 0, 50.0], 51.0)
    [(name, _)] = rule.ctx.drain_events()
    assert name == "steer_finished"


def monitor_step(monitor, k, tip, target, stop):
    return monitor.step(
        k * PERIOD_NS,
        {
            "tip2em": np.asarray(tip, dtype=float),
            "target": np.asarray(target, dtype=float),
            "insertion_mm": np.array([float(k)]),
            "stop": np.array([stop]),
        },
    )


def test_monitor_scores_the_true_tip_when_the_system_stops_and_decides_nothing():
    monitor = make_monitor()
    target = [0.3, -0.4, 50.0]
    for k in range(10):
        monitor_step(monitor, k, pose([0.0, 0.0, 49.5 + 0.1 * k]), target, 0.0)
    assert math.isnan(monitor.metrics()["targeting_error_mm"])
    out = monitor_step(monitor, 10, pose([0.0, 0.0, 49.8]), target, 1.0)
    assert out["progress"] == [pytest.approx(np.hypot(0.5, 0.2)), pytest.approx(0.2)]
    monitor_step(monitor, 11, pose([0.0, 0.0, 55.0]), target, 1.0)
    m = monitor.metrics()
    assert m["steer_finished"] == 1.0
    assert m["targeting_error_mm"] == pytest.approx(np.hypot(0.5, 0.2))
    assert m["stop_depth_mm"] == pytest.approx(0.2)  # stopped before the target plane
    assert m["final_tip_z_mm"] == pytest.approx(49.8)
    assert monitor.ctx.drain_events() == []  # a scorer raises nothing a phase could end on
    assert SteerMonitor.ROLE == "scorer" and StopRule.ROLE == "decision"
