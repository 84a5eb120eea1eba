"""Forks of a recorded run: the instant, the state there, the new run from it (the machinery
under ``twin fork``, :mod:`twin.replay.fork`, and campaigns' shared prefixes,
:mod:`twin.campaigns.forked`).

What ``at`` names, how the state at that instant is reached and what the new run's recording
holds are described in :mod:`twin.replay.fork`; this module holds the pieces (resolving the
instant, the checkpoint, the swapped scenario text), the swapped components taking over through
:meth:`twin.runner.checkpoints.Resume.take_over`.
"""

from __future__ import annotations

import json
import re
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from twin.core.component import ComponentContext, load_class
from twin.core.errors import TwinError
from twin.core.state import StateError, encode, state_attributes
from twin.core.timebase import format_duration, parse_duration
from twin.core.yamlfile import parse_yaml
from twin.fmu.build import ensure_built
from twin.fmu.wrapper import fmu_digest
from twin.master.scheduler import EVENTS_TOPIC, PHASE_TOPIC
from twin.recording.checkpoints import Checkpoint, read_checkpoints
from twin.recording.reader import FMU_SHA256_PREFIX, RUN_METADATA, Recording
from twin.runner.checkpoints import Resume
from twin.runner.run import Runner, RunOptions
from twin.scenario.checkpoints import CheckpointPolicy
from twin.scenario.load import CONNECTION_RE
from twin.scenario.model import Scenario

EVENT_RE = re.compile(r"^([A-Za-z_][\w]*(?:\.[A-Za-z_][\w]*)?)(?:#([0-9]+))?$")


class ForkError(TwinError):
    """A fork cannot be made: an unknown instant, a run that ended before it, a bad swap."""


@dataclass(frozen=True)
class ForkPoint:
    """Where a fork continues: after every step at instants ``<= t_ns``."""

    t_ns: int
    label: str  # what --at named, resolved: "phase steer", "event gate.steer#2", "time 5 s"


def last_instant_before(scenario: Scenario, t_ns: int) -> int:
    """The latest instant of any component strictly before ``t_ns`` (-1: none)."""
    best = -1
    for decl in scenario.components:
        if decl.offset_ns < t_ns:
            n = (t_ns - 1 - decl.offset_ns) // decl.period_ns
            best = max(best, decl.offset_ns + n * decl.period_ns)
    return best


def resolve_at(recording: Recording, scenario: Scenario, at: str) -> ForkPoint:
    """The instant ``--at`` names (see the module docstring); ForkError listing what there is."""
    text = at.strip()
    try:
        t_ns = parse_duration(text)
    except ValueError:
        t_ns = None
    if t_ns is not None:
        end = recording.end_time_ns or 0
        if t_ns > end:
            raise ForkError(f"--at {at!r}: the recording ends at {format_duration(end)} (sim time)")
        before = last_instant_before(scenario, t_ns)
        if before < 0:
            raise ForkError(f"--at {at!r}: nothing steps before it; fork at a later time")
        return ForkPoint(before, f"time {format_duration(t_ns)}")
    phases = [
        (_stamp(recording, topic, log_time, m), _text(recording, topic, log_time, m, "phase"))
        for topic, log_time, m in _messages(recording, PHASE_TOPIC)
    ]
    for index, (stamp, name) in enumerate(phases):
        if name == text and index == 0:
            raise ForkError(
                f"--at {at!r}: the first phase starts the run; run it again with the swap: "
                "twin replay RUN.mcap --resimulate --swap ..."
            )
        if name == text:
            return ForkPoint(stamp, f"phase {name}")
    match = EVENT_RE.match(text)
    if match is None:
        raise ForkError(
            f"--at {at!r}: expected a phase, an event (component.event or event, #n for the "
            "n-th) or a time such as '5 s'"
        )
    name, nth = match.group(1), int(match.group(2) or 1)
    seen = 0
    names: dict[str, int] = {}
    for topic, log_time, event in _messages(recording, EVENTS_TOPIC):
        source = _text(recording, topic, log_time, event, "source")
        short = _text(recording, topic, log_time, event, "name")
        full = f"{source}.{short}"
        names[full] = names.get(full, 0) + 1
        if name in (full, short):
            seen += 1
            if seen == nth:
                return ForkPoint(_stamp(recording, topic, log_time, event), f"event {name}#{nth}")
    if seen:
        raise ForkError(f"--at {at!r}: the recording has {seen} {name} event(s), not {nth}")
    listing = ", ".join(f"{k} ({v})" for k, v in list(names.items())[:15]) or "none"
    raise ForkError(
        f"--at {at!r}: no such phase or event; phases: {', '.join(p for _, p in phases)}; "
        f"events (count): {listing}"
    )


