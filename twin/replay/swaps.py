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
import importlib
import inspect
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from twin.core.component import Component, load_class
from twin.core.errors import TwinError
from twin.core.yamlfile import parse_yaml
from twin.recording.reader import (
    RUN_METADATA,
    Recording,
)
from twin.scenario.load import load_scenario_text
from twin.scenario.model import ComponentDecl, Scenario


class CounterfactualError(TwinError):
    """A swap cannot be resolved or run."""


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
    )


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


def _role_candidates(scenario: Scenario, role: str) -> list[ComponentDecl]:
    wanted = {role, role + "s"}
    return [
        d
        for d in scenario.components
        if d.kind == "class"
        and d.host == "service"
        and wanted & set(d.source.partition(":")[0].split("."))
    ]


def resolve_target(scenario: Scenario, target: str) -> ComponentDecl:
    """The component a swap target names (see the module docstring)."""
    names = [d.name for d in scenario.components]
    if target in names:
        return scenario.component(target)
    found = _role_candidates(scenario, target)
    if len(found) > 1:
        services = {d.name for d in scenario.components if d.host == "service"}
        in_loop = [
            d
            for d in found
            if any(c.src == d.name and c.dst in services for c in scenario.connections)
        ]
        found = in_loop if in_loop else found
    if len(found) == 1:
        return found[0]
    if not found:
        raise CounterfactualError(
            f"--swap {target}=...: expected a component of {scenario.name} or a role whose "
            f"services live in a package named {target!r}/{target + 's'!r}; components: "
            f"{', '.join(names)}"
        )
    raise CounterfactualError(
        f"--swap {target}=...: the role matches {', '.join(d.name for d in found)}; "
        "name one of them instead"
    )


def _packages_of(class_path: str, role: str | None) -> list[str]:
    """Where to look a class name up: the role's package, else the class's module and then
    its parent package."""
    module = class_path.partition(":")[0]
    parts = module.split(".")
    if role is not None:
        for i, part in enumerate(parts):
            if part in (role, role + "s"):
                return [".".join(parts[: i + 1])]
    return [module, ".".join(parts[:-1])] if len(parts) > 1 else [module]


def resolve_class(name: str, packages: list[str]) -> str:
    """A class path for ``name``: itself if it has a ``:``, else a Component class of the first
    of ``packages`` that has one by that name (exact, then prefix, then substring;
    case-insensitive). A package may also name classes kept out of its namespace (say, to
    import torch only when used) in a ``SWAP_CLASSES`` mapping of class name to class path."""
    if ":" in name:
        load_class(name)
        return name
    known: list[str] = []
    for package in packages:
        try:
            module = importlib.import_module(package)
        except ImportError as exc:
            raise CounterfactualError(
                f"--swap ...={name}: cannot import {package} ({exc})"
            ) from None
        classes = [
            attr
            for attr, obj in vars(module).items()
            if inspect.isclass(obj) and issubclass(obj, Component) and obj is not Component
        ]
        extra: Mapping[str, str] = getattr(module, "SWAP_CLASSES", {})
        classes += [c for c in extra if c not in classes]
        known += classes
        key = name.casefold()
        for how in ("exact", "prefix", "substring"):
            hits = sorted(a for a in classes if _name_matches(a.casefold(), key, how))
            if len(hits) == 1:
                if hits[0] in extra:
                    load_class(extra[hits[0]])
                    return extra[hits[0]]
                return f"{package}:{hits[0]}"
            if len(hits) > 1:
                raise CounterfactualError(
                    f"--swap ...={name}: matches {', '.join(hits)} in {package}; name one exactly"
                )
    raise CounterfactualError(
        f"--swap ...={name}: expected a component of the scenario, a class path "
        f"'package.module:Class' or a class of {' or '.join(packages)} "
        f"({', '.join(sorted(set(known))) or 'none'})"
    )


def _name_matches(candidate: str, key: str, how: str) -> bool:
    if how == "exact":
        return candidate == key
    return candidate.startswith(key) if how == "prefix" else key in candidate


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
