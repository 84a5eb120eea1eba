"""``twin fork``: continue a recorded session from an instant, with a component swapped or
parameters changed, as a new run that names its parent.

``at`` names the instant: a phase (the instant it began), an event (``gate.steer``, ``steer``;
``#n`` for its n-th occurrence, ``gate.steer#2``) or a time in the scenario's duration syntax
(``"5 s"``: the state after every step before 5 s). The fork is the state after every step at
instants up to and including that instant ``T``; the new run steps from the first instant after
``T`` with the new configuration.

How: the recording's latest checkpoint at or before ``T`` (:mod:`twin.checkpoint`; every run
stores one at the start of each phase) is restored; when it lies before ``T`` the recorded
scenario runs on from it, in this process, to ``T`` (deterministic: the state it reaches is the
recorded run's), and a checkpoint is taken there. Then the new scenario (the recorded one with
the swaps and ``--set`` values) is built, every component and service restored from that state
except the swapped ones, which start anew (initialized at the fork, their outputs held at the
recorded component's last values until they first step), and it runs to its end. Its recording
opens with the parent's messages up to ``T`` (so it is a whole run: reports and tables read it as
any other) and holds ``twin.fork`` metadata: the parent's run id and file, the fork instant, the
swaps and overrides.

A ``--set`` on a component that is not swapped changes its parameters: its state is restored
except the attributes it builds from those parameters (found by building it with the old and the
new values). An FMU's parameters are part of its saved state: ``--set`` on an FMU is refused.
"""

from __future__ import annotations

import json
import re
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from twin.checkpoint import (
    Checkpoint,
    CheckpointPolicy,
    Resume,
    read_checkpoints,
)
from twin.component import ComponentContext, load_class
from twin.counterfactual import (
    compare_messages,
    recorded_overrides,
    recorded_scenario,
    resolve_swap,
    swapped_scenario_text,
)
from twin.errors import TwinError
from twin.master import EVENTS_TOPIC, PHASE_TOPIC
from twin.recording import RESULT_METADATA, RUN_METADATA, Recording, open_recording
from twin.scenario import Scenario
from twin.timebase import format_duration, parse_duration

_EVENT = re.compile(r"^([A-Za-z_][\w]*(?:\.[A-Za-z_][\w]*)?)(?:#([0-9]+))?$")


class ForkError(TwinError):
    """A fork cannot be made: an unknown instant, a run that ended before it, a bad swap."""


@dataclass(frozen=True)
class ForkPoint:
    """Where a fork continues: after every step at instants ``<= t_ns``."""

    t_ns: int
    label: str  # what --at named, resolved: "phase steer", "event gate.steer#2", "time 5 s"


@dataclass(frozen=True)
class ForkResult:
    """A fork and its parent."""

    result: Any  # twin.runner.RunResult of the new run
    parent: Path
    parent_run_id: str
    point: ForkPoint
    checkpoint_label: str  # the stored checkpoint it started from ("" : from the start)
    caught_up_s: float  # sim time run on from that checkpoint to the fork instant
    swaps: tuple[str, ...]
    overrides: Mapping[str, Mapping[str, Any]]
    identical: bool | None  # nothing changed: is every message the parent's? (None: changed)
    first_difference: str
    parent_result: Mapping[str, str]
    notes: tuple[str, ...] = ()  # connections dropped for a swapped-in class without the port

    def to_json(self) -> dict[str, Any]:
        out = self.result.to_json()
        out["parent"] = {
            "mcap": str(self.parent),
            "run_id": self.parent_run_id,
            "status": self.parent_result.get("status"),
            "targeting_error_mm": _number(self.parent_result.get("targeting_error_mm")),
        }
        out["fork"] = {
            "at": self.point.label,
            "at_ns": self.point.t_ns,
            "checkpoint": self.checkpoint_label,
            "caught_up_s": self.caught_up_s,
            "swaps": list(self.swaps),
            "overrides": {k: dict(v) for k, v in self.overrides.items()},
            "identical_to_parent": self.identical,
            "notes": list(self.notes),
        }
        return out


