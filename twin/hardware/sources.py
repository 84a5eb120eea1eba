"""Where a component's samples come from: ``source:`` in a scenario.

- ``fmu``: an FMU stepped by the master (the default when the component names an ``fmu:``);
- ``class``: a Python component (the default with ``class:``), in the master, or behind the bus
  when declared under ``services:``;
- ``remote``: the same class served by ``twin serve`` in its own OS process, whatever
  ``--services`` says; the master watches it with a deadline and its liveliness token;
- ``hardware``: an adapter (a :class:`HardwareAdapter`) that talks to a device and publishes the
  simulated component's ports. The adapter is the simulated class's ``HARDWARE_ADAPTER`` or
  ``hardware: {adapter: package.module:Class}``; ``hardware: {emulate: true}`` starts the
  adapter's ``EMULATOR`` as a separate process for the adapter to talk to;
- ``replay``: the component's outputs come from a recording (``replay: {path: run.mcap}``), in
  lock-step: at each instant it publishes the recorded value of that instant.

A ``hardware:`` or ``replay:`` block implies its source, so a swap is one line of YAML
(``source: hardware`` for a class that names its adapter, or ``hardware: {adapter: ...}``, or
``replay: {path: run.mcap}``). Nothing else in the scenario changes: the declared
``class:``/``fmu:`` and ``parameters:`` keep their meaning (the adapter and the emulator get
the parameters; a replay checks its ports against the simulated interface). The runner records
each component's source in the ``twin.sources`` metadata record, so every recorded sample's
provenance follows from its topic.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from twin.core.component import Component, ComponentContext, Interface, load_class
from twin.core.errors import TwinError
from twin.core.messages import decode_value
from twin.recording.reader import open_recording

SOURCES = ("fmu", "class", "remote", "hardware", "replay")
HARDWARE_KEYS = ("adapter", "emulate", "settings")
REPLAY_KEYS = ("path", "topics")
SOURCES_METADATA = "twin.sources"
"""Metadata record: ``component -> source`` (``hardware: <adapter> on <device>``...)."""


@dataclass(frozen=True)
class SourceSpec:
    """A component's source, resolved and checked.

    ``adapter`` is the hardware adapter's class path; ``settings`` the device settings given to
    :meth:`HardwareAdapter.connect`; ``replay_path`` the recording and ``replay_topics`` the
    recorded topic of each output port.
    """

    origin: str
    adapter: str = ""
    emulate: bool = False
    settings: Mapping[str, Any] = field(default_factory=dict)
    replay_path: str = ""
    replay_topics: Mapping[str, str] = field(default_factory=dict)

    def describe(self, decl_source: str) -> str:
        if self.origin == "hardware":
            how = " (emulated)" if self.emulate else ""
            return f"hardware: {self.adapter}{how}"
        if self.origin == "replay":
            return f"replay: {self.replay_path}"
        return f"{self.origin}: {decl_source}"


class HardwareAdapter(Component):
    """Base of hardware adapters: a component whose step talks to a device.

    An adapter has the ports of the simulated component it replaces (at least those the scenario
    connects). The runner builds it like any component, then calls :meth:`connect` with the
    device settings before the first step, and :meth:`hold` when the run aborts (the device must
    stop acting). A lost device is reported by raising :class:`~twin.core.errors.RunAborted` (or any
    :class:`~twin.core.errors.TwinError`) from :meth:`step`: the master stops at once and steps
    nothing after it.

    ``EMULATOR`` names a ``package.module:function`` that runs the device emulator in its own
    process (:mod:`twin.hardware.emulation`). The settings given to :meth:`connect` are the
    scenario's ``hardware.settings``, what the emulator reported when ready (a serial port
    path...), and, when the run has a bus, ``run_id`` and ``bus_endpoint``.
    """

    EMULATOR: ClassVar[str | None] = None
    TRUTH_INPUTS: ClassVar[tuple[str, ...]] = ()
    """Inputs an emulator gets over the side channel (what the real device would sense)."""

    def connect(self, settings: Mapping[str, Any]) -> None:
        """Open the device; raise TwinError naming the device and what was expected."""

    def hold(self, reason: str) -> None:
        """Tell the device to stop acting and hold (called once when the run aborts)."""

    def device(self) -> str:
        """One line naming the device (for the recording's provenance)."""
        return type(self).__name__


def adapter_class(path: str) -> type[HardwareAdapter]:
    cls = load_class(path)
    if not issubclass(cls, HardwareAdapter):
        raise TwinError(f"'{path}' is not a twin.hardware.sources.HardwareAdapter subclass")
    return cls


def check_source(
    scenario_path: Path,
    name: str,
    spec: Mapping[str, Any],
    kind: str,
    cls: type[Component] | None,
    interface: Interface,
    problem: Callable[..., None],
    at: tuple[Any, ...],
) -> tuple[SourceSpec | None, Interface]:
    """Check a component's ``source:`` and its ``hardware:``/``replay:`` block.

    Returns the source (None after a problem) and the interface the scenario wires: the
    adapter's for ``hardware``, the simulated one otherwise. Problems go to ``problem(message,
    *at, key)`` so they carry the line of the offending key.
    """
    # A hardware: or replay: block alone says the source: the swap is one line of YAML.
    implied = "hardware" if "hardware" in spec else "replay" if "replay" in spec else kind
    origin = spec.get("source", implied)
    if origin not in SOURCES:
        problem(
            f"{name}.source: expected one of {', '.join(SOURCES)}, got {origin!r}", *at, "source"
        )
        return None, interface
    if (
        origin in ("fmu", "class", "remote")
        and origin != kind
        and not (origin == "remote" and kind == "class")
    ):
        needs = "'fmu:'" if origin == "fmu" else "'class:'"
        problem(f"{name}: source {origin} needs {needs}, got '{kind}:'", *at, "source")
        return None, interface
    for key, owner in (("hardware", "hardware"), ("replay", "replay")):
        if key in spec and origin != owner:
            problem(f"{name}.{key}: only for 'source: {owner}', got source {origin}", *at, key)
            return None, interface
    if origin == "hardware":
        return _check_hardware(name, spec, cls, interface, problem, at)
    if origin == "replay":
        return _check_replay(scenario_path, name, spec, interface, problem, at)
    return SourceSpec(origin), interface


def _check_hardware(
    name: str,
    spec: Mapping[str, Any],
    cls: type[Component] | None,
    interface: Interface,
    problem: Callable[..., None],
    at: tuple[Any, ...],
) -> tuple[SourceSpec | None, Interface]:
    block = spec.get("hardware", {}) or {}
    if not isinstance(block, dict):
        problem(f"{name}.hardware: expected a mapping with {', '.join(HARDWARE_KEYS)}", *at)
        return None, interface
    ok = True
    for key in block:
        if key not in HARDWARE_KEYS:
            problem(
                f"{name}.hardware: unknown key '{key}' (expected: {', '.join(HARDWARE_KEYS)})",
                *at,
                "hardware",
                key,
            )
            ok = False
    adapter = block.get("adapter") or getattr(cls, "HARDWARE_ADAPTER", None)
    if not adapter:
        problem(
            f"{name}: source hardware needs 'hardware: {{adapter: package.module:Class}}' "
            "(the simulated component names no HARDWARE_ADAPTER)",
            *at,
            "source",
        )
        return None, interface
    emulate = block.get("emulate", False)
    if not isinstance(emulate, bool):
        problem(
            f"{name}.hardware.emulate: expected true or false, got {emulate!r}", *at, "hardware"
        )
        ok = False
    settings = block.get("settings", {}) or {}
    if not isinstance(settings, dict):
        problem(f"{name}.hardware.settings: expected a mapping, got {settings!r}", *at, "hardware")
        ok = False
    try:
        adapter_cls = adapter_class(adapter)
    except TwinError as exc:
        problem(f"{name}.hardware.adapter: {exc}", *at, "hardware")
        return None, interface
    if emulate and not adapter_cls.EMULATOR:
        problem(f"{name}.hardware.emulate: {adapter} has no EMULATOR", *at, "hardware")
        ok = False
    adapted = adapter_cls.describe(dict(spec))
    for sim_ports, hw_ports, what in (
        (interface.inputs, adapted.inputs, "input"),
        (interface.outputs, adapted.outputs, "output"),
    ):
        for port in hw_ports:
            sim = next((p for p in sim_ports if p.name == port.name), None)
            if sim is not None and sim.fields != port.fields:
                problem(
                    f"{name}: adapter {what} '{port.name}' carries ({', '.join(port.fields)}), "
                    f"the simulated one ({', '.join(sim.fields)})",
                    *at,
                    "hardware",
                )
                ok = False
    if not ok:
        return None, interface
    # The adapter's interface, with the simulated parameters (they go to the adapter and the
    # emulator: the tracker's sensor kind and error model).
    wired = Interface(adapted.inputs, adapted.outputs, interface.parameters, 0, adapted.role)
    return SourceSpec("hardware", adapter, emulate, dict(settings)), wired


def _check_replay(
    scenario_path: Path,
    name: str,
    spec: Mapping[str, Any],
    interface: Interface,
    problem: Callable[..., None],
    at: tuple[Any, ...],
) -> tuple[SourceSpec | None, Interface]:
    block = spec.get("replay")
    if (
        not isinstance(block, dict)
        or not isinstance(block.get("path"), str)
        or "\x00" in block["path"]
    ):
        problem(f"{name}: source replay needs 'replay: {{path: run.mcap}}'", *at, "source")
        return None, interface
    for key in block:
        if key not in REPLAY_KEYS:
            problem(
                f"{name}.replay: unknown key '{key}' (expected: {', '.join(REPLAY_KEYS)})",
                *at,
                "replay",
                key,
            )
            return None, interface
    path = (scenario_path.parent / block["path"]).resolve()
    topics = {p.name: f"{name}/{p.name}" for p in interface.outputs}
    given = block.get("topics", {}) or {}
    if not isinstance(given, dict):
        problem(f"{name}.replay.topics: expected a mapping port: topic", *at, "replay", "topics")
        return None, interface
    for port, topic in given.items():
        if port not in topics:
            outputs = ", ".join(topics) or "none"
            problem(f"{name}.replay.topics: no output '{port}' (outputs: {outputs})", *at, "replay")
            return None, interface
        topics[port] = str(topic)
    try:
        recorded = set(open_recording(path).topics)
    except TwinError as exc:
        problem(f"{name}.replay.path: {exc}", *at, "replay", "path")
        return None, interface
    missing = [f"{p} ({t})" for p, t in topics.items() if t not in recorded]
    # An output the original never published (a 3DOF tracker's axis) replays its initial value.
    present = {p: t for p, t in topics.items() if t in recorded}
    if not present:
        problem(
            f"{name}.replay: {path.name} holds none of the topics {', '.join(missing)}",
            *at,
            "replay",
        )
        return None, interface
    return SourceSpec("replay", replay_path=str(path), replay_topics=present), interface


class ReplaySource(Component):
    """Publishes a component's recorded outputs in lock-step: at instant ``t`` the value the
    original published at ``t`` (plus its output delay), held until the next recorded one.

    Inputs: those of the replayed component, ignored. Outputs: the replayed component's. Rate:
    the replayed component's period. Parameters: none (built by the runner from the scenario's
    ``replay:`` block).
    """

    # the recorded tracks, read once: a checkpoint keeps only where the replay is
    STATIC = ("interface", "offset_ns", "first_step_ns", "tracks", "firsts")

    def __init__(
        self,
        name: str,
        period_ns: int,
        interface: Interface,
        source: SourceSpec,
        ctx: ComponentContext,
        offset_ns: int = 0,
    ):
        self.name = name
        self.period_ns = period_ns
        self.params = {}
        self.ctx = ctx
        self.interface = interface
        self.offset_ns = interface.output_delay_periods * period_ns
        self.first_step_ns = offset_ns
        ports = {p.name: p for p in interface.outputs}
        # per port: stamps, values and where each value lies in the file (the original's
        # publishing order within an instant, which the replay keeps)
        self.tracks: dict[str, tuple[list[int], list[np.ndarray], list[int]]] = {
            port: ([], [], []) for port in source.replay_topics
        }
        # The first message at each stamp (what initialize published) and how many share it.
        self.firsts: dict[str, tuple[int, np.ndarray, int]] = {}
        by_topic = {topic: port for port, topic in source.replay_topics.items()}
        for index, message in enumerate(open_recording(source.replay_path).messages(by_topic)):
            port = by_topic[message.topic]
            stamp, value = decode_value(ports[port], message.payload)
            stamps, values, indices = self.tracks[port]
            if port not in self.firsts:
                self.firsts[port] = (stamp, value, 1)
            elif self.firsts[port][0] == stamp:
                self.firsts[port] = (stamp, self.firsts[port][1], self.firsts[port][2] + 1)
            if stamps and stamp == stamps[-1]:
                values[-1] = value  # a republished instant: the master kept the last one
                indices[-1] = index
            else:
                stamps.append(stamp)
                values.append(value)
                indices.append(index)
        self._next = dict.fromkeys(self.tracks, 0)
        self.replayed = 0

    def _at(self, t_ns: int) -> dict[str, np.ndarray]:
        found: list[tuple[int, str, np.ndarray]] = []
        for port, (stamps, values, indices) in self.tracks.items():
            i = self._next[port]
            while i < len(stamps) and stamps[i] <= t_ns:
                i += 1
            self._next[port] = i
            if i > 0:
                found.append((indices[i - 1], port, values[i - 1]))
        return {port: value for _, port, value in sorted(found, key=lambda f: f[0])}

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        """What the original's initialize published: a message at the start instant that its
        first step did not publish (that step's stamp differs, or two messages share it)."""
        self._next = dict.fromkeys(self.tracks, 0)
        stepped_at_start = self.first_step_ns + self.offset_ns == start_ns
        out = {}
        for port, (stamp, value, count) in self.firsts.items():
            if stamp == start_ns and count > int(stepped_at_start):
                out[port] = value
        return out

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, np.ndarray]:
        out = self._at(t_ns + self.offset_ns)
        self.replayed += len(out)
        return out

    def metrics(self) -> dict[str, float]:
        return {"replayed_samples": float(self.replayed)}
