"""``twin report RUN.mcap [RUN2.mcap ...] --out DIR``: metrics, PNG plots and DIR/report.html
(self-contained: the plots are embedded), several runs side by side."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("report", help="plots and metrics of recordings, as PNGs and report.html")
    p.description = __doc__
    p.add_argument("recordings", nargs="+", type=Path, help="MCAP files (several: side by side)")
    p.add_argument("--out", type=Path, default=Path("report"), help="output folder (./report)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from twin.replay.report import write_report

    report = write_report(args.recordings, args.out)
    for table, path in zip(report.metrics, report.recordings, strict=True):
        print(path)
        for key, value in table.items():
            print(f"  {key:<72} {value}")
    print(f"report     {report.html_path}")
    for plot in report.plots:
        print(f"plot       {plot}")
    return 0
