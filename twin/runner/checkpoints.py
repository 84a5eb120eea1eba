"""Checkpoints: a run's whole state at an instant, stored in its recording, and resuming from one.

A checkpoint at instant ``T`` is the state after every step at instants up to and including
``T``: the master's (each signal's held history, the phase, the events so far), every
component's (:mod:`twin.core.state`: its saved state, RNG stream and phase; an FMU's serialized
FMU state), every service host's (its component's, its held outputs and the inputs it keeps), the
Foxglove views', and how many messages the recording held then. Resuming (:class:`Resume`)
rebuilds the run from it and continues with the first instant after ``T``, so that the
continuation records exactly what the original did.

When (:class:`twin.scenario.checkpoints.CheckpointPolicy`, the scenario's ``checkpoints:``): at
the start of each phase (the instant the phase began; the default), after given events
(``component.event``), every ``N`` s of sim time. A run with hardware or in real time stores
none, nor one with an FMU that cannot save its state; ``twin.checkpoints`` metadata says why.
In the recording each is an attachment (:mod:`twin.recording.checkpoints`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.core.component import Event, as_port_value
from twin.core.errors import TwinError
from twin.core.state import (
    CheckpointError,
    StateError,
    decode,
    encode,
    restore_component,
    save_component,
)
from twin.master.checkpoints import restore_master, save_master
from twin.recording.checkpoints import (
    FORMAT,
    Checkpoint,
    scenario_digest,
    write_checkpoint,
)
from twin.recording.reader import channel_schemas, open_recording
from twin.scenario.checkpoints import CheckpointPolicy


class Checkpointer:
    """Takes the policy's checkpoints at the end of instants and writes them to the recording.

    The runner builds one when the run can be checkpointed and hands :meth:`after_instant` to
    the master (``Master.after_instant``).
    """

    def __init__(
        self,
        scenario: Any,
        policy: CheckpointPolicy,
        master: Any,
        components: Mapping[str, tuple[Any, Any]],
        bus: Any,
        views: Any,
        recorder: Any,
        start_ns: int = 0,
        first_index: int = 0,
    ):
        self.scenario = scenario
        self.policy = policy
        self.master = master
        self.components = components
        self.bus = bus
        self.views = views
        self.recorder = recorder
        self.written = first_index
        self._phase_index = master.phase_index
        self._events_seen = len(master.events)
        self._event_counts: dict[str, int] = {}
        for event in master.events:
            self._count(event)
        every = policy.every_ns
        self._next_due = None if every is None else (start_ns // every + 1) * every
        self.taken: list[Checkpoint] = []
        self.failed = ""  # why the run stopped taking checkpoints (the run itself goes on)

    def _count(self, event: Event) -> list[str]:
        labels = []
        for key in (f"{event.source}.{event.name}", event.name):
            self._event_counts[key] = self._event_counts.get(key, 0) + 1
            if key in self.policy.events:
                labels.append(f"event {key}#{self._event_counts[key]}")
        return labels

    def after_instant(self, t_ns: int) -> str | None:
        """Take the checkpoint this instant calls for, if any; a stop reason after the policy's
        ``stop_after`` checkpoint."""
        label = None
        if self.master.phase_index != self._phase_index:
            self._phase_index = self.master.phase_index
            if self.policy.phases:
                label = f"phase {self.master.phase}"
        events = self.master.events
        if len(events) != self._events_seen:
            for event in events[self._events_seen :]:
                labels = self._count(event)
                if self.policy.stop_after in labels:
                    label = self.policy.stop_after
                label = label or (labels[0] if labels else None)
            self._events_seen = len(events)
        if self.policy.at_ns == t_ns:
            label = label or f"instant {t_ns} ns"
        if self._next_due is not None and t_ns >= self._next_due:
            every = self.policy.every_ns
            assert every is not None
            label = label or f"time {t_ns / 1e9:g} s"
            self._next_due = (t_ns // every + 1) * every
        if label is not None and not self.failed:
            try:
                self.take(t_ns, label)
            except (TwinError, StateError) as exc:
                # a run never fails for a checkpoint: it goes on without (metadata says why)
                self.failed = f"at {t_ns / 1e9:g} s ({label}): {exc}"
                return None
            if label == self.policy.stop_after:
                return f"checkpoint {label} taken"
        return None

    def capture(self, t_ns: int, label: str) -> Checkpoint:
        """The checkpoint of the run as it is now (between two instants)."""
        components = {
            name: save_component(component, ctx, name)
            for name, (component, ctx) in self.components.items()
        }
        services = {}
        for decl in self.scenario.components:
            if decl.host == "service":
                services[decl.name] = self.bus.save_state(decl.name, timeout_s=30.0)
        data = {
            "format": FORMAT,
            "t_ns": int(t_ns),
            "label": label,
            "messages": self.recorder.message_count if self.recorder is not None else 0,
            "scenario_sha256": scenario_digest(self.scenario.text),
            "seed": int(self.scenario.seed),
            "master": save_master(self.master),
            "components": components,
            "services": services,
            "views": encode(self.views.save_state(), "views") if self.views is not None else None,
        }
        return Checkpoint(int(t_ns), label, data["messages"], data)

    def take(self, t_ns: int, label: str) -> Checkpoint:
        checkpoint = self.capture(t_ns, label)
        if self.recorder is not None:
            write_checkpoint(self.recorder, self.written, checkpoint)
            self.written += 1
        self.taken.append(checkpoint)
        return checkpoint

    def metadata(self) -> dict[str, str]:
        labels = [f"{c.t_ns}:{c.label}" for c in self.taken]
        out = {"count": str(self.written), "taken": "; ".join(labels)}
        if self.failed:
            out["failed"] = self.failed
        return out


def start_checkpoints(
    scenario: Any,
    policy: CheckpointPolicy | None,
    master: Any,
    components: Mapping[str, tuple[Any, Any]],
    bus: Any,
    views: Any,
    recorder: Any,
    start_ns: int,
) -> tuple[Checkpointer | None, str]:
    """The runner's checkpointer, hooked to the master's ``after_instant``; None and why when
    the run takes none (``checkpoints: false``, hardware, an FMU without state)."""
    policy = policy if policy is not None else CheckpointPolicy()
    if not policy.enabled:
        return None, "checkpoints: false"
    why = why_not_checkpointed(scenario, components)
    if why:
        return None, why
    checkpointer = Checkpointer(
        scenario, policy, master, components, bus, views, recorder, start_ns
    )
    master.after_instant = checkpointer.after_instant
    return checkpointer, ""


def index_metadata(checkpointer: Checkpointer | None, note: str) -> dict[str, str]:
    """The ``twin.checkpoints`` record: how many, their instants and labels, or why none."""
    index = checkpointer.metadata() if checkpointer is not None else {"count": "0"}
    if note:
        index["disabled"] = note
    return index


def write_restore_file(
    folder: Path, name: str, restore: Mapping[str, tuple[Any, frozenset[str]]]
) -> str:
    """The file a service host of a resumed run starts from (``ServiceSpec.restore_path``);
    "" for a service not restored."""
    if name not in restore:
        return ""
    saved, keep = restore[name]
    path = folder / f"{name}.restore.json"
    path.write_text(json.dumps({"host": saved, "keep": sorted(keep)}), encoding="utf-8")
    return str(path)


def why_not_checkpointed(scenario: Any, components: Mapping[str, tuple[Any, Any]]) -> str:
    """Why a run cannot store checkpoints ("" when it can)."""
    if scenario.realtime is not None:
        return "the run is in real time"
    for decl in scenario.components:
        if decl.origin.origin in ("hardware", "remote"):
            return f"{decl.name} is {decl.origin.origin}"
    for name, (component, _) in components.items():
        if getattr(component, "can_save_state", True) is False:
            return f"{name}'s FMU does not declare canGetAndSetFMUstate and canSerializeFMUstate"
        if not callable(getattr(component, "save_state", None)):
            return f"{name} ({type(component).__name__}) cannot save its state"
    return ""


def _last_instant(decl: Any, t_ns: int) -> int | None:
    if decl.offset_ns > t_ns:
        return None
    return decl.offset_ns + (t_ns - decl.offset_ns) // decl.period_ns * decl.period_ns


def _hold(signal: Any, stamp: int, value: np.ndarray) -> None:
    """Make ``value`` the signal's value at ``stamp`` (its newest, as the step that published
    it was the last before the fork)."""
    if signal.stamps and signal.stamps[-1] == stamp:
        signal.values[-1] = value
    elif not signal.stamps or signal.stamps[-1] < stamp:
        signal.stamps.append(stamp)
        signal.values.append(value)


@dataclass(frozen=True)
class Resume:
    """How a run starts from a checkpoint instead of from its initial state.

    Parameters
    ----------
    checkpoint : Checkpoint
        The state to start from; the run continues with the first instant after its ``t_ns``.
    parent : Path or None
        The recording the checkpoint came from: its channels and its first
        ``checkpoint.messages`` messages open the new recording, so the new run's file is a whole
        run. None: the new recording holds only what comes after.
    fresh : frozenset of str
        Components started anew at that instant (swapped in): built, initialized, not restored.
    keep : mapping of str to frozenset of str
        Per component, attributes it keeps as built (parameters changed with ``--set``).
    metadata : mapping of str to str
        Written as the new recording's ``twin.fork`` metadata.
    """

    checkpoint: Checkpoint
    parent: Path | None = None
    fresh: frozenset[str] = frozenset()
    keep: Mapping[str, frozenset[str]] = field(default_factory=dict)
    metadata: Mapping[str, str] = field(default_factory=dict)

    @property
    def start_ns(self) -> int:
        return self.checkpoint.t_ns + 1

    def steps_before(self, scenario: Any) -> int:
        """The steps the original run took up to the checkpoint (every component at every one
        of its instants up to ``t_ns``), for the resumed run's step count."""
        t = self.checkpoint.t_ns
        return sum(
            (t - d.offset_ns) // d.period_ns + 1 for d in scenario.components if d.offset_ns <= t
        )

    def check(self, scenario: Any) -> None:
        """CheckpointError unless the checkpoint holds every component this run restores."""
        # each section on its own: a component saved as a service (or the other way round) has
        # the other section's shape and is restored by the other host
        for section, host, saved in (
            ("components", "master", self.checkpoint.components),
            ("services", "service", self.checkpoint.services),
        ):
            names = {d.name for d in scenario.components if d.host == host}
            missing = sorted(names - set(saved) - self.fresh)
            extra = sorted(set(saved) - names)
            if missing or extra:
                raise CheckpointError(
                    f"the checkpoint ({self.checkpoint.label}) does not fit this scenario: "
                    f"{section} missing {', '.join(missing) or 'none'}; unknown "
                    f"{', '.join(extra) or 'none'}"
                )
        if self.checkpoint.t_ns >= scenario.duration_ns:
            raise CheckpointError(
                f"the checkpoint at {self.checkpoint.t_ns / 1e9:g} s lies past the scenario's "
                f"duration {scenario.duration_ns / 1e9:g} s"
            )

    def services_restore(self) -> dict[str, tuple[Any, frozenset[str]]]:
        """Per service to restore: its saved host and the attributes it keeps."""
        return {
            name: (saved, self.keep.get(name, frozenset()))
            for name, saved in self.checkpoint.services.items()
            if name not in self.fresh
        }

    def copy_prefix(self, recorder: Any) -> None:
        """Open ``recorder`` with the parent's channels and its first messages."""
        if self.parent is None:
            return
        recording = open_recording(self.parent)
        channels = {}
        # a recovered (truncated) recording's channels come from a scan, not its summary
        schemas = channel_schemas(recording).values()
        for topic, schema_name, encoding, data, message_encoding in schemas:
            channels[topic] = recorder.add_channel(
                topic, schema_name, data, message_encoding, schema_encoding=encoding
            )
        count = self.checkpoint.messages
        copied = 0
        if count:
            for topic, log_time, payload in recording.messages():
                recorder.write(channels[topic], log_time, payload)
                copied += 1
                if copied == count:
                    break
        if copied != count:
            raise CheckpointError(
                f"{self.parent}: the checkpoint follows message {count}, the recording holds "
                f"{copied}"
            )

    def apply(
        self, master: Any, components: Mapping[str, tuple[Any, Any]], views: Any, bus: Any = None
    ) -> int:
        """Restore the master, the in-master components and the views; return the instant to
        run from. Restored components are initialized first (an FMU is instantiated and
        initialized, then set to its saved state); their events from that are dropped. A fresh
        (swapped-in) component takes over: see :meth:`take_over`."""
        saved_components = self.checkpoint.components
        for name in master.scenario.order:
            if name not in components:
                continue
            component, ctx = components[name]
            if name in self.fresh:
                continue
            interface = master.nodes[name].decl.interface
            component.set_initial_inputs({p.name: p.initial_value() for p in interface.inputs})
            component.initialize(0)
            ctx.drain_events()
            restore_component(
                component, ctx, saved_components[name], name, self.keep.get(name, frozenset())
            )
        restore_master(master, self.checkpoint.data["master"], self.fresh)
        for name in master.scenario.order:
            if name in self.fresh:
                self.take_over(master, name, components.get(name), bus)
        saved_views = self.checkpoint.data.get("views")
        if views is not None and saved_views is not None:
            try:
                views.restore_state(decode(saved_views, "views"))
            except (StateError, ValueError, KeyError, TypeError) as exc:
                raise CheckpointError(f"views: cannot restore them: {exc}") from None
        return self.start_ns

    def take_over(self, master: Any, name: str, local: Any, bus: Any) -> None:
        """A swapped-in component takes its place as if it had been there: initialized and
        stepped once at its last instant at or before the fork, on the inputs it would have read
        then, its outputs replacing the recorded component's held ones (not recorded: up to the
        fork the recording is the parent's). So a component that was stateless or idle until
        the fork (a controller its gate had not enabled) continues as a run that had it from the
        start; its events of that step are dropped."""
        node = master.nodes[name]
        t_last = _last_instant(node.decl, self.checkpoint.t_ns)
        if t_last is None:
            if local is not None:
                component, ctx = local
                component.initialize(self.start_ns)
                ctx.drain_events()
            return
        if local is not None:
            component, ctx = local
            inputs = {p.name: p.initial_value() for p in node.decl.interface.inputs}
            for binding in node.bindings:
                inputs[binding.port] = binding.signal.at(t_last - binding.delay_ns)[1]
            component.set_initial_inputs(inputs)
            started = component.initialize(t_last) or {}
            ctx.phase = master.phase
            outputs = {**started, **(component.step(t_last, inputs) or {})}
            ctx.drain_events()
        else:
            # a fresh service host has none of the values published before the fork: hand it
            # what the master keeps of each input (what its next ticks may still ask for)
            expect = {}
            for binding in node.bindings:
                signal = binding.signal
                for kept_stamp, kept in zip(signal.stamps, signal.values, strict=True):
                    bus.publish(signal.component, signal.port, kept_stamp, kept)
                expect[binding.port] = signal.at(t_last - binding.delay_ns)[0]
            bus.tick(name, t_last, master.phase, expect)
            outputs, _ = bus.wait(name, t_last, 60.0)
        stamp = t_last + node.stamp_offset_ns
        for port_name, value in outputs.items():
            signal = node.outputs.get(port_name)
            if signal is not None:
                _hold(signal, stamp, as_port_value(signal.port, value, name))
