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

from twin.component import ComponentContext
from twin.fmu import FmuComponent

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
    assert {n.split(".")[0] for n in torsion if "." in n} == {"asymmetric", "growing", "stick_slip"}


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