def _messages(recording: Recording, topic: str) -> Any:
    """The decoded messages of a topic; none when the recording has no such channel."""
    if topic not in recording.topics:
        return iter(())
    return recording.decoded_messages([topic])


def _malformed(recording: Recording, topic: str, log_time: int, what: str, message: Any) -> Any:
    return ForkError(
        f"{recording.path}: {topic} at {log_time / 1e9:.3f} s: expected {what}, got "
        f"{json.dumps(message, default=repr)[:80]}"
    )


def _stamp(recording: Recording, topic: str, log_time: int, message: Any) -> int:
    value = message.get("stamp_ns") if isinstance(message, dict) else None
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise _malformed(recording, topic, log_time, "a non-negative integer 'stamp_ns'", message)
    return value


def _text(recording: Recording, topic: str, log_time: int, message: Any, key: str) -> str:
    value = message.get(key) if isinstance(message, dict) else None
    if not isinstance(value, str):
        raise _malformed(recording, topic, log_time, f"a string '{key}'", message)
    return value


def fit_connections(text: str, classes: Mapping[str, str]) -> tuple[str, list[str]]:
    """The swapped scenario text without the connections to or from a port that a swapped-in
    class (``{component: class path}``) does not have (a gate's ``enable`` into a controller that
    takes none), each named in the returned notes."""
    if not classes:
        return text, []
    data, _ = parse_yaml(text, "swapped scenario")
    kept, notes = [], []
    for item in data.get("connections") or []:
        line = next(iter(item)) if isinstance(item, dict) else item
        match = CONNECTION_RE.match(str(line))
        if match is None:
            kept.append(item)
            continue
        src, src_port, dst, dst_port = match.groups()
        drop = ""
        for name, port, kind in ((src, src_port, "output"), (dst, dst_port, "input")):
            if name in classes:
                interface = load_class(classes[name]).describe({"class": classes[name]})
                ports = interface.outputs if kind == "output" else interface.inputs
                if all(p.name != port for p in ports):
                    short = classes[name].rpartition(":")[2]
                    drop = f"'{line}' dropped: {short} has no {kind} '{port}'"
        if drop:
            notes.append(drop)
        else:
            kept.append(item)
    if not notes:
        return text, []
    data["connections"] = kept
    header = "".join(f"# {note}\n" for note in notes)
    return header + yaml.safe_dump(data, sort_keys=False), notes


def check_fmus(recording: Recording, scenario: Scenario) -> None:
    """ForkError when an FMU differs from the one the recording ran (or the recording does not
    say which it ran): its saved state is the struct of that build and may not fit another."""
    run = recording.metadata.get(RUN_METADATA, {})
    for decl in scenario.components:
        if decl.kind != "fmu":
            continue
        recorded = run.get(FMU_SHA256_PREFIX + decl.name)
        if not isinstance(recorded, str):
            # every `twin run` records the digest of each FMU: without it nothing says that
            # this file is the build the saved state is of
            raise ForkError(
                f"{decl.name}: the recording holds no digest of its FMU ({decl.source}): cannot "
                "tell whether it is the build the recording ran"
            )
        path = Path(decl.source)
        now = fmu_digest(path if path.is_dir() else ensure_built(path))
        if now != recorded:
            raise ForkError(
                f"{decl.name}: the FMU differs from the one the recording ran (sha256 "
                f"{recorded[:12]}, now {now[:12]}): its saved state may not fit this build"
            )


def had_foxglove(recording: Recording) -> bool:
    return any(t.startswith("foxglove/") for t in recording.topics)


def checkpoint_at(
    recording: Recording,
    scenario: Scenario,
    overrides: Mapping[str, Mapping[str, Any]],
    point: ForkPoint,
    *,
    on_progress: Callable[[int, Any], None] | None = None,
) -> tuple[Checkpoint, str, float]:
    """The state at the fork instant: the stored checkpoint there, or one taken by running the
    recorded scenario (with its recorded ``overrides``) on from the latest stored one before it
    (or from the start). Returns it, the stored checkpoint's label and the sim time run on (s)."""
    stored = [c for c in read_checkpoints(recording.path) if c.t_ns <= point.t_ns]
    best = stored[-1] if stored else None
    if best is not None and best.t_ns == point.t_ns:
        return best, best.label, 0.0
    start_ns = best.t_ns + 1 if best is not None else 0
    end = recording.end_time_ns or 0
    if point.t_ns >= end:
        raise ForkError(
            f"the fork instant {point.t_ns / 1e9:g} s is at or after the recording's end "
            f"({end / 1e9:g} s)"
        )
    short = replace(scenario, duration_ns=point.t_ns + 1)
    with tempfile.TemporaryDirectory(prefix="twin-fork-") as folder:
        options = RunOptions(
            seed=scenario.seed,
            overrides=overrides,
            services="inprocess",
            foxglove=had_foxglove(recording),
            checkpoints=CheckpointPolicy(phases=False, at_ns=point.t_ns),
            resume=Resume(best, parent=recording.path) if best is not None else None,
        )
        runner = Runner(short, options, on_progress)
        runner.mcap_path = Path(folder) / "catch-up.mcap"
        result = runner.run()
    if runner.checkpoint_note:
        raise ForkError(f"cannot fork this run: {runner.checkpoint_note}")
    taken = [c for c in runner.checkpointer.taken if c.t_ns == point.t_ns]
    if not taken:
        raise ForkError(
            f"the recorded scenario ended ({result.reason}) at {result.sim_time_s:g} s, before "
            f"the fork instant {point.t_ns / 1e9:g} s"
        )
    caught_up = (point.t_ns + 1 - start_ns) / 1e9
    return taken[0], best.label if best is not None else "", caught_up


