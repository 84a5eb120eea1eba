"""Offline figure (seed section 3.8.2, Fig 3.16 right): AxangNet and QuatNet3D on a dataset's
held-out steers beside every baseline, one histogram of per-step angular error per method.

Example::

    python tools/plot_learned_offline.py --dataset datasets/gelatin \
        --plot docs/figures/learned-offline.png
    python tools/plot_learned_offline.py --dataset datasets/realistic \
        --axangnet realistic-axangnet --quatnet3d realistic-quatnet3d \
        --baseline-scenario realistic-gelatin-5dof-ekf-ch3.yaml \
        --plot docs/figures/realistic-learned-offline.png

The numbers are those of ``twin evaluate axangnet --dataset DIR`` and ``twin evaluate quatnet3d
--dataset DIR --no-baselines`` (the baselines do not depend on the model, except FD's AxangNet).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from components.estimators.learned.evaluate import LABELS, evaluate, plot_histograms


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--split", default="test")
    parser.add_argument("--axangnet", default="axangnet")
    parser.add_argument("--quatnet3d", default="quatnet3d")
    parser.add_argument("--mc-dropout", type=int, default=20)
    parser.add_argument(
        "--baseline-scenario",
        default=None,
        help="take the 5DOF baselines from this scenario (in scenarios/); no 3DOF ones",
    )
    parser.add_argument("--plot", type=Path, required=True)
    args = parser.parse_args()

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    ax = evaluate(
        args.axangnet,
        args.dataset,
        args.split,
        mc_dropout_samples=args.mc_dropout,
        progress=say,
        baseline_scenario=args.baseline_scenario,
    )
    q = evaluate(args.quatnet3d, args.dataset, args.split, baselines=False, progress=say)
    plot_histograms([ax, q], args.plot)
    methods = {**ax["methods"], **q["methods"]}
    for name, summary in methods.items():
        print(
            f"{LABELS.get(name, name):28s} mean {summary['mean_angular_error_deg']:6.2f} deg, "
            f"median {summary['median_angular_error_deg']:6.2f}, "
            f"p90 {summary['p90_angular_error_deg']:6.2f} ({ax['n_steers']} steers)"
        )
    for kind, cover in ax["uncertainty"].items():
        print(
            f"AxangNet {kind}: 2-sigma band covers the true roll on "
            f"{100 * cover['coverage_2sigma']:.1f} % of steer steps "
            f"(mean std {cover['mean_std_deg']:.2f} deg)"
        )
    short = {
        n: {k: v for k, v in s.items() if k != "steer_mean_angular_error_deg"}
        for n, s in methods.items()
    }
    print(
        json.dumps({"n_steers": ax["n_steers"], "methods": short, "uncertainty": ax["uncertainty"]})
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
