"""Hardware-in-the-loop figures: the emulated-Aurora steer against the simulated one, and how fast
a killed Aurora emulator is detected.

    python bench/bench_hil.py [--seed 1] [--kills 3]

1. ``gelatin-6dof-smc`` (simulated tracker) and ``gelatin-6dof-smc-hil`` (the NDI Aurora through
   sksurgerynditracker, the emulator in its own process, real time, hard_limit with 0 misses
   allowed): status, targeting error, deadline misses (all and hard), the tracker step's p99 and
   maximum wall time, and the machine's load average before the run.
2. ``--kills`` times: the HIL scenario (best effort, so a loaded machine does not abort it first),
   the emulator SIGKILLed at 2 s of sim time; detection latency = the adapter's detection instant
   minus the kill, and the master's end of loop minus the kill.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import tempfile
import time
from pathlib import Path

from twin.runner.run import Runner, RunOptions, run_scenario
from twin.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"
HIL = ROOT / "scenarios" / "gelatin-6dof-smc-hil.yaml"


def steer(seed: int, out: Path) -> None:
    for path in (SIM, HIL):
        load = os.getloadavg()[0]
        result = run_scenario(path, RunOptions(seed=seed, out_dir=out))
        m = result.metrics
        error = result.targeting_error_mm
        line = (
            f"{result.scenario:22s} {result.status:9s} targeting "
            f"{error if error is not None else float('nan'):.3f} mm"
            f"  sim {result.sim_time_s:.2f} s  wall {result.wall_time_s:.2f} s  load {load:.1f}"
        )
        if "realtime.deadline_misses" in m:
            line += (
                f"\n{'':22s} deadline misses {m['realtime.deadline_misses']:.0f}, hard "
                f"{m['realtime.hard_deadline_misses']:.0f}; tracker step p99 "
                f"{m['realtime.tracker.step_wall_p99_us'] / 1e3:.2f} ms, max "
                f"{m['realtime.tracker.step_wall_max_us'] / 1e3:.2f} ms; priority applied "
                f"{m.get('realtime.priority_applied', 0):.0f}"
            )
        if result.status != "completed":
            line += f"\n{'':22s} {result.reason}"
        print(line, flush=True)


def kills(seed: int, n: int, out: Path) -> None:
    text = HIL.read_text().replace("../fmus/build/", f"{ROOT}/fmus/build/")
    text = text.replace("policy: hard_limit", "policy: best_effort")
    best_effort = out / HIL.name
    best_effort.write_text(text)
    detection, loop_end = [], []
    for _ in range(n):
        killed: dict[str, float] = {}

        def kill_at_2s(t_ns, runner, killed=killed):
            if t_ns >= 2_000_000_000 and not killed:
                os.kill(runner.hil.emulator_pids["tracker"], signal.SIGKILL)
                killed["at"] = time.perf_counter()

        runner = Runner(load_scenario(best_effort, seed=seed), RunOptions(out_dir=out), kill_at_2s)
        result = runner.run()
        assert result.status == "aborted" and "lost the NDI Aurora" in result.reason, result.reason
        detection.append((runner.hil.adapters["tracker"].lost_at_perf_s - killed["at"]) * 1e3)
        loop_end.append((runner.outcome.ended_perf_s - killed["at"]) * 1e3)
        print(f"kill -> detected {detection[-1]:.1f} ms, loop ended {loop_end[-1]:.1f} ms: "
              f"{result.reason}", flush=True)  # fmt: skip
    print(
        f"detection latency over {n} kills: median {statistics.median(detection):.1f} ms, "
        f"max {max(detection):.1f} ms (the tracker steps every 25 ms)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--kills", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        steer(args.seed, Path(tmp))
        if args.kills:
            kills(args.seed, args.kills, Path(tmp))


if __name__ == "__main__":
    main()
