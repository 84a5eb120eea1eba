"""``twin sweep CAMPAIGN --out DIR``: run a campaign of seeded runs on local worker processes
(or a Dask cluster: ``--scheduler tcp://HOST:PORT`` or ``--scheduler local-dask``), write
DIR/results.csv, print a summary per parameter combination (or one JSON line).

Rerunning the same command resumes an interrupted campaign without redoing finished runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from twin.campaigns.campaign import CampaignResult, load_campaign
from twin.campaigns.sweep import run_campaign
from twin.campaigns.table import FAILED, summarize


def register(sub: Any) -> None:
    p = sub.add_parser(
        "sweep", help="run a campaign of seeded runs over parameter grids", description=__doc__
    )
    p.add_argument("campaign", type=Path, help="campaign YAML file")
    p.add_argument("--out", type=Path, required=True, help="directory for progress and results")
    p.add_argument(
        "--jobs",
        type=int,
        help="worker processes, or runs in flight on a Dask cluster (default: one per CPU, "
        "or the cluster's worker threads)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a Dask cluster: tcp://HOST:PORT of its scheduler, or local-dask to start "
        "one on this machine for the campaign (the workers need needle-twin, not its files)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument(
        "--restart",
        action="store_true",
        help="discard what --out holds (also another campaign's results) and start over",
    )
    p.add_argument(
        "--retry-failed", action="store_true", help="run again the runs that raised last time"
    )
    p.add_argument(
        "--no-fork",
        action="store_true",
        help="run a campaign with fork: from the start, each run whole (to compare the tables)",
    )
    p.set_defaults(func=main)


class CampaignProgressBar:
    """Runs done out of all, on stderr, only when stderr is a terminal (stdout stays clean)."""

    def __init__(self, name: str):
        self.name = name
        self.bar: Any = None
        self.task: Any = None
        self.failed = 0
        self.enabled = sys.stderr.isatty()

    def __call__(self, n_done: int, n_total: int, row: dict[str, Any] | None) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.bar = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("runs, {task.fields[failed]} failed"),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                transient=True,
            )
            self.bar.start()
            self.task = self.bar.add_task(self.name, total=n_total, completed=n_done, failed=0)
        if row is not None and row.get("status") == FAILED:
            self.failed += 1
        self.bar.update(self.task, completed=n_done, failed=self.failed)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def _cell(value: float | None, width: int) -> str:
    return f"{value:>{width}.3f}" if value is not None else f"{'n/a':>{width}}"


def format_summary(result: CampaignResult) -> str:
    """One line per parameter combination: n, completed, mean/std/max targeting error (mm)."""
    summaries = summarize(result.rows, result.parameters)
    names = list(result.parameters)
    shown = [[_format_value(v) for _, v in s.point] for s in summaries]
    widths = [max([len(n), *(len(row[i]) for row in shown)]) for i, n in enumerate(names)]
    head = [n.rjust(w) for n, w in zip(names, widths, strict=True)]
    lines = [
        "  ".join([*head, f"{'n':>4}", f"{'ok':>4}", "mean_mm", " std_mm", " max_mm"]),
    ]
    for s, values in zip(summaries, shown, strict=True):
        cells = [v.rjust(w) for v, w in zip(values, widths, strict=True)]
        lines.append(
            "  ".join(
                [
                    *cells,
                    f"{s.n:>4}",
                    f"{s.n_completed:>4}",
                    _cell(s.mean_mm, 7),
                    _cell(s.std_mm, 7),
                    _cell(s.max_mm, 7),
                ]
            )
        )
    lines.append(
        f"{result.n_runs} runs ({result.n_executed} run now, {result.n_skipped} resumed), "
        f"{result.n_failed} failed, {result.wall_time_s:.1f} s wall; table {result.table}"
    )
    return "\n".join(lines)


def _format_value(value: Any) -> str:
    if not isinstance(value, float):
        return str(value)
    text = f"{value:.4g}"
    return text if any(c in text for c in ".einf") else f"{text}.0"


def main(args: argparse.Namespace) -> int:
    if args.jobs is not None and args.jobs < 1:
        print(f"--jobs: expected a positive integer, got {args.jobs}", file=sys.stderr)
        return 1
    campaign = load_campaign(args.campaign)
    if args.no_fork:
        from dataclasses import replace

        campaign = replace(campaign, fork=None)
    bar = CampaignProgressBar(campaign.name)
    try:
        result = run_campaign(
            campaign,
            args.out,
            jobs=args.jobs,
            progress=bar,
            restart=args.restart,
            retry_failed=args.retry_failed,
            scheduler=args.scheduler,
        )
    except KeyboardInterrupt:
        bar.close()
        print(
            f"interrupted: finished runs are kept in {args.out / 'progress.jsonl'}; "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    finally:
        bar.close()
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(format_summary(result))
    completed = sum(1 for r in result.rows if r.get("status") == "completed")
    return 0 if completed == result.n_runs else 2
