"""Steer monitor: the stopping rule, one event, the targeting error."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.needle.monitor import SteerMonitor
from twin.core.component import ComponentContext

PERIOD_NS = 4_000_000


def make(**params):
    monitor = SteerMonitor("monitor", PERIOD_NS, params, ComponentContext("monitor", 0))
    monitor.initialize(0)
    return monitor


def pose(position, rotation=None):
    rotation = Rotation.identity() if rotation is None else rotation
    return np.concatenate([np.asarray(position, dtype=float), rotation.as_quat()])


def test_fires_once_when_the_tip_reaches_the_target_plane():
    monitor = make()
    target = np.array([0.3, -0.4, 50.0])
    events = []
    for k in range(3000):
        z = 0.02 * k
        out = monitor.step(
            k * PERIOD_NS,
            {"tip2em": pose([0.0, 0.0, z]), "target": target, "insertion_mm": np.array([z])},
        )
        events += [(k, name, data) for name, data in monitor.ctx.drain_events()]
        if k == 0:
            assert out["progress"] == [pytest.approx(np.linalg.norm(target)), 50.0]
    [(k, name, data)] = events
    assert name == "steer_finished"
    assert k == 2500  # first z with 50 - z <= 0; no interpolation
    assert data["reason"] == "target reached plane"
    assert data["targeting_error_mm"] == pytest.approx(0.5, abs=1e-9)
    assert data["insertion_mm"] == pytest.approx(50.0)
    metrics = monitor.metrics()
    assert metrics["steer_finished"] == 1.0
    assert metrics["targeting_error_mm"] == data["targeting_error_mm"]
    assert metrics["final_tip_z_mm"] == pytest.approx(50.0)
    assert metrics["insertion_mm"] == pytest.approx(50.0)


def test_plane_follows_the_tip_axis_not_the_tracker_z():
    monitor = make()
    tilted = Rotation.from_rotvec([0.0, np.pi / 2, 0.0])  # tip z along tracker +x
    target = np.array([10.0, 0.0, 40.0])
    out = monitor.step(
        0, {"tip2em": pose([0.0, 0.0, 0.0], tilted), "target": target, "insertion_mm": [40.0]}
    )
    assert out["progress"][1] == pytest.approx(10.0)
    assert monitor.ctx.drain_events() == []
    out = monitor.step(
        PERIOD_NS,
        {"tip2em": pose([10.5, 0.0, 0.0], tilted), "target": target, "insertion_mm": [50.0]},
    )
    assert out["progress"] == [pytest.approx(np.hypot(0.5, 40.0)), pytest.approx(-0.5)]
    [(name, data)] = monitor.ctx.drain_events()
    assert data["reason"] == "target reached plane"
    assert data["targeting_error_mm"] == pytest.approx(np.hypot(0.5, 40.0))


def test_fires_at_maximum_insertion():
    monitor = make(max_insertion_mm=30.0)
    target = np.array([0.0, 0.0, 100.0])
    fired = []
    for k in range(200):
        out = monitor.step(
            k * PERIOD_NS,
            {"tip2em": pose([0, 0, k * 0.2]), "target": target, "insertion_mm": [k * 0.2]},
        )
        fired += monitor.ctx.drain_events()
    assert len(fired) == 1
    name, data = fired[0]
    assert name == "steer_finished" and data["reason"] == "maximum insertion"
    assert data["insertion_mm"] == pytest.approx(30.0)
    assert data["targeting_error_mm"] == pytest.approx(70.0)
    assert out["progress"][0] == pytest.approx(100.0 - 199 * 0.2)
    assert monitor.metrics()["final_tip_z_mm"] == pytest.approx(30.0)


def test_metrics_before_finishing():
    monitor = make()
    assert math.isnan(monitor.metrics()["targeting_error_mm"])
    monitor.step(0, {"tip2em": pose([0, 0, 1.0]), "target": [0, 0, 50.0], "insertion_mm": [1.0]})
    metrics = monitor.metrics()
    assert metrics["steer_finished"] == 0.0
    assert math.isnan(metrics["targeting_error_mm"])
    assert metrics["insertion_mm"] == 1.0 and metrics["final_tip_z_mm"] == 1.0


def test_plane_rule_needs_the_target_ahead_first():
    """A target still at its initial zeros (tip at the origin, depth 0) must not score 0 mm."""
    monitor = make()
    start = pose([0.0, 0.0, 0.0])
    monitor.step(0, {"tip2em": start, "target": np.zeros(3), "insertion_mm": [0.0]})
    assert monitor.ctx.drain_events() == []
    monitor.step(PERIOD_NS, {"tip2em": start, "target": [0, 0, 50.0], "insertion_mm": [0.0]})
    monitor.step(
        2 * PERIOD_NS,
        {"tip2em": pose([0, 0, 51.0]), "target": [0, 0, 50.0], "insertion_mm": [51.0]},
    )
    [(name, data)] = monitor.ctx.drain_events()
    assert data["reason"] == "target reached plane"
    assert data["targeting_error_mm"] == pytest.approx(1.0)
