"""Real-time mode: ticks paced to the wall clock, every deadline miss recorded per component.

A scenario turns it on with ``realtime:`` (it turns on by itself when a component's source is
``hardware``)::

    realtime: {factor: 1.0, policy: hard_limit, max_misses: 0, hard: [tracker]}

- ``factor``: the real-time factor, sim seconds per wall second (1: real time);
- the instant ``t`` starts no earlier than ``wall0 + (t - start) / factor``; when the master is
  late it does not sleep and catches up;
- a step at ``t`` of a component with period ``p`` must end by the wall time of ``t + p`` (its
  next instant): otherwise it is a deadline miss, recorded with its lateness;
- ``policy``: ``best_effort`` logs every miss and goes on; ``hard_limit`` aborts the run, with
  the reason, once a hard component has missed more than ``max_misses`` deadlines;
- ``hard``: the components whose deadlines are hard (default: every ``hardware`` and ``remote``
  component); misses of the others are recorded, never counted against the limit;
- ``priority``: 1-99 runs the run's processes (master, services, emulators: children inherit
  it) under the kernel's round-robin real-time scheduler (``SCHED_RR``) at that priority, as a
  HIL rig does, so that a loaded machine does not preempt a tick; 0 (default) leaves the normal
  scheduler. Without the privilege the run goes on normally and ``realtime.priority_applied`` is 0.

Per step, the channel ``realtime/<component>`` records ``step_wall_us`` (wall time of the step),
``lateness_us`` (end of the step past its deadline, negative when early) and ``missed``; the run's
result carries per-component counts, the step-time p99 and maximum, and the total of hard misses.

The master calls :meth:`Pacer.wait_until` once per instant and :meth:`Pacer.stepped` after each
step; nothing else of the master changes, and without ``realtime:`` it calls neither.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.core.errors import RunAborted
from twin.core.messages import encode_json

MIN_FACTOR = 1e-3
MAX_FACTOR = 1e3
POLICIES = ("best_effort", "hard_limit")
REALTIME_KEYS = ("factor", "policy", "max_misses", "hard", "priority")
STEP_SCHEMA: dict[str, Any] = {
    "title": "twin.RealtimeStep",
    "type": "object",
    "properties": {
        "stamp_ns": {"type": "integer", "description": "sim instant of the step, ns"},
        "step_wall_us": {"type": "number", "description": "wall time the step took, us"},
        "lateness_us": {"type": "number", "description": "end past the deadline, us (<0: early)"},
        "missed": {"type": "integer", "description": "1: the step ended after its deadline"},
    },
    "required": ["stamp_ns", "step_wall_us", "lateness_us", "missed"],
}


@dataclass(frozen=True)
class RealtimeSpec:
    """The scenario's ``realtime:`` block, resolved (``auto``: turned on by a hardware source)."""

    factor: float = 1.0
    policy: str = "best_effort"
    max_misses: int = 0
    hard: tuple[str, ...] = ()
    auto: bool = False
    priority: int = 0


def apply_priority(priority: int) -> bool:
    """Put the calling thread (and what it starts later) under SCHED_RR at ``priority``, or
    back under the normal scheduler for 0; False when the system refuses."""
    import os

    try:
        if priority > 0:
            os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        return False
    return True


def check_realtime(
    raw: Any, decls: Iterable[Any], problem: Callable[..., None]
) -> RealtimeSpec | None:
    """Validate ``realtime:``; None when the run is not real time."""
    decls = list(decls)
    devices = tuple(d.name for d in decls if d.origin.origin in ("hardware", "remote"))
    hardware = [d.name for d in decls if d.origin.origin == "hardware"]
    if raw is None or raw is True:
        if raw is None and not hardware:
            return None
        return RealtimeSpec(hard=devices, auto=raw is None)
    if raw is False:
        if hardware:
            problem(
                f"realtime: false, but {', '.join(hardware)}: source hardware runs in real time "
                "only",
                "realtime",
            )
        return None
    if not isinstance(raw, dict):
        problem(
            "'realtime' must be true, false or a mapping such as "
            "{factor: 1.0, policy: hard_limit, max_misses: 0}",
            "realtime",
        )
        return None
    ok = True
    for key in raw:
        if key not in REALTIME_KEYS:
            problem(
                f"realtime: unknown key '{key}' (expected: {', '.join(REALTIME_KEYS)})",
                "realtime",
                key,
            )
            ok = False
    factor = raw.get("factor", 1.0)
    if (
        isinstance(factor, bool)
        or not isinstance(factor, int | float)
        or not MIN_FACTOR <= factor <= MAX_FACTOR
    ):
        # beyond these a run either waits for ever or is no longer paced
        problem(
            f"realtime.factor: expected a number in [{MIN_FACTOR:g}, {MAX_FACTOR:g}], "
            f"got {factor!r}",
            "realtime",
            "factor",
        )
        ok = False
    policy = raw.get("policy", "best_effort")
    if policy not in POLICIES:
        problem(
            f"realtime.policy: expected one of {', '.join(POLICIES)}, got {policy!r}",
            "realtime",
            "policy",
        )
        ok = False
    max_misses = raw.get("max_misses", 0)
    if isinstance(max_misses, bool) or not isinstance(max_misses, int) or max_misses < 0:
        problem(
            f"realtime.max_misses: expected an integer >= 0, got {max_misses!r}",
            "realtime",
            "max_misses",
        )
        ok = False
    hard = raw.get("hard", list(devices))
    names = {d.name for d in decls}
    if not isinstance(hard, list) or not all(isinstance(h, str) for h in hard):
        problem(f"realtime.hard: expected a list of component names, got {hard!r}", "realtime")
        ok = False
    else:
        for item in hard:
            if item not in names:
                problem(
                    f"realtime.hard: unknown component '{item}' "
                    f"(components: {', '.join(sorted(names))})",
                    "realtime",
                    "hard",
                )
                ok = False
    priority = raw.get("priority", 0)
    if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= 99:
        problem(
            f"realtime.priority: expected an integer in [0, 99], got {priority!r}",
            "realtime",
            "priority",
        )
        ok = False
    if not ok:
        return None
    return RealtimeSpec(float(factor), policy, int(max_misses), tuple(hard), priority=priority)


