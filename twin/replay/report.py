"""Reports of recorded runs: metrics, PNG plots and one self-contained ``report.html``.

Everything is read from the recordings, by message type and naming convention, never by what a
component means:

- a Pose port named ``<words>_<child>2<parent>`` is a pose of frame ``<child>`` (its last word:
  ``estimated_tip2em`` and ``tip2em`` are both poses of ``tip`` in ``em``); the first such topic
  in channel order is the truth (``needle/tip2em``), later ones are measurements or estimates
  of it, and their errors are taken against the truth's latest value at or before each stamp;
- an ``AngularError`` channel (field ``deg``) is an estimator's angular error as the run scored
  it; an ``EstimateUncertainty`` channel (``*_std_mm``, ``*_std_deg`` fields) gives the bands of
  the Pose estimate of the same component;
- Point channels are targets, SteerProgress gives the distance to the target over time;
- scalar channels named like a ventilator or a gate (``phase``, ``breath_hold``,
  ``steer_enable``, ``gate_state``, ``volume_ml``, ``pressure_*``) form the gating timeline, the
  runner's phases are shaded;
- the ``twin.result`` metadata gives the targeting errors (``*targeting_error*_mm``) and any
  ``*deadline_miss*`` counts; events named ``*deadline*`` are counted too;
- a run made by ``twin fork`` (``twin.fork`` metadata) is reported beside its parent (the
  parent's file is added when it is not given and still exists), and the time plots mark the
  fork instant.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.core.errors import TwinError
from twin.core.messages import decode_json
from twin.recording.checkpoints import FORK_METADATA
from twin.recording.reader import RESULT_METADATA, RUN_METADATA, channel_schemas, open_recording
from twin.replay.bus_replay import iter_batches

POSE_FIELDS = ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw")
POINT_FIELDS = ("x_mm", "y_mm", "z_mm")
_POSE_NAME = re.compile(r"^([A-Za-z][A-Za-z0-9_]*?)2([A-Za-z][A-Za-z0-9_]*)$")
_GATING_PORT = re.compile(r"^(phase|breath_hold|steer_enable|gate_state|volume_ml|pressure\w*)$")
PLOTS = (
    "trajectory_3d.png",
    "error_over_time.png",
    "angular_error_hist.png",
    "gating_timeline.png",
    "uncertainty_bands.png",
)


class ReportError(TwinError):
    """A recording cannot be reported on."""


@dataclass
class Series:
    """One channel's values: times (s, from the recording's start) and values (N, fields)."""

    topic: str
    fields: tuple[str, ...]
    t_s: np.ndarray
    values: np.ndarray

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.fields.index(name)]


@dataclass
class RunData:
    path: Path
    label: str
    run: dict[str, str]
    result: dict[str, str]
    series: dict[str, Series]
    phases: list[tuple[float, str]]
    events: list[tuple[float, str, str]]
    duration_s: float
    pairs: list[tuple[str, str]] = field(default_factory=list)  # (estimate topic, truth topic)
    fork_at_s: float | None = None  # a fork: its fork instant (s from the recording's start)
    parent: Path | None = None  # a fork: its parent's recording
    unreadable: int = 0  # messages that do not fit their channel's schema, left out


def load_run(path: str | Path) -> RunData:
    """Read a recording's JSON channels into arrays (one pass over the file)."""
    recording = open_recording(path)
    if recording.start_time_ns is None:
        raise ReportError(f"{recording.path} has no messages to report on")
    origin = recording.start_time_ns
    fields_of: dict[int, tuple[str, ...]] = {}
    topic_of: dict[int, str] = {}
    for channel_id, (topic, _, encoding, data, message_encoding) in channel_schemas(
        recording
    ).items():
        topic_of[channel_id] = topic
        if message_encoding != "json" or encoding != "jsonschema":
            continue
        fields = _number_fields(data)
        if topic in ("events", "runner/phase") or fields:
            fields_of[channel_id] = fields or ()
    rows: dict[int, list[list[float]]] = {i: [] for i in fields_of}
    times: dict[int, list[float]] = {i: [] for i in fields_of}
    phases: list[tuple[float, str]] = []
    events: list[tuple[float, str, str]] = []
    unreadable = 0
    for batch in iter_batches(recording, list(fields_of)):
        for channel_id, log_time, payload in batch:
            t = (log_time - origin) / 1e9
            topic = topic_of[channel_id]
            try:
                message = decode_json(payload)
                if topic == "runner/phase":
                    phases.append((t, str(message["phase"])))
                elif topic == "events":
                    events.append((t, str(message["source"]), str(message["name"])))
                else:
                    row = [float(message[f]) for f in fields_of[channel_id]]
                    if not all(math.isfinite(v) for v in row):
                        raise ValueError("not finite")
                    times[channel_id].append(t)
                    rows[channel_id].append(row)
            except (ValueError, TypeError, KeyError, IndexError):
                unreadable += 1  # a foreign or damaged message that does not fit its schema
    series = {}
    for channel_id, fields in fields_of.items():
        if topic_of[channel_id] in ("events", "runner/phase") or not rows[channel_id]:
            continue
        series[topic_of[channel_id]] = Series(
            topic_of[channel_id],
            fields,
            np.array(times[channel_id]),
            np.array(rows[channel_id]),
        )
    run = recording.metadata.get(RUN_METADATA, {})
    name = run.get("scenario_name", recording.path.stem)
    label = f"{name} seed {run.get('seed', '?')} ({recording.path.stem})"
    fork = recording.metadata.get(FORK_METADATA)
    fork_at_s = parent = None
    if fork:
        fork_at_s = (int(fork.get("at_ns", "0")) - origin) / 1e9
        parent = Path(fork.get("parent_recording", ""))
        swaps = re.sub(r"\S+:(\w+)", r"\1", fork.get("swaps") or "") or "nothing swapped"
        label = f"fork of {parent.stem} at {fork.get('at', '?')} ({swaps})"
    data = RunData(
        recording.path,
        label,
        run,
        recording.metadata.get(RESULT_METADATA, {}),
        series,
        phases,
        events,
        recording.duration_ns / 1e9,
        fork_at_s=fork_at_s,
        parent=parent,
    )
    data.pairs = _pairs(series)
    data.unreadable = unreadable
    return data


