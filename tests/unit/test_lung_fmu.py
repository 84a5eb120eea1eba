"""The lung FMU: a volume-controlled ventilator on a single-compartment lung, with end-inspiratory
breath holds that leak after about 10 s (seed section 2.3.5) and a deterministic per-breath
volume variation.

Defaults: 750 mL, 15 breaths/min (4 s), I:E 1:2 (T_i = 4/3 s), PEEP 10 cmH2O, C 45 mL/cmH2O,
R 5 cmH2O.s/L (R C = 0.225 s), leak after 10 s with a 30 s time constant, 10 mL per-breath std.
"""

import numpy as np
import pytest

from twin.core.component import ComponentContext
from twin.core.errors import FmuError
from twin.fmu.build import check_fmu
from twin.fmu.wrapper import FmuComponent

PERIOD_NS = 4_000_000
T_I = 4.0 / 3.0
RC_S = 0.225
EXACT = {"breath_volume_std_ml": 0.0}


def run_lung(fmu_path, duration_s, hold=None, period_ns=PERIOD_NS, **params):
    """Outputs after each step: dict of arrays ``t`` (s, the instant they describe), ``volume``,
    ``pressure``, ``phase``, ``hold_time``. ``hold(t)`` gives the breath_hold input of the step
    starting at t (default 0)."""
    fmu = FmuComponent(
        "lung", period_ns, {"fmu": str(fmu_path), **params}, ComponentContext("lung", 0)
    )
    rows = []
    try:
        fmu.initialize(0)
        for n in range(round(duration_s * 1e9 / period_ns)):
            t_ns = n * period_ns
            request = 0.0 if hold is None else float(hold(t_ns / 1e9))
            out = fmu.step(t_ns, {"breath_hold": np.array([request])})
            rows.append(
                [
                    (t_ns + period_ns) / 1e9,
                    out["volume_ml"][0],
                    out["pressure_cmH2O"][0],
                    out["phase"][0],
                    out["hold_time_s"][0],
                ]
            )
    finally:
        fmu.terminate()
    table = np.array(rows)
    return dict(zip(("t", "volume", "pressure", "phase", "hold_time"), table.T, strict=True))


def hold_between(start_s, end_s):
    return lambda t: 1.0 if start_s <= t < end_s else 0.0


def test_the_built_fmu_is_clean_and_has_the_ventilator_interface(built_fmus):
    path = built_fmus["lung"].path
    assert check_fmu(path) == []
    interface = FmuComponent.describe({"fmu": str(path)})
    assert [p.name for p in interface.inputs] == ["breath_hold"]
    assert [p.name for p in interface.outputs] == [
        "volume_ml",
        "pressure_cmH2O",
        "phase",
        "hold_time_s",
    ]
    defaults = {p.name: (p.default, p.kind, p.unit) for p in interface.parameters}
    assert defaults == {
        "tidal_volume_ml": (750.0, "float", "mL"),
        "rate_bpm": (15.0, "float", "1/min"),
        "peep_cmH2O": (10.0, "float", "cmH2O"),
        "ie_ratio": (0.5, "float", "1"),
        "compliance_ml_per_cmH2O": (45.0, "float", "mL/cmH2O"),
        "resistance_cmH2O_s_per_L": (5.0, "float", "cmH2O.s/L"),
        "leak_onset_s": (10.0, "float", "s"),
        "leak_time_constant_s": (30.0, "float", "s"),
        "breath_volume_std_ml": (10.0, "float", "mL"),
        "seed": (0, "int", ""),
    }


def test_defaults_in_c_match_the_model_description(built_fmus):
    path = built_fmus["lung"].path
    interface = FmuComponent.describe({"fmu": str(path)})
    explicit = {p.name: p.default for p in interface.parameters}
    hold = hold_between(9.0, 25.0)
    a = run_lung(path, 30.0, hold)
    b = run_lung(path, 30.0, hold, **explicit)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


def test_volume_waveform_has_the_period_inspiratory_fraction_and_tidal_volume(built_fmus):
    out = run_lung(built_fmus["lung"].path, 20.0, **EXACT)
    t, volume, phase = out["t"], out["volume"], out["phase"]
    cycle = np.mod(t, 4.0)
    # Period 60/15 = 4 s; inspiration is the first third (I:E 1:2).
    np.testing.assert_array_equal(phase, np.where(cycle < T_I - 1e-9, 1.0, 0.0))
    assert phase.mean() == pytest.approx(1.0 / 3.0, abs=2e-3)
    # First inspiration: constant flow 750 mL / T_i from an empty lung.
    first = t < T_I
    np.testing.assert_allclose(volume[first], 750.0 / T_I * t[first], rtol=1e-12)
    # Then passive expiration with time constant R C.
    expiring = (t >= T_I) & (t < 4.0)
    np.testing.assert_allclose(
        volume[expiring], 750.0 * np.exp(-(t[expiring] - T_I) / RC_S), rtol=1e-12
    )
    # Every breath rises by the tidal volume from the nearly empty lung (7e-6 of it left).
    for k in range(5):
        breath = (t >= 4.0 * k) & (t < 4.0 * (k + 1))
        assert volume[breath].min() < 0.01
        assert 750.0 * (1 - 0.004 / T_I) <= volume[breath].max() <= 750.01


