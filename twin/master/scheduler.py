"""The multi-rate master: exact instants, sample and hold, topological order, lock-step services.

Each component steps at ``offset + n * period``. A step at ``t`` reads, for each input, the latest
value its producer published at or before ``t - delay``; outputs are held until the next publish.
Within one instant components step in the scenario's topological order. An FMU's outputs after
``doStep(t, h)`` describe ``t + h`` and are stamped so.

Services live behind the bus: at their instants the master sends a tick naming, for each input,
the exact stamp to use, and waits (with a deadline) for the outputs stamped ``t`` and the ack.
Every published value and event is handed to the recorder in this schedule order, so two runs
with the same scenario and seed record the same messages in the same order.
"""

from __future__ import annotations

import heapq
import math
import time
from bisect import bisect_right
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from twin.core.component import ABORT_EVENT, ComponentContext, Event, PortSpec, as_port_value
from twin.core.errors import BusError, RunAborted, TwinError
from twin.core.messages import (
    EVENT_SCHEMA,
    PHASE_SCHEMA,
    encode_event,
    encode_json,
    port_schema,
    value_encoder,
)
from twin.scenario.model import ComponentDecl, Scenario

EVENTS_TOPIC = "events"
PHASE_TOPIC = "runner/phase"
_FLOAT64 = np.dtype(np.float64)


class Sink(Protocol):
    """Where the master sends what it records (the MCAP recorder, or a list in tests).

    A sink may also offer ``port_writer(channel_id, encode)``, returning a callable
    ``(stamp_ns, value)`` that records one port value (``encode(stamp_ns, value)`` is its
    payload): the master then calls it for every value of that channel, so that a sink that
    needs the numbers (the Foxglove view) does not decode the payload again, and the path per
    message is one call (:func:`port_writer`).
    """

    def add_channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> int: ...

    def write(self, channel_id: int, log_time_ns: int, payload: bytes) -> None: ...


PortWriter = Callable[[int, np.ndarray], None]
"""Records one value of a port: ``writer(stamp_ns, value)``."""


def port_writer(
    sink: Any, channel_id: int, encode: Callable[[int, np.ndarray], bytes]
) -> PortWriter:
    """The sink's own ``port_writer`` for a channel, or one made of ``sink.write``."""
    make = getattr(sink, "port_writer", None)
    if make is not None:
        return make(channel_id, encode)
    write = sink.write

    def record(stamp_ns: int, value: np.ndarray) -> None:
        write(channel_id, stamp_ns, encode(stamp_ns, value))

    return record


class Bus(Protocol):
    """The master's side of the lock-step bus (``twin.bus.lockstep.BusMaster``)."""

    def publish(self, component: str, port: PortSpec, stamp_ns: int, value: np.ndarray) -> None: ...

    def tick(self, name: str, t_ns: int, phase: str, expect: Mapping[str, int | None]) -> None: ...

    def wait(
        self, name: str, t_ns: int, deadline_s: float
    ) -> tuple[dict[str, np.ndarray], list[tuple[str, dict[str, Any]]]]: ...