def _number_fields(schema_data: bytes) -> tuple[str, ...] | None:
    """The required number fields of a JSON Schema (``stamp_ns`` aside; integers and booleans,
    a typed FMU port's, count), or None when the schema is not an object whose required fields
    are all numbers."""
    try:
        schema = decode_json(schema_data) if schema_data else {}
    except ValueError:
        return None
    if not isinstance(schema, dict):
        return None
    required = schema.get("required", ())
    properties = schema.get("properties", {})
    if not isinstance(required, list) or not isinstance(properties, dict):
        return None
    fields = tuple(f for f in required if f != "stamp_ns")
    if not fields or not all(isinstance(f, str) for f in fields):
        return None
    for f in fields:
        spec = properties.get(f)
        if not isinstance(spec, dict) or spec.get("type") not in ("number", "integer", "boolean"):
            return None
    return fields


def _child(topic: str) -> tuple[str, str] | None:
    match = _POSE_NAME.match(topic.partition("/")[2])
    if match is None:
        return None
    child, parent = match.groups()
    return child.rsplit("_", 1)[-1], parent


def _pairs(series: dict[str, Series]) -> list[tuple[str, str]]:
    truth: dict[tuple[str, str], str] = {}
    pairs = []
    for topic, s in series.items():
        if s.fields != POSE_FIELDS:
            continue
        key = _child(topic)
        if key is None:
            continue
        if key not in truth:
            truth[key] = topic
        else:
            pairs.append((topic, truth[key]))
    return pairs


def _truth_at(truth: Series, t_s: np.ndarray) -> np.ndarray:
    index = np.searchsorted(truth.t_s, t_s, side="right") - 1
    return truth.values[np.clip(index, 0, len(truth.t_s) - 1)]