def test_rate_and_ie_ratio_are_parameters(built_fmus):
    out = run_lung(built_fmus["lung"].path, 12.0, rate_bpm=20.0, ie_ratio=1.0, **EXACT)
    cycle = np.mod(out["t"], 3.0)
    np.testing.assert_array_equal(out["phase"], np.where(cycle < 1.5 - 1e-9, 1.0, 0.0))


@pytest.mark.parametrize("peep", [0.0, 5.0, 10.0])
def test_peep_offsets_the_pressure_of_the_compliance_and_resistance(built_fmus, peep):
    out = run_lung(built_fmus["lung"].path, 8.0, peep_cmH2O=peep, **EXACT)
    volume, pressure, phase = out["volume"], out["pressure"], out["phase"]
    inspiring = phase == 1
    flow_l_per_s = 0.75 / T_I
    np.testing.assert_allclose(
        pressure[inspiring], peep + volume[inspiring] / 45.0 + 5.0 * flow_l_per_s, rtol=1e-12
    )
    np.testing.assert_array_equal(pressure[phase == 0], peep)
    # Peak about the seed's 30 cmH2O at 750 mL with PEEP 10.
    assert pressure.max() == pytest.approx(peep + 750.0 / 45.0 + 5.0 * flow_l_per_s, abs=0.07)


def test_peep_accepts_only_0_5_or_10(built_fmus):
    with pytest.raises(FmuError, match=r"peep_cmH2O: expected 0, 5 or 10 .*got 7"):
        run_lung(built_fmus["lung"].path, 0.1, peep_cmH2O=7.0)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"tidal_volume_ml": 0.0}, r"tidal_volume_ml: expected > 0, got 0"),
        ({"rate_bpm": 0.0}, r"rate_bpm: expected > 0, got 0"),
        # Below the declared minimum the wrapper refuses it before the FMU sees it.
        ({"rate_bpm": -1.0}, r"lung.rate_bpm: expected a number >= 0 \(1/min\), got -1"),
        ({"leak_time_constant_s": 0.0}, r"leak_time_constant_s: expected > 0, got 0"),
        ({"breath_volume_std_ml": 200.0}, r"breath_volume_std_ml: expected at most .*got 200"),
    ],
)
def test_out_of_range_parameters_fail_initialization_by_name(built_fmus, params, message):
    with pytest.raises(FmuError, match=message):
        run_lung(built_fmus["lung"].path, 0.1, **params)


def test_breath_hold_plateaus_then_leaks_after_10_s(built_fmus):
    # Requested during the first inspiration: the hold begins at its end, T_i.
    out = run_lung(built_fmus["lung"].path, 30.0, hold_between(1.0, 60.0), **EXACT)
    t, volume, phase, hold_time = out["t"], out["volume"], out["phase"], out["hold_time"]
    holding = t >= T_I
    np.testing.assert_array_equal(phase[holding], 2.0)
    np.testing.assert_allclose(hold_time[holding], t[holding] - T_I, atol=1e-9)
    np.testing.assert_array_equal(hold_time[~holding], 0.0)
    plateau = holding & (hold_time <= 10.0)
    np.testing.assert_allclose(volume[plateau], 750.0, rtol=1e-12)
    leaking = hold_time > 10.0
    np.testing.assert_allclose(
        volume[leaking], 750.0 * np.exp(-(hold_time[leaking] - 10.0) / 30.0), rtol=1e-9
    )
    assert volume[-1] < 0.8 * 750.0
    # Plateau pressure: no flow, PEEP + V / C.
    np.testing.assert_allclose(out["pressure"][holding], 10.0 + volume[holding] / 45.0)


def test_leak_onset_and_time_constant_are_parameters(built_fmus):
    out = run_lung(
        built_fmus["lung"].path,
        12.0,
        hold_between(0.0, 60.0),
        leak_onset_s=5.0,
        leak_time_constant_s=10.0,
        **EXACT,
    )
    hold_time, volume = out["hold_time"], out["volume"]
    np.testing.assert_allclose(volume[(hold_time > 0) & (hold_time <= 5.0)], 750.0)
    leaking = hold_time > 5.0
    np.testing.assert_allclose(volume[leaking], 750.0 * np.exp(-(hold_time[leaking] - 5.0) / 10.0))


