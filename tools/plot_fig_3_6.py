"""Seed Figs 3.5/3.6: the 3DOF EKF under SMC against injected unmodeled torsional lag.

Reads two ``twin sweep`` tables,

- ``--lag``: ``campaigns/fig-3-6.yaml`` (one row per steer, the injected lag in the column
  ``--lag-column``, default ``torsion.deadband_deg``, the truth deadband's full width 2C),
- ``--baseline``: ``campaigns/fig-3-6-6dof-baseline.yaml`` (the 6DOF SMC, same target),

and writes one PNG: right, Fig 3.6, the mean targeting error per lag level with its 2-sigma band
(sample std) and the 6DOF baseline as a horizontal band (mean +- 2 sigma); left, a Fig 3.5
summary, the EKF's mean angular error (eq 3.13 over the steer) per lag level, mean +- 2 sigma.
Prints a table; with ``--json`` the last stdout line is one JSON object.

Statistics use the rows with ``status == completed``; the others are counted (``n_failed``).
Checks reported (not asserted):

- ``zero_lag_within_baseline_band``: the zero-lag mean lies in the baseline's mean +- 2 sigma;
- ``grows_monotonic``: every level's mean exceeds the previous level's;
- per level, ``diff_vs_zero_mm`` and ``z_vs_zero`` (Welch: difference of means over its standard
  error) against the zero-lag level: which levels are distinguishable from no lag at all;
- ``slope_mm_per_deg`` (+- its 95 % interval, least squares over all completed steers).

Usage::

    python tools/plot_fig_3_6.py --lag runs/fig-3-6/results.csv \
        --baseline runs/fig-3-6-6dof/results.csv --out runs/fig-3-6/fig_3_6.png [--json]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any

COMPLETED = "completed"
ERROR_COLUMN = "targeting_error_mm"
ANGLE_COLUMN = "mean_angular_error_deg"


def read_rows(path: str | Path) -> list[dict[str, str]]:
    """Rows of a results.csv (a directory means its results.csv)."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.csv"
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _float(value: str | None) -> float | None:
    if value is None or value == "":
        return None
    out = float(value)
    return out if math.isfinite(out) else None


def summarize(values: list[float]) -> dict[str, Any]:
    """n, mean, sample std (0 for one value), 2-sigma band, min and max."""
    n = len(values)
    if n == 0:
        return {
            "n": 0,
            "mean": None,
            "std": None,
            "lo2": None,
            "hi2": None,
            "min": None,
            "max": None,
        }
    mean = statistics.fmean(values)
    std = statistics.stdev(values) if n > 1 else 0.0
    return {
        "n": n,
        "mean": mean,
        "std": std,
        "lo2": mean - 2 * std,
        "hi2": mean + 2 * std,
        "min": min(values),
        "max": max(values),
    }


def split(rows: list[dict[str, str]], column: str) -> tuple[list[float], int]:
    """Values of ``column`` in completed rows, and the number of other rows."""
    values, failed = [], 0
    for row in rows:
        value = _float(row.get(column))
        if row.get("status") != COMPLETED or value is None:
            failed += 1
        else:
            values.append(value)
    return values, failed


def by_level(rows: list[dict[str, str]], lag_column: str) -> dict[float, list[dict[str, str]]]:
    if rows and lag_column not in rows[0]:
        raise SystemExit(f"error: the lag table has no column {lag_column!r}")
    levels: dict[float, list[dict[str, str]]] = {}
    for row in rows:
        levels.setdefault(float(row[lag_column]), []).append(row)
    return dict(sorted(levels.items()))


def slope_fit(xs: list[float], ys: list[float]) -> tuple[float | None, float | None]:
    """Least-squares slope and its 95 % half-interval (normal approximation)."""
    n = len(xs)
    if n < 3 or len(set(xs)) < 2:
        return None, None
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx
    resid = [y - my - slope * (x - mx) for x, y in zip(xs, ys, strict=True)]
    se = math.sqrt(sum(r * r for r in resid) / (n - 2) / sxx)
    return slope, 1.96 * se


