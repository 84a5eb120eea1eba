"""Checks of a validated scenario that need the real parts: each FMU instantiated with the
scenario's parameters and taken through its initialization, so that what only the FMU itself
checks (``radius_mm: expected > 0``) is found by ``twin validate``, not minutes into a run.
"""

from __future__ import annotations

import contextlib
import math

from twin.core.component import ComponentContext
from twin.core.errors import Problem, ScenarioError, TwinError
from twin.fmu.wrapper import FmuComponent
from twin.scenario.model import Scenario


def initialize_fmus(scenario: Scenario) -> None:
    """Instantiate and initialize every FMU component of ``scenario`` once, then free it.

    Raises
    ------
    ScenarioError
        One problem per FMU that refuses its parameters (with the FMU's own log) or starts
        with a non-finite output.
    """
    problems: list[Problem] = []
    for decl in scenario.components:
        if decl.kind != "fmu" or decl.origin.origin != "fmu":
            continue  # a replayed or remote FMU component does not run here
        try:
            fmu = FmuComponent(
                decl.name,
                decl.period_ns,
                {"fmu": decl.source, **decl.params},
                ComponentContext(decl.name, scenario.seed),
            )
        except TwinError as exc:
            problems.append(Problem(f"cannot load the FMU: {_one_line(exc)}", where=decl.name))
            continue
        try:
            outputs = fmu.initialize(0)
            for port, value in outputs.items():
                spec = fmu.interface.output(port)
                bad = [
                    f
                    for f, kind, v in zip(spec.fields, spec.field_kinds, value, strict=True)
                    if kind != "string" and not math.isfinite(v)
                ]
                if bad:
                    problems.append(
                        Problem(
                            f"the FMU starts with a non-finite output {port}.{bad[0]}",
                            where=decl.name,
                        )
                    )
        except TwinError as exc:
            problems.append(
                Problem(
                    f"the FMU refuses its parameters at initialization: {_one_line(exc)}",
                    where=decl.name,
                )
            )
        finally:
            with contextlib.suppress(TwinError):
                fmu.terminate()
    if problems:
        raise ScenarioError(str(scenario.path), problems)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())
