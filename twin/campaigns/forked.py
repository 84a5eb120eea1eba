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

import os
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from pathlib import Path
from typing import Any

from twin.campaigns.local_executor import _Pool
from twin.campaigns.worker import _one_line
from twin.core.timebase import parse_duration
from twin.recording.checkpoints import read_checkpoints
from twin.recording.reader import open_recording
from twin.runner.fork import (
    EVENT_RE,
    ForkError,
    changed_attributes,
    check_fmus,
    fork_metadata,
    last_instant_before,
    resolve_at,
    run_fork,
    swapped_text,
)
from twin.runner.run import Runner, RunOptions, recording_path
from twin.scenario.checkpoints import CheckpointPolicy
from twin.scenario.load import load_scenario, load_scenario_text
from twin.scenario.model import Scenario

PREFIX_DIR = "prefix-{seed}"


def _prefix_policy(scenario: Scenario, at: str) -> Any:
    try:
        t_ns = parse_duration(at)
    except ValueError:
        t_ns = None
    if t_ns is not None:
        instant = last_instant_before(scenario, t_ns)
        return CheckpointPolicy(phases=False, at_ns=instant, stop_after=f"instant {instant} ns")
    if at in [p.name for p in scenario.phases]:
        return CheckpointPolicy(phases=True, stop_after=f"phase {at}")
    match = EVENT_RE.match(at)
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
    scenario_path: str,
    seed: int,
    fixed: Mapping[str, Mapping[str, Any]],
    at: str,
    overrides: Mapping[str, Mapping[str, Any]],
    swaps: Mapping[str, Mapping[str, Any]],
    out_path: str | None,
    services: str,
) -> tuple[dict[str, Any] | None, str | None]:
    """One run of a forked campaign (in a worker): its seed's prefix forked at ``at`` with its
    swaps and overrides (``out_path`` None: not recorded)."""
    try:
        recording = open_recording(prefix)
        base = load_scenario(scenario_path, seed=seed, overrides=fixed)
        check_fmus(recording, base)
        point = resolve_at(recording, base, at)
        text, notes = swapped_text(base, swaps)
        new = load_scenario_text(text, scenario_path, seed=seed, overrides=overrides)
        fresh = frozenset(
            name
            for name, choice in swaps.items()
            if choice["class"] != base.component(name).source or choice["parameters"]
        )
        keep = {}
        for name in overrides:
            decl = base.component(name)
            if name in fresh or decl.params == new.component(name).params:
                continue
            if decl.kind == "fmu":
                raise ForkError(f"{name}: an FMU's parameters cannot change at the fork")
            keep[name] = changed_attributes(decl, decl.params, new.component(name).params, seed)
        labels = "; ".join(f"{k} -> {v['class']}" for k, v in swaps.items() if k in fresh)
        done = run_fork(
            recording,
            base,
            fixed,
            point,
            new,
            overrides,
            fresh=fresh,
            keep=keep,
            metadata=fork_metadata(recording, point, labels, overrides, notes),
            out_path=Path(out_path) if out_path else None,
            services=services,
        )
        return done.result.to_json(), None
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
                        str(campaign.scenario_path),
                        spec.seed,
                        campaign.fixed,
                        campaign.fork,
                        spec.overrides,
                        spec.swaps,
                        str(out_path) if campaign.record else None,
                        campaign.services,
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
