"""The error budget: which source of the truth world costs how much, per experiment.

Each experiment runs in its realistic scenario with every source on, with all of them off, and
with each source off in turn (:func:`components.truth.setting.off_overrides`, which says
exactly what "off" is per source: the robot's model for some, the idealised truth for others,
e.g. the needle off still follows the tissue's curvature scale, the torsion off keeps the
truth's own band as a backlash). A source's cost is the mean targeting error with everything
on minus the mean with that source off (the same seeds: common random numbers), in the EM
tracker frame as the seed measured it (``scorer.measured_error_mm``); the true-tip error and
the CT-frame error are beside where the scenario has them. Costs do not add up: sources interact.

    python tools/error_budget.py --json                          # in vivo and ex vivo 5DOF
    python tools/error_budget.py --only exvivo-5dof-piecewise --seeds 4
    python tools/error_budget.py --doc docs/validation.md --plot docs/figures/error-budget.png

Every run is a resumable ``twin sweep`` campaign under ``--out`` (default
``runs/error-budget``). With ``--json`` the last stdout line is one object:
``{"experiments": [{"name", "seeds", "all_on_mm", "all_off_mm", "sources": [{"source",
"off_mm", "cost_mm", "off_true_mm", "off_ct_mm"}]}]}``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from validate_against_seed import (  # noqa: E402
    ERROR_METRIC,
    EXPERIMENTS,
    _fmt,
    completed_values,
    run_experiment,
)

from components.truth.setting import SOURCES, off_overrides  # noqa: E402
from twin.scenario.calibrated import read_calibration  # noqa: E402

TRUE_METRIC = "targeting_error_mm"
CT_METRIC = "metrics.monitor.targeting_error_ct_mm"
DEFAULT = ("invivo-5dof-piecewise", "exvivo-5dof-piecewise")
DOC_BEGIN = "<!-- error budget: begin (tools/error_budget.py --doc) -->"
DOC_END = "<!-- error budget: end -->"


def experiment_sources(scenario_text: str) -> list[str]:
    """The sources a scenario holds: those whose component it declares (and uses)."""
    present = []
    for source in SOURCES:
        if f"\n  {source.component}:\n" not in scenario_text:
            continue
        if source.key in ("cardiac", "scope", "ct_volume") and "BeatingTissueCoupling" not in (
            scenario_text
        ):
            continue
        if source.key == "ct_shift" and "lung_motion: true" not in scenario_text:
            continue
        if source.key == "channel" and "helical.channel_factor: 1.0\n" in scenario_text:
            continue
        present.append(source.key)
    return present


def needle_of(scenario_text: str) -> str:
    return "ch3" if "realistic-ch3-" in scenario_text else "lung5dof"


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    """The mean of ``key`` over the completed runs (aborted ones are not trials)."""
    values = completed_values(rows, key)
    return float(values.mean()) if values.size else math.nan


def budget(
    out: Path, name: str, seeds: int, jobs: int | None, scheduler: str | None, restart: bool
) -> dict[str, Any]:
    experiment = next(e for e in EXPERIMENTS if e.name == name)
    text = (ROOT / experiment.scenario).read_text()
    needle = needle_of(text)
    data, _ = read_calibration(ROOT / "calibration" / f"realistic-{needle}-needle-radius.json")
    radius = float(data["parameters"]["radius_mm"])
    keys = experiment_sources(text)
    variants: dict[str, dict[str, Any]] = {"all_on": {}}
    all_off: dict[str, Any] = {}
    for key in keys:
        overrides = off_overrides(key, needle, radius)
        variants[f"{key}_off"] = overrides
        all_off.update(overrides)
    variants["all_off"] = all_off
    rows = {}
    for label, overrides in variants.items():
        print(f"{name} / {label}: {seeds} seeds", file=sys.stderr)
        rows[label] = run_experiment(
            out,
            experiment,
            seeds,
            jobs,
            scheduler,
            overrides=dict(overrides),
            label=f"{name}--{label}",
            restart=restart,
        )
    on = _mean(rows["all_on"], ERROR_METRIC)
    entry: dict[str, Any] = {
        "name": name,
        "seeds": seeds,
        "all_on_mm": on,
        "all_on_true_mm": _mean(rows["all_on"], TRUE_METRIC),
        "all_on_ct_mm": _mean(rows["all_on"], CT_METRIC),
        "all_off_mm": _mean(rows["all_off"], ERROR_METRIC),
        "sources": [],
    }
    for key in keys:
        off = _mean(rows[f"{key}_off"], ERROR_METRIC)
        entry["sources"].append(
            {
                "source": key,
                "off_mm": off,
                "cost_mm": on - off,
                "off_true_mm": _mean(rows[f"{key}_off"], TRUE_METRIC),
                "off_ct_mm": _mean(rows[f"{key}_off"], CT_METRIC),
            }
        )
    return entry


def print_budget(entry: dict[str, Any]) -> None:
    print(
        f"{entry['name']} ({entry['seeds']} seeds): all sources on "
        f"{_fmt(entry['all_on_mm'])} mm (true tip {_fmt(entry['all_on_true_mm'])}, CT frame "
        f"{_fmt(entry['all_on_ct_mm'])}), all off {_fmt(entry['all_off_mm'])} mm"
    )
    print(f"  {'source off':<16} {'error (mm)':>10} {'cost (mm)':>10} {'true':>7} {'CT':>7}")
    for s in sorted(entry["sources"], key=lambda s: -s["cost_mm"]):
        print(
            f"  {s['source']:<16} {_fmt(s['off_mm']):>10} {_fmt(s['cost_mm']):>10} "
            f"{_fmt(s['off_true_mm']):>7} {_fmt(s['off_ct_mm']):>7}"
        )


def plot(entries: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(entries), figsize=(6 * len(entries), 4.2), squeeze=False)
    for ax, entry in zip(axes[0], entries, strict=True):
        sources = sorted(entry["sources"], key=lambda s: s["cost_mm"])
        costs = [s["cost_mm"] for s in sources]
        colors = ["tab:red" if c > 0 else "tab:blue" for c in costs]
        ax.barh([s["source"] for s in sources], costs, color=colors)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel("cost: error all on - error with the source off (mm)")
        ax.set_title(
            f"{entry['name']}: all on {entry['all_on_mm']:.2f} mm, all off "
            f"{entry['all_off_mm']:.2f} mm",
            fontsize=9,
        )
        ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def markdown(entries: list[dict[str, Any]]) -> str:
    lines = []
    for entry in entries:
        lines += [
            f"**{entry['name']}** ({entry['seeds']} seeds): all sources on "
            f"{_fmt(entry['all_on_mm'])} mm (true tip {_fmt(entry['all_on_true_mm'])} mm, CT "
            f"frame {_fmt(entry['all_on_ct_mm'])} mm); all sources off "
            f"{_fmt(entry['all_off_mm'])} mm.",
            "",
            "| source switched off | error (mm) | cost (mm) | true tip (mm) | CT frame (mm) |",
            "|---|---|---|---|---|",
        ]
        for s in sorted(entry["sources"], key=lambda s: -s["cost_mm"]):
            lines.append(
                f"| {s['source']} | {_fmt(s['off_mm'])} | {_fmt(s['cost_mm'])} | "
                f"{_fmt(s['off_true_mm'])} | {_fmt(s['off_ct_mm'])} |"
            )
        lines.append("")
    return "\n".join(lines)


def write_doc(path: Path, entries: list[dict[str, Any]]) -> None:
    block = f"{DOC_BEGIN}\n{markdown(entries)}{DOC_END}"
    text = path.read_text() if path.exists() else ""
    if DOC_BEGIN in text and DOC_END in text:
        head, rest = text.split(DOC_BEGIN, 1)
        text = head + block + rest.split(DOC_END, 1)[1]
    else:
        text = (text + "\n\n" if text else "") + block + "\n"
    path.write_text(text)


def seeds_per_experiment(text: str, names: list[str], default: int = 10) -> dict[str, int]:
    """``--seeds``: one count for every experiment, or ``NAME=N`` pairs (the others: 10)."""
    if "=" not in text:
        if not text.strip().isdigit() or int(text) < 1:
            raise ValueError(f"--seeds: expected a positive count or NAME=N pairs, got {text!r}")
        return dict.fromkeys(names, int(text))
    out = dict.fromkeys(names, default)
    for item in text.split(","):
        name, _, count = item.partition("=")
        if name.strip() not in out or not count.strip().isdigit() or int(count) < 1:
            raise ValueError(f"--seeds: expected NAME=N with NAME one of {names}, got {item!r}")
        out[name.strip()] = int(count)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "error-budget")
    parser.add_argument("--only", default=",".join(DEFAULT), help="experiments, comma-separated")
    parser.add_argument(
        "--seeds",
        default="10",
        help="seeds per experiment: N, or NAME=N,NAME=N (the default 10 for the others)",
    )
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--scheduler", default=None, help="local-dask or tcp://HOST:PORT")
    parser.add_argument("--restart", action="store_true")
    parser.add_argument("--doc", type=Path, default=None)
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(",") if n]
    known = {e.name for e in EXPERIMENTS}
    if set(names) - known:
        parser.error(f"unknown experiments {sorted(set(names) - known)} (known: {sorted(known)})")
    try:
        seeds = seeds_per_experiment(args.seeds, names)
    except ValueError as exc:
        parser.error(str(exc))
    entries = [
        budget(args.out, n, seeds[n], args.jobs, args.scheduler, args.restart) for n in names
    ]
    for entry in entries:
        print_budget(entry)
    if args.plot:
        plot(entries, args.plot)
        print(f"plot: {args.plot}")
    if args.doc:
        write_doc(args.doc, entries)
        print(f"table: {args.doc}")
    if args.json:
        print(json.dumps({"experiments": entries}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
