"""Validate the realistic twin by prediction: the dissertation's results against the twin's spread.

Runs the seven experiments of the dissertation that the twin can hold, each in its realistic
scenario (``scenarios/realistic-*.yaml``: the truth world of :mod:`components.truth.setting`, one
setting for all), over seeded runs, and asks for each: does the figure the dissertation reports
lie inside the twin's 95 % prediction interval for that figure? The figure is the mean targeting
error of as many trials as the dissertation ran (3 in vivo, 10 or 14 ex vivo, ...), in the EM
tracker frame as the dissertation measured it (the tracked tip against the target the robot aimed
at: ``scorer.measured_error_mm``), so the interval is that of the mean of ``n`` new trials,
predicted from the twin's runs: a two-level bootstrap (:func:`bootstrap_interval`). The angular
error of the estimate is shown beside where the dissertation gives one.

It also runs the central finding (section 2.3.3, 3.1.2): on the helical needle in gelatin,
continuous SMC with the model-based EKF against piece-wise SMC with it, and the learned 5DOF
estimator against the EKF under continuous SMC.

    python tools/validate_against_seed.py --json                    # everything, local workers
    python tools/validate_against_seed.py --scheduler local-dask    # on a local Dask cluster
    python tools/validate_against_seed.py --only invivo-5dof-piecewise --seeds 3  # a quick look
    python tools/validate_against_seed.py --doc docs/validation.md \
        --plot docs/figures/validation.png

Every experiment is a ``twin sweep`` campaign under ``--out`` (default ``runs/validation``):
interrupted, the command resumes where it stopped. The last stdout line with ``--json`` is one
object::

    {"experiments": [{"name", "seed_figure", "twin_mean", "interval": [lo, hi], "inside", "n",
                      "runs", "failed", "seed_angle_deg", "twin_angle_deg", "angle_interval"}],
     "central_finding": {"continuous_smc_mm", "piecewise_smc_mm", "ratio",
                         "learned_5dof_mm", "ekf_5dof_mm"}}
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twin.campaigns.campaign import campaign_hash, expand, load_campaign  # noqa: E402
from twin.campaigns.progress import read_progress  # noqa: E402
from twin.campaigns.sweep import run_campaign  # noqa: E402
from twin.campaigns.table import _row  # noqa: E402

ERROR_METRIC = "metrics.scorer.measured_error_mm"
ANGLE_METRIC = "metrics.estimate_error.mean_angular_error_deg"
DIAGNOSTICS = (
    ("true_tip_mm", "targeting_error_mm"),
    ("ct_frame_mm", "metrics.monitor.targeting_error_ct_mm"),
    ("stop_depth_mm", "metrics.monitor.stop_depth_mm"),
    ("estimate_position_mm", "metrics.estimate_error.mean_position_error_mm"),
    ("tracker_static_mm", "metrics.tracker.largest_static_error_mm"),
)
"""What each experiment's error is made of (means over the completed runs): the true tip's
error, the error in the CT frame (the lung's), the true tip's depth past the target's plane at
the stop (positive: short of it), the estimate's mean position error and the tracker's largest
static error."""
BOOTSTRAP_DRAWS = 20_000
BOOTSTRAP_SEED = 14


@dataclass(frozen=True)
class Experiment:
    """One experiment of the dissertation and the realistic scenario that stands for it."""

    name: str
    scenario: str
    seed_figure: float
    trials: int
    seeds: int
    section: str
    seed_angle_deg: float | None = None
    validated: bool = True


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment(
        "invivo-5dof-piecewise",
        "scenarios/realistic-invivo-5dof-piecewise.yaml",
        (3.4 + 1.78 + 1.88) / 3.0,
        3,
        10,
        "2.3.5: in vivo pig, 5DOF EKF, piece-wise SMC (3.4, 1.78, 1.88 mm)",
    ),
    Experiment(
        "exvivo-5dof-piecewise",
        "scenarios/realistic-exvivo-5dof-piecewise.yaml",
        3.67,
        10,
        20,
        "2.3.4: ex vivo lung, 5DOF EKF, piece-wise SMC, fiducials + ICP",
    ),
    Experiment(
        "exvivo-6dof-planner",
        "scenarios/realistic-exvivo-6dof-planner.yaml",
        1.92,
        14,
        20,
        "2.3.1: ex vivo lung, 6DOF, planner + SMC",
    ),
    Experiment(
        "gelatin-axangnet",
        "scenarios/realistic-gelatin-5dof-axangnet.yaml",
        0.43,
        10,
        20,
        "3.8.3: gelatin, AxangNet closed loop",
        12.7,
    ),
    Experiment(
        "gelatin-quatnet3d",
        "scenarios/realistic-gelatin-3dof-quatnet3d.yaml",
        1.14,
        10,
        20,
        "3.8.3: gelatin, QuatNet3D closed loop",
        7.1,
    ),
    Experiment(
        "exvivo-axangnet",
        "scenarios/realistic-exvivo-5dof-axangnet.yaml",
        1.60,
        3,
        20,
        "3.8.5: ex vivo lung, AxangNet",
        9.20,
    ),
    Experiment(
        "exvivo-quatnet3d",
        "scenarios/realistic-exvivo-3dof-quatnet3d.yaml",
        2.88,
        3,
        20,
        "3.8.5: ex vivo lung, QuatNet3D",
        19.55,
    ),
)
"""The seven validated experiments, in the issue's order."""

CENTRAL: tuple[Experiment, ...] = (
    Experiment(
        "gelatin-5dof-continuous",
        "scenarios/realistic-gelatin-5dof-ekf.yaml",
        math.nan,
        1,
        20,
        "2.3.3 / 3.1.2: helical needle, EKF + continuous SMC",
        validated=False,
    ),
    Experiment(
        "gelatin-5dof-piecewise",
        "scenarios/realistic-gelatin-5dof-ekf-piecewise.yaml",
        4.0,
        1,
        20,
        "2.3.3: helical needle, EKF + piece-wise SMC (usually under 4 mm over ~50 mm)",
        validated=False,
    ),
    Experiment(
        "gelatin-5dof-ekf-ch3",
        "scenarios/realistic-gelatin-5dof-ekf-ch3.yaml",
        math.nan,
        1,
        20,
        "3.8.3: the EKF in AxangNet's place (chapter 3 needle, continuous SMC)",
        validated=False,
    ),
)
"""The central finding's runs (not part of the 7: the dissertation gives no interval-ready mean)."""


def bootstrap_interval(
    values: np.ndarray, n: int, draws: int = BOOTSTRAP_DRAWS, seed: int = BOOTSTRAP_SEED
) -> tuple[float, float]:
    """The 95 % prediction interval of the mean of ``n`` new trials, from the twin's ``N`` runs
    ``values``: a two-level bootstrap. The ``N`` runs are a sample of the twin's population,
    not the population: each draw resamples them (``N`` with replacement: another sample the
    twin could have given), then draws the ``n`` trials from that resample, so the interval
    carries the uncertainty of the twin's own mean (variance about ``s^2 (1/n + 1/N)``) beside
    the trials' spread. The percentile bootstrap still under-covers for small ``N``; its
    deviations from the runs' mean are widened by ``t_{N-1} / z * sqrt(N / (N - 1))`` (the
    Student-t factor for an estimated spread, and the bootstrap's ``1/N`` variance), which
    brings the coverage of seeded synthetic populations to 93.5-94.2 % (normal) and
    92.7-93.5 % (skewed, log-normal sigma 0.5; 1,500 repeats each) for ``(N, n)`` = (9, 3),
    (16, 14), (16, 3), (20, 10), where the one-level bootstrap (``n`` drawn from the runs as if
    they were the population) gave 81-85 %: still a little short of 95 %. With one run there
    is no spread to go on: the interval is that run."""
    from scipy import stats

    values = np.asarray(values, dtype=float)
    size = values.size
    if size < 2:
        return float(values[0]), float(values[0])
    rng = np.random.default_rng(seed)
    resampled = values[rng.integers(0, size, size=(draws, size))]
    picks = rng.integers(0, size, size=(draws, n))
    means = np.take_along_axis(resampled, picks, axis=1).mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    widen = stats.t.ppf(0.975, size - 1) / stats.norm.ppf(0.975) * math.sqrt(size / (size - 1))
    centre = float(values.mean())
    return centre + widen * (float(lo) - centre), centre + widen * (float(hi) - centre)


def campaign_text(experiment: Experiment, seeds: int, overrides: dict) -> str:
    """The experiment's campaign file's text (its runs: the seeds 1 to ``seeds``)."""
    lines = [
        f"name: validate-{experiment.name}",
        f"scenario: {(ROOT / experiment.scenario).resolve()}",
        f"seeds: {{start: 1, count: {seeds}}}",
        "record: false",
    ]
    if overrides:
        lines.append("fixed:")
        lines += [f"  {key}: {json.dumps(value)}" for key, value in sorted(overrides.items())]
    return "\n".join(lines) + "\n"


def campaign_file(out: Path, experiment: Experiment, seeds: int, overrides: dict) -> Path:
    """Write (or rewrite, identically) the experiment's campaign file; return its path."""
    folder = out / experiment.name
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "campaign.yaml"
    text = campaign_text(experiment, seeds, overrides)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def run_experiment(
    out: Path,
    experiment: Experiment,
    seeds: int,
    jobs: int | None,
    scheduler: str | None,
    overrides: dict | None = None,
    label: str | None = None,
    restart: bool = False,
) -> list[dict[str, Any]]:
    """Run (or resume) one experiment's campaign; its table rows."""
    name = label or experiment.name
    target = Experiment(**{**experiment.__dict__, "name": name})
    campaign = load_campaign(campaign_file(out, target, seeds, overrides or {}))
    started = time.perf_counter()

    def progress(n_done: int, n_total: int, row: Any) -> None:
        if row is not None:
            print(
                f"  {name}: {n_done}/{n_total} (seed {row.get('seed')}: "
                f"{_fmt(_number(row.get(ERROR_METRIC)))} mm, "
                f"{time.perf_counter() - started:.0f} s)",
                file=sys.stderr,
                flush=True,
            )

    result = run_campaign(
        campaign, out / name / "sweep", jobs, progress, scheduler=scheduler, restart=restart
    )
    return list(result.rows)


def finished_rows(
    out: Path, experiment: Experiment, seeds: int, overrides: dict | None = None
) -> list[dict[str, Any]]:
    """The rows of the experiment's runs finished so far (``--partial``): nothing is run; runs
    of another campaign (another scenario text or seed count) are not counted."""
    with tempfile.TemporaryDirectory() as folder:  # the experiment's own file stays as it is
        path = Path(folder) / "campaign.yaml"
        path.write_text(campaign_text(experiment, seeds, overrides or {}))
        campaign = load_campaign(path)
    specs = expand(campaign)
    progress = out / experiment.name / "sweep" / "progress.jsonl"
    done = read_progress(progress, campaign_hash(campaign, specs))
    return [_row(done[s.key], campaign.parameters) for s in specs if s.key in done]


def _number(value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return math.nan
    return number


def completed_values(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    """``key``'s finite values over the completed runs only: an aborted run (a planner that
    found no path, a stop rule that fired early) carries a figure too, and it is not a trial."""
    values = np.array(
        [_number(r.get(key)) for r in rows if r.get("status") == "completed"], dtype=float
    )
    return values[np.isfinite(values)]


def _fmt(value: float, digits: int = 2) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def summarize(experiment: Experiment, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The experiment's figure, the twin's mean and interval, and whether it falls inside."""
    values = completed_values(rows, ERROR_METRIC)
    angles = completed_values(rows, ANGLE_METRIC)
    entry: dict[str, Any] = {
        "name": experiment.name,
        "section": experiment.section,
        "seed_figure": round(experiment.seed_figure, 4)
        if math.isfinite(experiment.seed_figure)
        else None,
        "n": experiment.trials,
        "runs": int(values.size),
        "failed": int(len(rows) - values.size),
        "twin_mean": float(values.mean()) if values.size else None,
        "twin_std": float(values.std(ddof=1)) if values.size > 1 else None,
        "interval": None,
        "inside": None,
        "seed_angle_deg": experiment.seed_angle_deg,
        "twin_angle_deg": float(angles.mean()) if angles.size else None,
        "angle_interval": None,
    }
    if 0 < values.size < experiment.trials:
        print(
            f"warning: {experiment.name}: {values.size} completed runs, fewer than the "
            f"{experiment.trials} trials its figure is the mean of: the interval is wide and "
            "rests on few runs",
            file=sys.stderr,
        )
    if values.size:
        lo, hi = bootstrap_interval(values, experiment.trials)
        entry["interval"] = [lo, hi]
        if math.isfinite(experiment.seed_figure) and experiment.validated:
            entry["inside"] = bool(lo <= experiment.seed_figure <= hi)
    if angles.size:
        entry["angle_interval"] = list(bootstrap_interval(angles, experiment.trials))
    entry["diagnostics"] = diagnostics(rows)
    return entry


def diagnostics(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """:data:`DIAGNOSTICS` over the completed runs, and why the others failed."""
    out: dict[str, Any] = {}
    for name, key in DIAGNOSTICS:
        values = completed_values(rows, key)
        out[name] = float(values.mean()) if values.size else None
    reasons: dict[str, int] = {}
    for r in rows:
        if r.get("status") != "completed":
            reason = str(r.get("reason") or r.get("error") or "?").split(":")[0]
            reasons[reason] = reasons.get(reason, 0) + 1
    out["failed_reasons"] = reasons
    return out


def diagnostics_markdown(entries: list[dict[str, Any]]) -> str:
    lines = [
        "| experiment | EM frame (mm) | true tip (mm) | CT frame (mm) | stop depth (mm) | "
        "estimate position (mm) | tracker static (mm) | failed runs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in entries:
        d = e["diagnostics"]
        failed = ", ".join(f"{n} {why}" for why, n in d["failed_reasons"].items()) or "-"
        lines.append(
            f"| {e['name']} | {_fmt(e['twin_mean'] or math.nan)} | "
            + " | ".join(
                _fmt(d[name] if d[name] is not None else math.nan) for name, _ in DIAGNOSTICS
            )
            + f" | {failed} |"
        )
    return "\n".join(lines)


def print_table(entries: list[dict[str, Any]]) -> None:
    print(
        f"{'experiment':<26} {'n':>3} {'runs':>4} {'seed mm':>8} {'twin mean':>9} "
        f"{'95 % interval':>17} {'inside':>6} {'seed deg':>8} {'twin deg':>8}"
    )
    for e in entries:
        interval = e["interval"]
        shown = f"[{_fmt(interval[0])}, {_fmt(interval[1])}]" if interval else "-"
        inside = {True: "yes", False: "NO", None: "-"}[e["inside"]]
        seed_angle = e["seed_angle_deg"]
        print(
            f"{e['name']:<26} {e['n']:>3} {e['runs']:>4} {_fmt(e['seed_figure'] or math.nan):>8} "
            f"{_fmt(e['twin_mean'] or math.nan):>9} {shown:>17} {inside:>6} "
            f"{_fmt(seed_angle if seed_angle is not None else math.nan, 1):>8} "
            f"{_fmt(e['twin_angle_deg'] or math.nan, 1):>8}"
        )


def plot(entries: list[dict[str, Any]], path: Path) -> None:
    """The intervals with the dissertation's results marked (mm, and deg where given)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    shown = [e for e in entries if e["interval"]]
    fig, (ax1, ax2) = plt.subplots(
        1, 2, figsize=(12, 0.55 * len(shown) + 1.8), gridspec_kw={"width_ratios": [3, 2]}
    )
    for i, e in enumerate(reversed(shown)):
        lo, hi = e["interval"]
        color = "tab:green" if e["inside"] else ("tab:red" if e["inside"] is False else "tab:gray")
        ax1.plot([lo, hi], [i, i], color=color, lw=6, alpha=0.6, solid_capstyle="butt")
        ax1.plot(e["twin_mean"], i, "o", color="k", ms=4)
        if e["seed_figure"] is not None:
            ax1.plot(e["seed_figure"], i, "x", color="tab:red", ms=10, mew=2.5)
        if e["angle_interval"]:
            alo, ahi = e["angle_interval"]
            ax2.plot([alo, ahi], [i, i], color="tab:blue", lw=6, alpha=0.5, solid_capstyle="butt")
            ax2.plot(e["twin_angle_deg"], i, "o", color="k", ms=4)
            if e["seed_angle_deg"] is not None:
                ax2.plot(e["seed_angle_deg"], i, "x", color="tab:red", ms=10, mew=2.5)
    labels = [f"{e['name']} (n = {e['n']})" for e in reversed(shown)]
    for ax in (ax1, ax2):
        ax.set_yticks(range(len(shown)))
        ax.set_yticklabels(labels if ax is ax1 else [""] * len(shown))
        ax.grid(axis="x", alpha=0.3)
    ax1.set_xlabel("targeting error, mean of n trials (mm, EM tracker frame)")
    ax1.set_title("95 % prediction interval (bar), twin mean (dot), dissertation (x)")
    ax2.set_xlabel("mean angular error of the estimate (deg)")
    ax2.set_title("angular error, where the dissertation gives it")
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def central_finding(rows: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    def mean(name: str) -> float | None:
        values = completed_values(rows.get(name, []), ERROR_METRIC)
        return float(values.mean()) if values.size else None

    continuous = mean("gelatin-5dof-continuous")
    piecewise = mean("gelatin-5dof-piecewise")
    return {
        "continuous_smc_mm": continuous,
        "piecewise_smc_mm": piecewise,
        "ratio": continuous / piecewise if continuous and piecewise else None,
        "learned_5dof_mm": mean("gelatin-axangnet"),
        "ekf_5dof_mm": mean("gelatin-5dof-ekf-ch3"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "validation")
    parser.add_argument("--jobs", type=int, default=None, help="workers (default: the cores)")
    parser.add_argument(
        "--scheduler",
        default=None,
        help="local-dask, or tcp://HOST:PORT of a Dask scheduler (default: local workers)",
    )
    parser.add_argument("--seeds", type=int, default=None, help="seeds per experiment")
    parser.add_argument("--only", default="", help="comma-separated experiment names")
    parser.add_argument("--no-central", action="store_true", help="skip the central finding")
    parser.add_argument(
        "--restart", action="store_true", help="discard earlier results (a changed scenario)"
    )
    parser.add_argument("--doc", type=Path, default=None, help="write the markdown table here")
    parser.add_argument("--plot", type=Path, default=None, help="write the interval plot here")
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument(
        "--partial",
        action="store_true",
        help="summarise the runs finished so far (an interrupted validation); run nothing",
    )
    args = parser.parse_args(argv)
    only = {n for n in args.only.split(",") if n}
    known = {e.name for e in (*EXPERIMENTS, *CENTRAL)}
    if only - known:
        parser.error(f"unknown experiments {sorted(only - known)} (known: {sorted(known)})")
    selected = [e for e in EXPERIMENTS if not only or e.name in only]
    central = [] if args.no_central else [e for e in CENTRAL if not only or e.name in only]
    rows: dict[str, list[dict[str, Any]]] = {}
    for experiment in [*selected, *central]:
        seeds = args.seeds or experiment.seeds
        print(f"{experiment.name}: {seeds} seeds ({experiment.section})", file=sys.stderr)
        if args.partial:
            rows[experiment.name] = finished_rows(args.out, experiment, seeds)
            continue
        rows[experiment.name] = run_experiment(
            args.out, experiment, seeds, args.jobs, args.scheduler, restart=args.restart
        )
    entries = [summarize(e, rows[e.name]) for e in selected]
    print_table(entries)
    extra = [summarize(e, rows[e.name]) for e in central]
    if extra:
        print("central finding runs:")
        print_table(extra)
    finding = central_finding(rows)
    if central:
        print(
            "central finding: continuous SMC + EKF "
            f"{_fmt(finding['continuous_smc_mm'] or math.nan)} mm, piece-wise SMC + EKF "
            f"{_fmt(finding['piecewise_smc_mm'] or math.nan)} mm (ratio "
            f"{_fmt(finding['ratio'] or math.nan)}); AxangNet "
            f"{_fmt(finding['learned_5dof_mm'] or math.nan)} mm, EKF "
            f"{_fmt(finding['ekf_5dof_mm'] or math.nan)} mm under continuous SMC"
        )
    inside = sum(1 for e in entries if e["inside"])
    print(f"inside the 95 % interval: {inside} of {len(entries)}")
    if args.plot:
        plot(entries, args.plot)
        print(f"plot: {args.plot}")
    if args.doc:
        write_doc(args.doc, entries, extra, finding)
        print(f"table: {args.doc}")
    if args.json:
        print(json.dumps(payload(entries, finding)))
    return 0


def payload(entries: list[dict[str, Any]], finding: dict[str, Any]) -> dict[str, Any]:
    """The ``--json`` object: the issue's keys first, then the extra ones."""
    keys = ("name", "seed_figure", "twin_mean", "interval", "inside", "n")
    keys_extra = (
        "runs",
        "failed",
        "seed_angle_deg",
        "twin_angle_deg",
        "angle_interval",
        "diagnostics",
    )
    return {
        "experiments": [{k: e[k] for k in (*keys, *keys_extra)} for e in entries],
        "central_finding": finding,
    }


DOC_BEGIN = "<!-- validation table: begin (tools/validate_against_seed.py --doc) -->"
DOC_END = "<!-- validation table: end -->"


def table_markdown(entries: list[dict[str, Any]]) -> str:
    lines = [
        "| experiment (seed section) | n | twin runs | seed (mm) | twin mean (mm) | 95 % interval "
        "(mm) | inside | seed (deg) | twin (deg) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for e in entries:
        interval = e["interval"]
        seed_angle = e["seed_angle_deg"]
        lines.append(
            f"| {e['name']} ({e['section']}) | {e['n']} | {e['runs']} "
            f"({e['failed']} failed) | {_fmt(e['seed_figure'] or math.nan)} | "
            f"{_fmt(e['twin_mean'] or math.nan)} | "
            + (f"[{_fmt(interval[0])}, {_fmt(interval[1])}]" if interval else "-")
            + f" | {({True: 'yes', False: '**no**', None: '-'})[e['inside']]} | "
            f"{_fmt(seed_angle if seed_angle is not None else math.nan, 1)} | "
            f"{_fmt(e['twin_angle_deg'] or math.nan, 1)} |"
        )
    return "\n".join(lines)


def write_doc(path: Path, entries: list, extra: list, finding: dict) -> None:
    """Replace the generated block of ``path`` (or create the file with it)."""
    block = "\n".join(
        [
            DOC_BEGIN,
            table_markdown(entries),
            "",
            "What the errors are made of (means over the completed runs; the stop depth is the "
            "true tip's distance short of the target's plane, negative past it):",
            "",
            diagnostics_markdown(entries + extra),
            "",
            "Central finding runs (not among the 7; the piece-wise figure is a bound, not a mean):",
            "",
            table_markdown(extra) if extra else "(not run)",
            "",
            "Central finding: continuous SMC + EKF "
            f"{_fmt(finding['continuous_smc_mm'] or math.nan)} mm, piece-wise SMC + EKF "
            f"{_fmt(finding['piecewise_smc_mm'] or math.nan)} mm, ratio "
            f"{_fmt(finding['ratio'] or math.nan)}; AxangNet "
            f"{_fmt(finding['learned_5dof_mm'] or math.nan)} mm against the EKF "
            f"{_fmt(finding['ekf_5dof_mm'] or math.nan)} mm under continuous SMC.",
            DOC_END,
        ]
    )
    text = path.read_text() if path.exists() else ""
    if DOC_BEGIN in text and DOC_END in text:
        head, rest = text.split(DOC_BEGIN, 1)
        _, tail = rest.split(DOC_END, 1)
        text = head + block + tail
    else:
        text = (text + "\n\n" if text else "") + block + "\n"
    path.write_text(text)


if __name__ == "__main__":
    raise SystemExit(main())