def _number(text: str | None) -> float | None:
    try:
        value = float(text) if text is not None else None
    except ValueError:
        return None
    return value if value is None or value == value else None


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
        (int(m["stamp_ns"]), str(m["phase"]))
        for _, _, m in recording.decoded_messages([PHASE_TOPIC])
    ]
    for index, (stamp, name) in enumerate(phases):
        if name == text and index == 0:
            raise ForkError(
                f"--at {at!r}: the first phase starts the run; run it again with the swap: "
                "twin replay RUN.mcap --resimulate --swap ..."
            )
        if name == text:
            return ForkPoint(stamp, f"phase {name}")
    match = _EVENT.match(text)
    if match is None:
        raise ForkError(
            f"--at {at!r}: expected a phase, an event (component.event or event, #n for the "
            "n-th) or a time such as '5 s'"
        )
    name, nth = match.group(1), int(match.group(2) or 1)
    seen = 0
    names: dict[str, int] = {}
    for _, _, event in recording.decoded_messages([EVENTS_TOPIC]):
        full = f"{event['source']}.{event['name']}"
        names[full] = names.get(full, 0) + 1
        if name in (full, event["name"]):
            seen += 1
            if seen == nth:
                return ForkPoint(int(event["stamp_ns"]), f"event {name}#{nth}")
    if seen:
        raise ForkError(f"--at {at!r}: the recording has {seen} {name} event(s), not {nth}")
    listing = ", ".join(f"{k} ({v})" for k, v in list(names.items())[:15]) or "none"
    raise ForkError(
        f"--at {at!r}: no such phase or event; phases: {', '.join(p for _, p in phases)}; "
        f"events (count): {listing}"
    )


def fit_connections(text: str, swaps: tuple[Any, ...]) -> tuple[str, list[str]]:
    """The swapped scenario text without the connections to or from a port that a swapped-in
    class does not have (a gate's ``enable`` into a controller that takes none), each named in
    the returned notes."""
    import yaml

    from twin.scenario import CONNECTION_RE, parse_yaml

    classes = {s.component: s.class_path for s in swaps if not s.same_as_recorded}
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


def _check_fmus(recording: Recording, scenario: Scenario) -> None:
    """ForkError when an FMU differs from the one the recording ran: its saved state is the
    struct of that build and may not fit another."""
    from twin.fmu import fmu_digest
    from twin.fmubuild import ensure_built
    from twin.recording import FMU_SHA256_PREFIX

    run = recording.metadata.get(RUN_METADATA, {})
    for decl in scenario.components:
        recorded = run.get(FMU_SHA256_PREFIX + decl.name)
        if decl.kind != "fmu" or recorded is None:
            continue
        path = Path(decl.source)
        now = fmu_digest(path if path.is_dir() else ensure_built(path))
        if now != recorded:
            raise ForkError(
                f"{decl.name}: the FMU differs from the one the recording ran (sha256 "
                f"{recorded[:12]}, now {now[:12]}): its saved state may not fit this build"
            )


def _had_foxglove(recording: Recording) -> bool:
    return any(t.startswith("foxglove/") for t in recording.topics)


def checkpoint_at(
    recording: Recording,
    scenario: Scenario,
    point: ForkPoint,
    *,
    on_progress: Callable[[int, Any], None] | None = None,
) -> tuple[Checkpoint, str, float]:
    """The state at the fork instant: the stored checkpoint there, or one taken by running the
    recorded scenario on from the latest stored one before it (or from the start). Returns it,
    the stored checkpoint's label and the sim time run on (s)."""
    from twin.runner import Runner, RunOptions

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
            overrides=recorded_overrides(recording),
            services="inprocess",
            foxglove=_had_foxglove(recording),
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


def _changed_attributes(decl: Any, old: Mapping[str, Any], new: Mapping[str, Any], seed: int):
    """The attributes a class builds differently from the old and the new parameters."""
    from twin.state import StateError, encode, state_attributes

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


