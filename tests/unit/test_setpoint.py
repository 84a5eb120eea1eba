"""Setpoint generator: velocity commands integrated into cumulative setpoints."""

import numpy as np
import pytest

from components.needle.setpoint import SetpointGenerator
from twin.core.component import ComponentContext
from twin.core.errors import ScenarioError

PERIOD_NS = 4_000_000


def make(**params):
    generator = SetpointGenerator("setpoints", PERIOD_NS, params, ComponentContext("setpoints", 0))
    generator.initialize(0)
    return generator


def run(generator, command, steps, start=0):
    out = {}
    for k in range(start, start + steps):
        out = generator.step(k * PERIOD_NS, {"command": np.asarray(command, dtype=float)})
    return out["insertion_mm"][0], out["base_roll_rad"][0]


def test_integrates_the_held_command_over_the_period():
    generator = make()
    out = generator.step(0, {"command": np.array([5.0, 2.0])})
    assert out["insertion_mm"] == [pytest.approx(5.0 * 0.004)]
    assert out["base_roll_rad"] == [pytest.approx(2.0 * 0.004)]
    insertion, roll = run(generator, [5.0, 2.0], 249, start=1)
    assert insertion == pytest.approx(5.0, rel=1e-12)
    assert roll == pytest.approx(2.0, rel=1e-12)
    insertion, roll = run(generator, [0.0, -1.0], 250, start=250)
    assert insertion == pytest.approx(5.0, rel=1e-12)
    assert roll == pytest.approx(1.0, rel=1e-12)


def test_commands_beyond_the_limits_are_clipped():
    insertion, roll = run(make(), [50.0, 100.0], 250)
    assert insertion == pytest.approx(10.0, rel=1e-12)
    assert roll == pytest.approx(4 * np.pi, rel=1e-12)
    insertion, roll = run(make(max_rotation_speed_rad_per_s=1.0), [0.0, -100.0], 250)
    assert roll == pytest.approx(-1.0, rel=1e-12)


def test_insertion_never_goes_below_zero():
    generator = make()
    run(generator, [5.0, 0.0], 50)
    insertion, _ = run(generator, [-10.0, 0.0], 100, start=50)
    assert insertion == 0.0
    insertion, _ = run(generator, [5.0, 0.0], 1, start=150)
    assert insertion == pytest.approx(0.02)


def test_maximum_insertion_clamps_and_raises_one_event():
    generator = make(max_insertion_mm=1.0)
    names = []
    insertions = []
    for k in range(100):
        out = generator.step(k * PERIOD_NS, {"command": np.array([10.0, 0.0])})
        insertions.append(out["insertion_mm"][0])
        names += [(k, name, data) for name, data in generator.ctx.drain_events()]
    assert max(insertions) == 1.0 and insertions[-1] == 1.0
    assert len(names) == 1
    k, name, data = names[0]
    assert name == "max_insertion" and data == {"insertion_mm": 1.0}
    assert insertions[k] == 1.0 and insertions[k - 1] < 1.0
    assert generator.metrics()["insertion_mm"] == 1.0


def test_a_non_finite_command_aborts_and_holds():
    generator = make()
    run(generator, [5.0, 1.0], 10)
    assert generator.step(10 * PERIOD_NS, {"command": np.array([np.nan, 0.0])}) == {}
    [(name, data)] = generator.ctx.drain_events()
    assert name == "abort" and "expected a finite command" in data["reason"]
    assert generator.metrics()["insertion_mm"] == pytest.approx(0.2)


def test_negative_limits_are_refused():
    with pytest.raises(ScenarioError, match="max_insertion_mm: expected a number >= 0"):
        make(max_insertion_mm=-1.0)


def test_setpoints_hold_outside_the_active_phases():
    ctx = ComponentContext("setpoint", 0)
    gen = SetpointGenerator("setpoint", 4_000_000, {"active_phases": ["steer"]}, ctx)
    gen.initialize(0)
    command = {"command": np.array([5.0, 1.0])}
    ctx.phase = "homing"
    held = gen.step(0, command)
    assert held == {"insertion_mm": [0.0], "base_roll_rad": [0.0], "heartbeat": [1.0]}
    ctx.phase = "steer"
    out = gen.step(4_000_000, command)
    assert out["insertion_mm"][0] == pytest.approx(0.02)
    assert out["base_roll_rad"][0] == pytest.approx(0.004)
    assert out["heartbeat"] == [2.0]  # the link stays alive while the setpoints hold


def test_setpoints_hold_while_disabled():
    gen = SetpointGenerator("setpoint", 4_000_000, {}, ComponentContext("setpoint", 0))
    gen.initialize(0)
    off = gen.step(0, {"command": np.array([5.0, 1.0]), "enable": np.array([0.0])})
    assert off["insertion_mm"] == [0.0] and off["base_roll_rad"] == [0.0]
    on = gen.step(4_000_000, {"command": np.array([5.0, 1.0]), "enable": np.array([1.0])})
    assert on["insertion_mm"][0] == pytest.approx(0.02)
