"""The DC motor twin end to end: run the scenario, record it, re-simulate it with the controller
swapped, and compare the two runs.

    python examples/dc_motor/demo.py [--out runs/] [--seed 1] [--swap PidController]

Steps: the motor FMU is built from ``fmus/dcmotor/`` (with the twin's shared FMU scaffold) if it
is missing or stale; ``dc-motor-speed.yaml`` runs (a PI speed loop, spin-up then a load step) and
is recorded to MCAP; the recording is re-simulated from its own scenario and seed with the
controller swapped (``twin replay --resimulate --swap controller=...``); the two runs' figures
are printed side by side. Only the twin framework is used: nothing of the needle system.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # the example's own package, dcmotor

from twin.core.errors import TwinError  # noqa: E402
from twin.replay.resimulate import ResimulateResult, format_resimulate, resimulate  # noqa: E402
from twin.runner.run import RunOptions, RunResult, run_scenario  # noqa: E402

SCENARIO = HERE / "dc-motor-speed.yaml"


def run_demo(
    out_dir: Path, seed: int = 1, swap: str = "PidController"
) -> tuple[RunResult, ResimulateResult]:
    """Record the scenario under ``out_dir``, then re-simulate it with ``controller=swap``."""
    recorded = run_scenario(SCENARIO, RunOptions(seed=seed, out_dir=out_dir))
    if recorded.status != "completed" or recorded.mcap is None:
        raise TwinError(f"{SCENARIO.name}: the run {recorded.status}: {recorded.reason}")
    return recorded, resimulate(recorded.mcap, {"controller": swap})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs"), help="recordings (runs/)")
    parser.add_argument("--seed", type=int, default=1, help="scenario seed (default 1)")
    parser.add_argument("--swap", default="PidController", help="controller to swap in")
    args = parser.parse_args(argv)
    try:
        recorded, swapped = run_demo(args.out, args.seed, args.swap)
    except TwinError as exc:
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(
        f"recorded   {recorded.mcap} ({recorded.sim_time_s:g} s simulated in "
        f"{recorded.wall_time_s:.2f} s)"
    )
    print(format_resimulate(swapped))
    return 0


if __name__ == "__main__":
    sys.exit(main())
