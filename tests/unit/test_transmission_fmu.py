"""The transmission FMU (seed section 2.2.1): homing, 1 kHz PID tracking, limits, link loss.

The step response of one axis is checked against a linear model built with python-control
(motor + gearhead + load, ZOH-discretized, the FMU's discrete PID at 1 kHz).
"""

import ctypes
import math
import xml.etree.ElementTree as ET
import zipfile

import control
import numpy as np
import pytest

from twin.core.component import ComponentContext
from twin.core.errors import FmuError
from twin.fmu.build import check_fmu
from twin.fmu.wrapper import FmuComponent

HOST_PERIOD_NS = 4_000_000
PID_PERIOD_NS = 1_000_000
AXES = (
    "sheath_insertion",
    "aiming_insertion",
    "aiming_roll",
    "tendon_insertion",
    "tendon_roll",
    "needle_insertion",
    "needle_roll",
)
ROTATIONS = {"aiming_roll", "tendon_roll", "needle_roll"}
# With the default parameters: 3 mm at 10 mm/s, then 1 rad at 2 pi rad/s, two 0.2 s settles.
HOMING_BOUND_S = 1.0
FMI2_FUNCTIONS = (
    "GetTypesPlatform GetVersion SetDebugLogging Instantiate FreeInstance SetupExperiment "
    "EnterInitializationMode ExitInitializationMode Terminate Reset GetReal GetInteger "
    "GetBoolean GetString SetReal SetInteger SetBoolean SetString GetFMUstate SetFMUstate "
    "FreeFMUstate SerializedFMUstateSize SerializeFMUstate DeSerializeFMUstate "
    "GetDirectionalDerivative SetRealInputDerivatives GetRealOutputDerivatives DoStep "
    "CancelStep GetStatus GetRealStatus GetIntegerStatus GetBooleanStatus GetStringStatus"
)
FMI2_FUNCTIONS = tuple("fmi2" + name for name in FMI2_FUNCTIONS.split())
assert len(FMI2_FUNCTIONS) == 34


def unit(axis):
    return "rad" if axis in ROTATIONS else "mm"


class Sim:
    """The FMU stepped through FmuComponent; inputs persist until changed, outputs recorded."""

    def __init__(self, fmu_path, period_ns=HOST_PERIOD_NS, **params):
        self.fmu = FmuComponent(
            "transmission",
            period_ns,
            {"fmu": str(fmu_path), **params},
            ComponentContext("transmission", 0),
        )
        self.period_ns = period_ns
        self.n = 0
        self.heartbeat = 0.0
        self.beating = True
        self.setpoints = {axis: 0.0 for axis in AXES}
        self.rows: list[dict] = []
        self.initial = self.fmu.initialize(0)

    def run(self, seconds, setpoint_of_t=None):
        """Step for ``seconds``; ``setpoint_of_t(t) -> {axis: value}`` updates the setpoints."""
        for _ in range(round(seconds * 1e9 / self.period_ns)):
            t = self.n * self.period_ns / 1e9
            if setpoint_of_t is not None:
                self.setpoints.update(setpoint_of_t(t))
            if self.beating:
                self.heartbeat += 1.0
            inputs = {f"{a}_setpoint_{unit(a)}": np.array([v]) for a, v in self.setpoints.items()}
            inputs["host_heartbeat"] = np.array([self.heartbeat])
            out = self.fmu.step(self.n * self.period_ns, inputs)
            self.n += 1
            out["t"] = np.array([self.n * self.period_ns / 1e9])
            out["commanded"] = np.array([self.setpoints[a] for a in AXES])
            self.rows.append(out)
        return self

    def series(self, port, field=None):
        """One output over time; ``field`` picks an axis of a vector port."""
        index = AXES.index(field) if field is not None else 0
        if port == "limit_switch" and field is not None:
            index = [a for a in AXES if a not in ROTATIONS].index(field)
        return np.array([row[port][index] for row in self.rows])

    def position(self, axis):
        return self.series(f"{axis}_{unit(axis)}")

    def home(self):
        """Run until homed; return the homing time, s."""
        while not self.rows or self.rows[-1]["homed"][0] != 1.0:
            assert self.n * self.period_ns < 5e9, "not homed within 5 s"
            self.run(self.period_ns / 1e9)
        return self.rows[-1]["t"][0]

    def close(self):
        self.fmu.terminate()


