"""What refusing a hostile file costs: wall time, CPU time and peak memory of ``twin validate`` on
a 10-line alias bomb and of ``twin sweep`` on a billion-draw campaign, each in a fresh process,
beside ``twin validate`` of a shipped scenario (the CLI's own start and a real validation).

    python bench/bench_hostile_input.py [--repeat 5]

Prints, per command, the median and worst of each figure over the repeats. CPU time (user +
system, from ``wait4``) is the figure to trust on a shared machine; wall time follows the load.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ALIAS_BOMB = "".join(
    f"{chr(97 + k)}: &{chr(97 + k)} [" + ",".join([f"*{chr(96 + k)}" if k else '"lol"'] * 9) + "]\n"
    for k in range(9)
)
BILLION = """\
name: billion
scenario: {scenario}
random:
  draws: 1000000000
  parameters:
    controller.insertion_speed_mm_per_s: {{uniform: [4.0, 6.0]}}
"""


PEAK = """
import atexit, runpy, sys

def peak():  # the process's own high-water mark (VmHWM), not the forking parent's
    line = next(l for l in open("/proc/self/status") if l.startswith("VmHWM:"))
    print("peak-rss-kb", line.split()[1], file=sys.stderr)

atexit.register(peak)
sys.argv = ["twin", *sys.argv[1:]]
runpy.run_module("twin", run_name="__main__")
"""


def measure(argv: list[str]) -> tuple[float, float, float, int]:
    """Wall s, CPU s, peak RSS MB and the exit code of ``python -m twin ARGV``."""
    started = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-c", PEAK, *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        cwd=ROOT,
        text=True,
    )
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - started
    peak_kb = int(err.splitlines()[-1].split()[1])
    cpu = usage.ru_utime + usage.ru_stime
    return wall, cpu, peak_kb / 1024, os.waitstatus_to_exitcode(status)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        bomb = folder / "bomb.yaml"
        bomb.write_text(ALIAS_BOMB, encoding="utf-8")
        scenario = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"
        billion = folder / "billion.yaml"
        billion.write_text(BILLION.format(scenario=scenario), encoding="utf-8")
        commands = {
            "twin validate alias-bomb.yaml": ["validate", str(bomb)],
            "twin sweep billion-draws.yaml": ["sweep", str(billion), "--out", str(folder / "o")],
            "twin validate gelatin-6dof-smc.yaml (baseline)": ["validate", str(scenario)],
        }
        rows = {
            name: [measure(argv) for _ in range(args.repeat)] for name, argv in commands.items()
        }
    print(f"{'command':<48} {'exit':>4} {'wall s':>13} {'CPU s':>13} {'peak RSS MB':>13}")
    for name, runs in rows.items():
        cells = []
        for i in range(3):
            values = [r[i] for r in runs]
            cells.append(f"{statistics.median(values):.2f} / {max(values):.2f}")
        codes = sorted({r[3] for r in runs})
        print(
            f"{name:<48} {','.join(map(str, codes)):>4} "
            f"{cells[0]:>13} {cells[1]:>13} {cells[2]:>13}"
        )
    print(f"median / worst of {args.repeat} fresh processes; load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
