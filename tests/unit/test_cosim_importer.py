"""Our FMUs in a second, independent importer: libcosimpy (Open Simulation Platform's libcosim).

libcosim loads the FMUs with FMI Library and steps them with its own fixed-step algorithm; the
tip pose it observes must match :class:`FmuComponent` (fmpy's loader, our ctypes calls) driven
with the same inputs and step to 1e-9.

libcosim 0.0.6 ignores FMI 2.0 Enumeration variables (it logs "FMI 2.0 Enumeration variable type
not supported, variable with name model will be ignored"), so the ``model`` parameters keep their
start values here: unicycle and rigid.
"""

import numpy as np
from libcosimpy import CosimConstants
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
from scipy.spatial.transform import Rotation

from twin.core.component import ComponentContext
from twin.fmu.wrapper import FmuComponent

PERIOD_NS = 4_000_000
H_S = PERIOD_NS / 1e9
N_STEPS = 1000  # 4 s
START = Rotation.from_euler("xyz", [0.3, -0.4, 0.9]).as_quat()
NEEDLE_PARAMS = {
    "radius_mm": 80.0,
    "max_step_s": 0.001,
    **dict(zip(["start.x_mm", "start.y_mm", "start.z_mm"], [1.0, -2.0, 0.5], strict=True)),
    **dict(zip(["start.qx", "start.qy", "start.qz", "start.qw"], START, strict=True)),
}


def steer_profile():
    """Cumulative insertion (mm) and roll (rad) at the end of each step: insert, spin, both."""
    t = np.arange(1, N_STEPS + 1) * H_S
    insertion = 6.0 * t - 3.0 * np.clip(t - 2.0, 0.0, 1.0)
    roll = np.where(t < 1.0, 0.0, 2.0 * np.sin(1.5 * (t - 1.0)) + 0.8 * (t - 1.0))
    return insertion, roll


def fmu_component(fmu, name, **params):
    return FmuComponent(name, PERIOD_NS, {"fmu": str(fmu), **params}, ComponentContext(name, 0))


class Cosim:
    """A libcosim execution with a last-value observer and an override manipulator."""

    def __init__(self):
        log_output_level(CosimLogLevel.WARNING)  # the default, DEBUG, logs every FMI call
        self.execution = CosimExecution.from_step_size(PERIOD_NS)
        self.observer = CosimObserver.create_last_value()
        self.manipulator = CosimManipulator.create_override()
        self.execution.add_observer(self.observer)
        self.execution.add_manipulator(self.manipulator)

    def add(self, fmu, name):
        index = self.execution.add_local_slave(CosimLocalSlave(str(fmu.resolve()), name))
        assert index >= 0, f"libcosim could not load {fmu}"
        refs = {v.name.decode(): v.reference for v in self.execution.slave_variables(index)}
        return index, refs

    def set_initial(self, index, refs, params):
        for name, value in params.items():
            assert self.execution.real_initial_value(index, refs[name], value), name

    def set_inputs(self, index, refs, values):
        names = list(values)
        ok = self.manipulator.slave_real_values(
            index, [refs[n] for n in names], [float(values[n]) for n in names]
        )
        assert ok

    def step(self):
        assert self.execution.step(), self.execution.status()

    def outputs(self, index, refs, names):
        return np.array(self.observer.last_real_values(index, [refs[n] for n in names]))


