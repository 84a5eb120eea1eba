"""``twin evaluate MODEL --dataset DIR [--split test] [--json]``: score a learned estimator on a
dataset split beside every baseline (rigid, deadband lookup, deadband EKF, FD n = 10 and 20) on
the same steers; mean angular error (eq 3.13) over the steer-phase steps, a histogram figure
with ``--plot``. MODEL is ``axangnet``, ``quatnet3d`` (the shipped models) or a model path.

With ``--json`` the last stdout line is one object: ``mean_angular_error_deg`` (the model's),
``n_steers``, ``split``, ``kind`` and ``methods`` (each method's mean, median, p90, steps).

``--calibrate-uncertainty SPLIT`` first scales AxangNet's ensemble spread so that its 2-sigma
band covers 95 % of SPLIT's steps (write it into the model's metadata; calibrate on ``val``,
score on ``test``). ``--baseline-scenario FILE`` takes the 5DOF baselines from that scenario.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser(
        "evaluate", help="score a learned estimator and the baselines offline", description=__doc__
    )
    p.add_argument("model", help="axangnet, quatnet3d, or a model path (.pt)")
    p.add_argument("--dataset", type=Path, required=True, help="directory made by twin dataset")
    p.add_argument("--split", default="test", help="train, val or test (default test)")
    p.add_argument("--no-baselines", action="store_true", help="score only the model")
    p.add_argument(
        "--fd-model", default="axangnet", help="AxangNet used by the FD baselines (default shipped)"
    )
    p.add_argument(
        "--mc-dropout", type=int, default=0, metavar="N", help="also MC-dropout with N passes"
    )
    p.add_argument(
        "--baseline-scenario",
        default=None,
        help="scenario file in scenarios/ whose rigid, lookup and ekf services are the baselines",
    )
    p.add_argument(
        "--calibrate-uncertainty",
        default=None,
        metavar="SPLIT",
        help="first calibrate the ensemble's band on SPLIT (AxangNet; writes the model's metadata)",
    )
    p.add_argument("--plot", type=Path, help="write the histograms (PNG) here")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from components.estimators.learned.evaluate import (
        LABELS,
        calibrate_uncertainty,
        evaluate,
        plot_histograms,
    )

    calibration = None
    if args.calibrate_uncertainty:
        calibration = calibrate_uncertainty(args.model, args.dataset, args.calibrate_uncertainty)
        print(
            f"calibrated on {calibration['split']}: raw 2-sigma coverage "
            f"{100 * calibration['raw_coverage_2sigma']:.1f} %, spread scaled by "
            f"{calibration['std_scale']:.3f} to cover {100 * calibration['target_coverage']:.0f} %",
            file=sys.stderr,
        )
    report = evaluate(
        args.model,
        args.dataset,
        args.split,
        axangnet_for_fd=args.fd_model,
        baselines=not args.no_baselines,
        mc_dropout_samples=args.mc_dropout,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
        baseline_scenario=args.baseline_scenario,
    )
    if args.plot is not None:
        plot_histograms([report], args.plot)
    methods = {
        name: {k: v for k, v in summary.items() if k != "steer_mean_angular_error_deg"}
        for name, summary in report["methods"].items()
    }
    out = {
        k: report[k]
        for k in ("model", "kind", "split", "dataset_hash", "model_dataset_hash", "n_steers")
    }
    out["methods"] = methods
    if "uncertainty" in report:
        out["uncertainty"] = report["uncertainty"]
    if calibration is not None:
        out["uncertainty_calibration"] = calibration
    if args.plot is not None:
        out["plot"] = str(args.plot)
    out["mean_angular_error_deg"] = report["mean_angular_error_deg"]
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{report['kind']} on {report['n_steers']} {args.split} steers ({args.dataset}):")
    for name, summary in methods.items():
        print(
            f"  {LABELS.get(name, name):28s} mean {summary['mean_angular_error_deg']:6.2f} deg, "
            f"median {summary['median_angular_error_deg']:6.2f}, "
            f"p90 {summary['p90_angular_error_deg']:6.2f}"
        )
    for kind, cover in out.get("uncertainty", {}).items():
        print(
            f"  {kind} 2-sigma band covers the true roll on {100 * cover['coverage_2sigma']:.1f} % "
            f"of steps (mean std {cover['mean_std_deg']:.2f} deg)"
        )
    return 0
