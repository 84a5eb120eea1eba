"""The plant loop alone (transmission -> torsion -> needle FMUs, 4 ms steps), three masters:

- ``direct``: FmuComponent.step on the three FMUs in the master's order, values passed in Python
  with the twin's one-step delay per FMU-to-FMU connection (the master's per-step floor);
- ``master``: twin.master.scheduler.Master on a minimal scenario: a :class:`HostReplay`
  component sends the setpoints, the three FMUs are connected as in gelatin-6dof-smc.yaml,
  nothing is recorded;
- ``libcosim``: libcosimpy's C++ fixed-step master with the same FMUs and connections inside
  libcosim; the host's values go in through its override manipulator from a Python loop
  (``libcosim-py``, one ``execution.step()`` per step) or through a libcosim scenario file with
  one override event per variable and step and a single ``simulate_until`` (``libcosim-scn``);
  ``libcosim-idle`` is one ``simulate_until`` with no host values at all (a floor, not the same
  workload: the link times out, the transmission holds, the needle stays put).

Every master but libcosim-idle replays the same precomputed host sequence (heartbeat counter,
after homing needle insertion 5 mm/s and roll 2 pi rad/s) and must end at the same needle tip
pose (checked to 1e-9).
Prints sim s / wall s of each, best of ``--repeat``, and the ratios to libcosim::

    python bench/bench_plant_loop.py --sim-s 15
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

BENCH = Path(__file__).resolve().parent
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))  # the scenario names bench_plant_loop:HostReplay

from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec  # noqa: E402
from twin.fmu.build import build_all  # noqa: E402
from twin.fmu.wrapper import FmuComponent  # noqa: E402
from twin.master.scheduler import Master  # noqa: E402
from twin.scenario.load import load_scenario  # noqa: E402

ROOT = BENCH.parent
PERIOD_NS = 4_000_000
H_S = PERIOD_NS / 1e9
RAMP_START_S = 1.0  # homing takes 0.86 s with the default offsets
# As gelatin-6dof-smc.yaml sets them (torsion rigid and needle unicycle are the start values),
# except that the needle roll also powers up at its mark: libcosim passes initial outputs along
# its connections while initializing, the twin does not, so with the default 1 rad offset the
# two needles would start 1 rad of roll apart (tests/unit/test_cosim_importer.py).
PARAMS: dict[str, dict[str, float]] = {
    "transmission": {"start_offset_needle_insertion": 0.0, "start_offset_needle_roll": 0.0},
    "torsion": {},
    "needle": {"radius_mm": 100.0},
}
HOST_TO_TRANSMISSION = {
    "insertion_mm": "needle_insertion_setpoint_mm",
    "base_roll_rad": "needle_roll_setpoint_rad",
    "heartbeat": "host_heartbeat",
}
# (producer, output variable, consumer, input variable)
PLANT_LINKS = (
    ("transmission", "needle_insertion_mm", "needle", "insertion_mm"),
    ("transmission", "needle_roll_rad", "torsion", "base_roll_rad"),
    ("torsion", "tip_roll_rad", "needle", "roll_rad"),
)
TIP = tuple(f"tip2em.{f}" for f in ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw"))


def host_sequence(n_steps: int) -> dict[str, np.ndarray]:
    """The host's message at each step, keyed by HostReplay's output ports."""
    t = np.arange(n_steps) * H_S
    after = np.clip(t - RAMP_START_S, 0.0, None)
    return {
        "insertion_mm": 5.0 * after,
        "base_roll_rad": 2.0 * np.pi * after,
        "heartbeat": np.arange(1, n_steps + 1, dtype=float),
    }


class HostReplay(Component):
    """Replays :func:`host_sequence`: one setpoint message per step.

    Inputs: none. Outputs: ``insertion_mm`` (mm), ``base_roll_rad`` (rad), ``heartbeat`` (count).
    Rate: the scenario's period (4 ms). Parameters: ``steps``, the length of the sequence; past
    its end the last message repeats.
    """

    OUTPUTS = (
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "insertion setpoint, mm"),
        PortSpec("base_roll_rad", ("roll_rad",), "Scalar", None, "base roll setpoint, rad"),
        PortSpec("heartbeat", ("count",), "Scalar", None, "setpoint messages sent"),
    )
    PARAMETERS = (ParamSpec("steps", 1, "int", "", "steps in the sequence", minimum=1),)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        sequence = host_sequence(self.params["steps"])
        n = len(sequence["heartbeat"])
        # one list of ready port values per step: the replay itself costs a list index
        self._messages = [{k: v[i : i + 1] for k, v in sequence.items()} for i in range(n)]
        self._n = 0

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._n = 0
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, np.ndarray]:
        message = self._messages[min(self._n, len(self._messages) - 1)]
        self._n += 1
        return message


def make_fmu(paths: Mapping[str, Path], name: str) -> FmuComponent:
    params = {"fmu": str(paths[name]), **PARAMS[name]}
    return FmuComponent(name, PERIOD_NS, params, ComponentContext(name, 0))


def run_direct(paths: Mapping[str, Path], n_steps: int) -> tuple[float, np.ndarray]:
    """FmuComponent.step in the master's order; each consumer reads the previous step's output."""
    sequence = host_sequence(n_steps)
    host = [
        {HOST_TO_TRANSMISSION[k]: v[i : i + 1] for k, v in sequence.items()} for i in range(n_steps)
    ]
    transmission, torsion, needle = (
        make_fmu(paths, n) for n in ("transmission", "torsion", "needle")
    )
    try:
        tr_out = transmission.initialize(0)
        to_out = torsion.initialize(0)
        ne_out = needle.initialize(0)
        start = time.perf_counter()
        for n in range(n_steps):
            t_ns = n * PERIOD_NS
            next_tr = transmission.step(t_ns, host[n])
            next_to = torsion.step(t_ns, {"base_roll_rad": tr_out["needle_roll_rad"]})
            ne_out = needle.step(
                t_ns,
                {"insertion_mm": tr_out["needle_insertion_mm"], "roll_rad": to_out["tip_roll_rad"]},
            )
            tr_out, to_out = next_tr, next_to
        wall = time.perf_counter() - start
    finally:
        for fmu in (needle, torsion, transmission):
            fmu.terminate()
    return wall, ne_out["tip2em"]


SCENARIO = """\
name: bench-plant-loop
duration: {duration_ns} ns
components:
  host:
    class: bench_plant_loop:HostReplay
    period: 4 ms
    parameters: {{steps: {steps}}}
  transmission:
    fmu: {transmission}
    period: 4 ms
    parameters: {transmission_params}
  torsion:
    fmu: {torsion}
    period: 4 ms
  needle:
    fmu: {needle}
    period: 4 ms
    parameters: {needle_params}