def quaternion_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    dot = np.abs(np.sum(a * b, axis=1)) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def estimate_errors(
    run: RunData, estimate: str, truth: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (s), position error (mm) and angular error (deg) of an estimate against its truth."""
    est = run.series[estimate]
    true = _truth_at(run.series[truth], est.t_s)
    position = np.linalg.norm(est.values[:, :3] - true[:, :3], axis=1)
    angle = quaternion_angle_deg(est.values[:, 3:], true[:, 3:])
    return est.t_s, position, angle


def _stats(x: np.ndarray) -> str:
    if x.size == 0:
        return "n/a"
    return f"{np.mean(x):.3g} / {np.percentile(x, 95):.3g} / {np.max(x):.3g}"


def metrics(run: RunData) -> dict[str, str]:
    """The report's metrics of one run, as display strings, in a stable order."""
    out: dict[str, str] = {
        "status": f"{run.result.get('status', '?')}: {run.result.get('reason', '')}",
        "sim time (s)": _seconds(run.result.get("sim_time_s", str(run.duration_s))),
    }
    for key, value in run.result.items():
        if "targeting_error" in key and key.endswith("_mm"):
            out[f"{key} (mm)"] = _number(value)
    for key, value in run.result.items():
        if key.endswith("mean_angular_error_deg"):
            out[f"{key} (deg, as the run scored it)"] = _number(value)
    for topic, s in run.series.items():
        if s.fields == ("deg",):
            out[f"{topic}: angular error mean / p95 / max (deg)"] = _stats(s.values[:, 0])
    for estimate, truth in run.pairs:
        _, position, angle = estimate_errors(run, estimate, truth)
        out[f"{estimate} vs {truth}: position error mean / p95 / max (mm)"] = _stats(position)
        if not _is_measurement(estimate):
            out[f"{estimate} vs {truth}: angular error mean / p95 / max (deg)"] = _stats(angle)
    plan = [t for t in run.series if "plan" in t and run.series[t].fields[:3] == POINT_FIELDS]
    if plan and run.pairs:
        truth = run.series[run.pairs[0][1]]
        planned = run.series[plan[0]].values[:, :3]
        distance = np.min(
            np.linalg.norm(truth.values[:, None, :3] - planned[None, :, :], axis=2), axis=1
        )
        out["trajectory error vs plan mean / p95 / max (mm)"] = _stats(distance)
    else:
        out["trajectory error vs plan (mm)"] = "n/a (no plan recorded)"
    for topic, s in run.series.items():
        port = topic.partition("/")[2]
        if port == "breath_hold":
            holds = int(np.sum(np.diff((s.values[:, 0] > 0.5).astype(int)) == 1))
            out[f"{topic}: breath holds"] = str(holds + int(s.values[0, 0] > 0.5))
        elif port == "steer_enable":
            out[f"{topic}: time enabled (%)"] = f"{100 * np.mean(s.values[:, 0] > 0.5):.1f}"
    for key, value in run.result.items():
        if key.endswith(".breath_holds"):
            out[key] = _number(value)
    misses = sum(1 for _, _, name in run.events if "deadline" in name)
    misses += sum(
        int(float(v)) for k, v in run.result.items() if "deadline_miss" in k and _is_number(v)
    )
    out["deadline misses"] = str(misses)
    if run.unreadable:
        out["messages left out (not fitting their schema)"] = str(run.unreadable)
    return out


def _is_number(value: str) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _seconds(value: str) -> str:
    return f"{float(value):.3f}" if _is_number(value) else value


def _number(value: str) -> str:
    return f"{float(value):.4g}" if _is_number(value) else value


def _figure(columns: int, rows: int = 1, three_d: bool = False) -> tuple[Any, list[Any]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(5.5 * columns, 4.2 * rows), dpi=100)
    axes = [
        fig.add_subplot(rows, columns, i + 1, projection="3d" if three_d else None)
        for i in range(columns * rows)
    ]
    return fig, axes


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_trajectories(runs: Sequence[RunData], path: Path) -> Path:
    fig, axes = _figure(len(runs), three_d=True)
    for ax, run in zip(axes, runs, strict=True):
        truths = list(dict.fromkeys(truth for _, truth in run.pairs))
        for estimate, _ in run.pairs:
            if not _is_measurement(estimate):
                ax.plot(*run.series[estimate].values[:, :3].T, lw=0.7, label=estimate)
        for topic in truths or [t for t, s in run.series.items() if s.fields == POSE_FIELDS]:
            ax.plot(*run.series[topic].values[:, :3].T, lw=2.5, color="k", label=f"{topic} (truth)")
        for topic, s in run.series.items():
            if s.fields == POINT_FIELDS:
                ax.scatter(*s.values[-1], marker="*", s=150, color="red", label=f"{topic} (final)")
            elif "plan" in topic and s.fields[:3] == POINT_FIELDS:
                ax.plot(*s.values[:, :3].T, ":", color="k", label=topic)
        ax.set_title(run.label, fontsize=10)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        _legend(ax, loc="upper left")
    return _save(fig, path)


def _is_measurement(topic: str) -> bool:
    """A measured pose (``measured_tip2em``): its orientation may be partial (5DOF), so only its
    position is scored."""
    return topic.partition("/")[2].startswith("measured")


def plot_errors(runs: Sequence[RunData], path: Path) -> Path:
    fig, axes = _figure(len(runs), rows=2)
    for i, run in enumerate(runs):
        top, bottom = axes[i], axes[len(runs) + i]
        for topic, s in run.series.items():
            if "distance_to_target_mm" in s.fields:
                top.plot(s.t_s, s.column("distance_to_target_mm"), label=f"{topic} distance")
        scored = [t for t, s in run.series.items() if s.fields == ("deg",)]
        for estimate, truth in run.pairs:
            t, position, angle = estimate_errors(run, estimate, truth)
            top.plot(t, position, lw=0.8, label=f"{estimate} position error")
            if not scored and not _is_measurement(estimate):
                bottom.plot(t, angle, lw=0.8, label=f"{estimate} vs {truth}")
        for topic in scored:
            s = run.series[topic]
            bottom.plot(s.t_s, s.values[:, 0], lw=0.8, label=f"{topic} (as the run scored it)")
        top.set_yscale("symlog", linthresh=0.1)
        top.set_ylabel("mm")
        top.set_title(f"{run.label}\ndistances and position errors", fontsize=10)
        bottom.set_ylabel("angular error (deg)")
        bottom.set_xlabel("sim time (s)")
        for ax in (top, bottom):
            _shade_phases(ax, run)
            _legend(ax)
    return _save(fig, path)


def plot_angular_histograms(runs: Sequence[RunData], path: Path) -> Path:
    fig, axes = _figure(len(runs))
    bins = np.linspace(0.0, 60.0, 61)
    for ax, run in zip(axes, runs, strict=True):
        for topic, s in run.series.items():
            if s.fields == ("deg",):
                values = s.values[:, 0]
                label = f"{topic} (mean {values.mean():.2f} deg)"
                ax.hist(values, bins=bins, histtype="step", lw=1.5, label=label)
        ax.set_xlabel("angular error (deg)")
        ax.set_ylabel("samples")
        ax.set_title(f"{run.label}\nangular error", fontsize=10)
        _legend(ax)
    return _save(fig, path)


def plot_gating(runs: Sequence[RunData], path: Path) -> Path:
    fig, axes = _figure(len(runs))
    fig.set_size_inches(7.5 * len(runs), 4.5)
    for ax, run in zip(axes, runs, strict=True):
        names: list[str] = []
        for topic, s in run.series.items():
            if len(s.fields) == 1 and _GATING_PORT.match(topic.partition("/")[2]):
                values = s.values[:, 0]
                span = np.ptp(values) or 1.0
                offset = 1.5 * len(names)
                ax.step(s.t_s, offset + (values - values.min()) / span, where="post", lw=1.2)
                names.append(f"{topic}\n[{values.min():.3g}, {values.max():.3g}]")
        _shade_phases(ax, run, labels=True)
        what = "ventilator and gating" if names else "phases (no ventilator or gate recorded)"
        ax.set_title(f"{run.label}\n{what}", fontsize=10)
        ax.set_xlabel("sim time (s)")
        ax.set_yticks([1.5 * k + 0.5 for k in range(len(names))], names, fontsize=7)
    return _save(fig, path)


def plot_uncertainty(runs: Sequence[RunData], path: Path) -> Path:
    fig, axes = _figure(len(runs), rows=2)
    for i, run in enumerate(runs):
        top, bottom = axes[i], axes[len(runs) + i]
        for topic, s in run.series.items():
            component = topic.partition("/")[0]
            if "position_std_mm" not in s.fields:
                continue
            estimate = next((e for e, _ in run.pairs if e.startswith(component + "/")), None)
            if estimate is None:
                continue
            truth = dict(run.pairs)[estimate]
            t, position, angle = estimate_errors(run, estimate, truth)
            sigma = _truth_at(s, t)
            band = 2.0 * math.sqrt(3.0) * sigma[:, s.fields.index("position_std_mm")]
            top.fill_between(t, 0, band, alpha=0.3, label=f"{component} 2 sigma (3D)")
            top.plot(t, position, lw=0.8, label=f"{estimate} error")
            angular = [f for f in ("tilt_std_deg", "roll_std_deg") if f in s.fields]
            if angular:
                spread = np.sqrt(sum(sigma[:, s.fields.index(f)] ** 2 for f in angular))
                bottom.fill_between(t, 0, 2 * spread, alpha=0.3, label=f"{component} 2 sigma")
                bottom.plot(t, angle, lw=0.8, label=f"{estimate} error")
        top.set_ylabel("position error (mm)")
        top.set_title(f"{run.label}\nestimator uncertainty", fontsize=10)
        bottom.set_ylabel("angular error (deg)")
        bottom.set_xlabel("sim time (s)")
        for ax in (top, bottom):
            _legend(ax)
    return _save(fig, path)


def _legend(ax: Any, loc: str = "best") -> None:
    """A legend when something is plotted (a foreign recording may have nothing to show)."""
    if ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=7, loc=loc)


