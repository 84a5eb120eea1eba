"""The torsion FMU: rigid; static symmetric deadband (seed section 2.3.2, 2C = 30 deg);
asymmetric deadband (section 2.3.3, C_l 217 deg / C_r 29 deg); deadband growing with insertion
(Fig 3.4, 80 to 150 deg); the stick-slip truth model (frozen: golden values).

Angles are roll about the needle's distal axis; "left" is the base turning negative.
"""

import numpy as np
import pytest

from twin.core.component import ComponentContext
from twin.core.errors import FmuError
from twin.fmu.wrapper import FmuComponent

PERIOD_NS = 4_000_000
MODELS = ("rigid", "deadband", "asymmetric", "growing", "stick_slip", "helical")


def run_torsion(fmu_path, base_deg, insertion_mm=None, twist=False, **params):
    """Tip roll (deg) after each step, for the base roll (deg) (and the insertion, mm, when
    given; else the input stays unconnected) set for that step. With ``twist``, also the twist
    output (deg)."""
    fmu = FmuComponent(
        "torsion", PERIOD_NS, {"fmu": str(fmu_path), **params}, ComponentContext("torsion", 0)
    )
    tips, twists = [], []
    try:
        initial = fmu.initialize(0)["tip_roll_rad"][0]
        for n, b in enumerate(base_deg):
            inputs = {"base_roll_rad": np.array([np.radians(b)])}
            if insertion_mm is not None:
                inputs["insertion_mm"] = np.array([insertion_mm[n]])
            out = fmu.step(n * PERIOD_NS, inputs)
            tips.append(out["tip_roll_rad"][0])
            twists.append(out["twist_rad"][0])
    finally:
        fmu.terminate()
    if twist:
        return np.degrees(initial), np.degrees(tips), np.degrees(twists)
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
    assert (model.kind, model.default, model.choices) == ("str", "rigid", MODELS)
    _, tip = run_torsion(built_fmus["torsion"].path, [10.0, -5.0])
    np.testing.assert_allclose(tip, [10.0, -5.0], atol=1e-12)
    with pytest.raises(
        FmuError,
        match=r"^torsion.model: expected one of rigid, deadband, asymmetric, growing, stick_slip, "
        r"helical, got 'backlash'$",
    ):
        run_torsion(built_fmus["torsion"].path, [0.0], model="backlash")


def test_deadband_width_is_a_parameter(built_fmus):
    _, tip = run_torsion(
        built_fmus["torsion"].path, [100.0, 70.0, 39.0], model="deadband", deadband_deg=60
    )
    np.testing.assert_allclose(tip, [70.0, 70.0, 69.0], atol=1e-9)


def back_and_forth(amplitude_deg, step_deg, legs):
    """Base angles (deg): 0 -> +A -> -A -> +A ..., ``step_deg`` per step, ``legs`` full legs."""
    parts = [np.arange(1, round(amplitude_deg / step_deg) + 1) * step_deg]
    leg = np.arange(1, round(2 * amplitude_deg / step_deg) + 1) * step_deg
    for i in range(legs):
        parts.append(amplitude_deg - leg if i % 2 == 0 else -amplitude_deg + leg)
    return np.concatenate(parts)


def plateau_widths(base, tip, threshold_deg=0.1):
    """Base travel (deg) after each reversal before the tip moves > threshold the new way."""
    direction = np.sign(np.diff(base))
    reversals = list(np.flatnonzero(direction[1:] != direction[:-1]) + 1)
    widths = []
    for start, end in zip(reversals, [*reversals[1:], len(base)], strict=True):
        ahead = np.sign(base[start + 1] - base[start]) * tip[start:end]
        first = int(np.argmax(ahead - np.minimum.accumulate(ahead) > threshold_deg))
        assert first > 0, f"the tip never moved after the reversal at step {start}"
        widths.append(abs(base[start + first - 1] - base[start]))
    return np.array(widths)


def test_every_port_is_a_scalar_angle_or_length_no_quaternions(built_fmus):
    interface = FmuComponent.describe({"fmu": str(built_fmus["torsion"].path)})
    ports = {p.name: p.fields for p in (*interface.inputs, *interface.outputs)}
    assert ports == {
        "base_roll_rad": ("value",),
        "insertion_mm": ("value",),
        "friction_scale": ("value",),
        "tip_roll_rad": ("value",),
        "twist_rad": ("value",),
    }


@pytest.mark.parametrize("model", MODELS)
def test_twist_is_base_minus_tip_for_every_model(built_fmus, model):
    base = np.concatenate([np.linspace(0, 300, 150), np.linspace(300, -100, 200)])
    insertion = np.linspace(0, 80, len(base))
    _, tip, twist = run_torsion(
        built_fmus["torsion"].path, base, insertion, twist=True, model=model
    )
    np.testing.assert_allclose(twist, base - tip, rtol=0, atol=1e-9)
    assert (np.abs(twist).max() < 1e-12) == (model == "rigid")