@dataclass
class Signal:
    """The published history of one output: stamps (ns, increasing) and values.

    A signal no consumer reads (``history`` False: no connection, no phase condition) keeps its
    newest value only, so ``values[-1]`` is its latest; one that is read keeps what its
    consumers may still ask for (``keep_ns``), pruned so that long runs stay bounded.
    """

    component: str
    port: PortSpec
    channel: int = -1
    to_bus: bool = False
    stamps: list[int] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)
    keep_ns: int = 0
    history: bool = False

    def __post_init__(self) -> None:
        # what as_port_value passes through unchanged (the master checks this inline)
        self.shape = (len(self.port.fields),)
        # records a value (port_writer, set when there is a sink)
        self.record: PortWriter | None = None

    def at(self, t_ns: int) -> tuple[int | None, np.ndarray]:
        """The value published at or before ``t_ns`` and its stamp (None: the port's initial)."""
        stamps = self.stamps
        if stamps and stamps[-1] <= t_ns:  # the newest value, the common case
            return stamps[-1], self.values[-1]
        i = bisect_right(stamps, t_ns) - 1
        if i < 0:
            return None, self.port.initial_value()
        return self.stamps[i], self.values[i]

    def value_at(self, t_ns: int) -> np.ndarray:
        """``at(t_ns)[1]``: the value alone."""
        stamps = self.stamps
        if stamps and stamps[-1] <= t_ns:
            return self.values[-1]
        i = bisect_right(stamps, t_ns) - 1
        if i < 0:
            return self.port.initial_value()
        return self.values[i]

    def append(self, stamp_ns: int, value: np.ndarray) -> None:
        stamps = self.stamps
        if not stamps:
            stamps.append(stamp_ns)
            self.values.append(value)
            return
        last = stamps[-1]
        if stamp_ns <= last:
            # A producer republished at an earlier or equal stamp: keep history increasing.
            if stamp_ns == last:
                self.values[-1] = value
                return
            raise RunAborted(
                f"{self.component}.{self.port.name}: stamp {stamp_ns} ns is before "
                f"the previous {last} ns"
            )
        if not self.history:
            stamps[0] = stamp_ns
            self.values[0] = value
            return
        stamps.append(stamp_ns)
        self.values.append(value)
        if len(stamps) > 64:
            self._prune(stamp_ns)

    def _prune(self, now_ns: int) -> None:
        # Keep the newest value at or before the oldest instant any consumer may still ask for.
        i = bisect_right(self.stamps, now_ns - self.keep_ns) - 2
        if i > 0:
            del self.stamps[:i]
            del self.values[:i]


@dataclass
class Binding:
    """One input of a node: which signal feeds it, with what delay."""

    port: str
    signal: Signal
    delay_ns: int


class Node:
    """A schedulable unit: a local component or a remote service."""

    def __init__(self, decl: ComponentDecl, index: int):
        self.decl = decl
        self.name = decl.name
        self.index = index
        self.bindings: list[Binding] = []
        self.outputs: dict[str, Signal] = {}
        self.stamp_offset_ns = decl.interface.output_delay_periods * decl.period_ns
        self.period_ns = decl.period_ns
        self.offset_ns = decl.offset_ns
        self.count = 0  # the instant n of offset + n * period it steps next (Master.run)
        # (input port, signal, delay) of each binding, for the step loop
        self.reads: tuple[tuple[str, Signal, int], ...] = ()


class LocalNode(Node):
    def __init__(self, decl: ComponentDecl, index: int, component: Any, ctx: ComponentContext):
        super().__init__(decl, index)
        self.component = component
        self.ctx = ctx
        self._inputs: dict[str, np.ndarray] = {}
        # A component with ``step_flat`` (FmuComponent) returns all outputs as one vector: the
        # master slices out the signals that are read (``flat_read``: their history, and the
        # bus for those a service reads) and the values it records (``flat_recorded``, every
        # output when there is a sink), and holds the vector for the signals nobody reads
        # (``flat_held``), filled in when the run ends.
        self.step_flat: Callable[[int, Mapping[str, np.ndarray]], np.ndarray] | None = None
        self.flat_plan: tuple[tuple[Signal, slice], ...] = ()  # every output, in order
        self.flat_read: tuple[tuple[Signal, slice], ...] = ()
        self.flat_recorded: tuple[tuple[PortWriter, slice], ...] = ()
        self.flat_held: tuple[tuple[Signal, slice], ...] = ()
        self.flat_stamp: int | None = None  # the stamp of the last flat publish
        self.held: tuple[int, np.ndarray] | None = None  # not yet filled into flat_held


class RemoteNode(Node):
    pass


def _check_finite(owner: str, stamp_ns: int, values: list[tuple[PortSpec, np.ndarray]]) -> None:
    """Abort the run at the first non-finite value, before anyone reads or records it (a sum
    that overflowed to infinity from finite values is no reason). NaN passes on a port that
    declares it its "not known" (``PortSpec.nan_means_unknown``); an infinity never does."""
    for port, value in values:
        if value.dtype == object:  # a port with string fields: its numbers
            kinds = port.field_kinds
            bad = np.array(
                [i for i, x in enumerate(value) if kinds[i] != "string" and not math.isfinite(x)],
                dtype=int,
            )
        else:
            bad = np.flatnonzero(np.isinf(value) if port.nan_means_unknown else ~np.isfinite(value))
        if bad.size:
            field = port.fields[int(bad[0])] if bad[0] < len(port.fields) else str(bad[0])
            raise RunAborted(
                f"{owner}.{port.name}: non-finite output {field} = {value[bad[0]]} at "
                f"t = {stamp_ns / 1e9:.6g} s; it reaches no consumer and is not recorded"
            )


