"""``twin emulate``: run a device emulator in this process until the master goes away."""

from __future__ import annotations

import argparse

from twin.hardware.emulation import EmulatorSpec, serve_emulator


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "emulate",
        help="run a hardware emulator (started by the runner for 'hardware: {emulate: true}')",
    )
    parser.add_argument("--spec-json", metavar="JSON", required=True, help="the emulator spec")
    parser.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    serve_emulator(EmulatorSpec.from_json(args.spec_json))
    return 0