def _welch(level: dict[str, Any], zero: dict[str, Any] | None) -> tuple[Any, Any]:
    if zero is None:
        return None, None
    a, z = level["targeting_error_mm"], zero["targeting_error_mm"]
    if not a["n"] or not z["n"]:
        return None, None
    diff = a["mean"] - z["mean"]
    se = math.sqrt(a["std"] ** 2 / a["n"] + z["std"] ** 2 / z["n"])
    return diff, (diff / se if se > 0 else None)


def analyse(
    lag_rows: list[dict[str, str]],
    baseline_rows: list[dict[str, str]],
    lag_column: str = "torsion.deadband_deg",
) -> dict[str, Any]:
    """Per-level statistics, the baseline's and the checks, as one JSON-able dict."""
    levels = []
    xs: list[float] = []
    ys: list[float] = []
    for lag, rows in by_level(lag_rows, lag_column).items():
        errors, failed = split(rows, ERROR_COLUMN)
        angles, _ = split(rows, ANGLE_COLUMN)
        levels.append(
            {
                "lag_deg": lag,
                "n_runs": len(rows),
                "n_failed": failed,
                "targeting_error_mm": summarize(errors),
                "mean_angular_error_deg": summarize(angles),
            }
        )
        xs += [lag] * len(errors)
        ys += errors
    base_errors, base_failed = split(baseline_rows, ERROR_COLUMN)
    base = {
        "n_runs": len(baseline_rows),
        "n_failed": base_failed,
        "targeting_error_mm": summarize(base_errors),
    }
    means = [lv["targeting_error_mm"]["mean"] for lv in levels]
    grows = (
        bool(means)
        and None not in means
        and all(b > a for a, b in zip(means, means[1:], strict=False))
    )
    slope, slope_ci = slope_fit(xs, ys)
    zero = next((lv for lv in levels if lv["lag_deg"] == 0.0), None)
    for lv in levels:
        lv["diff_vs_zero_mm"], lv["z_vs_zero"] = _welch(lv, zero)
    b = base["targeting_error_mm"]
    within = None
    diff = None
    if zero is not None and zero["targeting_error_mm"]["n"] and b["n"]:
        z = zero["targeting_error_mm"]
        within = b["lo2"] <= z["mean"] <= b["hi2"]
        diff = z["mean"] - b["mean"]
    return {
        "lag_column": lag_column,
        "levels": levels,
        "baseline_6dof": base,
        "zero_lag_minus_baseline_mm": diff,
        "zero_lag_within_baseline_band": within,
        "grows_monotonic": grows,
        "slope_mm_per_deg": slope,
        "slope_ci95_mm_per_deg": slope_ci,
    }