def _shade_phases(ax: Any, run: RunData, labels: bool = False) -> None:
    if run.fork_at_s is not None:
        ax.axvline(run.fork_at_s, color="k", linestyle="--", linewidth=0.8)
    if not run.phases:  # an imported or foreign recording has no runner/phase channel
        return
    ends = [t for t, _ in run.phases[1:]] + [run.duration_s]
    for k, ((start, name), end) in enumerate(zip(run.phases, ends, strict=True)):
        ax.axvspan(start, end, color=f"C{k % 10}", alpha=0.08)
        if labels:
            ax.text(
                (start + end) / 2,
                0.02 + 0.05 * (k % 2),
                name,
                transform=ax.get_xaxis_transform(),
                fontsize=8,
                ha="center",
            )


@dataclass(frozen=True)
class Report:
    html_path: Path
    plots: tuple[Path, ...]
    metrics: tuple[dict[str, str], ...]
    recordings: tuple[Path, ...] = ()  # the runs reported, in column order (a fork's parent too)


def write_report(paths: Sequence[str | Path], out_dir: str | Path) -> Report:
    """Write ``out_dir/report.html`` and the PNG plots for one or several recordings."""
    if not paths:
        raise ReportError("expected at least one recording")
    runs = [load_run(p) for p in paths]
    given = {r.path.resolve() for r in runs}
    for index, run in reversed(list(enumerate(runs))):
        # a fork beside its parent: the parent's file, when it is not given and still exists
        if run.parent is not None and run.parent.is_file() and run.parent.resolve() not in given:
            runs.insert(index, load_run(run.parent))
            given.add(run.parent.resolve())
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plots = (
        plot_trajectories(runs, out / PLOTS[0]),
        plot_errors(runs, out / PLOTS[1]),
        plot_angular_histograms(runs, out / PLOTS[2]),
        plot_gating(runs, out / PLOTS[3]),
        plot_uncertainty(runs, out / PLOTS[4]),
    )
    table = [metrics(r) for r in runs]
    page = out / "report.html"
    page.write_text(_html(runs, table, plots), encoding="utf-8")
    return Report(page, plots, tuple(table), tuple(r.path for r in runs))


