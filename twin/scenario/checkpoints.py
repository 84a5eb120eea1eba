"""When a run stores checkpoints: the scenario's ``checkpoints:`` key (see
:mod:`twin.runner.checkpoints`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from twin.core.timebase import parse_duration


@dataclass(frozen=True)
class CheckpointPolicy:
    """When a run stores checkpoints.

    Parameters
    ----------
    phases : bool
        At the start of every phase after the first (default True).
    events : tuple of str
        After each of these events: ``component.event`` or ``event`` (any source).
    every_ns : int or None
        Every so much sim time, ns.
    at_ns : int or None
        After this one instant (``twin fork`` runs on to its fork instant with it).
    stop_after : str or None
        A label (``"event gate.steer#1"``): the run ends, completed, right after the checkpoint
        of that label is taken (a campaign's shared prefix, ``twin.campaigns.forked``).
    """

    phases: bool = True
    events: tuple[str, ...] = ()
    every_ns: int | None = None
    at_ns: int | None = None
    stop_after: str | None = None

    @property
    def enabled(self) -> bool:
        return (
            self.phases or bool(self.events) or self.every_ns is not None or self.at_ns is not None
        )


NO_CHECKPOINTS = CheckpointPolicy(phases=False)


NO_CHECKPOINTS = CheckpointPolicy(phases=False)


def check_policy(raw: Any, components: set[str], problem: Any) -> CheckpointPolicy:
    """The scenario's ``checkpoints:`` (``false``, or ``{phases, events, every}``), checked;
    problems reported through ``problem(message, *yaml_path)``."""
    if raw is None:
        return CheckpointPolicy()
    if raw is False:
        return NO_CHECKPOINTS
    if not isinstance(raw, dict):
        problem(
            "checkpoints: expected false or a mapping such as {phases: true, events: "
            "[gate.steer], every: 5 s}",
            "checkpoints",
        )
        return CheckpointPolicy()
    for key in raw:
        if key not in ("phases", "events", "every"):
            problem(
                f"checkpoints: unknown key '{key}' (expected: phases, events, every)",
                "checkpoints",
                key,
            )
    phases = raw.get("phases", True)
    if not isinstance(phases, bool):
        problem("checkpoints.phases: expected true or false", "checkpoints", "phases")
        phases = True
    events = raw.get("events", []) or []
    if not isinstance(events, list) or not all(isinstance(e, str) and e for e in events):
        problem("checkpoints.events: expected a list of component.event names", "checkpoints")
        events = []
    for name in events:
        source, dot, _ = name.partition(".")
        if dot and source not in components:
            problem(f"checkpoints.events: unknown component '{source}' in {name!r}", "checkpoints")
    every_ns = None
    if "every" in raw:
        try:
            every_ns = parse_duration(raw["every"])
            if every_ns <= 0:
                raise ValueError("expected a positive duration")
        except ValueError as exc:
            problem(f"checkpoints.every: {exc}", "checkpoints", "every")
            every_ns = None
    return CheckpointPolicy(phases, tuple(events), every_ns)
