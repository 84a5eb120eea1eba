"""One table of closed-loop figures before and after a change, from two sets of seed tables.

Each set is a folder of ``tools/seed_table.py --json`` files, one per configuration
(``<config>.json``: one object per run; ``invivo-lung-breathhold@ungated.json`` names a
configuration with overrides). The seed tables must have been run with
``--last monitor/progress:depth_to_target_plane_mm`` (the target's depth along the true tip axis
when the run ended: positive, the steer stopped before the target's plane).

Example::

    python tools/seed_table.py scenarios/gelatin-6dof-smc.yaml --seeds 1-10 \\
        --columns targeting_error_ct_mm,mean_angular_error_deg \\
        --last monitor/progress:depth_to_target_plane_mm --json before/gelatin-6dof-smc.json
    python tools/before_after_table.py before/ after/ > table.md
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

DEPTH = "monitor/progress:depth_to_target_plane_mm"


def rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def values(runs: list[dict], key: str) -> list[float]:
    out = []
    for run in runs:
        value = run.get(key)
        if value is None:
            value = run.get("last", {}).get(key)
        if isinstance(value, int | float) and math.isfinite(value):
            out.append(float(value))
    return out


def cell(numbers: list[float], digits: int = 2) -> str:
    if not numbers:
        return "-"
    return f"{statistics.fmean(numbers):.{digits}f} ({max(numbers):.{digits}f})"


def finished(runs: list[dict]) -> list[dict]:
    """The runs whose steer ended (completed on the stop event, not aborted or timed out)."""
    return [r for r in runs if r.get("status") == "completed" and "steer_finished" in r["reason"]]


def stop_share(runs: list[dict]) -> str:
    depths = values(finished(runs), DEPTH)
    if not depths:
        return "-"
    before = sum(1 for d in depths if d > 0.0)
    return f"{before}/{len(depths)} before, {len(depths) - before} after"


def table(before_dir: Path, after_dir: Path) -> str:
    names = sorted({p.stem for p in (*before_dir.glob("*.json"), *after_dir.glob("*.json"))})
    names = [n for n in names if ".s" not in n]  # per-seed files
    lines = [
        "| scenario | steers finished, before / after | tracker frame, mm: before | after "
        "| CT frame, mm: before | after | angular error, deg: before | after "
        "| stop vs target plane: before | after |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in names:
        b = rows(before_dir / f"{name}.json") if (before_dir / f"{name}.json").exists() else []
        a = rows(after_dir / f"{name}.json") if (after_dir / f"{name}.json").exists() else []
        lines.append(
            f"| {name} | {len(finished(b))}/{len(b)} / {len(finished(a))}/{len(a)} "
            f"| {cell(values(b, 'targeting_error_mm'))} | {cell(values(a, 'targeting_error_mm'))} "
            f"| {cell(values(b, 'targeting_error_ct_mm'))} "
            f"| {cell(values(a, 'targeting_error_ct_mm'))} "
            f"| {cell(values(b, 'mean_angular_error_deg'), 1)} "
            f"| {cell(values(a, 'mean_angular_error_deg'), 1)} "
            f"| {stop_share(b)} | {stop_share(a)} |"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    args = parser.parse_args()
    print("Cells: mean (max) over the runs.")
    print()
    print(table(args.before, args.after))
    return 0


if __name__ == "__main__":
    sys.exit(main())
