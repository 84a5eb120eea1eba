"""Closed loop in gelatin (seed section 3.8.3, Fig 3.16 left): the learned estimators, the EKF and
FD side by side on the same seeded targets, each steering the continuous SMC; targeting error
(mm) and mean angular error (eq 3.13 over the steer, deg) per run, a table and a figure.

Example::

    python tools/compare_learned.py --seeds 1-10 --plot docs/figures/learned-closed-loop.png

A scenario seed decides the target (``target`` stream) and the tracker noise, so seed s gives
every method the same target. The runs go to ``--jobs`` worker processes.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
METHODS: dict[str, tuple[str, dict[str, dict[str, Any]]]] = {
    "axangnet": ("gelatin-5dof-axangnet.yaml", {}),
    "ekf": ("gelatin-5dof-ekf.yaml", {}),
    "quatnet3d": ("gelatin-3dof-quatnet3d.yaml", {}),
    "fd20": ("gelatin-3dof-fd.yaml", {}),
    "fd10": ("gelatin-3dof-fd.yaml", {"fd": {"window": 10}}),
    "ekf_3dof": ("gelatin-3dof-ekf.yaml", {}),
}
LABELS = {
    "axangnet": "AxangNet\n5DOF",
    "ekf": "EKF\n5DOF",
    "quatnet3d": "QuatNet3D\n3DOF",
    "fd20": "FD n=20\n3DOF",
    "fd10": "FD n=10\n3DOF",
    "ekf_3dof": "EKF\n3DOF",
}


def seed_range(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def _run(method: str, seed: int) -> dict[str, Any]:
    from twin.runner.run import RunOptions, run_scenario

    scenario, overrides = METHODS[method]
    result = run_scenario(
        ROOT / "scenarios" / scenario, RunOptions(seed=seed, overrides=overrides, record=False)
    ).to_json()
    return {
        "method": method,
        "seed": seed,
        "status": result["status"],
        "targeting_error_mm": result.get("targeting_error_mm"),
        "mean_angular_error_deg": result.get("mean_angular_error_deg"),
    }


def plot(rows: list[dict[str, Any]], methods: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for i, method in enumerate(methods):
        mine = [r for r in rows if r["method"] == method and r["targeting_error_mm"] is not None]
        errors = [r["targeting_error_mm"] for r in mine]
        angles = [r["mean_angular_error_deg"] for r in mine]
        color = "tab:blue" if method in ("axangnet", "quatnet3d") else "tab:gray"
        for ax, values in ((left, errors), (right, angles)):
            ax.scatter([i] * len(values), values, color=color, alpha=0.6, s=18)
            ax.hlines(statistics.fmean(values), i - 0.3, i + 0.3, color="tab:red")
    for ax, label in ((left, "targeting error, mm"), (right, "mean angular error per steer, deg")):
        ax.set_xticks(range(len(methods)), [LABELS[m] for m in methods], fontsize=8)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    n = len({r["seed"] for r in rows})
    fig.suptitle(f"Closed loop in gelatin, stick_slip truth, {n} seeded targets per method")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=seed_range, default=seed_range("1-10"))
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--plot", type=Path)
    parser.add_argument("--json", action="store_true", help="one JSON object as the last line")
    args = parser.parse_args()
    specs = [(m, s) for m in args.methods for s in args.seeds]
    rows = []
    with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        for row in pool.map(_run, *zip(*specs, strict=True)):
            rows.append(row)
            print(
                f"{row['method']:>10} seed {row['seed']:3d} {row['status']:>10} "
                f"{row['targeting_error_mm'] or float('nan'):7.3f} mm "
                f"{row['mean_angular_error_deg'] or float('nan'):7.2f} deg",
                file=sys.stderr,
                flush=True,
            )
    summary = {}
    for method in args.methods:
        mine = [r for r in rows if r["method"] == method and r["status"] == "completed"]
        errors = [r["targeting_error_mm"] for r in mine]
        angles = [r["mean_angular_error_deg"] for r in mine]
        summary[method] = {
            "runs": len(mine),
            "mean_targeting_error_mm": statistics.fmean(errors) if errors else None,
            "max_targeting_error_mm": max(errors) if errors else None,
            "mean_angular_error_deg": statistics.fmean(angles) if angles else None,
        }
        print(
            f"{method:>10}: {len(mine)} runs, targeting error mean "
            f"{summary[method]['mean_targeting_error_mm']:.3f} mm, max "
            f"{summary[method]['max_targeting_error_mm']:.3f} mm; mean angular error "
            f"{summary[method]['mean_angular_error_deg']:.2f} deg"
        )
    if args.plot is not None:
        plot(rows, args.methods, args.plot)
    if args.json:
        print(json.dumps({"methods": summary, "runs": rows}))
    return 0 if all(r["status"] == "completed" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
