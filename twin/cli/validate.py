"""``twin validate SCENARIO``: check a scenario; print every problem with its line, exit 1.

Beyond the file's own checks, each FMU is instantiated and initialized with the scenario's
parameters (what only the FMU checks, such as ``radius_mm: expected > 0``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from twin.scenario.load import load_scenario
from twin.scenario.preflight import initialize_fmus


def register(sub: Any) -> None:
    p = sub.add_parser("validate", help="check a scenario file", description=__doc__)
    p.add_argument("scenario", type=Path, help="scenario YAML file")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    initialize_fmus(scenario)
    services = sum(1 for c in scenario.components if c.host == "service")
    print(
        f"{args.scenario}: ok ({len(scenario.components) - services} components, "
        f"{services} services, {len(scenario.connections)} connections; "
        f"step order: {', '.join(scenario.order)})"
    )
    return 0
