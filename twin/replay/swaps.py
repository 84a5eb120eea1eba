"""Swaps for counterfactuals: ``TARGET=NAME`` parsed and resolved against a recorded scenario.

A swap is ``TARGET=NAME``. ``TARGET`` is a component of the recorded scenario (``ekf``) or a role
(``estimator``, ``controller``): the services whose class lives in a package named after the role
(``components.estimators``, ``components.controllers``); when several match, the one whose
outputs feed another service (the one in the loop). ``NAME`` is, in this order: another
component of the scenario (its class and parameters), a class path ``package.module:Class``, or
a class of the target's package found by name, case-insensitively: the exact name, else the
one class whose name starts with it, else the one that contains it (``AxangNet`` finds
``AxangNetEstimator`` once it exists). Parameters of the original that the new class declares
are kept (all of them for the same class), then ``--set TARGET.param=value`` applies.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from twin.core.component import load_class
from twin.core.yamlfile import parse_yaml
from twin.recording.reader import (
    RUN_METADATA,
    Recording,
)
from twin.runner.run import CALIBRATION_PREFIX
from twin.scenario.load import load_scenario_text
from twin.scenario.model import Scenario
from twin.scenario.swaps import (
    CounterfactualError,
    _packages_of,
    resolve_class,
    resolve_target,
)


@dataclass(frozen=True)
class Swap:
    """One resolved swap: which component gets which class and parameters."""

    target: str  # as the user wrote it: a component name or a role
    component: str
    class_path: str
    params: Mapping[str, Any]
    same_as_recorded: bool

    @property
    def text(self) -> str:
        return f"{self.component} -> {self.class_path}"


def parse_swaps(items: Iterable[str]) -> dict[str, str]:
    """``["estimator=TipEKF"]`` -> ``{"estimator": "TipEKF"}``."""
    out: dict[str, str] = {}
    for item in items:
        target, sep, name = item.partition("=")
        if not sep or not target.strip() or not name.strip():
            raise CounterfactualError(f"--swap: expected TARGET=NAME, got {item!r}")
        out[target.strip()] = name.strip()
    return out


def recorded_scenario(
    recording: Recording,
    *,
    text: str | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> Scenario:
    """The scenario a recording was made from, with its seed and ``--set`` overrides.

    ``text`` replaces the recorded scenario text (a swapped one); ``overrides`` replace the
    recorded ones. Paths resolve relative to the recorded scenario file's folder.
    """
    run = recording.metadata.get(RUN_METADATA)
    if not run or "scenario_text" not in run:
        raise CounterfactualError(
            f"{recording.path}: expected a '{RUN_METADATA}' metadata record with the scenario "
            "text (written by `twin run`), found none"
        )
    path = Path(run.get("scenario_path", "scenario.yaml"))
    merged = recorded_overrides(recording) if overrides is None else overrides
    seed = run.get("seed", "")
    if not seed.isdigit():
        raise CounterfactualError(
            f"{recording.path}: metadata seed: expected a non-negative integer, got {seed!r}"
        )
    return load_scenario_text(
        run["scenario_text"] if text is None else text,
        path,
        seed=int(seed),
        overrides=merged,
        calibrations=recorded_calibrations(recording),
    )


def recorded_calibrations(recording: Recording) -> dict[Path, str]:
    """The calibration files a run read, by resolved path, as the recording carries them
    (``calibration:<path>`` in its run metadata): a replay, a resimulation or a fork resolves
    the scenario's ``{calibrated: FILE}`` references from these, not from today's files."""
    run = recording.metadata.get(RUN_METADATA, {})
    return {
        Path(key[len(CALIBRATION_PREFIX) :]): text
        for key, text in run.items()
        if key.startswith(CALIBRATION_PREFIX)
    }


def recorded_overrides(recording: Recording) -> dict[str, dict[str, Any]]:
    raw = recording.metadata.get(RUN_METADATA, {}).get("overrides", "{}")
    try:
        value = ast.literal_eval(raw)
        if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
            raise ValueError(value)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        raise CounterfactualError(
            f"{recording.path}: metadata overrides: expected a dict literal "
            f"{{component: {{parameter: value}}}}, got {raw[:80]!r}"
        ) from None
    return {str(k): dict(v) for k, v in value.items()}


def _yaml_data(recording: Recording) -> dict[str, Any]:
    run = recording.metadata[RUN_METADATA]
    data, _ = parse_yaml(run["scenario_text"], run.get("scenario_path", "scenario.yaml"))
    return data


def _raw_params(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    for section in ("components", "services"):
        block = data.get(section) or {}
        if name in block:
            return dict((block[name] or {}).get("parameters") or {})
    return {}


def resolve_swap(
    recording: Recording,
    scenario: Scenario,
    target: str,
    name: str,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> Swap:
    """Which component gets which class and parameters (see the module docstring)."""
    decl = resolve_target(scenario, target)
    data = _yaml_data(recording)
    original = _raw_params(data, decl.name)
    if name in {d.name for d in scenario.components}:
        other = scenario.component(name)
        class_path = other.source
        params = {**original, **_raw_params(data, other.name)}
        params = _declared(class_path, params) if other.source != decl.source else params
        if other.kind != "class":
            raise CounterfactualError(f"--swap {target}={name}: {name} is an FMU, not a class")
    else:
        role = None if target == decl.name else target
        class_path = resolve_class(name, _packages_of(decl.source, role))
        params = original if class_path == decl.source else _declared(class_path, original)
    recorded = recorded_overrides(recording).get(decl.name, {})
    if class_path == decl.source:
        params = {**params, **recorded}
    for key in {target, decl.name}:
        params = {**params, **dict((overrides or {}).get(key, {}))}
    same = class_path == decl.source and dict(params) == {**original, **recorded}
    return Swap(target, decl.name, class_path, params, same)


def _declared(class_path: str, params: Mapping[str, Any]) -> dict[str, Any]:
    interface = load_class(class_path).describe({"class": class_path, "parameters": {}})
    known = {p.name for p in interface.parameters}
    return {k: v for k, v in params.items() if k in known}


def swapped_scenario_text(recording: Recording, swaps: Iterable[Swap]) -> str:
    """The recorded scenario text with each swap's class and parameters written in."""
    run = recording.metadata[RUN_METADATA]
    swaps = list(swaps)
    if all(s.same_as_recorded for s in swaps):
        return run["scenario_text"]
    data = _yaml_data(recording)
    for swap in swaps:
        for section in ("components", "services"):
            block = data.get(section) or {}
            if swap.component in block:
                entry = dict(block[swap.component] or {})
                entry["class"] = swap.class_path
                entry["parameters"] = dict(swap.params)
                block[swap.component] = entry
    header = "# resimulated from {} with {}\n".format(
        recording.path.name, ", ".join(s.text for s in swaps)
    )
    return header + yaml.safe_dump(data, sort_keys=False)
