"""Services: a component stepped behind the bus, in a thread or in its own process.

A :class:`ServiceHost` builds the component from a :class:`ServiceSpec`, connects to the master's
endpoint and runs its own loop. Zenoh callbacks only queue what arrives; the loop decodes, keeps
each input's values by stamp, and steps a tick once every input carries the exact stamp the
master expects for it (the barrier that keeps a chain of services inside one instant correct).
The protocol and keys are described in :mod:`twin.bus.lockstep`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import queue
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import zenoh

from twin.bus.lockstep import (
    MASTER,
    Inbox,
    ack_key,
    alive_key,
    check_name,
    declare_json_publisher,
    declare_value_publisher,
    enqueue,
    open_session,
    sim_time,
    source_key,
    tick_key,
)
from twin.bus.safety import MessageGuard
from twin.bus.security import BusSecurity
from twin.core.component import ComponentContext, Interface, PortSpec, as_port_value, load_class
from twin.core.errors import BusError, PortError
from twin.core.messages import encode_json, encode_value

STARTUP_TIMEOUT_S = 10.0
"""How long a service waits to see the master's liveliness token before giving up."""


@dataclass(frozen=True)
class ServiceSpec:
    """Everything a service host needs; JSON-serializable (``twin serve --spec-json``).

    Parameters
    ----------
    run_id : str
        The run's key chunk (``twin/<run_id>/...``).
    endpoint : str
        The master's endpoint (``tcp/127.0.0.1:<port>``).
    name : str
        The service's component name: its keys, its RNG stream.
    class_path : str
        ``package.module:Class`` of a :class:`~twin.core.component.Component` subclass.
    params : dict
        Parameters given to the component, as in the scenario.
    period_ns : int
        The component's period, ns.
    seed : int
        The scenario seed.
    inputs : dict of str to str
        For each connected input port, the zenoh key of its source. Unconnected inputs hold their
        initial value.
    """

    run_id: str
    endpoint: str
    name: str
    class_path: str
    params: dict[str, Any] = field(default_factory=dict)
    period_ns: int = 0
    seed: int = 0
    inputs: dict[str, str] = field(default_factory=dict)
    security: dict[str, Any] = field(default_factory=dict)
    """A :class:`twin.bus.security.BusSecurity` as a mapping (paths and user, no password)."""

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ServiceSpec:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise BusError(f"service spec: expected JSON, got {text[:60]!r} ({exc})") from None
        return cls.from_mapping(data)

    @classmethod
    def from_mapping(cls, data: Any) -> ServiceSpec:
        names = [f.name for f in dataclasses.fields(cls)]
        if not isinstance(data, Mapping):
            raise BusError(
                f"service spec: expected an object with {', '.join(names)}, got {data!r}"
            )
        unknown = sorted(set(data) - set(names))
        missing = [n for n in ("run_id", "endpoint", "name", "class_path") if n not in data]
        if unknown or missing:
            raise BusError(
                f"service spec: expected keys {', '.join(names)}; "
                f"missing: {', '.join(missing) or 'none'}; unknown: {', '.join(unknown) or 'none'}"
            )
        spec = cls(**data)
        for name, kind in (("params", dict), ("inputs", dict), ("period_ns", int), ("seed", int)):
            if not isinstance(getattr(spec, name), kind):
                raise BusError(
                    f"service spec: expected {name} to be {kind.__name__}, "
                    f"got {getattr(spec, name)!r}"
                )
        return spec


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class _Stop(Exception):
    """The master asked this service to stop."""