def _html(runs: Sequence[RunData], table: Sequence[dict[str, str]], plots: Sequence[Path]) -> str:
    esc = html.escape
    keys = list(dict.fromkeys(k for m in table for k in m))
    head = "".join(f"<th>{esc(r.label)}<br><small>{esc(r.path.name)}</small></th>" for r in runs)
    body = "".join(
        "<tr><td>"
        + esc(k)
        + "</td>"
        + "".join(f"<td>{esc(m.get(k, '-'))}</td>" for m in table)
        + "</tr>"
        for k in keys
    )
    images = "".join(
        f'<figure><img alt="{esc(p.stem)}" src="data:image/png;base64,'
        f'{base64.b64encode(p.read_bytes()).decode()}"><figcaption>{esc(p.stem)}</figcaption>'
        "</figure>"
        for p in plots
    )
    runs_list = "".join(
        f"<li>{esc(r.label)}: run {esc(r.run.get('run_id', '?'))}, {esc(str(r.path))}</li>"
        for r in runs
    )
    return (
        '<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>needle-twin report</title>'
        "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:4px 8px;font-size:13px;text-align:left}"
        "img{max-width:100%}figure{margin:1em 0}</style></head><body>"
        f"<h1>needle-twin report</h1><ul>{runs_list}</ul>"
        f"<h2>Metrics</h2><table><tr><th>metric</th>{head}</tr>{body}</table>"
        f"<h2>Plots</h2>{images}</body></html>\n"
    )