def fork(
    path: str | Path,
    at: str,
    *,
    swaps: Mapping[str, str] | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    out_path: str | Path | None = None,
    services: str | None = None,
    on_progress: Callable[[int, Any], None] | None = None,
    compare: bool = True,
    record: bool = True,
) -> ForkResult:
    """Fork a recording at ``at`` (see the module docstring).

    Parameters
    ----------
    path : path-like
        The parent recording (written by ``twin run`` or ``twin fork``).
    at : str
        Phase, event or time.
    swaps : mapping
        ``{target: name}`` as ``twin replay --swap`` takes them.
    overrides : mapping
        ``{component: {parameter: value}}`` (``--set``).
    out_path : path-like, optional
        The new recording; default ``<parent stem>.fork-<instant>.mcap`` beside the parent.
    services : str, optional
        ``inprocess``, ``thread`` or ``process``; default as recorded.
    compare : bool
        With nothing changed, compare every message with the parent's (``identical``).
    record : bool
        False: no recording of the fork (a campaign with ``record: false``).
    """
    from twin.runner import Runner, RunOptions

    recording = open_recording(path)
    run = recording.metadata.get(RUN_METADATA)
    if not run:
        raise ForkError(f"{recording.path}: expected a recording written by `twin run`")
    scenario = recorded_scenario(recording)
    _check_fmus(recording, scenario)
    point = resolve_at(recording, scenario, at)
    swaps = dict(swaps or {})
    overrides = {k: dict(v) for k, v in (overrides or {}).items()}
    resolved = tuple(resolve_swap(recording, scenario, t, n, overrides) for t, n in swaps.items())
    swapped = {s.component for s in resolved if not s.same_as_recorded}
    targets = {s.component for s in resolved} | {s.target for s in resolved}
    recorded = recorded_overrides(recording)
    final = {k: dict(v) for k, v in recorded.items() if k not in targets}
    for name, values in overrides.items():
        if name not in targets:
            final.setdefault(name, {}).update(values)
    if all(s.same_as_recorded for s in resolved) and not overrides:
        final = recorded
    text, notes = fit_connections(swapped_scenario_text(recording, resolved), resolved)
    new_scenario = recorded_scenario(recording, text=text, overrides=final)
    keep: dict[str, frozenset[str]] = {}
    for name in overrides:
        if name in targets:
            continue
        decl = scenario.component(name)
        if decl.kind == "fmu":
            raise ForkError(
                f"--set {name}...: an FMU's parameters are part of its saved state and fixed "
                "once it is initialized; fork cannot change them"
            )
        keep[name] = _changed_attributes(
            decl,
            scenario.component(name).params,
            new_scenario.component(name).params,
            scenario.seed,
        )
    parent_run_id = run.get("run_id", "")
    stem = recording.path.stem
    instant = f"{max(point.t_ns, 0) / 1e6:g}ms"
    out = Path(out_path) if out_path else recording.path.with_name(f"{stem}.fork-{instant}.mcap")
    if out.resolve() == recording.path.resolve():
        raise ForkError(f"--out {out}: expected another file than the recording")
    metadata = {
        "parent_run_id": parent_run_id,
        "parent_recording": str(recording.path),
        "at": point.label,
        "at_ns": str(point.t_ns),
        "swaps": "; ".join(s.text for s in resolved if not s.same_as_recorded),
        "overrides": repr(overrides),
        "notes": "; ".join(notes),
    }
    options = dict(
        seed=new_scenario.seed,
        overrides=final,
        services=services or run.get("services", "inprocess"),
        foxglove=_had_foxglove(recording),
        record=record,
    )
    checkpoint, checkpoint_label, caught_up = checkpoint_at(
        recording, scenario, point, on_progress=on_progress
    )
    metadata["checkpoint"] = checkpoint_label or "(none: run on from the start)"
    resume = Resume(
        checkpoint, parent=recording.path, fresh=frozenset(swapped), keep=keep, metadata=metadata
    )
    runner = Runner(new_scenario, RunOptions(resume=resume, **options), on_progress)
    runner.mcap_path = out.resolve() if record else None
    result = runner.run()
    identical: bool | None = None
    first = ""
    if compare and record and not swapped and not overrides:
        identical, first, _, _ = compare_messages(recording, open_recording(out))
    return ForkResult(
        result=result,
        parent=recording.path,
        parent_run_id=parent_run_id,
        point=point,
        checkpoint_label=checkpoint_label,
        caught_up_s=caught_up,
        swaps=tuple(s.text for s in resolved if not s.same_as_recorded),
        overrides=overrides,
        identical=identical,
        first_difference=first,
        parent_result=recording.metadata.get(RESULT_METADATA, {}),
        notes=tuple(notes),
    )


def format_fork(result: ForkResult) -> str:
    """The human summary: parent and fork side by side."""
    r = result.result
    parent = result.parent_result

    def number(value: Any) -> str:
        n = _number(value) if isinstance(value, str) else value
        return f"{n:.4f}" if isinstance(n, float) else "n/a"

    lines = [
        f"parent     {result.parent} (run {result.parent_run_id})",
        f"fork at    {result.point.label} (t = {max(result.point.t_ns, 0) / 1e9:.3f} s), "
        + (
            f"from checkpoint '{result.checkpoint_label}'"
            if result.checkpoint_label
            else "from the start"
        )
        + (f" + {result.caught_up_s:.3f} s run on" if result.caught_up_s else ""),
        f"changes    {', '.join(result.swaps) or 'no swap'}"
        + (f"; --set {json.dumps(result.overrides)}" if result.overrides else ""),
        f"{'':<22}{'parent':>18}{'fork':>18}",
        f"{'status':<22}{parent.get('status', '?'):>18}{r.status:>18}",
        f"{'targeting (mm)':<22}{number(parent.get('targeting_error_mm')):>18}"
        f"{number(r.targeting_error_mm):>18}",
        f"{'sim time (s)':<22}{number(parent.get('sim_time_s')):>18}{r.sim_time_s:>18.3f}",
        f"reason     parent: {parent.get('reason', '?')}; fork: {r.reason}",
    ]
    lines += [f"note       {note}" for note in result.notes]
    if result.identical is not None:
        lines.append(
            "identical  every message of the parent, in order (nothing changed)"
            if result.identical
            else f"different  {result.first_difference}"
        )
    lines.append(f"recording  {r.mcap}")
    return "\n".join(lines)
