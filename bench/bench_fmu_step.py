"""Per-step cost of FmuComponent.step against a plain fmpy FMU2Slave loop, same FMUs, same process.

The plain loop is the usual fmpy way: ``setReal(list, list)``, ``doStep``, ``getReal(list)``.
FmuComponent does one batched ``fmi2SetReal`` / ``fmi2GetReal`` over preallocated ctypes arrays
and returns numpy port values. Both step the FMU at 250 Hz (4 ms communication steps)::

    python bench/bench_fmu_step.py --steps 20000
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from twin.core.component import ComponentContext
from twin.fmu.build import build_all
from twin.fmu.wrapper import FmuComponent

ROOT = Path(__file__).resolve().parents[1]
PERIOD_NS = 4_000_000


def input_values(name: str, n: int) -> dict[str, np.ndarray]:
    if name == "needle":
        return {
            "insertion_mm": np.array([0.02 * (n + 1)]),
            "roll_rad": np.array([0.01 * (n + 1)]),
        }
    return {"base_roll_rad": np.array([0.01 * (n + 1)])}


def bench_component(path: Path, name: str, steps: int) -> float:
    fmu = FmuComponent(name, PERIOD_NS, {"fmu": str(path)}, ComponentContext(name, 0))
    inputs = [input_values(name, n) for n in range(steps)]
    try:
        fmu.initialize(0)
        start = time.perf_counter()
        for n in range(steps):
            fmu.step(n * PERIOD_NS, inputs[n])
        elapsed = time.perf_counter() - start
    finally:
        fmu.terminate()
    return elapsed / steps * 1e6


def bench_plain(path: Path, name: str, steps: int) -> float:
    md = read_model_description(str(path))
    in_vrs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    out_vrs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    inputs = [[float(v[0]) for v in input_values(name, n).values()] for n in range(steps)]
    unzipdir = extract(str(path), tempfile.mkdtemp(prefix="bench-fmu-"))
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzipdir,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    h = PERIOD_NS / 1e9
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        start = time.perf_counter()
        for n in range(steps):
            fmu.setReal(in_vrs, inputs[n])
            fmu.doStep(currentCommunicationPoint=n * h, communicationStepSize=h)
            fmu.getReal(out_vrs)
        elapsed = time.perf_counter() - start
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzipdir, ignore_errors=True)
    return elapsed / steps * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per measurement")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many measurements")
    args = parser.parse_args(argv)
    results = {r.name: r.path for r in build_all(ROOT / "fmus")}
    print(f"{args.steps} steps of 4 ms, best of {args.repeat}; us per step")
    print(f"{'FMU':<10}{'FmuComponent':>14}{'plain fmpy':>12}{'ratio':>8}")
    for name in ("needle", "torsion"):
        ours = min(bench_component(results[name], name, args.steps) for _ in range(args.repeat))
        plain = min(bench_plain(results[name], name, args.steps) for _ in range(args.repeat))
        print(f"{name:<10}{ours:>14.2f}{plain:>12.2f}{ours / plain:>8.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
