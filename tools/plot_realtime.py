"""Plot a real-time run's deadline accounts from its recording: step wall times and lateness.

Example::

    twin run scenarios/gelatin-6dof-smc-hil.yaml
    python tools/plot_realtime.py runs/gelatin-6dof-smc-hil-1.mcap --out realtime.png

Top: each component's step wall time (ms, log scale) against sim time. Bottom: each step's end
relative to its deadline (ms; above 0: a deadline miss, marked). The title gives the misses per
component and how many were hard.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from twin.recording.reader import open_recording  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mcap", type=Path)
    parser.add_argument("--out", type=Path, default=Path("realtime.png"))
    args = parser.parse_args(argv)
    rec = open_recording(args.mcap)
    topics = [t for t in rec.topics if t.startswith("realtime/")]
    if not topics:
        print(f"{args.mcap}: no realtime/* channels (not a real-time run)", file=sys.stderr)
        return 1
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    result = rec.metadata.get("twin.result", {})
    summary = []
    for topic in topics:
        name = topic.split("/", 1)[1]
        rows = [d for _, _, d in rec.decoded_messages([topic])]
        t = [r["stamp_ns"] / 1e9 for r in rows]
        top.plot(t, [max(r["step_wall_us"], 1.0) / 1e3 for r in rows], ".", ms=2, label=name)
        line = bottom.plot(t, [r["lateness_us"] / 1e3 for r in rows], lw=0.8, label=name)[0]
        missed = [(x, r["lateness_us"] / 1e3) for x, r in zip(t, rows, strict=True) if r["missed"]]
        if missed:
            bottom.plot(*zip(*missed, strict=True), "x", color=line.get_color(), ms=5)
        summary.append(f"{name} {len(missed)}")
    top.set_yscale("log")
    top.set_ylabel("step wall time (ms)")
    top.legend(ncol=4, fontsize=8)
    bottom.axhline(0.0, color="black", lw=0.8)
    bottom.set_ylabel("end - deadline (ms); > 0 missed")
    bottom.set_xlabel("sim time (s)")
    hard = result.get("realtime.hard_deadline_misses", "?")
    fig.suptitle(
        f"{rec.metadata.get('twin.run', {}).get('scenario_name', args.mcap.name)}: "
        f"{result.get('status', '?')}; hard misses {hard}\nmisses: " + ", ".join(summary),
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