connections:
{connections}
"""


def write_scenario(paths: Mapping[str, Path], n_steps: int, folder: Path) -> Path:
    lines = [f"  - host.{src} -> transmission.{dst}" for src, dst in HOST_TO_TRANSMISSION.items()]
    lines += [f"  - {a}.{out} -> {b}.{inp}" for a, out, b, inp in PLANT_LINKS]
    text = SCENARIO.format(
        duration_ns=n_steps * PERIOD_NS,
        steps=n_steps,
        transmission=paths["transmission"].resolve(),
        torsion=paths["torsion"].resolve(),
        needle=paths["needle"].resolve(),
        transmission_params=json.dumps(PARAMS["transmission"]),
        needle_params=json.dumps(PARAMS["needle"]),
        connections="\n".join(lines),
    )
    path = folder / "bench-plant-loop.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def run_master(paths: Mapping[str, Path], n_steps: int, scenario_path: Path) -> tuple[float, Any]:
    """twin.master.scheduler.Master over the minimal scenario (no sink, no services)."""
    scenario = load_scenario(scenario_path)
    components: dict[str, tuple[Any, ComponentContext]] = {}
    for decl in scenario.components:
        ctx = ComponentContext(decl.name, scenario.seed)
        if decl.kind == "fmu":
            params = {"fmu": decl.source, **decl.params}
            components[decl.name] = (FmuComponent(decl.name, decl.period_ns, params, ctx), ctx)
        else:
            components[decl.name] = (HostReplay(decl.name, decl.period_ns, decl.params, ctx), ctx)
    try:
        master = Master(scenario, components)
        master.initialize(0)
        start = time.perf_counter()
        outcome = master.run(0)
        wall = time.perf_counter() - start
        assert outcome.status == "completed", outcome.reason
        assert outcome.steps == 4 * n_steps, outcome.steps
        tip = master.nodes["needle"].outputs["tip2em"].values[-1]
    finally:
        for component, _ in components.values():
            component.terminate()
    return wall, tip


class LibcosimPlant:
    """The three FMUs in a libcosim execution, connected inside it, with override manipulator
    and last-value observer; ``model`` enumerations keep their start values (libcosim 0.0.6
    ignores Enumeration variables)."""

    def __init__(self, paths: Mapping[str, Path], manipulator: str = "override"):
        from libcosimpy import CosimConstants
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimManipulator import CosimManipulator
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave

        log_output_level(CosimLogLevel.ERROR)  # not the enumeration warnings, not every call
        self.execution = CosimExecution.from_step_size(PERIOD_NS)
        self.observer = CosimObserver.create_last_value()
        if manipulator == "override":
            self.manipulator = CosimManipulator.create_override()
        else:
            self.manipulator = CosimManipulator.create_scenario_manager()
        self.execution.add_observer(self.observer)
        self.execution.add_manipulator(self.manipulator)
        self.index: dict[str, int] = {}
        self.refs: dict[str, dict[str, int]] = {}
        for name in ("transmission", "torsion", "needle"):
            index = self.execution.add_local_slave(
                CosimLocalSlave(str(paths[name].resolve()), name)
            )
            assert index >= 0, f"libcosim could not load {paths[name]}"
            self.index[name] = index
            self.refs[name] = {
                v.name.decode(): v.reference for v in self.execution.slave_variables(index)
            }
            for var, value in PARAMS[name].items():
                assert self.execution.real_initial_value(index, self.refs[name][var], value), var
        for a, out, b, inp in PLANT_LINKS:
            status = self.execution.connect_real_variables(
                self.index[a], self.refs[a][out], self.index[b], self.refs[b][inp]
            )
            assert status == CosimConstants.success, (a, out, b, inp)

    def tip(self) -> np.ndarray:
        refs = self.refs["needle"]
        return np.array(
            self.observer.last_real_values(self.index["needle"], [refs[v] for v in TIP])
        )


def run_libcosim_python(paths: Mapping[str, Path], n_steps: int) -> tuple[float, np.ndarray]:
    """One override call (three values) and one ``execution.step()`` per step from Python."""
    plant = LibcosimPlant(paths)
    sequence = host_sequence(n_steps)
    index = plant.index["transmission"]
    vrs = [plant.refs["transmission"][HOST_TO_TRANSMISSION[k]] for k in sequence]
    rows = np.column_stack(list(sequence.values())).tolist()
    set_values = plant.manipulator.slave_real_values
    step = plant.execution.step
    start = time.perf_counter()
    for row in rows:
        set_values(index, vrs, row)
        step()
    wall = time.perf_counter() - start
    return wall, plant.tip()


def write_libcosim_scenario(n_steps: int, folder: Path) -> Path:
    """One override event per host variable and step, at the middle of the step before (so
    that no rounding of seconds to ns moves an event across the step it belongs to); the first
    step's values are events at t = 0."""
    sequence = host_sequence(n_steps)
    events = []
    for n in range(n_steps):
        time_s = 0.0 if n == 0 else (n - 0.5) * H_S
        for port, values in sequence.items():
            events.append(
                {"time": time_s, "variable": HOST_TO_TRANSMISSION[port], "value": values[n]}
            )
    scenario = {
        "description": "bench_plant_loop host sequence",
        "defaults": {"model": "transmission", "action": "override"},
        "events": events,
        "end": n_steps * H_S,
    }
    path = folder / "libcosim-host.json"
    path.write_text(json.dumps(scenario), encoding="utf-8")
    return path


