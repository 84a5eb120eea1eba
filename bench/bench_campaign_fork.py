"""A campaign that forks from a shared prefix against the same campaign run whole.

Both ``twin sweep`` processes run at the same time (``--jobs`` each, nice'd like their parent),
so that a shared machine's load falls on both alike; each one's wall time and CPU time (its
process tree's user + system) is measured, then the two tables are compared cell by cell
(``tools/compare_campaign_tables.py --ignore-wall-clock-metrics``)::

    nice -n 10 python bench/bench_campaign_fork.py campaigns/invivo-controllers.yaml \\
        --out runs/bench-campaign-fork --jobs 1

Prints one line per campaign and the table comparison; exit 1 when the tables differ.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("campaign", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--jobs", type=int, default=1, help="workers of each campaign")
    parser.add_argument("--restart", action="store_true", help="start both campaigns over")
    args = parser.parse_args(argv)
    twin = [sys.executable, "-m", "twin", "sweep", str(args.campaign), "--jobs", str(args.jobs)]
    runs = {
        "forked": [*twin, "--out", str(args.out / "forked"), "--json"],
        "whole": [*twin, "--out", str(args.out / "whole"), "--json", "--no-fork"],
    }
    if args.restart:
        for command in runs.values():
            command.append("--restart")
    args.out.mkdir(parents=True, exist_ok=True)
    times = {name: args.out / f"{name}.cpu" for name in runs}
    wrapped = {
        name: ["/usr/bin/time", "-o", str(times[name]), "-f", "%U %S", *command]
        for name, command in runs.items()
    }
    started = time.perf_counter()
    logs = {name: (args.out / f"{name}.out").open("w") for name in runs}
    procs = {
        name: subprocess.Popen(command, cwd=ROOT, stdout=logs[name], stderr=subprocess.STDOUT)
        for name, command in wrapped.items()
    }
    ended: dict[str, float] = {}
    while len(ended) < len(procs):
        for name, proc in procs.items():
            if name not in ended and proc.poll() is not None:
                ended[name] = time.perf_counter() - started
        time.sleep(1.0)
    figures = {}
    for name, proc in procs.items():
        logs[name].close()
        out = (args.out / f"{name}.out").read_text()
        lines = [line for line in out.splitlines() if line.startswith("{")]
        result = json.loads(lines[-1]) if lines else {}
        cpu = sum(float(x) for x in times[name].read_text().split()[-2:])
        figures[name] = {"wall_s": ended[name], "cpu_s": cpu, "status": proc.returncode, **result}
        print(
            f"{name:<7} {result.get('n_runs', '?')} runs ({result.get('n_failed', '?')} failed), "
            f"wall {ended[name]:.0f} s, CPU {cpu:.0f} s (exit {proc.returncode})"
        )
    compare = subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools" / "compare_campaign_tables.py"),
            str(args.out / "forked" / "results.csv"),
            str(args.out / "whole" / "results.csv"),
            "--ignore-wall-clock-metrics",
        ],
        capture_output=True,
        text=True,
    )
    print((compare.stdout + compare.stderr).strip())
    f, w = figures["forked"], figures["whole"]
    print(
        f"forked / whole: wall {f['wall_s'] / w['wall_s']:.2f} "
        f"({w['wall_s'] - f['wall_s']:.0f} s saved), CPU {f['cpu_s'] / w['cpu_s']:.2f}"
    )
    print(json.dumps({"forked": f, "whole": w, "tables_equal": compare.returncode == 0}))
    return compare.returncode


if __name__ == "__main__":
    raise SystemExit(main())