class ServiceHost:
    """Runs one component behind the bus until the master stops it or disappears."""

    def __init__(self, spec: ServiceSpec, startup_timeout_s: float = STARTUP_TIMEOUT_S):
        self.spec = spec
        self.startup_timeout_s = startup_timeout_s
        check_name("run id", spec.run_id)
        check_name("service name", spec.name)
        cls = load_class(spec.class_path)
        self.interface = cls.describe({"class": spec.class_path, "parameters": dict(spec.params)})
        known = {p.name for p in self.interface.inputs}
        unknown = sorted(set(spec.inputs) - known)
        if unknown:
            inputs = ", ".join(sorted(known)) or "none"
            raise BusError(
                f"service '{spec.name}': {spec.class_path} has no input "
                f"{', '.join(repr(u) for u in unknown)} (inputs: {inputs})"
            )
        self.ctx = ComponentContext(spec.name, spec.seed)
        try:
            self.component = cls(spec.name, spec.period_ns, dict(spec.params), self.ctx)
        except Exception as exc:
            raise BusError(
                f"service '{spec.name}': cannot build {spec.class_path}: {_one_line(exc)}"
            ) from None
        self._values: dict[str, dict[int, np.ndarray]] = {name: {} for name in spec.inputs}
        self._ports_of_key: dict[str, list[PortSpec]] = {}
        for input_name, key in spec.inputs.items():
            port = self.interface.input(input_name)
            assert port is not None
            self._ports_of_key.setdefault(key, []).append(port)
        self._held = {p.name: p.initial_value() for p in self.interface.outputs}
        self._pending: deque[dict[str, Any]] = deque()
        self._initialized = False
        self._terminated = False
        self._master_seen = False
        self.guard = MessageGuard()  # malformed, out-of-schema, NaN inputs: dropped, counted

    def run(self) -> None:
        """Serve ticks until a stop message; BusError if the master vanishes or never appears."""
        spec = self.spec
        inbox: Inbox = queue.SimpleQueue()
        security = None
        if spec.security:
            security = BusSecurity.from_mapping(spec.security)
        session, _ = open_session(listen=False, connect=[spec.endpoint], security=security)
        declared: list[Any] = []
        try:
            liveliness = session.liveliness()
            declared.append(
                liveliness.declare_subscriber(
                    alive_key(spec.run_id, MASTER), enqueue(inbox, "@alive"), history=True
                )
            )
            declared.append(
                session.declare_subscriber(
                    tick_key(spec.run_id, spec.name), enqueue(inbox, "@tick")
                )
            )
            for key in self._ports_of_key:
                declared.append(session.declare_subscriber(key, enqueue(inbox, "input")))
            self._outputs = {
                p.name: declare_value_publisher(
                    session, source_key(spec.run_id, spec.name, p.name), p
                )
                for p in self.interface.outputs
            }
            self._ack = declare_json_publisher(session, ack_key(spec.run_id, spec.name))
            declared += [*self._outputs.values(), self._ack]
            # The token goes last: once the master sees it, every subscription above is known.
            declared.append(liveliness.declare_token(alive_key(spec.run_id, spec.name)))
            self._loop(inbox)
        finally:
            self._terminate()
            for entity in reversed(declared):
                with contextlib.suppress(zenoh.ZError):
                    entity.undeclare()
            session.close()

    def _loop(self, inbox: Inbox) -> None:
        started = time.monotonic()
        while True:
            try:
                item = inbox.get(timeout=0.5)
            except queue.Empty:
                if not self._master_seen and time.monotonic() - started > self.startup_timeout_s:
                    raise BusError(
                        f"service '{self.spec.name}': no master on {self.spec.endpoint} for run "
                        f"'{self.spec.run_id}' within {self.startup_timeout_s:g} s"
                    ) from None
                continue
            try:
                self._handle(item)
                with contextlib.suppress(queue.Empty):
                    while True:
                        self._handle(inbox.get_nowait())
                while self._pending and self._ready(self._pending[0]):
                    self._step(self._pending.popleft())
            except _Stop:
                self._stop()
                return

    def _handle(self, item: tuple[str, str, zenoh.SampleKind, bytes]) -> None:
        tag, key, kind, payload = item
        if tag == "@alive":
            if kind == zenoh.SampleKind.PUT:
                self._master_seen = True
                return
            raise BusError(
                f"service '{self.spec.name}': the master's liveliness token dropped; exiting"
            )
        if tag == "@tick":
            message = self.guard.decode(key, payload)
            if message is not None and message.get("stop") is True:
                raise _Stop
            if message is not None and _valid_tick(message):
                self._pending.append(message)
            elif message is not None:
                self.guard.reject(key, "out of schema")
            return
        ports = self._ports_of_key[key]
        checked = self.guard.value(key, ports[0].fields, payload)  # one source: one schema
        if checked is not None:
            for port in ports:
                self._values[port.name][checked[0]] = checked[1]

    def _ready(self, tick: Mapping[str, Any]) -> bool:
        """True once every expected stamp has arrived (an unknown input counts as ready: the
        step reports it)."""
        for name, stamp in (tick.get("expect") or {}).items():
            values = self._values.get(name)
            if stamp is not None and values is not None and int(stamp) not in values:
                return False
        return True

    def _step(self, tick: Mapping[str, Any]) -> None:
        t_ns = int(tick["t_ns"])
        try:
            inputs = self._inputs_for(tick)
            held = dict(self._held)
            if not self._initialized:
                self._initialized = True
                for name, start_value in self.component.initialize(t_ns).items():
                    held[name] = self._output_value(name, start_value)
            self.ctx.phase = str(tick.get("phase", ""))
            for name, value in (self.component.step(t_ns, inputs) or {}).items():
                held[name] = self._output_value(name, value)
            events = [[name, data] for name, data in self.ctx.drain_events()]
            ack = encode_json({"t_ns": t_ns, "events": events, "error": None})
        except Exception as exc:
            error = f"{_one_line(exc)} (in {self.spec.class_path}.step)"
            self._ack.put(encode_json({"t_ns": t_ns, "events": [], "error": error}))
            return
        self._held = held
        for port in self.interface.outputs:
            self._outputs[port.name].put(encode_value(port, t_ns, held[port.name]))
        self._ack.put(ack)

    def _inputs_for(self, tick: Mapping[str, Any]) -> dict[str, np.ndarray]:
        t_ns, expect = int(tick["t_ns"]), tick.get("expect") or {}
        return select_inputs(self.spec.name, self.interface, self._values, t_ns, expect)

    def _output_value(self, name: str, value: Any) -> np.ndarray:
        port = self.interface.output(name)
        if port is None:
            outputs = ", ".join(p.name for p in self.interface.outputs) or "none"
            raise PortError(f"{self.spec.name} has no output '{name}' (outputs: {outputs})")
        return as_port_value(port, value, self.spec.name)

    def _stop(self) -> None:
        metrics: dict[str, float] = {}
        error = None
        try:
            self._terminate()
            metrics = {str(k): float(v) for k, v in self.component.metrics().items()}
            metrics.update(self.guard.metrics())
        except Exception as exc:
            error = _one_line(exc)
        self._ack.put(
            encode_json({"t_ns": None, "stopped": True, "metrics": metrics, "error": error})
        )

    def _terminate(self) -> None:
        if not self._terminated:
            self._terminated = True
            self.component.terminate()


