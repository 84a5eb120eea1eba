"""The foundation's figures, measured in one process run:

- the gelatin scenario's real-time factor (services in-process and as processes; with and without
  the MCAP recording);
- the per-step cost of FmuComponent against a plain fmpy FMU2Slave loop over the same FMUs;
- how long the master takes to notice a SIGKILLed controller process.

    python bench/bench_foundation.py [--seeds 3] [--steps 20000] [--kills 5]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_fmu_step import bench_component, bench_plain  # noqa: E402

from twin.fmu.build import build_all  # noqa: E402
from twin.runner.run import Runner, RunOptions, run_scenario  # noqa: E402
from twin.scenario.load import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"


def scenario_rtf(seeds: int, services: str, record: bool, out: Path) -> tuple[float, float]:
    sim = wall = 0.0
    for seed in range(1, seeds + 1):
        r = run_scenario(
            SCENARIO, RunOptions(seed=seed, out_dir=out, services=services, record=record)
        )
        sim += r.sim_time_s
        wall += r.wall_time_s
    return sim / wall, wall / seeds


def kill_detection_ms(out: Path) -> float:
    """SIGKILL the controller at 2 s of sim time; ms until the master's loop ended aborted."""
    killed: dict[str, float] = {}

    def kill(t_ns: int, runner: Runner) -> None:
        if t_ns >= 2_000_000_000 and not killed:
            os.kill(runner.service_pids["controller"], signal.SIGKILL)
            killed["at"] = time.perf_counter()

    options = RunOptions(seed=1, out_dir=out, services="process")
    runner = Runner(load_scenario(SCENARIO), options, on_progress=kill)
    result = runner.run()
    assert result.status == "aborted" and runner.outcome is not None, result.reason
    return (runner.outcome.ended_perf_s - killed["at"]) * 1e3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--kills", type=int, default=5)
    args = parser.parse_args(argv)
    built = {r.name: r.path for r in build_all(ROOT / "fmus")}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        print(f"gelatin-6dof-smc, seeds 1..{args.seeds}: real-time factor (sim s / wall s)")
        for services in ("inprocess", "process"):
            for record in (True, False):
                rtf, per_run = scenario_rtf(args.seeds, services, record, out)
                label = f"services={services:<9} record={'yes' if record else 'no '}"
                print(f"  {label}  rtf {rtf:6.1f}   {per_run:5.2f} s wall per steer")
        print(f"\nFMU call path, {args.steps} steps of 4 ms, best of 3; us per step")
        print(f"  {'FMU':<10}{'FmuComponent':>14}{'plain fmpy':>12}{'ratio':>8}")
        for name in ("needle", "torsion"):
            ours = min(bench_component(built[name], name, args.steps) for _ in range(3))
            plain = min(bench_plain(built[name], name, args.steps) for _ in range(3))
            print(f"  {name:<10}{ours:>14.2f}{plain:>12.2f}{ours / plain:>8.2f}")
        if args.kills:
            delays = [kill_detection_ms(out) for _ in range(args.kills)]
            print(
                f"\nSIGKILL of the controller process -> run aborted: median "
                f"{statistics.median(delays):.1f} ms, max {max(delays):.1f} ms "
                f"over {args.kills} kills"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