def test_asymmetric_deadband_lags_217_deg_turning_left_29_deg_turning_right(built_fmus):
    up = np.arange(1, 91, 1.0)  # to +90: turning positive ("right")
    down = np.arange(89, -301, -1.0)  # to -300: turning negative ("left")
    back = np.arange(-299, 1, 1.0)
    base = np.concatenate([up, down, back])
    _, tip = run_torsion(built_fmus["torsion"].path, base, model="asymmetric")
    tip_up, tip_down, tip_back = tip[: len(up)], tip[len(up) : -len(back)], tip[-len(back) :]
    # From rest the tip waits C_r = 29 deg, then lags 29 deg behind a base turning positive.
    np.testing.assert_allclose(tip_up, np.maximum(up - 29, 0), atol=1e-9)
    # Reversal at +90: the tip stays at 61 deg until the base is C_l + C_r = 246 deg back ...
    np.testing.assert_allclose(tip_down[down >= 61 - 217], 61.0, atol=1e-9)
    # ... then lags C_l = 217 deg behind the base turning negative.
    np.testing.assert_allclose(tip_down[down <= 61 - 217], down[down <= 61 - 217] + 217, atol=1e-9)
    # Reversal at -300: the tip waits at -83 deg for 246 deg again (memory), then lags 29 deg.
    np.testing.assert_allclose(tip_back[back <= -83 + 29], -83.0, atol=1e-9)
    np.testing.assert_allclose(tip_back[back >= -83 + 29], back[back >= -83 + 29] - 29, atol=1e-9)
    np.testing.assert_allclose(plateau_widths(base, tip, threshold_deg=0.5), [246, 246], atol=1)


def test_asymmetric_sides_are_parameters_and_small_motions_stay_inside(built_fmus):
    path = built_fmus["torsion"].path
    params = {"asymmetric.left_deg": 10.0, "asymmetric.right_deg": 50.0}
    _, tip = run_torsion(path, [-30.0, 40.0, 60.0, 0.0], model="asymmetric", **params)
    np.testing.assert_allclose(tip, [-20.0, -10.0, 10.0, 10.0], atol=1e-9)
    base = -200.0 + 120.0 * np.sin(np.linspace(0.0, 30.0, 400))  # first dragged to -80 + 217
    _, tip = run_torsion(path, base, model="asymmetric")
    np.testing.assert_allclose(tip[np.argmin(base) :], base.min() + 217, atol=1e-9)


@pytest.mark.parametrize(
    ("insertion_mm", "width_deg"), [(0, 80), (37.5, 115), (75, 150), (150, 150)]
)
def test_growing_deadband_width_grows_with_insertion_from_80_to_150_deg(
    built_fmus, insertion_mm, width_deg
):
    base = back_and_forth(200.0, 0.25, legs=3)
    _, tip = run_torsion(
        built_fmus["torsion"].path, base, np.full(len(base), insertion_mm), model="growing"
    )
    np.testing.assert_allclose(plateau_widths(base, tip, threshold_deg=0.2), width_deg, atol=0.5)
    np.testing.assert_allclose(tip[-50:], base[-50:] + width_deg / 2, atol=1e-9)  # turning -


def test_growing_deadband_defaults_to_zero_insertion_and_is_a_filter_with_memory(built_fmus):
    path = built_fmus["torsion"].path
    _, tip = run_torsion(path, [100.0, 70.0], model="growing")  # insertion unconnected: 0 mm
    np.testing.assert_allclose(tip, [60.0, 60.0], atol=1e-9)
    # Dragged at 0 mm (lag 40 deg); inserting to 75 mm widens the band: the tip stays put;
    # retracting narrows it again and the band's edge pushes the tip.
    base = [100.0, 100.0, 100.0, 100.0]
    _, tip = run_torsion(path, base, [0.0, 75.0, 75.0, 0.0], model="growing")
    np.testing.assert_allclose(tip, [60.0, 60.0, 60.0, 60.0], atol=1e-9)
    _, tip = run_torsion(
        path, [100.0, 100.0, -10.0, -10.0], [0.0, 75.0, 75.0, 0.0], model="growing"
    )
    np.testing.assert_allclose(tip, [60.0, 60.0, 60.0, 30.0], atol=1e-9)
    params = {"growing.start_deg": 20.0, "growing.full_deg": 60.0, "full_insertion_mm": 10.0}
    _, tip = run_torsion(path, [50.0, 50.0], [0.0, 5.0], model="growing", **params)
    np.testing.assert_allclose(tip, [40.0, 40.0], atol=1e-9)


