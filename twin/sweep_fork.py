"""Campaigns over swapped components, and campaigns that fork every run from a shared prefix.

Two keys of a campaign file (``twin.sweep``):

``swap:`` a grid over the classes of components, ``{target: [choice, ...]}``. A target is a
component or a role, as ``twin fork --swap`` takes it (``controller``); a choice is a class
name (``MPCController``), a class path, or ``{class: NAME, parameters: {...}}``. The table
gets a column ``swap.<target>`` with each run's choice. Each run is the scenario with the class
(and parameters) written in; connections to a port the class does not have are dropped
(:func:`twin.fork.fit_connections`).

``fork: {at: PHASE_EVENT_OR_TIME}``: runs that share a seed share their prefix, the run of the
scenario as written (``fixed`` applied) up to that instant. It runs once per seed, recorded with
a checkpoint there and stopped (``runs/prefix-<seed>/``); every run of that seed is then a
``twin fork`` of it, with its swaps and its grid values. Such a run's row is the one it would
have had without the fork as long as nothing it varies acts before the fork instant: the
swapped components must be idle until then (a controller gated by a breath-hold gate that has
not enabled it yet), and ``grid:``/``random:`` may only vary parameters of swapped components.
``tools/compare_campaign_tables.py`` checks a forked table against an unforked one.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.errors import TwinError
from twin.scenario import Scenario, load_scenario_text, parse_yaml

SWAP_PREFIX = "swap."
PREFIX_DIR = "prefix-{seed}"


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
    from twin.counterfactual import CounterfactualError, _packages_of, resolve_class, resolve_target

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
    from twin.fork import _EVENT
    from twin.timebase import parse_duration

    if raw is None:
        return None
    if not isinstance(raw, dict) or set(raw) != {"at"} or not isinstance(raw["at"], str):
        problem("'fork' must be a mapping {at: PHASE_EVENT_OR_TIME}", "fork")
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
    match = _EVENT.match(at)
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


def swapped_text(scenario: Scenario, swaps: Mapping[str, Mapping[str, Any]]) -> str:
    """The scenario text with each ``{component: {"class", "parameters"}}`` swap written in
    (the original's parameters that the new class declares kept, the choice's over them) and
    the connections it has no port for dropped."""
    import yaml

    from twin.component import load_class
    from twin.counterfactual import Swap
    from twin.fork import fit_connections

    data, _ = parse_yaml(scenario.text, str(scenario.path))
    resolved = []
    for component, choice in swaps.items():
        decl = scenario.component(component)
        if choice["class"] == decl.source and not choice["parameters"]:
            continue
        interface = load_class(choice["class"]).describe({"class": choice["class"]})
        declared = {p.name for p in interface.parameters}
        for section in ("components", "services"):
            block = data.get(section) or {}
            if component in block:
                entry = dict(block[component] or {})
                original = dict(entry.get("parameters") or {})
                kept = (
                    original
                    if choice["class"] == decl.source
                    else {k: v for k, v in original.items() if k in declared}
                )
                entry["class"] = choice["class"]
                entry["parameters"] = {**kept, **choice["parameters"]}
                block[component] = entry
        resolved.append(Swap(component, component, choice["class"], {}, False))
    text = yaml.safe_dump(data, sort_keys=False)
    text, _ = fit_connections(text, tuple(resolved))
    return text


# --- running ---------------------------------------------------------------------------------


def execute_swapped(
    scenario_path: str,
    seed: int,
    overrides: Mapping[str, Mapping[str, Any]],
    swaps: Mapping[str, Mapping[str, Any]],
    out_dir: str,
    services: str,
    record: bool,
) -> tuple[dict[str, Any] | None, str | None]:
    """One run of a ``swap:`` campaign without ``fork:`` (in a worker)."""
    from twin.runner import Runner, RunOptions
    from twin.scenario import load_scenario
    from twin.sweep import _one_line

    try:
        base = load_scenario(scenario_path)
        text = swapped_text(base, swaps)
        scenario = load_scenario_text(text, scenario_path, seed=seed, overrides=overrides)
        options = RunOptions(
            seed=seed, overrides=overrides, out_dir=Path(out_dir), services=services, record=record
        )
        return Runner(scenario, options).run().to_json(), None
    except Exception as exc:
        return None, _one_line(exc)


def _prefix_policy(scenario: Scenario, at: str) -> Any:
    from twin.checkpoint import CheckpointPolicy
    from twin.fork import _EVENT, last_instant_before
    from twin.timebase import parse_duration

    try:
        t_ns = parse_duration(at)
    except ValueError:
        t_ns = None
    if t_ns is not None:
        instant = last_instant_before(scenario, t_ns)
        return CheckpointPolicy(phases=False, at_ns=instant, stop_after=f"instant {instant} ns")
    if at in [p.name for p in scenario.phases]:
        return CheckpointPolicy(phases=True, stop_after=f"phase {at}")
    match = _EVENT.match(at)
    assert match is not None
    name, nth = match.group(1), int(match.group(2) or 1)
    return CheckpointPolicy(phases=False, events=(name,), stop_after=f"event {name}#{nth}")


def execute_prefix(
    scenario_path: str,
    seed: int,
    fixed: Mapping[str, Mapping[str, Any]],
    at: str,
    out_dir: str,
    services: str,
) -> tuple[str | None, str | None]:
    """Run the shared prefix of one seed (in a worker): ``(recording path, None)`` or
    ``(None, error)``. A prefix recording already there (a resumed campaign) is reused."""
    from twin.checkpoint import read_checkpoints
    from twin.runner import Runner, RunOptions, recording_path
    from twin.scenario import load_scenario
    from twin.sweep import _one_line

    try:
        scenario = load_scenario(scenario_path, seed=seed, overrides=fixed)
        policy = _prefix_policy(scenario, at)
        folder = Path(out_dir)
        path = recording_path(scenario, "prefix", folder)
        done = path.with_suffix(".done")
        if done.is_file() and path.is_file():
            return str(path), None
        options = RunOptions(
            seed=seed, overrides=fixed, out_dir=folder, services=services, checkpoints=policy
        )
        runner = Runner(scenario, options)
        runner.mcap_path = path
        result = runner.run()
        if result.reason != f"checkpoint {policy.stop_after} taken":
            return None, f"the prefix ended before fork.at {at!r}: {result.status}: {result.reason}"
        if not read_checkpoints(path):
            return None, f"the prefix stored no checkpoint: {runner.checkpoint_note}"
        done.write_text(result.run_id)
        return str(path), None
    except Exception as exc:
        return None, _one_line(exc)


def execute_fork(
    prefix: str,
    at: str,
    overrides: Mapping[str, Mapping[str, Any]],
    swaps: Mapping[str, Mapping[str, Any]],
    out_path: str,
    services: str,
    record: bool,
) -> tuple[dict[str, Any] | None, str | None]:
    """One run of a forked campaign (in a worker): a fork of its seed's prefix."""
    from twin.fork import fork
    from twin.sweep import _one_line

    try:
        names = {target: choice["class"] for target, choice in swaps.items()}
        over = {k: dict(v) for k, v in overrides.items()}
        for target, choice in swaps.items():
            if choice["parameters"]:
                over.setdefault(target, {}).update(choice["parameters"])
        result = fork(
            prefix,
            at,
            swaps=names,
            overrides=over,
            out_path=out_path,
            services=services,
            compare=False,
            record=record,
        )
        return result.result.to_json(), None
    except Exception as exc:
        return None, _one_line(exc)


