"""``twin dataset --out DIR``: make a learned-estimator dataset with the twin (seed section
3.8.1): one steer per scenario seed through the campaign machinery, split into train / val /
test, stored as documented in ``docs/learned-estimators.md``. Rerunning resumes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from twin.cli.sweep import CampaignProgressBar
from twin.scenario.load import parse_overrides

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "gelatin-dataset.yaml"


def register(sub: Any) -> None:
    p = sub.add_parser(
        "dataset", help="make a training set for the learned estimators", description=__doc__
    )
    p.add_argument("--out", type=Path, required=True, help="dataset directory")
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="scenario with a probe")
    p.add_argument("--seed", type=int, default=1, help="steer seeds and split (default 1)")
    p.add_argument(
        "--split",
        type=int,
        nargs=3,
        default=[240, 30, 30],
        metavar=("TRAIN", "VAL", "TEST"),
        help="steers per split (default 240 30 30)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="COMPONENT.PARAM=VALUE",
        help="override a parameter of every steer (repeatable)",
    )
    p.add_argument("--jobs", type=int, help="worker processes (default: one per CPU)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from components.estimators.learned.dataset import make_dataset

    bar = CampaignProgressBar("steers")

    def progress(n_done: int, n_total: int, row: dict[str, Any] | None) -> None:
        bar(n_done, n_total, row)
        if not bar.enabled and row is not None and (n_done % 10 == 0 or n_done == n_total):
            print(f"steers {n_done}/{n_total}", file=sys.stderr, flush=True)

    try:
        manifest = make_dataset(
            args.scenario,
            args.out,
            seed=args.seed,
            sizes=args.split,
            overrides=parse_overrides(args.set),
            jobs=args.jobs,
            progress=progress,
        )
    finally:
        bar.close()
    summary = {
        "out": str(args.out),
        "dataset_hash": manifest["dataset_hash"],
        **{f"{k}_steers": v["steers"] for k, v in manifest["splits"].items()},
        **{f"{k}_samples": v["samples"] for k, v in manifest["splits"].items()},
    }
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f"{key}: {value}", file=sys.stdout)
    return 0
