"""Reproduce the seed's Table 4.1 (flexure-tip calibration from simulated 40 Hz measurements).

    .venv/bin/python tools/reproduce_table_4_1.py [--seeds N] [--first-seed S] [--jobs J]
        [--no-ablation] [--json]

Per noise seed, 15 steers and an offset test go through MCAP files and are calibrated from the
pre-calibration values (components.calibration.experiment). Prints the table (truth, median
recovered value, median relative error over the seeds, the seed's values beside), the singular
values of the stacked observability matrix O_G (eq 4.48) of the dataset and of the negative
control (exactly constant speed, no flips), and Table 4.4 (ablation, Cohen's d of eq 4.49).
With --json the last stdout line is one JSON object. Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from components.calibration.experiment import (
    SEED_TABLE_4_1,
    ablation,
    build_dataset,
    noisy_records,
    observability,
    run_seeds,
)
from components.calibration.flexure import CALIBRATED, GROUND_TRUTH, calibrate
from components.calibration.steers import SensorOffsets

TABLE_ORDER = ("k_x", "k_y", "c_n", "c_b", "c_t", "c_p")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="noise seeds (default 10)")
    parser.add_argument(
        "--first-seed", type=int, default=200,
        help="first noise seed (default 200: seeds 100-105 chose the settings)",
    )  # fmt: skip
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--no-ablation", action="store_true", help="skip Table 4.4")
    parser.add_argument("--json", action="store_true", help="last stdout line: one JSON object")
    args = parser.parse_args(argv)
    start = time.monotonic()

    def progress(line: str) -> None:
        print(f"[{time.monotonic() - start:6.1f} s] {line}", file=sys.stderr, flush=True)

    progress("simulating the 15 steers and the negative control")
    dataset = build_dataset()
    control = build_dataset(constant_speed=True)
    progress(f"calibrating {args.seeds} noise seeds on {args.jobs} processes")
    runs = run_seeds(dataset, args.seeds, args.jobs, progress, args.first_seed)
    recovered = {n: [r["result"].params[n] for r in runs] for n in CALIBRATED}
    relative = {n: [r["result"].relative_errors(GROUND_TRUTH)[n] for r in runs] for n in CALIBRATED}
    summary: dict[str, Any] = {
        "seeds": args.seeds,
        "noise_seeds": [r["seed"] for r in runs],
        "relative_error": {n: float(np.median(relative[n])) for n in TABLE_ORDER},
        "relative_error_max": {n: float(np.max(relative[n])) for n in TABLE_ORDER},
        "recovered_median": {n: float(np.median(recovered[n])) for n in TABLE_ORDER},
        "offsets_median": {
            k: float(np.median([getattr(r["offsets"], k) for r in runs]))
            for k in ("base_mm", "tip_mm", "base_roll_deg")
        },
        "fit_rms_position_mm": float(np.median([r["result"].rms_position_mm for r in runs])),
        "fit_rms_angle_deg": float(np.median([r["result"].rms_angle_deg for r in runs])),
    }
    progress("stacked observability O_G")
    full_og = observability(dataset)
    control_og = observability(control)
    summary["singular_values"] = full_og["singular_values"]
    summary["observability"] = full_og
    progress("negative control: calibrating constant-speed steers without flips (seed 0)")
    with tempfile.TemporaryDirectory(prefix="control-") as folder:
        offsets, records = noisy_records(control, 0, SensorOffsets(), Path(folder))
    control_fit = calibrate(records, offsets)
    summary["negative_control"] = {
        **control_og,
        "recovered": {n: control_fit.params[n] for n in TABLE_ORDER},
        "relative_error": {n: control_fit.relative_errors(GROUND_TRUTH)[n] for n in TABLE_ORDER},
        "trailer_minus_spring_at_5_mm_per_s": {
            "truth": 5e-3 * GROUND_TRUTH["c_t"] - GROUND_TRUTH["k_x"],
            "recovered": 5e-3 * control_fit.params["c_t"] - control_fit.params["k_x"],
        },
        "jacobian_singular_values": control_fit.jacobian_singular_values,
    }
    if not args.no_ablation:
        first = runs[0]["seed"]
        progress(f"ablation (Table 4.4) on noise seed {first}")
        summary["ablation"] = ablation(dataset, runs[0]["result"], first, args.jobs, progress)
    summary["runtime_s"] = time.monotonic() - start
    print_report(summary)
    if args.json:
        print(json.dumps(summary))
    return 0


def print_report(s: dict[str, Any]) -> None:
    seeds = s["noise_seeds"]
    print(
        f"Table 4.1 reproduced: median over {s['seeds']} noise seeds {seeds[0]}-{seeds[-1]} "
        "(15 steers each, MCAP)"
    )
    print(
        f"{'param':6} {'truth':>8} {'recovered':>10} {'rel.err':>8} {'max':>8} | "
        f"{'seed pre':>8} {'seed post':>9} {'seed err':>8}"
    )
    for n in TABLE_ORDER:
        truth, pre, post = SEED_TABLE_4_1[n]
        print(
            f"{n:6} {GROUND_TRUTH[n]:8.4g} {s['recovered_median'][n]:10.5g} "
            f"{100 * s['relative_error'][n]:7.2f}% {100 * s['relative_error_max'][n]:7.2f}% | "
            f"{pre:8.4g} {post:9.5g} {100 * abs(post - truth) / truth:7.2f}%"
        )
    o = s["offsets_median"]
    print(
        f"offsets (eqs 4.31-4.32), median: l_n {o['base_mm']:.3f} mm (8.4), l_t {o['tip_mm']:.3f} "
        f"mm (2.6), theta_n {o['base_roll_deg']:.3f} deg (13.1)"
    )
    print(
        f"fit residual rms: position {s['fit_rms_position_mm']:.3f} mm, "
        f"hinge angle {s['fit_rms_angle_deg']:.3f} deg"
    )
    for label, og in (("dataset", s["observability"]), ("negative control", s["negative_control"])):
        sv = " ".join(f"{v:.3g}" for v in og["singular_values"])
        print(f"O_G {label}: rank {og['rank']}/{og['size']} (threshold {og['threshold']:.3g})")
        print(f"  singular values: {sv}")
        for vector in og["null_vectors"]:
            print(f"  null direction: {vector}")
    nc = s["negative_control"]
    print(
        "negative control fit: "
        + ", ".join(
            f"{n} {nc['recovered'][n]:.4g} ({100 * nc['relative_error'][n]:.1f}%)"
            for n in TABLE_ORDER
        )  # fmt: skip
    )
    t = nc["trailer_minus_spring_at_5_mm_per_s"]
    print(f"  v c_t - k_x at 5 mm/s: truth {t['truth']:.4f}, recovered {t['recovered']:.4f}")
    if "ablation" in s:
        print("Table 4.4 (ablation, Cohen's d of eq 4.49 vs the full model; held-out noise draw)")
        print(f"{'removed':18} {'pos d':>7} {'|dmu| mm':>9} {'angle d':>8} {'|dmu| deg':>10}")
        for row in s["ablation"]:
            if "position_d" not in row:
                print(
                    f"{row['removed']:18} mean errors {row['position_mean_mm']:.3f} mm, "
                    f"{row['angle_mean_deg']:.3f} deg"
                )
                continue
            print(
                f"{row['removed']:18} {row['position_d']:7.3f} "
                f"{row['position_mean_difference_mm']:9.4f} {row['angle_d']:8.3f} "
                f"{row['angle_mean_difference_deg']:10.4f}"
            )
    print(f"runtime {s['runtime_s']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