def run_libcosim_scenario(
    paths: Mapping[str, Path], n_steps: int, scenario_path: Path
) -> tuple[float, np.ndarray]:
    """libcosim's scenario manager applies the host sequence; one ``simulate_until`` call."""
    plant = LibcosimPlant(paths, manipulator="scenario")
    assert plant.execution.load_scenario(plant.manipulator, str(scenario_path))
    end_ns = n_steps * PERIOD_NS
    start = time.perf_counter()
    assert plant.execution.simulate_until(end_ns), plant.execution.status()
    wall = time.perf_counter() - start
    steps = plant.execution.status().current_time // PERIOD_NS
    assert steps == n_steps, f"libcosim stopped at step {steps} of {n_steps}"
    return wall, plant.tip()


def run_libcosim_floor(paths: Mapping[str, Path], n_steps: int) -> tuple[float, np.ndarray]:
    """Not the same workload: no host values at all (the inputs keep their start values, the
    link times out and the transmission holds, the needle does not move); one ``simulate_until``.
    libcosim's master with nothing to feed in, a floor for the two runs above."""
    plant = LibcosimPlant(paths)
    start = time.perf_counter()
    assert plant.execution.simulate_until(n_steps * PERIOD_NS), plant.execution.status()
    wall = time.perf_counter() - start
    return wall, plant.tip()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-s", type=float, default=15.0, help="sim time per run, s")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    args = parser.parse_args(argv)
    n_steps = round(args.sim_s / H_S)
    paths = {r.name: r.path for r in build_all(ROOT / "fmus")}
    with tempfile.TemporaryDirectory(prefix="bench-plant-") as tmp:
        folder = Path(tmp)
        twin_scenario = write_scenario(paths, n_steps, folder)
        cosim_scenario = write_libcosim_scenario(n_steps, folder)
        runs = {
            "direct": lambda: run_direct(paths, n_steps),
            "master": lambda: run_master(paths, n_steps, twin_scenario),
            "libcosim-py": lambda: run_libcosim_python(paths, n_steps),
            "libcosim-scn": lambda: run_libcosim_scenario(paths, n_steps, cosim_scenario),
            "libcosim-idle": lambda: run_libcosim_floor(paths, n_steps),
        }
        best: dict[str, float] = {}
        tips: dict[str, np.ndarray] = {}
        for _ in range(args.repeat):
            for name, run in runs.items():  # interleaved: drift hits every master alike
                wall, tip = run()
                best[name] = min(best.get(name, np.inf), wall)
                tips[name] = np.asarray(tip, dtype=float)
    sim_s = n_steps * H_S
    print(
        f"plant loop transmission -> torsion -> needle, {sim_s:g} s sim at 4 ms "
        f"({n_steps} steps), best of {args.repeat}"
    )
    print(f"  {'master':<14}{'wall s':>9}{'sim/wall':>10}{'us/step':>9}")
    for name, wall in best.items():
        print(f"  {name:<14}{wall:>9.4f}{sim_s / wall:>10.1f}{wall / n_steps * 1e6:>9.2f}")
    print("  ratios, wall time (> 1: slower than libcosim)")
    for twin in ("direct", "master"):
        for cosim in ("libcosim-py", "libcosim-scn"):
            print(f"    {twin} / {cosim}: {best[twin] / best[cosim]:6.2f}")
    gaps = {
        n: float(np.max(np.abs(tips[n] - tips["direct"])))
        for n in tips
        if n not in ("direct", "libcosim-idle")
    }
    worst = max(gaps.values())
    print(
        "  final tip pose, largest difference to direct: "
        + ", ".join(f"{n} {g:.1e}" for n, g in gaps.items())
    )
    print(f"  final tip (direct): {np.array2string(tips['direct'], precision=4)}")
    if worst > 1e-9:
        print("  MISMATCH: the masters disagree", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
