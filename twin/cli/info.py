"""``twin info RUN.mcap [--json]``: what a recording holds, and whether it was finished."""

from __future__ import annotations

import argparse
import io
import json
import math
from pathlib import Path
from typing import Any

from rich.console import Console, Group
from rich.table import Table

from twin.recording.reader import (
    FMU_SHA256_PREFIX,
    RESULT_METADATA,
    RUN_METADATA,
    VERSION_PREFIX,
    Recording,
    open_recording,
)

SHORT_SHA256 = 12
_RUN_KEYS = ("scenario_name", "seed", "run_id")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("info", help="describe a recording (.mcap)")
    parser.add_argument("recording", help="an MCAP file written by `twin run`")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    description = describe(open_recording(args.recording))
    if args.json:
        print(json.dumps(description, indent=2))
    else:
        Console().print(renderable(description))
    return 0


def describe(recording: Recording) -> dict[str, Any]:
    """A JSON-ready description: file, state, sim-time span, run and result metadata, channels.

    Channel rates are message count over the recording's sim-time span, in Hz.
    """
    duration_s = recording.duration_ns / 1e9
    run = recording.metadata.get(RUN_METADATA, {})
    return {
        "file": str(recording.path),
        "size_bytes": recording.size_bytes,
        "complete": recording.complete,
        "recovered": recording.recovered,
        "recovery_note": recording.recovery_note,
        "message_count": recording.message_count,
        "start_time_ns": recording.start_time_ns,
        "end_time_ns": recording.end_time_ns,
        "duration_s": duration_s,
        "run": {
            **{key: run[key] for key in _RUN_KEYS if key in run},
            "versions": _prefixed(run, VERSION_PREFIX),
            "fmu_sha256": _prefixed(run, FMU_SHA256_PREFIX),
            # what the scenario gave a decision of the truth on purpose, and its calibrations
            "oracle_connections": json.loads(run.get("oracle_connections", "[]")),
            "calibrations": sorted(_prefixed(run, "calibration:")),
        }
        if run
        else None,
        "result": recording.metadata.get(RESULT_METADATA),
        "checkpoints": recording.metadata.get("twin.checkpoints"),
        "fork": recording.metadata.get("twin.fork"),
        "other_metadata": sorted(
            set(recording.metadata)
            - {RUN_METADATA, RESULT_METADATA, "twin.checkpoints", "twin.fork"}
        ),
        "channels": [
            {
                "topic": c.topic,
                "schema": c.schema_name,
                "message_encoding": c.message_encoding,
                "message_count": c.message_count,
                "rate_hz": c.message_count / duration_s if duration_s > 0 else None,
            }
            for c in recording.channels
        ],
    }


def renderable(description: dict[str, Any]) -> Group:
    """The human form of :func:`describe`'s object: a summary grid and a channel table."""
    d = description
    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="bold")
    grid.add_column()
    grid.add_row("file", f"{d['file']} ({_size(d['size_bytes'])})")
    state = "complete" if d["complete"] else f"recovered, not finished ({d['recovery_note']})"
    grid.add_row("state", state)
    if d["start_time_ns"] is None:
        grid.add_row("duration", "no messages")
    else:
        grid.add_row(
            "duration",
            f"{d['duration_s']:.3f} s sim ({d['start_time_ns'] / 1e9:.3f} s to "
            f"{d['end_time_ns'] / 1e9:.3f} s), {d['message_count']} messages",
        )
    run = d["run"]
    if run is not None:
        grid.add_row("scenario", run.get("scenario_name", "?"))
        grid.add_row("seed", run.get("seed", "?"))
        grid.add_row("run id", run.get("run_id", "?"))
        if run["versions"]:
            grid.add_row("versions", ", ".join(f"{k} {v}" for k, v in run["versions"].items()))
        if run["fmu_sha256"]:
            grid.add_row(
                "FMU sha256",
                ", ".join(f"{k} {v[:SHORT_SHA256]}" for k, v in run["fmu_sha256"].items()),
            )
        if run["oracle_connections"]:
            grid.add_row("ORACLE", "; ".join(run["oracle_connections"]))
        if run["calibrations"]:
            grid.add_row("calibrations", ", ".join(Path(p).name for p in run["calibrations"]))
    result = d["result"]
    if result is not None:
        status = result.get("status", "?")
        reason = result.get("reason", "")
        grid.add_row("result", f"{status}: {reason}" if reason else status)
        for key, value in result.items():
            if key not in ("status", "reason"):
                grid.add_row(f"  {key}", value)
    fork = d.get("fork")
    if fork:
        grid.add_row(
            "fork of",
            f"{fork.get('parent_recording', '?')} (run {fork.get('parent_run_id', '?')}) at "
            f"{fork.get('at', '?')}; {fork.get('swaps') or 'no swap'}",
        )
    checkpoints = d.get("checkpoints")
    if checkpoints:
        taken = checkpoints.get("taken") or ""
        line = f"{checkpoints.get('count', '0')}" + (f": {taken}" if taken else "")
        for key in ("disabled", "failed"):
            if checkpoints.get(key):
                line += f" ({key}: {checkpoints[key]})"
        grid.add_row("checkpoints", line)
    if d["other_metadata"]:
        grid.add_row("metadata", ", ".join(d["other_metadata"]))

    table = Table(title=f"{len(d['channels'])} channels", title_justify="left")
    table.add_column("topic")
    table.add_column("schema")
    table.add_column("messages", justify="right")
    table.add_column("rate Hz", justify="right")
    for c in d["channels"]:
        rate = "-" if c["rate_hz"] is None else f"{c['rate_hz']:.1f}"
        table.add_row(c["topic"], c["schema"], str(c["message_count"]), rate)
    return Group(grid, table)


def render_text(description: dict[str, Any], width: int = 100) -> str:
    """:func:`renderable` as plain text (no colour)."""
    buffer = io.StringIO()
    Console(file=buffer, width=width, color_system=None, force_terminal=False).print(
        renderable(description)
    )
    return "".join(line.rstrip() + "\n" for line in buffer.getvalue().splitlines())


def _prefixed(record: dict[str, str], prefix: str) -> dict[str, str]:
    return {k[len(prefix) :]: v for k, v in record.items() if k.startswith(prefix)}


def _size(n: int) -> str:
    if n < 1000:
        return f"{n} B"
    exponent = min(int(math.log10(n)) // 3, 3)
    return f"{n / 1000**exponent:.1f} {('kB', 'MB', 'GB')[exponent - 1]}"
