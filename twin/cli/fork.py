"""``twin fork RUN.mcap --at PHASE_EVENT_OR_TIME``: continue a recorded session from an instant,
every FMU, component and service restored, with a component swapped or parameters changed;
recorded as a new run that names its parent (see twin.replay.fork)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from twin.runner.run import SERVICE_MODES
from twin.scenario.load import parse_overrides


def register(sub: Any) -> None:
    p = sub.add_parser("fork", help="continue a recorded run from an instant", description=__doc__)
    p.add_argument("recording", type=Path, help="an MCAP file written by `twin run`")
    p.add_argument(
        "--at",
        required=True,
        metavar="PHASE_EVENT_OR_TIME",
        help="a phase (its start), an event (component.event or event, #n for the n-th: "
        "gate.steer#2) or a time ('5 s')",
    )
    p.add_argument(
        "--swap",
        action="append",
        default=[],
        metavar="TARGET=NAME",
        help="swap a component from the fork on (controller=MPCController; repeatable)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="COMPONENT.PARAM=VALUE",
        help="change a parameter from the fork on (repeatable); VALUE is read as YAML",
    )
    p.add_argument("--out", type=Path, help="directory (or .mcap file) of the new recording")
    p.add_argument(
        "--services",
        choices=SERVICE_MODES,
        help="how to host the services (default: as recorded)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from twin.replay.fork import fork, format_fork
    from twin.replay.swaps import parse_swaps

    out = args.out
    if out is not None and out.suffix != ".mcap":
        out = out / args.recording.with_suffix("").name
        out = out.with_name(out.name + ".fork.mcap")
    result = fork(
        args.recording,
        args.at,
        swaps=parse_swaps(args.swap),
        overrides=parse_overrides(args.overrides),
        out_path=out,
        services=args.services,
    )
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(format_fork(result))
    return 0 if result.result.status == "completed" else 2