@dataclass
class _Account:
    period_ns: int
    hard: bool
    channel: int = -1
    steps: int = 0
    misses: int = 0
    max_lateness_us: float = -float("inf")
    wall_us: list[float] = field(default_factory=list)


class Pacer:
    """Paces a master's instants to the wall clock and keeps the deadline accounts.

    Parameters
    ----------
    spec : RealtimeSpec
    periods : mapping
        ``component -> period_ns`` of every node the master steps.
    sink : Sink or None
        Where the per-step records go (``realtime/<component>``).
    clock, sleep : callables
        ``time.perf_counter`` and ``time.sleep``; tests pass a fake clock.
    """

    def __init__(
        self,
        spec: RealtimeSpec,
        periods: Mapping[str, int],
        sink: Any = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ):
        self.spec = spec
        self.sink = sink
        self.clock = clock
        self.sleep = sleep
        self.accounts = {
            name: _Account(period, name in spec.hard) for name, period in periods.items()
        }
        if sink is not None:
            for name, account in self.accounts.items():
                account.channel = sink.add_channel(
                    f"realtime/{name}", "twin.RealtimeStep", STEP_SCHEMA
                )
        self._wall0 = 0.0
        self._start_ns = 0
        self._mark = 0.0
        self.started = False

    def wall_of(self, t_ns: int) -> float:
        """The wall time (``clock()`` units, s) at which the instant ``t_ns`` is due."""
        return self._wall0 + (t_ns - self._start_ns) / 1e9 / self.spec.factor

    def start(self, start_ns: int) -> None:
        # A full collection of a process this size takes tens of ms: collect once now and move
        # everything that exists to the permanent generation, so that no tick pays for it.
        gc.collect()
        gc.freeze()
        self._start_ns = start_ns
        self._wall0 = self._mark = self.clock()
        self.started = True

    def wait_until(self, t_ns: int) -> None:
        """Sleep until the instant ``t_ns`` is due (not at all when already late)."""
        if not self.started:
            self.start(t_ns)
        due = self.wall_of(t_ns)
        now = self.clock()
        if due > now:
            self.sleep(due - now)
            now = self.clock()
        self._mark = now

    def stepped(self, name: str, t_ns: int) -> None:
        """Account the step of ``name`` at ``t_ns`` that just ended; RunAborted past the limit."""
        now = self.clock()
        account = self.accounts[name]
        wall_us = (now - self._mark) * 1e6
        self._mark = now
        lateness_us = (now - self.wall_of(t_ns + account.period_ns)) * 1e6
        missed = lateness_us > 0.0
        account.steps += 1
        account.wall_us.append(wall_us)
        account.max_lateness_us = max(account.max_lateness_us, lateness_us)
        if self.sink is not None:
            record = {
                "stamp_ns": t_ns,
                "step_wall_us": round(wall_us, 3),
                "lateness_us": round(lateness_us, 3),
                "missed": int(missed),
            }
            self.sink.write(account.channel, t_ns, encode_json(record))
        if not missed:
            return
        account.misses += 1
        if (
            account.hard
            and self.spec.policy == "hard_limit"
            and account.misses > self.spec.max_misses
        ):
            raise RunAborted(
                f"realtime: {name} missed {account.misses} hard deadlines (limit "
                f"{self.spec.max_misses}); the last at t={t_ns / 1e9:.3f} s, "
                f"{lateness_us / 1e3:.2f} ms late"
            )

    @property
    def hard_misses(self) -> int:
        return sum(a.misses for a in self.accounts.values() if a.hard)

    def metrics(self) -> dict[str, float]:
        """``realtime.<component>.*`` figures and the totals, for the run's result."""
        out: dict[str, float] = {
            "realtime.factor": self.spec.factor,
            "realtime.hard_deadline_misses": float(self.hard_misses),
            "realtime.deadline_misses": float(sum(a.misses for a in self.accounts.values())),
        }
        for name, account in self.accounts.items():
            if not account.steps:
                continue
            walls = np.asarray(account.wall_us)
            out[f"realtime.{name}.steps"] = float(account.steps)
            out[f"realtime.{name}.deadline_misses"] = float(account.misses)
            out[f"realtime.{name}.step_wall_p99_us"] = float(np.percentile(walls, 99))
            out[f"realtime.{name}.step_wall_max_us"] = float(walls.max())
            out[f"realtime.{name}.max_lateness_ms"] = account.max_lateness_us / 1e3
        return out