@dataclass(frozen=True)
class Outcome:
    """How the master's loop ended."""

    status: str  # "completed" or "aborted"
    reason: str
    end_ns: int
    events: tuple[Event, ...]
    steps: int
    ended_perf_s: float = 0.0  # time.perf_counter() when the loop ended (fault-detection figures)


class Master:
    """Runs a scenario's nodes over ``[start, duration)`` in exact, deterministic order.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario (its ``order`` is the in-instant topological order).
    components : mapping
        ``name -> (component, ctx)`` for every component hosted in this process.
    bus : Bus or None
        Needed when the scenario has services.
    sink : Sink or None
        Receives every published value, event and phase change.
    deadline_s : float
        How long to wait for a service's reply at one instant (sim mode: a miss aborts).
    pacer : twin.hardware.realtime.Pacer or None
        Real-time mode: paces each instant to the wall clock and accounts each step's deadline.
    """

    def __init__(
        self,
        scenario: Scenario,
        components: Mapping[str, tuple[Any, ComponentContext]],
        bus: Bus | None = None,
        sink: Sink | None = None,
        deadline_s: float | None = None,
        pacer: Any = None,
    ):
        self.scenario = scenario
        self.pacer = pacer  # twin.hardware.realtime.Pacer in real-time mode, else None
        self.bus = bus
        self.sink = sink
        self.deadline_s = deadline_s if deadline_s is not None else scenario.deadline_ns / 1e9
        self.events: list[Event] = []
        self.phase_index = 0
        self.now_ns = 0  # the instant being stepped (where an interrupt stopped the run)
        # called after each instant that does not end the run (a checkpointer,
        # twin.runner.checkpoints); a reason it returns ends the run there as completed
        self.after_instant: Callable[[int], str | None] | None = None
        self.nodes: dict[str, Node] = {}
        order = {name: i for i, name in enumerate(scenario.order)}
        for decl in scenario.components:
            if decl.host == "service":
                self.nodes[decl.name] = RemoteNode(decl, order[decl.name])
            else:
                component, ctx = components[decl.name]
                self.nodes[decl.name] = LocalNode(decl, order[decl.name], component, ctx)
        if any(isinstance(n, RemoteNode) for n in self.nodes.values()) and bus is None:
            raise ValueError("the scenario has services but no bus was given")
        self._wire()
        self._event_channel = self._phase_channel = -1
        if sink is not None:
            for node in self.nodes.values():
                for signal in node.outputs.values():
                    signal.channel = sink.add_channel(
                        f"{signal.component}/{signal.port.name}",
                        f"twin.{signal.port.msg_type}",
                        port_schema(signal.port),
                    )
                    signal.record = port_writer(sink, signal.channel, value_encoder(signal.port))
            self._event_channel = sink.add_channel(EVENTS_TOPIC, "twin.Event", EVENT_SCHEMA)
            self._phase_channel = sink.add_channel(PHASE_TOPIC, "twin.Phase", PHASE_SCHEMA)
        for node in self.nodes.values():
            if isinstance(node, LocalNode):
                self._plan_flat(node)

    @property
    def phase(self) -> str:
        phases = self.scenario.phases
        return phases[min(self.phase_index, len(phases) - 1)].name

    def _wire(self) -> None:
        for node in self.nodes.values():
            for port in node.decl.interface.outputs:
                node.outputs[port.name] = Signal(node.name, port)
        for node in self.nodes.values():
            if isinstance(node, LocalNode):
                # An unconnected input reads its port's initial value for the whole run.
                node._inputs = {p.name: p.initial_value() for p in node.decl.interface.inputs}
        for conn in self.scenario.connections:
            signal = self.nodes[conn.src].outputs[conn.src_port]
            consumer = self.nodes[conn.dst]
            consumer.bindings.append(Binding(conn.dst_port, signal, conn.delay_ns))
            producer = self.nodes[conn.src]
            # The oldest value a consumer may still ask for: its next instant minus the delay,
            # measured from a stamp that may lead the producer's instant by one period (FMUs).
            needed = conn.delay_ns + consumer.decl.period_ns + producer.stamp_offset_ns
            signal.keep_ns = max(signal.keep_ns, needed)
            signal.history = True
            if isinstance(consumer, RemoteNode):
                signal.to_bus = True
        for node in self.nodes.values():
            node.reads = tuple((b.port, b.signal, b.delay_ns) for b in node.bindings)
        for phase in self.scenario.phases:
            if phase.until_signal is not None:
                # read at each instant, possibly before the producer's newest stamp (FMUs)
                condition = phase.until_signal
                producer = self.nodes[condition.component]
                signal = producer.outputs[condition.port]
                signal.keep_ns = max(signal.keep_ns, producer.stamp_offset_ns)
                signal.history = True

    def _plan_flat(self, node: LocalNode) -> None:
        step_flat = getattr(node.component, "step_flat", None)
        slices = getattr(node.component, "output_slices", None)
        if step_flat is None or slices is None:
            return
        plan: list[tuple[Signal, slice]] = []
        for name, s in slices:
            signal = node.outputs.get(name)
            if signal is None:
                return  # the vector is not the interface's outputs: the generic path says so
            plan.append((signal, s))
        if len(plan) != len(node.outputs):
            return
        # the sink records every output; signals nobody reads need only their newest value
        node.step_flat = step_flat
        node.flat_plan = tuple(plan)
        node.flat_read = tuple((sig, s) for sig, s in plan if sig.history)
        node.flat_recorded = tuple((sig.record, s) for sig, s in plan if sig.record is not None)
        node.flat_held = tuple((sig, s) for sig, s in plan if not sig.history)

    def _fill_held(self, node: LocalNode) -> None:
        """Give the signals nobody reads their newest value (``values[-1]``)."""
        if node.held is not None:
            stamp_ns, values = node.held
            node.held = None
            for signal, s in node.flat_held:
                signal.append(stamp_ns, values[s])

    def _fill_all_held(self) -> None:
        for node in self.nodes.values():
            if isinstance(node, LocalNode):
                self._fill_held(node)

    def _publish_flat(self, node: LocalNode, stamp_ns: int, values: np.ndarray) -> None:
        """:meth:`_publish` for a :attr:`LocalNode.step_flat` vector, in the same order."""
        if not math.isfinite(sum(values.tolist())):  # NaN and inf survive a sum
            _check_finite(node.name, stamp_ns, [(sig.port, values[s]) for sig, s in node.flat_plan])
        last = node.flat_stamp
        if last is not None and stamp_ns <= last:
            # not increasing: the generic path raises or replaces, signal by signal
            self._publish(node, stamp_ns, {sig.port.name: values[s] for sig, s in node.flat_plan})
            return
        node.flat_stamp = stamp_ns
        bus = self.bus
        for signal, s in node.flat_read:
            value = values[s]
            signal.append(stamp_ns, value)
            if signal.to_bus and bus is not None:
                bus.publish(node.name, signal.port, stamp_ns, value)
        # recorded in the ports' order, as the generic path records them
        for record, s in node.flat_recorded:
            record(stamp_ns, values[s])
        if node.flat_held:
            node.held = (stamp_ns, values)

    def _publish(self, node: Node, stamp_ns: int, outputs: Mapping[str, Any]) -> None:
        signals = node.outputs
        bus = None
        if isinstance(node, LocalNode):
            bus = self.bus
            if node.step_flat is not None:
                self._fill_held(node)  # before any newer value of the same signals
                if outputs:
                    node.flat_stamp = stamp_ns
        for port_name, raw in outputs.items():
            signal = signals.get(port_name)
            if signal is None:
                raise RunAborted(f"{node.name} returned unknown output '{port_name}'")
            # as_port_value's own pass-through test, inline: what FMUs return passes as is
            if type(raw) is np.ndarray and raw.dtype == _FLOAT64 and raw.shape == signal.shape:
                value = raw
            else:
                value = as_port_value(signal.port, raw, node.name)
            if value.dtype == object or not math.isfinite(sum(value.tolist())):
                _check_finite(node.name, stamp_ns, [(signal.port, value)])
            signal.append(stamp_ns, value)
            if signal.record is not None:
                signal.record(stamp_ns, value)
            if signal.to_bus and bus is not None:
                bus.publish(node.name, signal.port, stamp_ns, value)

    def _enter_phase(self, t_ns: int, reason: str) -> None:
        if self.sink is not None:
            payload = encode_json({"stamp_ns": t_ns, "phase": self.phase, "reason": reason})
            self.sink.write(self._phase_channel, t_ns, payload)
        for node in self.nodes.values():
            if isinstance(node, LocalNode):
                node.ctx.phase = self.phase

    def _handle_events(
        self, node: Node, t_ns: int, raised: list[tuple[str, dict[str, Any]]]
    ) -> str | None:
        """Record events; return a reason when the run should stop after this instant."""
        stop: str | None = None
        for name, data in raised:
            event = Event(t_ns, node.name, name, data)
            self.events.append(event)
            if self.sink is not None:
                self.sink.write(self._event_channel, t_ns, encode_event(event))
            if name == ABORT_EVENT:
                raise RunAborted(f"{node.name}: {data.get('reason', 'aborted')}")
            phases = self.scenario.phases
            current = phases[self.phase_index] if self.phase_index < len(phases) else None
            if current is not None and current.until == (node.name, name):
                stop = self._advance_phase(t_ns, f"{node.name}.{name}") or stop
        return stop

    def _advance_phase(self, t_ns: int, reason: str) -> str | None:
        """Leave the current phase; return a stop reason when it was the last one."""
        self.phase_index += 1
        if self.phase_index >= len(self.scenario.phases):
            return reason
        self._enter_phase(t_ns, reason)
        return None

    def _check_signal_phase(self, t_ns: int) -> str | None:
        phases = self.scenario.phases
        if self.phase_index >= len(phases):
            return None
        condition = phases[self.phase_index].until_signal
        if condition is None:
            return None
        signal = self.nodes[condition.component].outputs[condition.port]
        if not condition.holds(float(signal.at(t_ns)[1][0])):
            return None
        return self._advance_phase(t_ns, condition.text)

    def initialize(self, start_ns: int = 0) -> None:
        """Initialize local components in step order, each told what its producers start at,
        and publish the initial outputs they report."""
        self._enter_phase(start_ns, "start")
        for name in self.scenario.order:
            node = self.nodes[name]
            if isinstance(node, LocalNode):
                initial_inputs = dict(node._inputs)
                for b in node.bindings:
                    initial_inputs[b.port] = b.signal.at(start_ns - b.delay_ns)[1]
                node.component.set_initial_inputs(initial_inputs)
                initial = node.component.initialize(start_ns) or {}
                self._publish(node, start_ns, initial)
                self._handle_events(node, start_ns, node.ctx.drain_events())

    def _step_local(self, node: LocalNode, t_ns: int) -> list[tuple[str, dict[str, Any]]]:
        inputs = node._inputs
        for port, signal, delay_ns in node.reads:
            inputs[port] = signal.value_at(t_ns - delay_ns)
        step_flat = node.step_flat
        try:
            if step_flat is not None:
                values = step_flat(t_ns, inputs)
            else:
                outputs = node.component.step(t_ns, inputs)
        except RunAborted:
            raise
        except TwinError as exc:
            raise RunAborted(f"{node.name} failed at t={t_ns / 1e9:.3f} s: {exc}") from exc
        if step_flat is not None:
            self._publish_flat(node, t_ns + node.stamp_offset_ns, values)
        else:
            self._publish(node, t_ns + node.stamp_offset_ns, outputs or {})
        return node.ctx.drain_events()

    def _joins(self, group: list[Node], name: str) -> bool:
        """Whether service ``name``, next at this instant, may be ticked before ``group``'s
        replies are in: it reads no output of the group at this instant, and no member before it
        ends the current phase (its tick carries the phase)."""
        node = self.nodes[name]
        if not isinstance(node, RemoteNode):
            return False
        members = {n.name for n in group}
        if any(b.signal.component in members and b.delay_ns == 0 for b in node.bindings):
            return False
        phases = self.scenario.phases
        current = phases[self.phase_index] if self.phase_index < len(phases) else None
        return current is None or current.until is None or current.until[0] not in members

    def _tick_remote(self, group: list[Node], t_ns: int) -> None:
        """Tick every service of ``group`` (independent at ``t_ns``) before waiting for any, so
        they step in parallel; :meth:`_collect_remote` then takes each reply in schedule order,
        and the recording keeps that order. (Should a service abort, those ticked after it in
        the group have stepped at that instant, though their replies are not recorded.)"""
        assert self.bus is not None
        try:
            for node in group:
                expect = {b.port: b.signal.at(t_ns - b.delay_ns)[0] for b in node.bindings}
                self.bus.tick(node.name, t_ns, self.phase, expect)
        except BusError as exc:
            raise RunAborted(str(exc)) from exc

    def _collect_remote(self, node: Node, t_ns: int) -> list[tuple[str, dict[str, Any]]]:
        assert self.bus is not None
        try:
            outputs, events = self.bus.wait(node.name, t_ns, self.deadline_s)
        except BusError as exc:
            raise RunAborted(str(exc)) from exc
        self._publish(node, t_ns, outputs)
        return events

    def run(
        self,
        start_ns: int = 0,
        progress: Callable[[int], None] | None = None,
        progress_every_ns: int = 100_000_000,
        end_ns: int | None = None,
    ) -> Outcome:
        """Step every node until ``end_ns`` (default: the duration after ``start_ns``), the last
        phase's event, or an abort. A run resumed from a checkpoint starts at its first instant
        after the checkpoint's (``twin.runner.checkpoints``)."""
        end_ns = start_ns + self.scenario.duration_ns if end_ns is None else end_ns
        heap: list[tuple[int, int, str]] = []
        for node in self.nodes.values():
            first = node.offset_ns
            n = 0
            while first + n * node.period_ns < start_ns:
                n += 1
            node.count = n
            heapq.heappush(heap, (first + n * node.period_ns, node.index, node.name))
        nodes = self.nodes
        heappop, heappush = heapq.heappop, heapq.heappush
        steps = 0
        next_progress = start_ns
        t_ns = start_ns
        pacer = self.pacer
        try:
            while heap and heap[0][0] < end_ns:
                t_ns = self.now_ns = heap[0][0]
                stop: str | None = None
                if pacer is not None:  # real-time mode (twin.hardware.realtime)
                    pacer.wait_until(t_ns)
                while heap and heap[0][0] == t_ns:
                    node = nodes[heappop(heap)[2]]
                    if isinstance(node, LocalNode):
                        group: tuple[Node, ...] | list[Node] = (node,)
                    else:
                        group = [node]
                        while heap and heap[0][0] == t_ns and self._joins(group, heap[0][2]):
                            group.append(nodes[heappop(heap)[2]])
                        self._tick_remote(group, t_ns)
                    for node in group:
                        if isinstance(node, LocalNode):
                            raised = self._step_local(node, t_ns)
                        else:
                            raised = self._collect_remote(node, t_ns)
                        if pacer is not None:
                            pacer.stepped(node.name, t_ns)
                        steps += 1
                        if raised:
                            stop = self._handle_events(node, t_ns, raised) or stop
                        node.count += 1
                        nxt = node.offset_ns + node.count * node.period_ns
                        heappush(heap, (nxt, node.index, node.name))
                stop = self._check_signal_phase(t_ns) or stop
                if progress is not None and t_ns >= next_progress:
                    progress(t_ns)
                    next_progress = t_ns + progress_every_ns
                if stop is not None:
                    return self._outcome("completed", stop, t_ns, steps)
                if self.after_instant is not None:
                    stop = self.after_instant(t_ns)
                    if stop is not None:
                        return self._outcome("completed", stop, t_ns, steps)
        except RunAborted as exc:
            ended = time.perf_counter()
            self._record_abort(t_ns, exc.reason)
            return Outcome("aborted", exc.reason, t_ns, tuple(self.events), steps, ended)
        finally:
            self._fill_all_held()
        reason = f"duration {self.scenario.duration_ns / 1e9:g} s reached"
        return self._outcome("completed", reason, end_ns, steps)

    def _outcome(self, status: str, reason: str, end_ns: int, steps: int) -> Outcome:
        return Outcome(status, reason, end_ns, tuple(self.events), steps, time.perf_counter())

    def interrupted(self, reason: str) -> Outcome:
        """Record an abort at the current instant (Ctrl-C) and return its outcome."""
        self._fill_all_held()
        self._record_abort(self.now_ns, reason)
        return Outcome("aborted", reason, self.now_ns, tuple(self.events), 0, time.perf_counter())

    def _record_abort(self, t_ns: int, reason: str) -> None:
        event = Event(t_ns, "master", ABORT_EVENT, {"reason": reason})
        self.events.append(event)
        if self.sink is not None:
            self.sink.write(self._event_channel, t_ns, encode_event(event))
