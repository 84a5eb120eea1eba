"""A campaign's ``swap:`` grid and ``fork:`` instant, checked against the scenario (see
:mod:`twin.campaigns.forked` for how such campaigns run).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from twin.core.errors import TwinError
from twin.core.timebase import parse_duration
from twin.runner.fork import EVENT_RE
from twin.scenario.model import Scenario
from twin.scenario.swaps import CounterfactualError, _packages_of, resolve_class, resolve_target

SWAP_PREFIX = "swap."


@dataclass(frozen=True)
class SwapChoice:
    """One choice of a ``swap:`` grid: a label for the table, the class and its parameters."""

    label: str
    class_path: str
    parameters: Mapping[str, Any]

    def to_mapping(self) -> dict[str, Any]:
        return {"label": self.label, "class": self.class_path, "parameters": dict(self.parameters)}


def check_swaps(
    raw: Any, scenario: Scenario | None, problem: Callable[..., None]
) -> tuple[tuple[str, tuple[SwapChoice, ...]], ...]:
    """The campaign's ``swap:`` grid, each choice resolved to a class."""
    if raw is None:
        return ()
    if not isinstance(raw, dict) or not raw:
        problem("'swap' must be a mapping of target: [class, ...]", "swap")
        return ()
    out = []
    for target, choices in raw.items():
        at = ("swap", target)
        if not isinstance(choices, list) or not choices:
            problem(f"swap: {target}: expected a non-empty list of classes", *at)
            continue
        if scenario is None:
            continue
        try:
            decl = resolve_target(scenario, str(target))
        except CounterfactualError as exc:
            problem(f"swap: {exc}", *at)
            continue
        role = None if target == decl.name else str(target)
        resolved = []
        for i, choice in enumerate(choices):
            name, params = choice, {}
            if isinstance(choice, dict):
                if set(choice) - {"class", "parameters"} or "class" not in choice:
                    problem(
                        f"swap: {target}: expected {{class: NAME, parameters: {{...}}}}", *at, i
                    )
                    continue
                name, params = choice["class"], choice.get("parameters") or {}
            if not isinstance(name, str) or not isinstance(params, dict):
                problem(f"swap: {target}: expected a class name, got {choice!r}", *at, i)
                continue
            try:
                class_path = resolve_class(name, _packages_of(decl.source, role))
            except (CounterfactualError, TwinError) as exc:
                problem(f"swap: {target}: {exc}", *at, i)
                continue
            short = class_path.rpartition(":")[2]
            label = short if not params else f"{short}({_params_text(params)})"
            resolved.append(SwapChoice(label, class_path, dict(params)))
        labels = [c.label for c in resolved]
        if len(set(labels)) != len(labels):
            problem(f"swap: {target}: a choice is listed twice ({', '.join(labels)})", *at)
            continue
        out.append((decl.name, tuple(resolved)))
    return tuple(out)


def _params_text(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in sorted(params.items()))


def check_fork(raw: Any, scenario: Scenario | None, problem: Callable[..., None]) -> str | None:
    """The campaign's ``fork: {at: ...}``: a phase after the first, an event of a known
    component (``#n`` allowed), or a time within the duration."""
    if raw is None:
        return None
    if not isinstance(raw, dict) or set(raw) != {"at"} or not isinstance(raw["at"], str):
        problem("'fork' must be a mapping {at: PHASEEVENT_RE_OR_TIME}", "fork")
        return None
    at = raw["at"].strip()
    if scenario is None:
        return at
    phases = [p.name for p in scenario.phases]
    try:
        t_ns = parse_duration(at)
    except ValueError:
        t_ns = None
    if t_ns is not None:
        if not 0 < t_ns < scenario.duration_ns:
            problem(f"fork.at: {at!r} lies outside the scenario's duration", "fork", "at")
        return at
    if at in phases:
        if at == phases[0]:
            problem(f"fork.at: {at!r} is the first phase (it starts the run)", "fork", "at")
        return at
    match = EVENT_RE.match(at)
    names = {d.name for d in scenario.components}
    if match is None or ("." in match.group(1) and match.group(1).split(".")[0] not in names):
        problem(
            f"fork.at: expected a phase ({', '.join(phases[1:]) or 'none after the first'}), "
            f"an event component.event[#n] or a time, got {at!r}",
            "fork",
            "at",
        )
    return at


def check_forked_parameters(
    varied: Sequence[str], swaps: Sequence[tuple[str, Any]], problem: Callable[..., None]
) -> None:
    """With ``fork:``, only the swapped components' parameters may vary (the prefix is
    shared)."""
    swapped = {target for target, _ in swaps}
    for key in varied:
        if key.split(".")[0] not in swapped:
            problem(
                f"with fork:, grid and random may only vary the swapped components' parameters "
                f"(the prefix is shared by every run of a seed): {key}",
                "fork",
            )
