"""The lock-step benchmark's parts, importable by the twin of any revision: its components,
its scenario and its measurement (``bench_bus.py``, and ``bench_bus.py --against REV``, which runs
this file with another revision's twin first on the path)."""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

try:
    from twin.core.component import Component, PortSpec
    from twin.runner.run import Runner, RunOptions
    from twin.scenario.load import load_scenario
except ImportError:  # a twin from before issue 18's restructure, measured by --against
    from twin.component import Component, PortSpec  # type: ignore[no-redef]

    from twin.runner import Runner, RunOptions  # type: ignore[no-redef]
    from twin.scenario import load_scenario  # type: ignore[no-redef]

VALUE = ("value",)


class Relay(Component):
    """Passes its input through. Inputs: ``x`` (value). Outputs: ``y`` (value). Any rate."""

    INPUTS = (PortSpec("x", VALUE, "Scalar"),)
    OUTPUTS = (PortSpec("y", VALUE, "Scalar"),)

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Any]:
        return {"y": inputs["x"]}


class Count(Component):
    """Counts its steps. Outputs: ``n`` (value)."""

    OUTPUTS = (PortSpec("n", VALUE, "Scalar"),)

    def initialize(self, start_ns: int) -> Mapping[str, Any]:
        self._n = 0.0
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Any]:
        self._n += 1.0
        return {"n": [self._n]}


LOCKSTEP = """\
name: bench-lockstep
duration: {duration_ms} ms
components:
  source: {{class: lockstep_bench:Count, period: 1 ms}}
services:
{services}
connections:
{connections}
"""


def lockstep_scenario(folder: Path, ticks: int, n_services: int = 4) -> Path:
    names = [f"relay{i}" for i in range(n_services)]
    text = LOCKSTEP.format(
        duration_ms=ticks,
        services="\n".join(f"  {n}: {{class: lockstep_bench:Relay, period: 1 ms}}" for n in names),
        connections="\n".join(f"  - source.n -> {n}.x" for n in names),
    )
    path = folder / "bench-lockstep.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def lockstep_figures(scenario_path: Path, services: str) -> dict[str, float]:
    """``ticks_per_s``: master instants per wall second, from the loop's first progress call to
    its last; ``cpu_us_per_tick``: CPU time of the master process and the service processes
    over the same instants, per instant (a figure the machine's load moves much less)."""
    marks: list[tuple[int, float, float]] = []

    def mark(t_ns: int, runner: Runner) -> None:
        pids = [os.getpid(), *runner.service_pids.values()]
        marks.append((t_ns, time.perf_counter(), sum(_cpu_s(pid) for pid in pids)))

    scenario = load_scenario(scenario_path)
    runner = Runner(scenario, RunOptions(services=services, record=False), on_progress=mark)
    result = runner.run()
    assert result.status == "completed", result.reason
    (t0, wall0, cpu0), (t1, wall1, cpu1) = marks[0], marks[-1]
    instants = (t1 - t0) // 1_000_000
    return {
        "ticks_per_s": instants / (wall1 - wall0),
        "cpu_us_per_tick": (cpu1 - cpu0) / instants * 1e6,
    }
