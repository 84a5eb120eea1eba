"""``twin serve``: run one component as a bus service until the master stops it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twin.bus.service_host import ServiceHost, ServiceSpec
from twin.core.errors import BusError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "serve", help="run a component behind the zenoh bus (started by the master)"
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--spec",
        metavar="FILE",
        type=Path,
        help="a file holding the spec JSON, or - for stdin (how the master starts a service: "
        "the spec holds the service's key, which a command line would show to every local user)",
    )
    source.add_argument("--spec-json", metavar="JSON", help="the service spec as a JSON object")
    parser.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if args.spec is not None and str(args.spec) == "-":
        text = sys.stdin.read()
    elif args.spec is not None:
        try:
            text = args.spec.read_text(encoding="utf-8")
        except OSError as exc:
            raise BusError(f"cannot read service spec {args.spec}: {exc.strerror}") from None
    else:
        text = args.spec_json
    ServiceHost(ServiceSpec.from_json(text)).run()
    return 0
