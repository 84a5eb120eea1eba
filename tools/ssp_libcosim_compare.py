"""A scenario's exported SSP in libcosim against the twin's run of the same plant: the largest
difference of any FMU output at any step.

The plant's open inputs (fed by non-FMU components in the scenario) are driven with the same
host sequence in both: libcosim's override manipulator, and in the twin a source component
(:class:`HostSetpoints`) connected in their place::

    python tools/ssp_libcosim_compare.py scenarios/gelatin-6dof-smc.yaml --steps 750

(``tests/scenarios/test_ssp_export.py`` asserts the same to 1e-9.)
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

TOOLS = Path(__file__).resolve().parent
if str(TOOLS) not in sys.path:
    sys.path.insert(0, str(TOOLS))  # the plant scenario names ssp_libcosim_compare:HostSetpoints

from twin.core.component import Component, PortSpec  # noqa: E402

PERIOD_NS = 4_000_000
HOST = {
    "needle_insertion_setpoint_mm": "insertion_mm",
    "needle_roll_setpoint_rad": "base_roll_rad",
    "host_heartbeat": "heartbeat",
}


def host_setpoints(n: int) -> dict[str, list[float]]:
    """The n-th (4 ms) host message: a heartbeat (1 at n = 0) and, after 1 s, ramps."""
    after = max(n * 0.004 - 1.0, 0.0)
    return {
        "insertion_mm": [5.0 * after],
        "base_roll_rad": [2.0 * math.pi * after + 0.5 * math.sin(3.0 * after)],
        "heartbeat": [float(n + 1)],
    }


class HostSetpoints(Component):
    """:func:`host_setpoints` step by step. Outputs: insertion_mm, base_roll_rad, heartbeat."""

    OUTPUTS = (
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar"),
        PortSpec("base_roll_rad", ("roll_rad",), "Scalar"),
        PortSpec("heartbeat", ("count",), "Scalar"),
    )

    def step(self, t_ns, inputs):
        return host_setpoints(round(t_ns / self.period_ns))


@dataclass
class Comparison:
    """libcosim's run of the exported plant against the twin's: per recorded output port, at
    every step."""

    ports: int  # output ports compared
    compared: int  # (port, step) pairs
    worst: float  # the largest |libcosim - twin| of any field
    end_ns: int  # libcosim's time after the last step


def run_twin_plant(
    scenario: Any, export: Any, out: Path, steps: int
) -> dict[str, dict[int, list[float]]]:
    """The twin's run of ``scenario``'s plant (as ``export`` holds it), its open inputs fed by
    :class:`HostSetpoints`: each exported component's output field values by topic and stamp."""
    from twin.recording.reader import open_recording
    from twin.runner.run import RunOptions, run_scenario
    from twin.scenario.ssp import plant_scenario_text

    plant = yaml.safe_load(plant_scenario_text(scenario))
    plant["duration"] = f"{steps * PERIOD_NS} ns"
    plant["components"] = {
        "host": {"class": "ssp_libcosim_compare:HostSetpoints", "period": "4 ms"},
        **plant["components"],
    }
    plant["connections"] += [f"host.{src} -> transmission.{dst}" for dst, src in HOST.items()]
    path = out / "plant.yaml"
    path.write_text(yaml.safe_dump(plant, sort_keys=False))
    result = run_scenario(path, RunOptions(out_dir=out, foxglove=False))
    if result.status != "completed":
        raise RuntimeError(f"the twin's plant run did not complete: {result.reason}")
    values: dict[str, dict[int, list[float]]] = {}
    for topic, _, message in open_recording(result.mcap).decoded_messages():
        if topic.partition("/")[0] in export.components:
            stamp = message.pop("stamp_ns")
            values.setdefault(topic, {})[stamp] = list(message.values())
    return values


def compare_in_libcosim(
    scenario: Any, ssp: Path, twin: dict[str, dict[int, list[float]]], steps: int
) -> Comparison:
    """Run the exported SSP in libcosim for ``steps`` host steps, the transmission's open inputs
    overridden with :func:`host_setpoints`, and compare every output with ``twin``'s."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)  # it warns that it ignores the Enumeration 'model'
    execution = CosimExecution.from_ssp_file(str(ssp))
    observer = CosimObserver.create_last_value()
    manipulator = CosimManipulator.create_override()
    execution.add_observer(observer)
    execution.add_manipulator(manipulator)
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = {
        name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
        for name, i in index.items()
    }
    # each recorded topic's variables, as libcosim names them
    topics = {}
    for topic in twin:
        component, _, port = topic.partition("/")
        spec = scenario.component(component).interface.output(port)
        names = [port if f == "value" else f"{port}.{f}" for f in spec.fields]
        topics[topic] = (component, [refs[component][n] for n in names])
    worst, compared = 0.0, 0
    for n in range(steps):
        sent = host_setpoints(n)
        if not manipulator.slave_real_values(
            index["transmission"],
            [refs["transmission"][dst] for dst in HOST],
            [sent[src][0] for src in HOST.values()],
        ):
            raise RuntimeError(f"libcosim refused the host's values at step {n}")
        if not execution.step():
            raise RuntimeError(f"libcosim failed step {n}")
        stamp = (n + 1) * PERIOD_NS
        for topic, (component, vrs) in topics.items():
            theirs = np.array(observer.last_real_values(index[component], vrs))
            mine = np.array(twin[topic][stamp])
            worst = max(worst, float(np.max(np.abs(theirs - mine))))
            compared += 1
    return Comparison(len(topics), compared, worst, execution.status().current_time)


def main(argv: list[str] | None = None) -> int:
    from twin.scenario.load import load_scenario
    from twin.scenario.ssp import export_ssp

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--steps", type=int, default=750)
    args = parser.parse_args(argv)
    out = Path(tempfile.mkdtemp(prefix="ssp-compare-"))
    scenario = load_scenario(args.scenario)
    export = export_ssp(scenario, out / "plant.ssp")
    twin = run_twin_plant(scenario, export, out, args.steps)
    found = compare_in_libcosim(scenario, export.path, twin, args.steps)
    print(
        f"{found.ports} output ports x {args.steps} steps = {found.compared} comparisons; "
        f"largest |libcosim - twin| = {found.worst:.3g}"
    )
    return 0 if found.worst < 1e-9 else 1


if __name__ == "__main__":
    raise SystemExit(main())
