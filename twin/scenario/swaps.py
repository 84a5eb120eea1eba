"""Which component and which class a swap ``TARGET=NAME`` names, on a scenario (no recording
needed): shared by the counterfactuals (:mod:`twin.replay.swaps`, ``twin fork``) and campaigns'
``swap:`` grids. The rules are in :mod:`twin.replay.swaps`'s docstring.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping

from twin.core.component import Component, load_class
from twin.core.errors import TwinError
from twin.scenario.model import ComponentDecl, Scenario


class CounterfactualError(TwinError):
    """A swap cannot be resolved or run."""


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
