"""The ``twin`` command: one module per verb; a verb turns arguments into options and calls the
library. Library code never prints or exits; this package does both.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse

# Nothing else is imported at module level: a Ctrl-C while the verbs' modules load must reach
# main()'s handler, not end in a traceback from the console script's import.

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
)


def build_parser(verbs: tuple[str, ...] = VERBS) -> argparse.ArgumentParser:
    """The parser of ``verbs`` (default: all of them)."""
    import argparse
    import importlib

    parser = argparse.ArgumentParser(
        prog="twin",
        description="needle-twin: a co-simulation digital twin of a robotic steerable-needle "
        "system. Run, check, record, sweep and calibrate scenarios.",
    )
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for verb in verbs:
        importlib.import_module(f"twin.cli.{verb}").register(sub)
    return parser


def _wanted(argv: list[str]) -> tuple[str, ...]:
    """Only the verb asked for, when the first argument names one: the others' modules (some
    import scipy, torch) stay unloaded, so that refusing a bad file costs little time and
    memory; anything else (``--help``, a typo) gets every verb."""
    return (argv[0],) if argv and argv[0] in VERBS else VERBS


def main(argv: list[str] | None = None) -> int:
    # Ctrl-C may come at any moment, also while the verbs' modules are imported
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `twin info x.mcap | head`: the reader went away
        import os

        # what is still buffered for stdout would fail again at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:  # the machine, not the input: a full disk, a vanished folder
        where = f": {exc.filename}" if exc.filename else ""
        print(f"{type(exc).__name__}: {exc.strerror or exc}{where}", file=sys.stderr)
        return 1


def _main(argv: list[str] | None) -> int:
    from twin.errors import TwinError

    argv = sys.argv[1:] if argv is None else argv
    try:
        parser = build_parser(_wanted(argv))
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except TwinError as exc:
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