def test_a_request_during_expiration_waits_for_the_next_inspiration(built_fmus):
    out = run_lung(built_fmus["lung"].path, 8.0, hold_between(2.0, 60.0), **EXACT)
    t, phase = out["t"], out["phase"]
    # Expiration of breath 0 continues; breath 1 (at 4 s) is delivered, then held at 4 + T_i.
    np.testing.assert_array_equal(phase[(t >= T_I) & (t < 4.0 - 1e-9)], 0.0)
    np.testing.assert_array_equal(phase[(t >= 4.0) & (t < 4.0 + T_I - 1e-9)], 1.0)
    np.testing.assert_array_equal(phase[t >= 4.0 + T_I], 2.0)
    assert out["volume"][-1] == pytest.approx(750.0, abs=0.01)


def test_release_resumes_the_cycle_from_the_release(built_fmus):
    release_s = 15.0
    out = run_lung(built_fmus["lung"].path, 30.0, hold_between(1.0, release_s), **EXACT)
    t, volume, phase = out["t"], out["volume"], out["phase"]
    after = t > release_s
    # The step starting at the release already expires, from the volume leaked so far.
    held = 750.0 * np.exp(-(release_s - T_I - 10.0) / 30.0)
    np.testing.assert_allclose(
        volume[after & (t < release_s + 8.0 / 3.0)],
        held * np.exp(-(t[after & (t < release_s + 8.0 / 3.0)] - release_s) / RC_S),
        rtol=1e-9,
    )
    # Then the 4 s cycle again, each breath one expiratory time (8/3 s) later than the release.
    cycle = np.mod(t[after] - release_s - 8.0 / 3.0, 4.0)
    np.testing.assert_array_equal(phase[after], np.where(cycle < T_I - 1e-9, 1.0, 0.0))
    np.testing.assert_array_equal(out["hold_time"][after], 0.0)


def hold_protocol(n_holds, hold_s=10.0):
    """Holds of ``hold_s`` separated by two breaths (the seed's gating), starting at 1 s."""
    starts = [1.0 + k * (hold_s + 8.0 + 4.0 / 3.0) for k in range(n_holds)]
    return lambda t: 1.0 if any(s <= t < s + hold_s for s in starts) else 0.0


def plateau_volumes(out):
    """The volume at the start of each hold, mL."""
    phase = out["phase"]
    starts = np.flatnonzero((phase[1:] == 2) & (phase[:-1] != 2)) + 1
    return out["volume"][starts]


def test_successive_holds_return_nearly_not_exactly_to_the_same_volume(built_fmus):
    path = built_fmus["lung"].path
    protocol = hold_protocol(4)
    a = plateau_volumes(run_lung(path, 80.0, protocol, period_ns=10_000_000, seed=3))
    assert len(a) == 4
    assert np.all(np.abs(a - 750.0) <= 30.0 + 1e-9)  # truncated at 3 std
    assert len(np.unique(a)) == 4
    # Same seed, same plateaus, bit for bit; another seed, other plateaus.
    again = plateau_volumes(run_lung(path, 80.0, protocol, period_ns=10_000_000, seed=3))
    np.testing.assert_array_equal(a, again)
    other = plateau_volumes(run_lung(path, 80.0, protocol, period_ns=10_000_000, seed=4))
    assert np.all(a != other)
    # Without variation every hold returns to the tidal volume (plus the 7e-6 left over).
    exact = plateau_volumes(run_lung(path, 80.0, protocol, period_ns=10_000_000, **EXACT))
    np.testing.assert_allclose(exact, 750.0, atol=0.01)


def test_breath_volumes_vary_with_the_set_std(built_fmus):
    # Each breath's volume from its inspiratory pressure: P - PEEP - V/C = R Q_k, V_k = Q_k T_i.
    out = run_lung(built_fmus["lung"].path, 400.0, period_ns=20_000_000, seed=11)
    inspiring = out["phase"] == 1
    flow_ml_per_s = (out["pressure"] - 10.0 - out["volume"] / 45.0) / 5.0 * 1e3
    breath = np.floor(out["t"] / 4.0).astype(int)
    volumes = np.array([flow_ml_per_s[inspiring & (breath == k)].mean() * T_I for k in range(100)])
    assert volumes.mean() == pytest.approx(750.0, abs=3.0)
    assert 8.0 < volumes.std() < 12.0


def test_outputs_do_not_depend_on_the_communication_step(built_fmus):
    path = built_fmus["lung"].path

    # Requests and releases on both grids: during inspiration, expiration, before the leak, after.
    def protocol(t):
        return 1.0 if 1.0 <= t < 13.0 or 16.0 <= t < 29.5 or 33.0 <= t < 35.0 else 0.0

    fine = run_lung(path, 40.0, protocol, period_ns=4_000_000)
    coarse = run_lung(path, 40.0, protocol, period_ns=20_000_000)
    assert coarse["hold_time"].max() > 12.0  # a hold that leaked
    # The 4 ms run at the 20 ms instants.
    for key in ("volume", "pressure", "phase", "hold_time"):
        np.testing.assert_allclose(fine[key][4::5], coarse[key], rtol=1e-9, atol=1e-9)
