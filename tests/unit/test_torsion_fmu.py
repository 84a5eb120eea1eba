"""The torsion FMU: rigid, and the static symmetric deadband (seed section 2.3.2, 2C = 30 deg)."""

import numpy as np
import pytest

from twin.component import ComponentContext
from twin.errors import FmuError
from twin.fmu import FmuComponent

PERIOD_NS = 4_000_000


def run_torsion(fmu_path, base_deg, **params):
    """Tip roll (deg) after each step, for the base roll (deg) held over that step."""
    fmu = FmuComponent(
        "torsion", PERIOD_NS, {"fmu": str(fmu_path), **params}, ComponentContext("torsion", 0)
    )
    try:
        initial = fmu.initialize(0)["tip_roll_rad"][0]
        tips = [
            fmu.step(n * PERIOD_NS, {"base_roll_rad": np.array([np.radians(b)])})["tip_roll_rad"][0]
            for n, b in enumerate(base_deg)
        ]
    finally:
        fmu.terminate()
    return np.degrees(initial), np.degrees(tips)


def test_rigid_tip_follows_the_base_exactly(built_fmus):
    base = np.random.default_rng(0).uniform(-720, 720, 200)
    initial, tip = run_torsion(built_fmus["torsion"].path, base, model="rigid")
    assert initial == 0.0
    np.testing.assert_allclose(tip, base, rtol=0, atol=1e-12)


def test_deadband_hysteresis_loop_is_30_deg_wide_and_remembers(built_fmus):
    up = np.linspace(0, 90, 91)
    down = np.linspace(90, -90, 181)
    back = np.linspace(-90, 0, 91)
    _, tip = run_torsion(
        built_fmus["torsion"].path, np.concatenate([up, down, back]), model="deadband"
    )
    tip_up, tip_down, tip_back = tip[:91], tip[91:272], tip[272:]
    # Going up from rest: the tip waits for the first C = 15 deg, then lags by 15 deg.
    np.testing.assert_allclose(tip_up, np.maximum(up - 15, 0), atol=1e-9)
    # Reversing at 90 deg: the tip stays at 75 deg while the base turns back 30 deg ...
    np.testing.assert_allclose(tip_down[down >= 60], 75.0, atol=1e-9)
    # ... then is dragged 15 deg ahead of the base.
    np.testing.assert_allclose(tip_down[down <= 60], down[down <= 60] + 15, atol=1e-9)
    # Reversing again at -90 deg: the tip waits at -75 deg, then lags 15 deg behind.
    np.testing.assert_allclose(tip_back[back <= -60], -75.0, atol=1e-9)
    np.testing.assert_allclose(tip_back[back >= -60], back[back >= -60] - 15, atol=1e-9)
    # Same base angle, opposite directions: the loop is 2C = 30 deg wide.
    base_values = np.arange(-60, 1)
    on_down = tip_down[np.searchsorted(-down, -base_values)]
    on_up = tip_back[np.searchsorted(back, base_values)]
    np.testing.assert_allclose(on_down - on_up, 30.0, atol=1e-9)


def test_small_motions_inside_the_deadband_never_reach_the_tip(built_fmus):
    base = 14.0 * np.sin(np.linspace(0, 20, 300))
    _, tip = run_torsion(built_fmus["torsion"].path, base, model="deadband")
    np.testing.assert_array_equal(tip, 0.0)


def test_the_model_is_a_named_choice_rigid_by_default(built_fmus):
    interface = FmuComponent.describe({"fmu": str(built_fmus["torsion"].path)})
    model = interface.parameter("model")
    assert (model.kind, model.default, model.choices) == ("str", "rigid", ("rigid", "deadband"))
    _, tip = run_torsion(built_fmus["torsion"].path, [10.0, -5.0])
    np.testing.assert_allclose(tip, [10.0, -5.0], atol=1e-12)
    with pytest.raises(
        FmuError, match=r"^torsion.model: expected one of rigid, deadband, got 'backlash'$"
    ):
        run_torsion(built_fmus["torsion"].path, [0.0], model="backlash")


def test_deadband_width_is_a_parameter(built_fmus):
    _, tip = run_torsion(
        built_fmus["torsion"].path, [100.0, 70.0, 39.0], model="deadband", deadband_deg=60
    )
    np.testing.assert_allclose(tip, [70.0, 70.0, 69.0], atol=1e-9)