def changed_attributes(decl: Any, old: Mapping[str, Any], new: Mapping[str, Any], seed: int):
    """The attributes a class builds differently from the old and the new parameters."""
    cls = load_class(decl.source)
    a = cls(decl.name, decl.period_ns, dict(old), ComponentContext(decl.name, seed))
    b = cls(decl.name, decl.period_ns, dict(new), ComponentContext(decl.name, seed))
    changed = set()
    for key in set(state_attributes(a)) | set(state_attributes(b)):
        try:
            same = json.dumps(encode(getattr(a, key, None))) == json.dumps(
                encode(getattr(b, key, None))
            )
        except StateError:
            same = False
        if not same:
            changed.add(key)
    for component in (a, b):
        component.terminate()
    return frozenset(changed)


def swapped_text(scenario: Scenario, swaps: Mapping[str, Mapping[str, Any]]) -> tuple[str, list]:
    """The scenario text with each ``{component: {"class", "parameters"}}`` swap written in (the
    original's parameters that the new class declares kept, the choice's over them) and the
    connections it has no port for dropped; returns the text and the notes of what was
    dropped."""
    data, _ = parse_yaml(scenario.text, str(scenario.path))
    classes = {}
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
                if choice["class"] != decl.source:
                    original = {k: v for k, v in original.items() if k in declared}
                entry["class"] = choice["class"]
                entry["parameters"] = {**original, **choice["parameters"]}
                block[component] = entry
        classes[component] = choice["class"]
    return fit_connections(yaml.safe_dump(data, sort_keys=False), classes)


@dataclass(frozen=True)
class ForkRun:
    """A fork that ran: its result, where it started from, what it kept."""

    result: Any  # twin.runner.run.RunResult
    checkpoint_label: str  # the stored checkpoint it started from ("": from the start)
    caught_up_s: float  # sim time run on from that checkpoint to the fork instant
    prefix_messages: int = 0  # messages of the parent copied into the fork (up to the instant)


def run_fork(
    recording: Recording,
    scenario: Scenario,
    recorded_overrides: Mapping[str, Mapping[str, Any]],
    point: ForkPoint,
    new_scenario: Scenario,
    new_overrides: Mapping[str, Mapping[str, Any]],
    *,
    fresh: frozenset[str],
    keep: Mapping[str, frozenset[str]],
    metadata: Mapping[str, str],
    out_path: Path | None,
    services: str,
    on_progress: Callable[[int, Any], None] | None = None,
) -> ForkRun:
    """Run ``new_scenario`` from the recorded run's state at ``point`` (``scenario`` with its
    ``recorded_overrides`` is what the recording ran): the checkpoint there (:func:`checkpoint_at`),
    then every component restored but those in ``fresh``; ``out_path`` None records nothing."""
    checkpoint, label, caught_up = checkpoint_at(
        recording, scenario, recorded_overrides, point, on_progress=on_progress
    )
    meta = {**metadata, "checkpoint": label or "(none: run on from the start)"}
    resume = Resume(checkpoint, parent=recording.path, fresh=fresh, keep=keep, metadata=meta)
    options = RunOptions(
        seed=new_scenario.seed,
        overrides=new_overrides,
        services=services,
        foxglove=had_foxglove(recording),
        record=out_path is not None,
        resume=resume,
    )
    runner = Runner(new_scenario, options, on_progress)
    runner.mcap_path = out_path.resolve() if out_path is not None else None
    return ForkRun(runner.run(), label, caught_up, checkpoint.messages)


def fork_metadata(recording: Recording, point: ForkPoint, swaps: str, overrides: Any, notes: list):
    """The ``twin.fork`` record of a fork of ``recording`` at ``point``."""
    return {
        "parent_run_id": recording.metadata.get(RUN_METADATA, {}).get("run_id", ""),
        "parent_recording": str(recording.path),
        "at": point.label,
        "at_ns": str(point.t_ns),
        "swaps": swaps,
        "overrides": repr(overrides),
        "notes": "; ".join(notes),
    }
