"""The ``twin`` command: one module per verb; a verb turns arguments into options and calls the
library. Library code never prints or exits; this package does both.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from twin.errors import TwinError

VERBS = (
    "run",
    "validate",
    "info",
    "fmus",
    "serve",
    "calibrate",
    "sweep",
    "replay",
    "report",
    "import",
    "dataset",
    "train",
    "evaluate",
    "emulate",
    "export",
    "fork",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="twin",
        description="needle-twin: a co-simulation digital twin of a robotic steerable-needle "
        "system. Run, check, record, sweep and calibrate scenarios.",
    )
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for verb in VERBS:
        importlib.import_module(f"twin.cli.{verb}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except TwinError as exc:
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
