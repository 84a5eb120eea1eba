"""``twin export SCENARIO --ssp plant.ssp``: the scenario's FMU plant as an SSP archive."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from twin.scenario.load import load_scenario, parse_overrides


def register(sub: Any) -> None:
    p = sub.add_parser(
        "export",
        help="write the scenario's FMU plant as SSP (System Structure and Parameterization)",
        description=__doc__,
    )
    p.add_argument("scenario", type=Path, help="scenario YAML file")
    p.add_argument("--ssp", type=Path, required=True, metavar="FILE", help="the .ssp to write")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="COMPONENT.PARAM=VALUE",
        help="override a parameter before exporting (repeatable)",
    )
    p.add_argument(
        "--plant-yaml",
        type=Path,
        metavar="FILE",
        help="also write the twin's scenario of the same plant (the FMUs alone)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from twin.scenario.ssp import export_ssp, plant_scenario_text

    scenario = load_scenario(args.scenario, overrides=parse_overrides(args.overrides))
    export = export_ssp(scenario, args.ssp)
    if args.plant_yaml is not None:
        args.plant_yaml.write_text(plant_scenario_text(scenario), encoding="utf-8")
    if args.json:
        print(
            json.dumps(
                {
                    "ssp": str(export.path),
                    "components": list(export.components),
                    "connections": list(export.connections),
                    "parameters": export.parameters,
                    "open_inputs": list(export.open_inputs),
                    "notes": list(export.notes),
                }
            )
        )
        return 0
    print(f"ssp          {export.path}")
    print(f"components   {', '.join(export.components)}")
    for connection in export.connections:
        print(f"connection   {connection}")
    for component, values in export.parameters.items():
        for key, value in values.items():
            print(f"parameter    {component}.{key} = {value!r}")
    for note in export.notes:
        print(f"note         {note}")
    if args.plant_yaml is not None:
        print(f"plant yaml   {args.plant_yaml}")
    return 0
