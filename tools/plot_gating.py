"""Plot a breath-hold gated steer from its recording: lung volume, gate and controller events.

Example::

    python -m twin run scenarios/invivo-lung-breathhold.yaml
    python tools/plot_gating.py runs/invivo-lung-breathhold-1.mcap --out gating.png

Top: the lung volume (``lung/volume_ml``) with the gate's windows shaded (plan purple, steer
green, pause orange) and the gate's events (hold_request, plan, steer, pause, release, breathe,
hold_limit, hold_lost, done, free) as vertical lines, the registration and the plan (events
``registered``, ``planned``) as stars. Bottom: the needle insertion (setpoint and transmission)
with the controller's ``reorientation`` events as markers.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from twin.recording.reader import open_recording  # noqa: E402

GATE_COLORS = {
    "hold_request": "tab:purple",
    "plan": "tab:pink",
    "steer": "tab:green",
    "pause": "tab:orange",
    "release": "tab:red",
    "breathe": "tab:blue",
    "hold_limit": "black",
    "hold_lost": "black",
    "done": "gray",
    "free": "gray",
}


def _series(recording, topic: str, field: str) -> tuple[list[float], list[float]]:
    if topic not in recording.topics:
        return [], []
    times, values = [], []
    for _, t_ns, message in recording.decoded_messages([topic]):
        times.append(t_ns / 1e9)
        values.append(float(message[field]))
    return times, values


def read_events(recording, sources: Iterable[str] | None = None) -> list[dict]:
    """The recording's events (stamp_ns, source, name, data), optionally by source."""
    if "events" not in recording.topics:
        return []
    wanted = set(sources) if sources is not None else None
    return [
        m
        for _, _, m in recording.decoded_messages(["events"])
        if wanted is None or m["source"] in wanted
    ]


def windows(events: list[dict], name: str, end_s: float) -> list[tuple[float, float]]:
    """Intervals (s) from each gate event ``name`` to the gate's next event."""
    spans = []
    for i, event in enumerate(events):
        if event["name"] == name:
            stop = events[i + 1]["stamp_ns"] / 1e9 if i + 1 < len(events) else end_s
            spans.append((event["stamp_ns"] / 1e9, stop))
    return spans


def plot(path: Path, out: Path, gate: str = "gate", controller: str = "controller") -> Path:
    recording = open_recording(path)
    t_vol, volume = _series(recording, "lung/volume_ml", "value")
    t_sp, setpoint = _series(recording, "setpoint/insertion_mm", "insertion_mm")
    t_tr, insertion = _series(recording, "transmission/needle_insertion_mm", "value")
    gate_events = read_events(recording, [gate])
    reorientations = [
        e for e in read_events(recording, [controller]) if e["name"] == "reorientation"
    ]
    end_s = max([t_vol[-1] if t_vol else 0.0, t_sp[-1] if t_sp else 0.0])

    fig, (ax_v, ax_i) = plt.subplots(2, 1, sharex=True, figsize=(14, 7))
    for ax in (ax_v, ax_i):
        for start, stop in windows(gate_events, "steer", end_s):
            ax.axvspan(start, stop, color="tab:green", alpha=0.18, lw=0)
        for start, stop in windows(gate_events, "pause", end_s):
            ax.axvspan(start, stop, color="tab:orange", alpha=0.25, lw=0)
        for start, stop in windows(gate_events, "plan", end_s):
            ax.axvspan(start, stop, color="tab:pink", alpha=0.35, lw=0)
    ax_v.plot(t_vol, volume, color="k", lw=0.8, label="lung volume")
    labelled = set()
    for event in gate_events:
        name = event["name"]
        ax_v.axvline(
            event["stamp_ns"] / 1e9,
            color=GATE_COLORS.get(name, "gray"),
            lw=0.8,
            ls="--",
            label=None if name in labelled else f"gate: {name}",
        )
        labelled.add(name)
    stages = [e for e in read_events(recording) if e["name"] in ("registered", "planned")]
    for event in stages:
        t = event["stamp_ns"] / 1e9
        ax_v.plot(
            t, _value_at(t_vol, volume, t), "*", ms=11, label=f"{event['source']}: {event['name']}"
        )
    ax_v.set_ylabel("volume above PEEP (mL)")
    ax_v.legend(loc="upper right", fontsize=7, ncol=4)
    holds = sum(1 for e in gate_events if e["name"] in ("steer", "plan"))
    ax_v.set_title(
        f"{path.name}: {holds} breath holds (pink: register and plan, green: steer, orange: pause)"
    )

    ax_i.plot(t_sp, setpoint, color="tab:blue", lw=1.0, label="insertion setpoint")
    ax_i.plot(t_tr, insertion, color="tab:cyan", lw=0.8, ls=":", label="needle insertion")
    if reorientations:
        times = [e["stamp_ns"] / 1e9 for e in reorientations]
        ax_i.plot(
            times,
            [_value_at(t_sp, setpoint, t) for t in times],
            "v",
            color="tab:red",
            label="controller: reorientation",
        )
    ax_i.set_xlabel("time (s)")
    ax_i.set_ylabel("insertion (mm)")
    ax_i.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _value_at(times: list[float], values: list[float], t: float) -> float:
    import bisect

    if not times:
        return 0.0
    i = max(bisect.bisect_right(times, t) - 1, 0)
    return values[i]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path)
    parser.add_argument("--out", type=Path, default=Path("gating.png"))
    parser.add_argument("--gate", default="gate", help="the gate component's name")
    parser.add_argument("--controller", default="controller", help="the controller's name")
    args = parser.parse_args()
    print(plot(args.recording, args.out, args.gate, args.controller))
    return 0


if __name__ == "__main__":
    sys.exit(main())
