"""``twin validate SCENARIO``: check a scenario; print every problem with its line, exit 1.

The checks include the truth firewall (:mod:`twin.core.truth`): a truth output wired into a
decision is a problem unless the connection says ``oracle: true``; such oracle connections are
listed. ``--roles`` prints each component's role and which of its outputs are truth. Beyond the
file's own checks, each FMU is instantiated and initialized with the scenario's parameters (what
only the FMU checks, such as ``radius_mm: expected > 0``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from twin.core.truth import describe_firewall
from twin.scenario.load import load_scenario
from twin.scenario.preflight import initialize_fmus


def register(sub: Any) -> None:
    p = sub.add_parser("validate", help="check a scenario file", description=__doc__)
    p.add_argument("scenario", type=Path, help="scenario YAML file")
    p.add_argument(
        "--roles", action="store_true", help="print each component's role and its truth outputs"
    )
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
    if scenario.oracle_connections:
        print(
            f"ORACLE: the truth feeds a decision on purpose ({len(scenario.oracle_connections)}): "
            + "; ".join(scenario.oracle_connections)
        )
    else:
        print("truth firewall: no truth reaches a decision")
    for phase in scenario.truth_timed_phases:
        print(f"truth-timed phase (a protocol: allowed before the last phase): {phase}")
    if args.roles:
        firewalls = {c.name: c.firewall for c in scenario.components}
        outputs = {c.name: [p.name for p in c.interface.outputs] for c in scenario.components}
        for line in describe_firewall(firewalls, outputs):
            print(f"  {line}")
    return 0