def select_inputs(
    name: str,
    interface: Interface,
    values: dict[str, dict[int, np.ndarray]],
    t_ns: int,
    expect: Mapping[str, int | None],
) -> dict[str, np.ndarray]:
    """A service's inputs for the tick at ``t_ns``: per input, the value stamped exactly as the
    master expects (None: the port's initial value), each a copy the step may change in place.
    ``values`` (input -> stamp -> value, what arrived) keeps the used stamp and later ones, so
    that the next tick may hold it (sample and hold). Shared by the bus host and the direct calls
    (:mod:`twin.master.direct`), so that both give a service the same inputs and errors.

    Raises
    ------
    BusError
        The tick names other inputs than those connected, or a stamp that has not arrived.
    """
    unknown = sorted(set(expect) - set(values))
    missing = sorted(set(values) - set(expect))
    if unknown or missing:
        raise BusError(
            f"tick at {sim_time(t_ns)} expects inputs {', '.join(sorted(expect)) or 'none'}; "
            f"connected: {', '.join(sorted(values)) or 'none'}"
        )
    inputs = {p.name: p.initial_value() for p in interface.inputs}
    for port_name, stamp in expect.items():
        if stamp is None:
            continue
        arrived = values[port_name]
        stamp = int(stamp)
        if stamp not in arrived:
            raise BusError(
                f"service '{name}': input '{port_name}' has no value stamped "
                f"{sim_time(stamp)} at {sim_time(t_ns)}"
            )
        inputs[port_name] = np.array(arrived[stamp], dtype=float)
        values[port_name] = {s: v for s, v in arrived.items() if s >= stamp}
    return inputs


def _valid_tick(message: Mapping[str, Any]) -> bool:
    """``{"t_ns": int >= 0, "phase": str, "expect": {input: int >= 0 or null}}``."""
    t_ns, phase, expect = message.get("t_ns"), message.get("phase"), message.get("expect")
    if set(message) != {"t_ns", "phase", "expect"} or not isinstance(phase, str):
        return False
    if not isinstance(t_ns, int) or isinstance(t_ns, bool) or t_ns < 0:
        return False
    if not isinstance(expect, dict):
        return False
    return all(
        v is None or (isinstance(v, int) and not isinstance(v, bool) and v >= 0)
        for v in expect.values()
    )


class ServiceThread(threading.Thread):
    """A daemon thread running a :class:`ServiceHost`; ``error`` holds what ended it, if any."""

    def __init__(self, spec: ServiceSpec):
        super().__init__(name=f"service-{spec.name}", daemon=True)
        self.spec = spec
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            ServiceHost(self.spec).run()
        except BaseException as exc:  # kept for the caller; a thread has nowhere to raise
            self.error = exc


def start_service_thread(spec: ServiceSpec) -> ServiceThread:
    """Run a service in this process, on a daemon thread with its own zenoh session."""
    thread = ServiceThread(spec)
    thread.start()
    return thread


def spawn_service_process(
    spec: ServiceSpec, log: str | Path | IO[Any] | None = None
) -> subprocess.Popen[bytes]:
    """Run a service as ``python -m twin serve --spec-json ...`` in a child process.

    The child gets this process's ``sys.path`` on its PYTHONPATH, so a class importable here is
    importable there. ``log``: a path or an open file for its stdout and stderr (inherited when
    None).
    """
    paths = [os.path.abspath(p or os.curdir) for p in sys.path]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        dict.fromkeys([*(p for p in paths if os.path.isdir(p)), env.get("PYTHONPATH", "")])
    ).rstrip(os.pathsep)
    command = [sys.executable, "-m", "twin", "serve", "--spec-json", spec.to_json()]
    if isinstance(log, str | Path):
        with open(log, "ab") as handle:
            return subprocess.Popen(command, env=env, stdout=handle, stderr=subprocess.STDOUT)
    if log is None:
        return subprocess.Popen(command, env=env)
    return subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)