TIP = [f"tip2em.{f}" for f in ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw")]


def test_libcosim_sees_our_variables_but_not_the_enumeration(built_fmus):
    cosim = Cosim()
    _, needle = cosim.add(built_fmus["needle"].path, "needle")
    _, torsion = cosim.add(built_fmus["torsion"].path, "torsion")
    reference = fmu_component(built_fmus["needle"].path, "needle")
    try:
        for name, vr in needle.items():
            assert reference.value_reference(name) == vr
    finally:
        reference.terminate()
    assert "model" not in needle and "model" not in torsion
    assert set(needle) >= {"insertion_mm", "roll_rad", *TIP, *NEEDLE_PARAMS}
    torsion_reference = fmu_component(built_fmus["torsion"].path, "torsion")
    try:
        for name, vr in torsion.items():
            assert torsion_reference.value_reference(name) == vr
    finally:
        torsion_reference.terminate()
    assert {"base_roll_rad", "insertion_mm", "tip_roll_rad", "twist_rad", "deadband_deg"} <= set(
        torsion
    )
    assert {n.split(".")[0] for n in torsion if "." in n} == {
        "asymmetric",
        "growing",
        "helical",
        "stick_slip",
    }


def test_needle_tip_pose_matches_fmu_component_over_a_short_steer(built_fmus):
    path = built_fmus["needle"].path
    cosim = Cosim()
    index, refs = cosim.add(path, "needle")
    cosim.set_initial(index, refs, NEEDLE_PARAMS)
    ours = fmu_component(path, "needle", **NEEDLE_PARAMS)
    insertion, roll = steer_profile()
    worst = 0.0
    try:
        ours.initialize(0)
        for n in range(N_STEPS):
            cosim.set_inputs(index, refs, {"insertion_mm": insertion[n], "roll_rad": roll[n]})
            cosim.step()
            theirs = cosim.outputs(index, refs, TIP)
            mine = ours.step(
                n * PERIOD_NS,
                {"insertion_mm": insertion[n : n + 1], "roll_rad": roll[n : n + 1]},
            )["tip2em"]
            worst = max(worst, float(np.max(np.abs(theirs - mine))))
    finally:
        ours.terminate()
    assert worst < 1e-9
    assert np.linalg.norm(mine[:3] - [1.0, -2.0, 0.5]) > 15.0  # 21 mm of insertion, curved
    assert abs(np.linalg.norm(mine[3:]) - 1.0) < 1e-12


def test_torsion_into_needle_through_a_libcosim_connection_matches(built_fmus):
    """libcosim passes torsion's output to the needle after each step: one step of delay, as in
    the twin's lock-step master (output_delay_periods = 1)."""
    cosim = Cosim()
    t_index, t_refs = cosim.add(built_fmus["torsion"].path, "torsion")
    n_index, n_refs = cosim.add(built_fmus["needle"].path, "needle")
    cosim.set_initial(n_index, n_refs, NEEDLE_PARAMS)
    status = cosim.execution.connect_real_variables(
        t_index, t_refs["tip_roll_rad"], n_index, n_refs["roll_rad"]
    )
    assert status == CosimConstants.success
    torsion = fmu_component(built_fmus["torsion"].path, "torsion")
    needle = fmu_component(built_fmus["needle"].path, "needle", **NEEDLE_PARAMS)
    insertion, base_roll = steer_profile()
    worst = 0.0
    try:
        tip_roll = torsion.initialize(0)["tip_roll_rad"]
        needle.initialize(0)
        for n in range(N_STEPS):
            cosim.set_inputs(t_index, t_refs, {"base_roll_rad": base_roll[n]})
            cosim.set_inputs(n_index, n_refs, {"insertion_mm": insertion[n]})
            cosim.step()
            theirs = cosim.outputs(n_index, n_refs, TIP)
            t_ns = n * PERIOD_NS
            mine = needle.step(t_ns, {"insertion_mm": insertion[n : n + 1], "roll_rad": tip_roll})[
                "tip2em"
            ]
            tip_roll = torsion.step(t_ns, {"base_roll_rad": base_roll[n : n + 1]})["tip_roll_rad"]
            worst = max(worst, float(np.max(np.abs(theirs - mine))))
        their_roll = cosim.outputs(t_index, t_refs, ["tip_roll_rad"])
    finally:
        needle.terminate()
        torsion.terminate()
    assert worst < 1e-9
    np.testing.assert_allclose(their_roll, tip_roll, rtol=0, atol=1e-12)


# --- the transmission, alone and in the plant chain ------------------------------------------

TRANSMISSION_PARAMS = {"start_offset_needle_insertion": 0.0}  # as in gelatin-6dof-smc.yaml
# In the chain the needle's roll also powers up at its mark, so that every initial output equals
# its consumer's input start value (0): libcosim carries initial outputs through the connections
# while initializing, the twin does not (see the test after the chain's).
CHAIN_TRANSMISSION_PARAMS = {**TRANSMISSION_PARAMS, "start_offset_needle_roll": 0.0}
RAMP_START_S = 1.0  # homing takes 0.86 s with the defaults; setpoints are ignored until then
CAUSALITY_INPUT, CAUSALITY_OUTPUT = 0, 2  # libcosim's variable causality codes


def host_setpoints(n_steps):
    """What the host's setpoint generator sends at each step: a heartbeat counter (one message
    per step, the first one 1) and, after homing, needle insertion and roll ramps."""
    t = np.arange(n_steps) * H_S
    after = np.clip(t - RAMP_START_S, 0.0, None)
    return {
        "needle_insertion_setpoint_mm": 5.0 * after,
        "needle_roll_setpoint_rad": 2.0 * np.pi * after + 0.5 * np.sin(3.0 * after),
        "host_heartbeat": np.arange(1, n_steps + 1, dtype=float),
    }


def variables(execution, index, causality):
    return [v.name.decode() for v in execution.slave_variables(index) if v.causality == causality]


def output_names(component):
    """``port.field`` (or the plain name) of every output variable, in FmuComponent's order."""
    return [
        port.name if port.fields == ("value",) else f"{port.name}.{field}"
        for port in component.interface.outputs
        for field in port.fields
    ]


def flat(outputs):
    return np.concatenate([np.asarray(v, dtype=float) for v in outputs.values()])


def test_transmission_outputs_match_fmu_component_through_homing_and_ramps(built_fmus):
    path = built_fmus["transmission"].path
    n_steps = 500  # 2 s: homing, then 1 s of ramps
    cosim = Cosim()
    index, refs = cosim.add(path, "transmission")
    cosim.set_initial(index, refs, TRANSMISSION_PARAMS)
    ours = fmu_component(path, "transmission", **TRANSMISSION_PARAMS)
    names = output_names(ours)
    assert set(names) == set(variables(cosim.execution, index, CAUSALITY_OUTPUT))
    host = host_setpoints(n_steps)
    worst = 0.0
    try:
        ours.initialize(0)
        for n in range(n_steps):
            sent = {name: values[n] for name, values in host.items()}
            cosim.set_inputs(index, refs, sent)
            cosim.step()
            theirs = cosim.outputs(index, refs, names)
            mine = flat(ours.step(n * PERIOD_NS, {k: np.array([v]) for k, v in sent.items()}))
            worst = max(worst, float(np.max(np.abs(theirs - mine))))
    finally:
        ours.terminate()
    assert worst < 1e-9
    out = dict(zip(names, mine, strict=True))
    assert out["homed"] == 1.0 and out["holding"] == 0.0
    assert abs(out["needle_insertion_mm"] - 5.0) < 0.1  # followed 1 s of the 5 mm/s ramp
    assert out["needle_roll_rad"] > 6.0


def libcosim_chain(built_fmus, transmission_params):
    """transmission -> torsion -> needle, connected inside libcosim as in gelatin-6dof-smc."""
    cosim = Cosim()
    tr, tr_refs = cosim.add(built_fmus["transmission"].path, "transmission")
    to, to_refs = cosim.add(built_fmus["torsion"].path, "torsion")
    ne, ne_refs = cosim.add(built_fmus["needle"].path, "needle")
    cosim.set_initial(tr, tr_refs, transmission_params)
    cosim.set_initial(ne, ne_refs, NEEDLE_PARAMS)
    links = [
        (tr, tr_refs, "needle_insertion_mm", ne, ne_refs, "insertion_mm"),
        (tr, tr_refs, "needle_roll_rad", to, to_refs, "base_roll_rad"),
        (to, to_refs, "tip_roll_rad", ne, ne_refs, "roll_rad"),
    ]
    for src, src_refs, out, dst, dst_refs, inp in links:
        status = cosim.execution.connect_real_variables(src, src_refs[out], dst, dst_refs[inp])
        assert status == CosimConstants.success, (out, inp)
    return cosim, (tr, tr_refs), (to, to_refs), (ne, ne_refs)


def test_plant_chain_connected_inside_libcosim_matches_the_twins_one_step_delays(built_fmus):
    """transmission -> torsion -> needle connected by libcosim against the same FMUs stepped by
    FmuComponent with the twin's semantics: an FMU's outputs after doStep(t, h) are seen by its
    consumers from t + h, so each FMU-to-FMU connection delays one step (the needle's roll is
    the base roll setpoint's effect two steps later). The first step's inputs are the producers'
    outputs after initialization, as the master publishes them at t = 0."""
    n_steps = 750  # 3 s: homing, then 2 s of steering
    cosim, (tr, tr_refs), (to, to_refs), (ne, ne_refs) = libcosim_chain(
        built_fmus, CHAIN_TRANSMISSION_PARAMS
    )
    transmission = fmu_component(
        built_fmus["transmission"].path, "transmission", **CHAIN_TRANSMISSION_PARAMS
    )
    torsion = fmu_component(built_fmus["torsion"].path, "torsion")
    needle = fmu_component(built_fmus["needle"].path, "needle", **NEEDLE_PARAMS)
    host = host_setpoints(n_steps)
    worst = worst_inputs = 0.0
    try:
        tr_out = transmission.initialize(0)
        to_out = torsion.initialize(0)
        needle.initialize(0)
        for n in range(n_steps):
            sent = {name: values[n] for name, values in host.items()}
            cosim.set_inputs(tr, tr_refs, sent)
            cosim.step()
            theirs = cosim.outputs(ne, ne_refs, TIP)
            # each consumer reads what its producer published at or before t: the previous step
            t_ns = n * PERIOD_NS
            needle_in = {
                "insertion_mm": tr_out["needle_insertion_mm"],
                "roll_rad": to_out["tip_roll_rad"],
            }
            torsion_in = {"base_roll_rad": tr_out["needle_roll_rad"]}
            mine = needle.step(t_ns, needle_in)["tip2em"]
            to_out = torsion.step(t_ns, torsion_in)
            tr_out = transmission.step(t_ns, {k: np.array([v]) for k, v in sent.items()})
            worst = max(worst, float(np.max(np.abs(theirs - mine))))
            # the inputs libcosim handed the needle and the torsion FMU in this step
            seen = np.concatenate(
                [
                    cosim.outputs(ne, ne_refs, ["insertion_mm", "roll_rad"]),
                    cosim.outputs(to, to_refs, ["base_roll_rad"]),
                ]
            )
            expected = flat(needle_in | torsion_in)
            worst_inputs = max(worst_inputs, float(np.max(np.abs(seen - expected))))
    finally:
        needle.terminate()
        torsion.terminate()
        transmission.terminate()
    assert worst < 1e-9
    assert worst_inputs < 1e-12
    assert tr_out["homed"][0] == 1.0
    assert np.linalg.norm(mine[:3] - [1.0, -2.0, 0.5]) > 8.0  # about 10 mm inserted


def test_initial_outputs_travel_along_connections_in_both_masters(built_fmus):
    """With the needle roll's default power-up offset (1 rad before its mark) the transmission's
    initial needle_roll_rad is -1. libcosim passes initial outputs along its connections while
    it initializes, so the torsion FMU initializes with base roll -1 and the needle's first step
    already sees roll -1. The twin's master does the same: before initializing a component it
    hands it what its producers start at (``set_initial_inputs``), so no FMU sees a jump from its
    own input start values in its first step."""
    cosim, (tr, tr_refs), (to, to_refs), (ne, ne_refs) = libcosim_chain(
        built_fmus, TRANSMISSION_PARAMS
    )
    cosim.set_inputs(tr, tr_refs, {"host_heartbeat": 1.0})
    cosim.step()
    np.testing.assert_array_equal(cosim.outputs(to, to_refs, ["base_roll_rad"]), [-1.0])
    np.testing.assert_array_equal(cosim.outputs(ne, ne_refs, ["roll_rad"]), [-1.0])
    transmission = fmu_component(
        built_fmus["transmission"].path, "transmission", **TRANSMISSION_PARAMS
    )
    torsion = fmu_component(built_fmus["torsion"].path, "torsion")
    try:
        start = transmission.initialize(0)["needle_roll_rad"]
        assert start[0] == -1.0
        torsion.set_initial_inputs({"base_roll_rad": start})
        assert torsion.initialize(0)["tip_roll_rad"][0] == -1.0  # what the needle's step 0 reads
    finally:
        torsion.terminate()
        transmission.terminate()
