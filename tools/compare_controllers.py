"""Run several controllers' scenarios on the same seeds (so the same targets) and compare them.

Per controller: mean and max targeting error, total base rotation commanded during the steer
(rad, the integral of ``|omega|`` over the recorded ``controller/command``), the number of
rotation-direction changes (sign changes of the non-zero rotation commands) and, for the MPC, its
solve time per step (mean and max of the per-run metrics). Rotation and direction changes are the
tissue-damage proxies of seed section 5.3.

Example::

    python tools/compare_controllers.py --seeds 1-10
    python tools/compare_controllers.py --seeds 1-10 --controllers smc,piecewise \
        --set torsion.model=asymmetric
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from twin.recording.reader import open_recording
from twin.runner.run import RunOptions, run_scenario
from twin.scenario.load import parse_overrides

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = {
    "smc": ROOT / "scenarios" / "gelatin-6dof-smc.yaml",
    "mpc": ROOT / "scenarios" / "gelatin-6dof-mpc.yaml",
    "piecewise": ROOT / "scenarios" / "gelatin-6dof-piecewise.yaml",
}
STEER_PHASE = "steer"


@dataclass(frozen=True)
class RunFigures:
    seed: int
    status: str
    error_mm: float | None
    rotation_rad: float
    direction_changes: int
    solve_ms_mean: float | None
    solve_ms_max: float | None
    wall_s: float


def seed_range(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def rotation_proxies(mcap: str | Path) -> tuple[float, int]:
    """Total commanded rotation (rad) and direction changes during the steer phase.

    Each command is held until the next one; commands outside the steer phase (homing), which
    the setpoint generator ignores, and after the steer finished are left out.
    """
    recording = open_recording(mcap)
    steer_start = None
    for _, t_ns, message in recording.decoded_messages(["runner/phase"]):
        if message["phase"] == STEER_PHASE:
            steer_start = t_ns
            break
    steer_end = None
    for _, t_ns, message in recording.decoded_messages(["events"]):
        if message["name"] == "steer_finished":
            steer_end = t_ns
            break
    if steer_start is None:
        return 0.0, 0
    commands = [
        (t_ns, float(m["rotation_speed_rad_per_s"]))
        for _, t_ns, m in recording.decoded_messages(["controller/command"])
        if t_ns >= steer_start and (steer_end is None or t_ns < steer_end)
    ]
    total, changes, last_sign = 0.0, 0, 0.0
    for (t_ns, rate), (t_next, _) in zip(commands, commands[1:], strict=False):
        total += abs(rate) * (t_next - t_ns) / 1e9
    for _, rate in commands:
        if rate != 0.0:
            sign = 1.0 if rate > 0.0 else -1.0
            if last_sign and sign != last_sign:
                changes += 1
            last_sign = sign
    return total, changes


def run_one(name: str, seed: int, overrides: dict, out: Path) -> RunFigures:
    result = run_scenario(SCENARIOS[name], RunOptions(seed=seed, overrides=overrides, out_dir=out))
    rotation, changes = rotation_proxies(result.mcap) if result.mcap else (0.0, 0)
    metrics = result.metrics
    return RunFigures(
        seed,
        result.status,
        result.targeting_error_mm,
        rotation,
        changes,
        metrics.get("controller.solve_ms_mean"),
        metrics.get("controller.solve_ms_max"),
        result.wall_time_s,
    )


def _fmt(value: float | None, width: int = 8, digits: int = 3) -> str:
    return f"{value:{width}.{digits}f}" if value is not None else f"{'n/a':>{width}}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=seed_range, default=seed_range("1-10"))
    parser.add_argument("--controllers", default="smc,mpc,piecewise")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        parser.error(f"expected controllers among {', '.join(SCENARIOS)}, got {unknown}")
    overrides = parse_overrides(args.overrides)
    table: dict[str, list[RunFigures]] = {}
    print(
        f"{'controller':>10} {'seed':>4} {'status':>10} {'error_mm':>8} {'rot_rad':>8} "
        f"{'dir_chg':>7} {'solve_ms':>8} {'max_ms':>8} {'wall_s':>7}"
    )
    with tempfile.TemporaryDirectory() as out:
        for name in names:
            table[name] = []
            for seed in args.seeds:
                f = run_one(name, seed, overrides, Path(out))
                table[name].append(f)
                print(
                    f"{name:>10} {seed:4d} {f.status:>10} {_fmt(f.error_mm)} "
                    f"{f.rotation_rad:8.2f} {f.direction_changes:7d} {_fmt(f.solve_ms_mean, 8, 2)} "
                    f"{_fmt(f.solve_ms_max, 8, 2)} {f.wall_s:7.2f}",
                    flush=True,
                )
    print()
    print(
        f"{'controller':>10} {'runs':>4} {'mean_mm':>8} {'max_mm':>8} {'rot_rad':>8} "
        f"{'dir_chg':>7} {'solve_ms':>8} {'max_ms':>8}"
    )
    complete = True
    for name, runs in table.items():
        errors = [r.error_mm for r in runs if r.error_mm is not None]
        complete &= len(errors) == len(runs)
        solve = [r.solve_ms_mean for r in runs if r.solve_ms_mean is not None]
        solve_max = [r.solve_ms_max for r in runs if r.solve_ms_max is not None]
        print(
            f"{name:>10} {len(errors):4d} {_fmt(statistics.fmean(errors) if errors else None)} "
            f"{_fmt(max(errors) if errors else None)} "
            f"{statistics.fmean(r.rotation_rad for r in runs):8.2f} "
            f"{statistics.fmean(r.direction_changes for r in runs):7.1f} "
            f"{_fmt(statistics.fmean(solve) if solve else None, 8, 2)} "
            f"{_fmt(max(solve_max) if solve_max else None, 8, 2)}"
        )
    return 0 if complete else 1


if __name__ == "__main__":
    sys.exit(main())
