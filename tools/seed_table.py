"""Run one scenario over a range of seeds and print a table of results and their means.

Example::

    python tools/seed_table.py scenarios/gelatin-6dof-smc.yaml --seeds 1-20
    python tools/seed_table.py scenarios/gelatin-6dof-smc.yaml --seeds 1-20 \
        --set tracker.noise_std_mm=0 --set tracker.noise_std_deg=0
    python tools/seed_table.py scenarios/invivo-lung-breathhold.yaml --seeds 1-10 \
        --columns targeting_error_ct_mm,trajectory_length_mm,breath_holds,fre_mm

``--columns`` adds result metrics (the headline names of ``twin run --json``, or any
``component.metric``) as columns, with their mean, min and max under the table. ``--last
TOPIC:FIELD`` adds the last recorded value of one field of a channel (``--last
monitor/progress:depth_to_target_plane_mm``: where the target lay along the tip axis when the
run ended, positive while still ahead). ``--json FILE`` writes one object per run (the ``twin run
--json`` result, with the ``--last`` values under ``last``) for tools that compare tables.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

from twin.recording.reader import open_recording
from twin.runner.run import SERVICE_MODES, RunOptions, run_scenario
from twin.scenario.load import parse_overrides


def seed_range(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def last_values(mcap: str | None, wanted: list[str]) -> dict[str, float | None]:
    """The last recorded value of each ``topic:field`` in a recording (None where absent)."""
    out: dict[str, float | None] = dict.fromkeys(wanted)
    if not wanted or mcap is None or not Path(mcap).exists():
        return out
    recording = open_recording(mcap)
    by_topic: dict[str, list[str]] = {}
    for item in wanted:
        topic, _, name = item.partition(":")
        if topic in recording.topics:
            by_topic.setdefault(topic, []).append(name)
    last: dict[str, dict] = {}
    for topic, _, message in recording.decoded_messages(list(by_topic)):
        last[topic] = message
    for item in wanted:
        topic, _, name = item.partition(":")
        value = last.get(topic, {}).get(name)
        if isinstance(value, int | float):
            out[item] = float(value)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--seeds", type=seed_range, default=seed_range("1-20"))
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--services", default="inprocess", choices=SERVICE_MODES)
    parser.add_argument(
        "--columns",
        type=lambda text: [c for c in text.split(",") if c],
        default=[],
        help="comma-separated result metrics to add as columns",
    )
    parser.add_argument(
        "--last",
        action="append",
        default=[],
        metavar="TOPIC:FIELD",
        help="add the last recorded value of a channel's field as a column",
    )
    parser.add_argument("--json", type=Path, help="write one JSON object per run to this file")
    args = parser.parse_args()
    for item in args.last:
        if ":" not in item:
            parser.error(f"--last: expected TOPIC:FIELD, got {item!r}")
    overrides = parse_overrides(args.overrides)
    errors, rtfs = [], []
    extra: dict[str, list[float]] = {c: [] for c in [*args.columns, *args.last]}
    head = "".join(f" {c[-22:]:>22}" for c in [*args.columns, *args.last])
    rows: list[dict] = []
    print(f"{'seed':>4} {'status':>10} {'error_mm':>9} {'sim_s':>7} {'wall_s':>7} {'rtf':>6}{head}")
    with tempfile.TemporaryDirectory() as out:
        for seed in args.seeds:
            r = run_scenario(
                args.scenario,
                RunOptions(
                    seed=seed, overrides=overrides, out_dir=Path(out), services=args.services
                ),
            )
            err = r.targeting_error_mm
            if err is not None:
                errors.append(err)
            rtfs.append(r.real_time_factor)
            shown = f"{err:9.3f}" if err is not None else "      n/a"
            cells = ""
            result = r.to_json()
            result["last"] = last_values(r.mcap, args.last)
            rows.append(result)
            if r.mcap is not None:
                Path(r.mcap).unlink(missing_ok=True)  # a temporary folder: keep it small
            for c in [*args.columns, *args.last]:
                if c in args.columns:
                    value = result.get(c, result.get("metrics", {}).get(c))
                else:
                    value = result["last"][c]
                if isinstance(value, (int, float)):
                    extra[c].append(float(value))
                    cells += f" {value:22.3f}"
                else:
                    cells += f" {'n/a':>22}"
            print(
                f"{seed:4d} {r.status:>10} {shown} {r.sim_time_s:7.2f} {r.wall_time_s:7.2f} "
                f"{r.real_time_factor:6.1f}{cells}",
                flush=True,
            )
            if args.json is not None:
                args.json.write_text("".join(json.dumps(row) + "\n" for row in rows))
    if errors:
        print(
            f"mean targeting error {statistics.fmean(errors):.3f} mm, "
            f"max {max(errors):.3f} mm over {len(errors)} runs; "
            f"mean real-time factor {statistics.fmean(rtfs):.1f}"
        )
    for c, values in extra.items():
        if values:
            print(
                f"{c}: mean {statistics.fmean(values):.3f}, min {min(values):.3f}, "
                f"max {max(values):.3f}"
            )
    return 0 if len(errors) == len(args.seeds) else 1


if __name__ == "__main__":
    sys.exit(main())
