"""Check that two campaign tables (results.csv) agree, wall-time columns aside.

Used to check that a campaign run on Dask gives the local executor's table::

    twin sweep campaigns/fig-3-6.yaml --out runs/fig-3-6 --jobs 2
    twin sweep campaigns/fig-3-6.yaml --out runs/fig-3-6-dask --scheduler local-dask --jobs 2
    python tools/compare_campaign_tables.py runs/fig-3-6/results.csv runs/fig-3-6-dask/results.csv

Columns in ``twin.campaigns.table.VOLATILE_COLUMNS`` (wall time, real-time factor, run id) are
ignored; a recording path is compared relative to its table's folder.
``--ignore-wall-clock-metrics`` also ignores the component metrics that time the computer rather
than the simulation (a planner's ``*_time_s``, MPC's ``solve_ms_*``): they differ between any
two runs of the same spec. Exit status 0 when every other cell is equal (as text, so floats must
match to the last digit), 1 otherwise, with the first differences.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from pathlib import Path

from twin.campaigns.table import VOLATILE_COLUMNS


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        return list(reader.fieldnames or []), rows


WALL_CLOCK_METRICS = re.compile(r"^metrics\..*(_time_s|\.solve_ms_[a-z0-9]+)$")


def comparable(
    row: dict[str, str], folder: Path, ignore_wall_clock: bool = False
) -> dict[str, str]:
    kept = {k: v for k, v in row.items() if k not in VOLATILE_COLUMNS}
    if ignore_wall_clock:
        kept = {k: v for k, v in kept.items() if not WALL_CLOCK_METRICS.match(k)}
    if kept.get("mcap"):
        kept["mcap"] = str(Path(kept["mcap"]).resolve().relative_to(folder.resolve()))
    return kept


def compare(a: Path, b: Path, ignore_wall_clock: bool = False) -> list[str]:
    """Every difference between two tables, wall-time columns aside (empty: equal)."""
    columns_a, rows_a = read_rows(a)
    columns_b, rows_b = read_rows(b)
    problems = []
    if columns_a != columns_b:
        problems.append(f"columns differ: {columns_a} vs {columns_b}")
    if len(rows_a) != len(rows_b):
        problems.append(f"{len(rows_a)} rows vs {len(rows_b)} rows")
    for i, (ra, rb) in enumerate(zip(rows_a, rows_b, strict=False)):
        ca = comparable(ra, a.parent, ignore_wall_clock)
        cb = comparable(rb, b.parent, ignore_wall_clock)
        for key in ca:
            if ca[key] != cb.get(key):
                problems.append(
                    f"row {i + 2} ({ra.get('run_key')}): {key}: {ca[key]!r} vs {cb.get(key)!r}"
                )
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="results.csv")
    parser.add_argument("b", type=Path, help="results.csv")
    parser.add_argument("--json", action="store_true", help="print one JSON object at the end")
    parser.add_argument(
        "--ignore-wall-clock-metrics",
        action="store_true",
        help="also ignore metrics that time the computer (*_time_s, solve_ms_*)",
    )
    args = parser.parse_args(argv)
    problems = compare(args.a, args.b, args.ignore_wall_clock_metrics)
    _, rows = read_rows(args.a)
    first = comparable(rows[0], args.a.parent, args.ignore_wall_clock_metrics) if rows else {}
    compared = list(first)
    if problems:
        print(f"{len(problems)} differences:", file=sys.stderr)
        for line in problems[:20]:
            print(f"  {line}", file=sys.stderr)
    else:
        ignored = [c for c in (rows[0] if rows else {}) if c not in first]
        print(f"equal: {len(rows)} rows x {len(compared)} columns (ignored: {', '.join(ignored)})")
    if args.json:
        print(json.dumps({"equal": not problems, "rows": len(rows), "differences": len(problems)}))
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
