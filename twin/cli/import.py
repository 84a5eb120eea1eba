"""``twin import BAG --out RUN.mcap``: convert a ROS 1 bag (``.bag``) or a ROS 2 bag (its
folder) into a twin recording that replays and reports like a simulated one. Topic mapping:
docs/import.md."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("import", help="convert a ROS 1/ROS 2 bag into a twin recording")
    p.description = __doc__
    p.add_argument("bag", type=Path, help="ROS 1 .bag file or ROS 2 bag folder")
    p.add_argument("--out", type=Path, required=True, help="the twin MCAP recording to write")
    p.add_argument(
        "--map",
        action="append",
        default=[],
        metavar="/ROS/TOPIC=component/port",
        help="name a topic's twin signal (repeatable), e.g. /aurora/tool0=tracker/measured_tip2em",
    )
    p.add_argument("--only-mapped", action="store_true", help="import only the --map topics")
    p.add_argument(
        "--length-scale-to-mm",
        type=float,
        default=1000.0,
        help="factor from the bag's length unit to mm (default 1000: metres)",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from twin.recording.ros_import import import_bag, parse_mapping

    result = import_bag(
        args.bag,
        args.out,
        mapping=parse_mapping(args.map),
        only_mapped=args.only_mapped,
        length_scale_to_mm=args.length_scale_to_mm,
    )
    for ros, twin in result.topics.items():
        print(f"topic      {ros} -> {twin}")
    for ros, kind in result.skipped.items():
        print(f"skipped    {ros} ({kind}: no twin message type)")
    if result.non_finite_dropped:
        print(f"dropped    {result.non_finite_dropped} messages with NaN or infinite values")
    print(
        f"imported   {result.messages} messages over {result.duration_ns / 1e9:.3f} s "
        f"into {result.out_path}"
    )
    return 0