# The stick_slip truth model is frozen: estimators are trained and judged against it. These
# golden values pin it; a change to them is a change of the truth and needs a reason in review.
# (The helical model stops its release solver at an exact root; stick_slip keeps its iteration,
# so these values and the calibration bench's stick-slip file stay as they were measured.)
SWEEP_BASE_DEG = back_and_forth(360.0, 0.36, legs=4)  # 90 deg/s at 4 ms: quasi-static
GOLDEN_PLATEAUS_DEG = {
    0.0: [78.48, 78.48, 78.48, 78.48],
    37.5: [110.88, 111.6, 110.88, 111.6],
    75.0: [147.6, 148.32, 147.6, 148.32],
}
GOLDEN_TRACE_TIP_DEG = [
    0.0,
    0.0,
    0.0,
    18.611485819413623,
    31.021975760380304,
    31.021975760380304,
    31.021975760380304,
    31.021975760380304,
    31.021975760380304,
    31.021975760380304,
    32.33122629238858,
    33.127252654751885,
    33.61251298395493,
    33.90884142399147,
    34.09004275031583,
]


def golden_profile():
    """0.6 s at 4 ms: the base turns +6 rad/s to 1.2 rad (slips), reverses at -3 rad/s for
    0.2 s (inside the plateau), then holds while the needle inserts at 5 mm/s (release)."""
    t = 0.004 * np.arange(1, 151)
    base = np.degrees(np.minimum(6.0 * t, 1.2) - 3.0 * np.clip(t - 0.2, 0.0, 0.2))
    return base, 5.0 * np.clip(t - 0.4, 0.0, None)


@pytest.mark.parametrize("insertion_mm", sorted(GOLDEN_PLATEAUS_DEG))
def test_stick_slip_plateaus_grow_from_80_to_150_deg_and_are_golden(built_fmus, insertion_mm):
    base = SWEEP_BASE_DEG
    _, tip = run_torsion(
        built_fmus["torsion"].path, base, np.full(len(base), insertion_mm), model="stick_slip"
    )
    widths = plateau_widths(base, tip)
    np.testing.assert_allclose(widths, GOLDEN_PLATEAUS_DEG[insertion_mm], rtol=0, atol=1e-9)
    # Fig 3.4: about 80 deg at the start, 150 deg at the final insertion (75 mm).
    expected = 80.0 + (150.0 - 80.0) * insertion_mm / 75.0
    assert abs(widths.mean() - expected) < 4.0


def test_stick_slip_golden_trace(built_fmus):
    base, insertion = golden_profile()
    _, tip = run_torsion(built_fmus["torsion"].path, base, insertion, model="stick_slip")
    np.testing.assert_allclose(tip[9::10], GOLDEN_TRACE_TIP_DEG, rtol=0, atol=1e-9)
    _, again = run_torsion(built_fmus["torsion"].path, base, insertion, model="stick_slip")
    np.testing.assert_array_equal(again, tip)


def test_stick_slip_sticks_slips_remembers_and_releases_on_insertion(built_fmus):
    path = built_fmus["torsion"].path
    ramp = np.arange(1, 501) * 0.36  # to 180 deg at 90 deg/s, 50 mm inserted, held
    held = np.full(250, ramp[-1])
    base = np.concatenate([ramp, held, held])
    insertion = np.concatenate([np.full(750, 50.0), 50.0 + 5.0 * 0.004 * np.arange(1, 251)])
    _, tip, twist = run_torsion(path, base, insertion, twist=True, model="stick_slip")
    # Dragged: the tip moves in slips of several degrees between sticks (stick-slip).
    jumps = np.diff(tip[200:500])
    assert np.count_nonzero(jumps == 0.0) > 200 and jumps.max() > 5.0
    # Held base, held insertion: the wound-up twist (about half the plateau) stays exactly.
    assert 50.0 < twist[749] < 70.0
    np.testing.assert_array_equal(tip[520:750], tip[520])
    # Inserting at 5 mm/s the contact slides axially and the twist releases (time constant
    # Tk r / (v k), about 0.12 s here).
    assert abs(twist[-126]) < 1.0 and abs(twist[-1]) < 0.05


def test_stick_slip_defaults_in_c_match_the_model_description(built_fmus):
    path = built_fmus["torsion"].path
    interface = FmuComponent.describe({"fmu": str(path)})
    explicit = {p.name: p.default for p in interface.parameters if p.name.startswith("stick_slip.")}
    assert len(explicit) == 8
    base, insertion = golden_profile()
    _, tip = run_torsion(path, base, insertion, model="stick_slip", **explicit)
    np.testing.assert_allclose(tip[9::10], GOLDEN_TRACE_TIP_DEG, rtol=0, atol=1e-9)


def test_stick_slip_refuses_a_kinetic_friction_above_the_static(built_fmus):
    # The declared maximum (1) stops it before the FMU's own check.
    with pytest.raises(
        FmuError, match=r"torsion.stick_slip.kinetic_ratio: expected a number in \[0, 1\].*got 1.5"
    ):
        run_torsion(
            built_fmus["torsion"].path,
            [0.0],
            model="stick_slip",
            **{"stick_slip.kinetic_ratio": 1.5},
        )
