"""``twin fork``: continue a recorded session from an instant, with a component swapped or
parameters changed, as a new run that names its parent.

``at`` names the instant: a phase (the instant it began), an event (``gate.steer``, ``steer``;
``#n`` for its n-th occurrence, ``gate.steer#2``) or a time in the scenario's duration syntax
(``"5 s"``: the state after every step before 5 s). The fork is the state after every step at
instants up to and including that instant ``T``; the new run steps from the first instant after
``T`` with the new configuration.

How: the recording's latest checkpoint at or before ``T`` (:mod:`twin.runner.checkpoints`; every run
stores one at the start of each phase) is restored; when it lies before ``T`` the recorded
scenario runs on from it, in this process, to ``T`` (deterministic: the state it reaches is the
recorded run's), and a checkpoint is taken there. Then the new scenario (the recorded one with
the swaps and ``--set`` values) is built, every component and service restored from that state
except the swapped ones, which take over (initialized and stepped once at their last instant
before the fork, their outputs in place of the recorded component's held ones), and it runs to
its end. Its recording
opens with the parent's messages up to ``T`` (so it is a whole run: reports and tables read it as
any other) and holds ``twin.fork`` metadata: the parent's run id and file, the fork instant, the
swaps and overrides.

A ``--set`` on a component that is not swapped changes its parameters: its state is restored
except the attributes it builds from those parameters (found by building it with the old and the
new values). An FMU's parameters are part of its saved state: ``--set`` on an FMU is refused.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.recording.reader import RESULT_METADATA, RUN_METADATA, open_recording
from twin.replay.resimulate import compare_messages
from twin.replay.swaps import (
    recorded_overrides,
    recorded_scenario,
    resolve_swap,
    swapped_scenario_text,
)
from twin.runner.fork import (
    ForkError,
    ForkPoint,
    changed_attributes,
    check_fmus,
    fit_connections,
    fork_metadata,
    resolve_at,
    run_fork,
)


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
    messages: int = 0  # nothing changed: the parent's messages compared (0: not compared)
    after_fork: int = 0  # of those, the ones after the fork instant (the fork's own)
    parent_recovered: bool = False  # the parent is a recovered file: compared up to its end

    def to_json(self) -> dict[str, Any]:
        out = self.result.to_json()
        out["parent"] = {
            "mcap": str(self.parent),
            "run_id": self.parent_run_id,
            "status": self.parent_result.get("status"),
            "targeting_error_mm": _number(self.parent_result.get("targeting_error_mm")),
            "recovered": self.parent_recovered,
        }
        out["fork"] = {
            "at": self.point.label,
            "at_ns": self.point.t_ns,
            "checkpoint": self.checkpoint_label,
            "caught_up_s": self.caught_up_s,
            "swaps": list(self.swaps),
            "overrides": {k: dict(v) for k, v in self.overrides.items()},
            "identical_to_parent": self.identical,
            "messages_compared": self.messages,
            "messages_after_fork": self.after_fork,
            "notes": list(self.notes),
        }
        return out


def _number(text: str | None) -> float | None:
    try:
        value = float(text) if text is not None else None
    except ValueError:
        return None
    return value if value is None or value == value else None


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
    """
    recording = open_recording(path)
    run = recording.metadata.get(RUN_METADATA)
    if not run:
        raise ForkError(f"{recording.path}: expected a recording written by `twin run`")
    scenario = recorded_scenario(recording)
    check_fmus(recording, scenario)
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
    classes = {s.component: s.class_path for s in resolved if not s.same_as_recorded}
    text, notes = fit_connections(swapped_scenario_text(recording, resolved), classes)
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
        keep[name] = changed_attributes(
            decl, decl.params, new_scenario.component(name).params, scenario.seed
        )
    instant = f"{max(point.t_ns, 0) / 1e6:g}ms"
    default = recording.path.with_name(f"{recording.path.stem}.fork-{instant}.mcap")
    out = Path(out_path) if out_path else default
    if out.resolve() == recording.path.resolve():
        raise ForkError(f"--out {out}: expected another file than the recording")
    swap_text = "; ".join(s.text for s in resolved if not s.same_as_recorded)
    done = run_fork(
        recording,
        scenario,
        recorded,
        point,
        new_scenario,
        final,
        fresh=frozenset(swapped),
        keep=keep,
        metadata=fork_metadata(recording, point, swap_text, overrides, notes),
        out_path=out,
        services=services or run.get("services", "inprocess"),
        on_progress=on_progress,
    )
    identical: bool | None = None
    first = ""
    messages = 0
    if compare and not swapped and not overrides:
        # a recovered parent (its writer killed) holds the beginning of the run only
        identical, first, messages, _ = compare_messages(
            recording, open_recording(out), prefix=recording.recovered
        )
    return ForkResult(
        result=done.result,
        parent=recording.path,
        parent_run_id=run.get("run_id", ""),
        point=point,
        checkpoint_label=done.checkpoint_label,
        caught_up_s=done.caught_up_s,
        swaps=tuple(s.text for s in resolved if not s.same_as_recorded),
        overrides=overrides,
        identical=identical,
        first_difference=first,
        parent_result=recording.metadata.get(RESULT_METADATA, {}),
        notes=tuple(notes),
        messages=messages,
        after_fork=max(0, messages - done.prefix_messages) if messages else 0,
        parent_recovered=recording.recovered,
    )


def _number(text: str | None) -> float | None:
    try:
        value = float(text) if text is not None else None
    except ValueError:
        return None
    return value if value is None or value == value else None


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
        if result.parent_recovered:
            lines.append("recovered  the parent recording was recovered: compared up to its end")
        part = "of the parent's recovered part" if result.parent_recovered else "of the parent"
        lines.append(
            f"identical  every message {part}, in order: {result.messages:,}, "
            f"{result.after_fork:,} after the fork instant (nothing changed)"
            if result.identical
            else f"different  {result.first_difference}"
        )
    lines.append(f"recording  {r.mcap}")
    return "\n".join(lines)
