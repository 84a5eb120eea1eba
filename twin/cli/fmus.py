"""``twin fmus build``: compile every FMU under fmus/ into fmus/build/<name>.fmu and check it."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from twin.core.errors import TwinError


def register(sub: Any) -> None:
    p = sub.add_parser("fmus", help="build and check the project's FMUs", description=__doc__)
    verbs = p.add_subparsers(dest="fmus_verb", required=True, metavar="ACTION")
    b = verbs.add_parser("build", help="compile every FMU source folder")
    b.add_argument("--dir", type=Path, default=None, help="FMU sources (default: ./fmus)")
    b.add_argument("--force", action="store_true", help="rebuild even when up to date")
    b.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from twin.fmu.build import build_all

    fmus_dir = args.dir or Path("fmus")
    if not fmus_dir.is_dir():
        raise TwinError(f"{fmus_dir}: no FMU source directory (expected fmus/<name>/ folders)")
    for built in build_all(fmus_dir.resolve(), force=args.force):
        state = "built" if built.rebuilt else "up to date"
        print(f"{built.name:12s} {state:10s} {built.path}  sha256 {built.sha256[:12]}")
    return 0