def dispatch_forked(
    campaign: Any,
    todo: Sequence[Any],
    out_dir: Path,
    jobs: int | None,
    finished: Callable[[Any, dict[str, Any] | None, str | None], None],
) -> None:
    """Run a forked campaign's ``todo``: each seed's prefix once, then its runs as forks of it,
    at most ``jobs`` tasks in flight on the campaign's worker pool."""
    import os
    from dataclasses import replace

    from twin.runner import recording_path
    from twin.scenario import load_scenario
    from twin.sweep import _Pool

    scenario = load_scenario(campaign.scenario_path)
    by_seed: dict[int, list[Any]] = {}
    for spec in todo:
        by_seed.setdefault(spec.seed, []).append(spec)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    prefixes = deque(sorted(by_seed))
    forks: deque[tuple[str, Any]] = deque()
    pool = _Pool(jobs)
    in_flight: dict[Future, tuple[str, Any]] = {}
    complete = False
    try:
        while prefixes or forks or in_flight:
            while len(in_flight) < jobs and (forks or prefixes):
                if forks:  # runs of a finished prefix first: their recordings free the disk
                    prefix, spec = forks.popleft()
                    run_dir = out_dir / "runs" / spec.key
                    run_dir.mkdir(parents=True, exist_ok=True)
                    # where the run would have recorded without the fork
                    out_path = recording_path(replace(scenario, seed=spec.seed), "fork", run_dir)
                    future = pool.executor.submit(
                        execute_fork,
                        prefix,
                        campaign.fork,
                        spec.overrides,
                        spec.swaps,
                        str(out_path),
                        campaign.services,
                        campaign.record,
                    )
                    in_flight[future] = ("fork", spec)
                else:
                    seed = prefixes.popleft()
                    folder = out_dir / "runs" / PREFIX_DIR.format(seed=seed)
                    folder.mkdir(parents=True, exist_ok=True)
                    future = pool.executor.submit(
                        execute_prefix,
                        str(campaign.scenario_path),
                        seed,
                        campaign.fixed,
                        campaign.fork,
                        str(folder),
                        campaign.services,
                    )
                    in_flight[future] = ("prefix", seed)
            ready, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            broken = False
            for future in ready:
                kind, item = in_flight.pop(future)
                try:
                    value, error = future.result()
                except BrokenProcessPool:
                    broken = True
                    value, error = None, "the worker process died during this task"
                if kind == "prefix":
                    if value is None:
                        for spec in by_seed[item]:
                            finished(spec, None, f"the shared prefix failed: {error}")
                    else:
                        forks.extend((value, spec) for spec in by_seed[item])
                else:
                    finished(item, value, error)
            if broken:
                for kind, item in in_flight.values():
                    specs = by_seed[item] if kind == "prefix" else [item]
                    for spec in specs:
                        finished(spec, None, "the worker process died during this task")
                in_flight.clear()
                pool.replace()
        complete = True
    finally:
        pool.close(finished=complete)