def plot(result: dict[str, Any], out: str | Path) -> Path:
    """Write the two-panel PNG (Fig 3.5 summary left, Fig 3.6 right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = [lv for lv in result["levels"] if lv["targeting_error_mm"]["n"]]
    lags = [lv["lag_deg"] for lv in levels]
    fig, (ax_a, ax_t) = plt.subplots(1, 2, figsize=(11, 4.2))

    ang = [lv["mean_angular_error_deg"] for lv in levels]
    if all(a["n"] for a in ang):
        ax_a.fill_between(
            lags,
            [a["lo2"] for a in ang],
            [a["hi2"] for a in ang],
            color="tab:red",
            alpha=0.25,
            label="2$\\sigma$",
        )
        ax_a.plot(lags, [a["mean"] for a in ang], "o-", color="tab:red", label="mean")
    ax_a.set_xlabel("injected torsional lag: truth deadband 2C (deg)")
    ax_a.set_ylabel("EKF mean angular error over the steer (deg)")
    ax_a.set_title("Fig 3.5 (summary): lag-unaware 3DOF EKF")
    ax_a.grid(alpha=0.3)
    ax_a.legend(loc="upper left")

    tgt = [lv["targeting_error_mm"] for lv in levels]
    b = result["baseline_6dof"]["targeting_error_mm"]
    if b["n"]:
        lo, hi = (min(lags), max(lags)) if lags else (0.0, 1.0)
        ax_t.axhspan(
            max(b["lo2"], 0.0) if b["lo2"] is not None else 0.0,
            b["hi2"],
            color="0.6",
            alpha=0.3,
            label=f"6DOF SMC baseline 2$\\sigma$ (N={b['n']})",
        )
        ax_t.axhline(b["mean"], color="0.3", ls="--", lw=1, label="6DOF baseline mean")
        ax_t.set_xlim(lo - 5, hi + 5)
    if tgt:
        ax_t.fill_between(
            lags,
            [max(t["lo2"], 0.0) for t in tgt],
            [t["hi2"] for t in tgt],
            color="tab:blue",
            alpha=0.25,
            label="3DOF EKF 2$\\sigma$",
        )
        n_text = "/".join(sorted({str(t["n"]) for t in tgt}))
        ax_t.plot(
            lags,
            [t["mean"] for t in tgt],
            "o-",
            color="tab:blue",
            label=f"3DOF EKF + SMC mean (N={n_text} per level)",
        )
    ax_t.set_xlabel("injected torsional lag: truth deadband 2C (deg)")
    ax_t.set_ylabel("targeting error (mm); bands mean $\\pm$ 2$\\sigma$, clipped at 0")
    ax_t.set_title("Fig 3.6: targeting error vs unmodeled lag")
    ax_t.grid(alpha=0.3)
    ax_t.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def _fmt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def table(result: dict[str, Any]) -> str:
    lines = [
        "lag 2C (deg) | N ok/runs | targeting error mm: mean, std, 2-sigma band, max "
        "| vs zero lag: diff mm, z | EKF mean angular error deg: mean, std"
    ]
    for lv in result["levels"]:
        t, a = lv["targeting_error_mm"], lv["mean_angular_error_deg"]
        lines.append(
            f"{lv['lag_deg']:>8.1f} | {t['n']}/{lv['n_runs']} | "
            f"{_fmt(t['mean'], 4)}, {_fmt(t['std'], 4)}, "
            f"[{_fmt(t['lo2'])}, {_fmt(t['hi2'])}], {_fmt(t['max'])} | "
            f"{_fmt(lv['diff_vs_zero_mm'], 4)}, {_fmt(lv['z_vs_zero'], 1)} | "
            f"{_fmt(a['mean'], 2)}, {_fmt(a['std'], 2)}"
        )
    b = result["baseline_6dof"]
    bt = b["targeting_error_mm"]
    lines.append(
        f"6DOF baseline | {bt['n']}/{b['n_runs']} | {_fmt(bt['mean'], 4)}, {_fmt(bt['std'], 4)}, "
        f"[{_fmt(bt['lo2'])}, {_fmt(bt['hi2'])}], {_fmt(bt['max'])} |"
    )
    lines.append(
        f"zero lag - baseline: {_fmt(result['zero_lag_minus_baseline_mm'])} mm; zero-lag mean "
        f"within the baseline's 2-sigma band: {result['zero_lag_within_baseline_band']}"
    )
    slope, ci = result["slope_mm_per_deg"], result["slope_ci95_mm_per_deg"]
    lines.append(
        f"grows monotonically with the lag: {result['grows_monotonic']}; slope "
        f"{_fmt(slope, 5)} +- {_fmt(ci, 5)} mm/deg (95 %)"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lag", required=True, help="results.csv (or its directory) of fig-3-6")
    parser.add_argument("--baseline", required=True, help="results.csv of the 6DOF baseline")
    parser.add_argument("--out", default="runs/fig-3-6/fig_3_6.png", help="PNG path")
    parser.add_argument("--lag-column", default="torsion.deadband_deg")
    parser.add_argument("--json", action="store_true", help="last stdout line: one JSON object")
    args = parser.parse_args(argv)
    result = analyse(read_rows(args.lag), read_rows(args.baseline), args.lag_column)
    result["png"] = str(plot(result, args.out))
    print(table(result))
    print(f"wrote {result['png']}")
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