@pytest.fixture
def fmu_path(built_fmus):
    return built_fmus["transmission"].path


@pytest.fixture
def sim_factory(fmu_path):
    sims = []

    def make(**kwargs):
        sims.append(Sim(fmu_path, **kwargs))
        return sims[-1]

    yield make
    for sim in sims:
        sim.close()


def test_the_fmu_validates_exports_all_34_functions_and_documents_every_parameter(
    fmu_path, tmp_path
):
    assert check_fmu(fmu_path) == []
    with zipfile.ZipFile(fmu_path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
        so = zf.read("binaries/linux64/transmission.so")
    refs = [v.get("valueReference") for v in root.iter("ScalarVariable")]
    assert len(refs) == len(set(refs))
    binary = tmp_path / "transmission.so"
    binary.write_bytes(so)
    library = ctypes.CDLL(str(binary))
    assert [f for f in FMI2_FUNCTIONS if not hasattr(library, f)] == []
    for var in root.iter("ScalarVariable"):
        if var.get("causality") == "parameter":
            real = var.find("Real")
            assert real is not None and real.get("unit"), var.get("name")
            assert len(var.get("description", "")) > 20, var.get("name")
    interface = FmuComponent.describe({"fmu": str(fmu_path)})
    inputs = {p.name for p in interface.inputs}
    outputs = {p.name: p.fields for p in interface.outputs}
    assert {"needle_insertion_setpoint_mm", "needle_roll_setpoint_rad", "host_heartbeat"} <= inputs
    assert len(inputs) == 8
    assert {"needle_insertion_mm", "needle_roll_rad", "homed", "holding"} <= set(outputs)
    assert outputs["encoder"] == AXES
    assert outputs["limit_switch"] == tuple(a for a in AXES if a not in ROTATIONS)


def test_the_c_defaults_equal_the_model_description_starts(fmu_path, tmp_path):
    from fmpy.fmi2 import FMU2Slave

    with zipfile.ZipFile(fmu_path) as zf:
        zf.extractall(tmp_path)
    root = ET.parse(tmp_path / "modelDescription.xml").getroot()
    params = {
        int(v.get("valueReference")): (v.get("name"), float(v.find("Real").get("start")))
        for v in root.iter("ScalarVariable")
        if v.get("causality") == "parameter"
    }
    slave = FMU2Slave(
        guid=root.get("guid"),
        unzipDirectory=str(tmp_path),
        modelIdentifier="transmission",
        instanceName="defaults",
    )
    slave.instantiate()
    try:
        values = slave.getReal(list(params))
    finally:
        slave.freeInstance()
        slave.freeLibrary()
    for (name, start), value in zip(params.values(), values, strict=True):
        assert value == pytest.approx(start, rel=1e-12), name


def test_homing_ends_at_zero_within_the_stated_time_and_ignores_setpoints(sim_factory):
    sim = sim_factory()
    assert sim.initial["homed"][0] == 0.0
    assert sim.initial["needle_insertion_mm"][0] == 3.0
    assert sim.initial["needle_roll_rad"][0] == -1.0
    # A setpoint sent while homing is ignored until every axis is homed.
    sim.setpoints["needle_insertion"] = 5.0
    t_homed = sim.home()
    assert 0.5 < t_homed < HOMING_BOUND_S
    homed = sim.rows[-1]
    for axis in AXES:
        assert abs(homed[f"{axis}_{unit(axis)}"][0]) < 0.01, axis
        assert abs(homed["encoder"][AXES.index(axis)]) < 0.01, axis
    # Before homed: only retraction (never past the start); the overshoot after the latch at
    # 10 mm/s stays far from the rear switch (-2 mm). Rotation: forward only.
    ins = sim.position("needle_insertion")
    assert ins.max() <= 3.0 and ins.min() > -0.2
    assert sim.series("limit_switch", "needle_insertion").max() == 0.0
    roll = sim.position("needle_roll")
    assert np.all(np.diff(roll[roll < -0.05]) >= -1e-6)
    # The rotation homes after its carriage's translation (seed 2.2.1 order).
    axis_homed = {a: sim.series("axis_homed", a) for a in AXES}
    first = {a: int(np.argmax(h > 0)) for a, h in axis_homed.items()}
    assert first["needle_roll"] > first["needle_insertion"]
    assert first["aiming_roll"] > first["aiming_insertion"]
    # Then the setpoint is followed (the jump slewed at max_speed_mm_per_s = 20 mm/s).
    sim.run(1.0)
    assert sim.position("needle_insertion")[-1] == pytest.approx(5.0, abs=0.005)


def test_homing_time_grows_with_the_start_offsets(sim_factory):
    sim = sim_factory(start_offset_sheath_insertion=12.0, start_offset_needle_roll=6.0)
    t_homed = sim.home()
    # Sheath: 12 mm / 10 mm/s + 0.2 s settle = 1.4 s; needle: 0.3 + 0.2 + 6 rad / 2 pi + 0.2.
    assert 1.6 < t_homed < 1.75
    assert abs(sim.position("needle_roll")[-1]) < 0.01


def ramp(t0, speed_mm_per_s=5.0, speed_rad_per_s=2 * math.pi):
    def setpoints(t):
        if t < t0:
            return {}
        return {
            "needle_insertion": speed_mm_per_s * (t - t0),
            "needle_roll": speed_rad_per_s * (t - t0),
        }

    return setpoints


def test_needle_follows_a_250_hz_ramp_of_5_mm_per_s_and_2_pi_rad_per_s(sim_factory):
    sim = sim_factory()
    t0 = round(sim.home(), 3)
    sim.run(2.2, ramp(t0))
    t = sim.series("t")
    after = t > t0 + 0.2
    ideal_ins = 5.0 * (t[after] - t0)
    ideal_roll = 2 * math.pi * (t[after] - t0)
    # Stated tracking error against the ideal ramp (setpoints are a 4 ms staircase of it).
    assert np.abs(sim.position("needle_insertion")[after] - ideal_ins).max() < 0.02
    assert np.abs(sim.position("needle_roll")[after] - ideal_roll).max() < 0.02
    assert np.abs(sim.series("encoder", "needle_insertion")[after] - ideal_ins).max() < 0.02
    # The other axes stay home.
    assert np.abs(sim.position("aiming_roll")[t > t0]).max() < 0.01
    assert np.abs(sim.series("motor_current", "needle_insertion")[after]).max() < 1.0


def test_software_limits_clamp_the_setpoint_and_raise_the_flag(sim_factory):
    sim = sim_factory(soft_max_needle_insertion=5.0)
    t0 = round(sim.home(), 3)
    sim.run(2.0, ramp(t0))
    ins = sim.position("needle_insertion")
    flag = sim.series("soft_limit", "needle_insertion")
    commanded = sim.series("commanded", "needle_insertion")
    # The clamp is an abrupt stop from 5 mm/s: a small overshoot, then the limit.
    assert ins.max() < 5.0 + 0.1
    assert ins[-1] == pytest.approx(5.0, abs=0.005)
    np.testing.assert_array_equal(flag, (commanded > 5.0).astype(float))
    # Rotation: the aiming device's default limit is +-2 pi rad.
    sim.setpoints["aiming_roll"] = 10.0
    sim.run(1.5)
    assert sim.position("aiming_roll")[-1] == pytest.approx(2 * math.pi, abs=0.005)
    assert sim.series("soft_limit", "aiming_roll")[-1] == 1.0
    assert sim.series("limit_switch", "needle_insertion").max() == 0.0


def test_the_end_of_travel_switch_cuts_the_current_and_the_carriage_stops(sim_factory):
    sim = sim_factory(soft_max_needle_insertion=30.0, hard_max_needle_insertion=10.0)
    t0 = round(sim.home(), 3)
    sim.run(3.0, ramp(t0, speed_rad_per_s=0.0))
    ins = sim.position("needle_insertion")
    switch = sim.series("limit_switch", "needle_insertion")
    current = sim.series("motor_current", "needle_insertion")
    # The carriage coasts on its friction past the switch (about 0.9 mm from 5 mm/s).
    assert ins[-1] > 10.0 and ins.max() < 11.5
    assert np.abs(np.diff(ins[-50:])).max() < 1e-9
    assert switch[-1] == 1.0 and switch[ins < 10.0].max() == 0.0
    assert current[-1] <= 0.0
    # Driving back out of the switch works.
    sim.run(1.0, lambda t: {"needle_insertion": 5.0})
    assert sim.position("needle_insertion")[-1] == pytest.approx(5.0, abs=0.005)
    assert sim.series("limit_switch", "needle_insertion")[-1] == 0.0


def test_link_loss_holds_the_last_setpoint_and_resumes(sim_factory):
    sim = sim_factory()
    t0 = round(sim.home(), 3)
    sim.run(0.5, ramp(t0))
    # The heartbeat stops while (stale) setpoints keep coming; it last changed at the start of
    # the last step.
    t_lost = sim.series("t")[-1]
    t_last_beat = t_lost - HOST_PERIOD_NS / 1e9
    sim.beating = False
    sim.run(0.5, ramp(t0))
    t = sim.series("t")
    holding = sim.series("holding")
    ins = sim.position("needle_insertion")
    lost = t > t_lost
    first_hold = t[np.argmax(holding > 0)]
    assert holding[~lost].max() == 0.0
    assert t_last_beat + 0.1 < first_hold <= t_last_beat + 0.1 + 0.005
    held = (t > first_hold + 0.1) & lost
    assert np.ptp(ins[held]) < 0.002
    # The carriage holds where it was when the link was declared lost.
    assert ins[held][-1] == pytest.approx(5.0 * (first_hold - t0), abs=0.03)
    sim.beating = True
    sim.run(0.5, ramp(t0))
    t = sim.series("t")
    assert sim.series("holding")[-1] == 0.0
    assert sim.position("needle_insertion")[-1] == pytest.approx(5.0 * (t[-1] - t0), abs=0.02)


def test_a_zero_link_timeout_disables_the_check(sim_factory):
    sim = sim_factory(link_timeout_s=0.0)
    sim.beating = False
    sim.home()
    sim.run(0.5, lambda t: {"needle_insertion": 2.0})
    assert sim.series("holding").max() == 0.0
    assert sim.position("needle_insertion")[-1] == pytest.approx(2.0, abs=0.005)


def linear_axis(axis, p):
    """Closed loop setpoint -> load position of one axis, discrete at the PID rate.

    Plant: current -> motor angle, kt / (J s^2 + b s), ZOH. PID as in the FMU: P and a
    backward-Euler integral on the error, backward-difference derivative on the measurement.
    """
    T = 1.0 / p["pid_rate_hz"]
    gear = p["gear_ratio"]
    if axis in ROTATIONS:
        scale = 1.0 / (gear * p["spur_gear_ratio"])
        inertia = p["motor_inertia_kg_m2"] + p["tool_inertia_kg_m2"] * scale**2
    else:
        lead_m_per_rad = p["lead_mm_per_rev"] * 1e-3 / (2 * math.pi)
        scale = p["lead_mm_per_rev"] / (2 * math.pi * gear)
        inertia = p["motor_inertia_kg_m2"] + p["carriage_mass_kg"] * (lead_m_per_rad / gear) ** 2
    plant = control.c2d(
        control.tf(
            [p["motor_torque_constant_nm_per_a"]],
            [inertia, p["motor_viscous_friction_nm_s_per_rad"], 0.0],
        ),
        T,
        "zoh",
    )
    kp, ki, kd = p["pid_kp_a_per_rad"], p["pid_ki_a_per_rad_s"], p["pid_kd_a_s_per_rad"]
    pi = control.tf([kp + ki * T, -kp], [1.0, -1.0], T)
    derivative = control.tf([kd / T, -kd / T], [1.0, 0.0], T)
    closed = control.minreal(pi * control.feedback(plant, pi + derivative), verbose=False)
    return closed, scale


def step_metrics(y, t):
    """10-90 % rise time (s, interpolated), overshoot (%), final error (fraction of the step)."""
    k90 = int(np.argmax(y >= 0.9))
    rise = np.interp(0.9, y[: k90 + 1], t[: k90 + 1]) - np.interp(0.1, y[: k90 + 1], t[: k90 + 1])
    return rise, (y.max() - 1.0) * 100.0, 1.0 - y[-1]


@pytest.mark.parametrize(("axis", "step"), [("needle_insertion", 0.01), ("needle_roll", 0.01)])
def test_a_small_step_matches_the_python_control_linear_model(fmu_path, sim_factory, axis, step):
    defaults = {p.name: p.default for p in FmuComponent.describe({"fmu": str(fmu_path)}).parameters}
    sim = sim_factory(period_ns=PID_PERIOD_NS, coulomb_friction_nm=0.0)
    sim.home()
    sim.run(0.3)
    before = len(sim.rows)
    y0 = sim.position(axis)[-1]
    sim.setpoints[axis] = step
    sim.run(0.4)
    y_fmu = (sim.position(axis)[before:] - y0) / step
    current = sim.series("motor_current", axis)[before:]
    assert np.abs(current).max() < defaults["current_limit_a"]  # linear: no saturation

    closed, scale = linear_axis(axis, defaults)
    n = len(y_fmu)
    t = np.arange(1, n + 1) * 1e-3
    y_lin = np.asarray(control.step_response(closed, T=np.arange(n + 1) * 1e-3).outputs)[1:]
    rise_fmu, over_fmu, err_fmu = step_metrics(y_fmu, t)
    rise_lin, over_lin, err_lin = step_metrics(y_lin, t)
    assert rise_fmu == pytest.approx(rise_lin, rel=0.10)
    assert over_fmu == pytest.approx(over_lin, abs=2.0)
    count = 2 * math.pi / defaults["encoder_counts_per_rev"] * scale
    assert abs(err_fmu * step) < count
    assert abs(err_lin) < 1e-6
    info = control.step_info(closed)
    assert info["Overshoot"] == pytest.approx(over_lin, abs=0.5)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (
            # 2 pi is within the declared [0, 2 pi]; the FMU itself wants it below.
            {"start_offset_needle_roll": 2.0 * math.pi},
            r"start_offset_needle_roll: expected 0 <= angle < 2 pi rad, got 6.28",
        ),
        (
            {"hard_min_sheath_insertion": 1.0},
            r"hard_min_sheath_insertion, hard_max_sheath_insertion: expected min < 0 < max",
        ),
        ({"substeps_per_pid": 2.5}, r"substeps_per_pid and encoder_counts_per_rev: expected"),
    ],
)
def test_bad_parameters_fail_initialization_with_the_reason(fmu_path, params, message):
    fmu = FmuComponent(
        "transmission",
        HOST_PERIOD_NS,
        {"fmu": str(fmu_path), **params},
        ComponentContext("transmission", 0),
    )
    try:
        with pytest.raises(FmuError, match=message):
            fmu.initialize(0)
    finally:
        fmu.terminate()


def test_a_parameter_outside_its_declared_range_is_refused_before_the_fmu_loads(fmu_path):
    with pytest.raises(
        FmuError,
        match=r"transmission.start_offset_needle_roll: expected a number in \[0, 6.28319\]",
    ):
        FmuComponent(
            "transmission",
            HOST_PERIOD_NS,
            {"fmu": str(fmu_path), "start_offset_needle_roll": 7.0},
            ComponentContext("transmission", 0),
        )


def test_counts_quantize_the_encoder(sim_factory):
    sim = sim_factory(encoder_counts_per_rev=16.0)
    sim.home()
    sim.run(0.5, lambda t: {"needle_insertion": 1.0})
    count_mm = 2.0 / (19.0 * 16.0)
    encoder = sim.series("encoder", "needle_insertion")
    np.testing.assert_allclose(encoder / count_mm, np.round(encoder / count_mm), atol=1e-9)
    assert sim.position("needle_insertion")[-1] == pytest.approx(1.0, abs=2 * count_mm)
