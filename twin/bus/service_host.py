"""Services: a component stepped behind the bus, in a thread or in its own process.

A :class:`ServiceHost` builds the component from a :class:`ServiceSpec`, connects to the master's
endpoint and runs its own loop. Zenoh callbacks only queue what arrives; the loop checks each
tick (signed with the service's key, later than the last one stepped, in schema), steps the
component with the inputs the tick carries and replies with all its outputs and events in one
signed message. The protocol and keys are described in :mod:`twin.bus.lockstep`;
:class:`ServiceCore` (the component, its held outputs, its first-step initialization) is shared
with the direct calls (:mod:`twin.master.direct`), so both step a service the same way.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import queue
import re
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgspec
import numpy as np
import zenoh

from twin.bus.lockstep import (
    MASTER,
    REPLY_QUEUE,
    STOP,
    Final,
    Inbox,
    Reply,
    Saved,
    Waker,
    ack_key,
    alive_key,
    attachment_bytes,
    check_name,
    declare_lockstep_publisher,
    decode_save,
    decode_tick,
    enqueue,
    open_session,
    read_values,
    signature,
    signed,
    signing_prefix,
    tick_key,
    wire_values,
)
from twin.bus.safety import MAX_PAYLOAD_BYTES, MessageGuard
from twin.bus.security import BusSecurity
from twin.core.component import ComponentContext, Interface, as_port_value, load_class
from twin.core.errors import BusError, PortError
from twin.core.state import restore_service_host, save_service_host

_encode = msgspec.json.Encoder().encode
STARTUP_TIMEOUT_S = 10.0
"""How long a service waits to see the master's liveliness token before giving up."""
WAKE_S = 0.5
"""How often a service that has not seen its master yet looks at the clock."""
_KEY = re.compile(r"^[0-9a-f]{64}$")


@dataclass(frozen=True)
class ServiceSpec:
    """Everything a service host needs; JSON-serializable (``twin serve --spec -`` on stdin).

    Parameters
    ----------
    run_id : str
        The run's key chunk (``twin/<run_id>/...``).
    endpoint : str
        The master's endpoint (``unixsock-stream/<folder>/bus.sock``, ``tls/host:port``).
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
        For each connected input port, the zenoh key of its source (the master sends the values
        in each tick). Unconnected inputs hold their initial value.
    security : dict
        How to connect: a :class:`twin.bus.security.BusSecurity` as a mapping (endpoint, paths
        and user; the password comes from the environment variable it names).
    key : str
        The service's signing key, 64 hex digits, from :meth:`twin.bus.BusMaster.register_service`:
        a secret, never on a command line (``twin serve --spec -`` reads the spec from stdin).
    state_dir : str
        Where the host writes its state when the master asks (:class:`twin.bus.lockstep.Save`:
        ``<state_dir>/<name>.<n>.json``); empty: it cannot save (:mod:`twin.runner.checkpoints`).
    restore_path : str
        A JSON file ``{"host": <saved host>, "keep": [attributes]}`` to start from (a run resumed
        from a checkpoint, :mod:`twin.runner.checkpoints`); empty: the initial state.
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
    key: str = ""
    state_dir: str = ""
    restore_path: str = ""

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
        missing = [n for n in ("run_id", "endpoint", "name", "class_path", "key") if n not in data]
        if unknown or missing:
            raise BusError(
                f"service spec: expected keys {', '.join(names)}; "
                f"missing: {', '.join(missing) or 'none'}; unknown: {', '.join(unknown) or 'none'}"
            )
        spec = cls(**data)
        kinds = (("params", dict), ("inputs", dict), ("security", dict), ("period_ns", int))
        paths = (("state_dir", str), ("restore_path", str))
        for name, kind in (*kinds, ("seed", int), *paths):
            if not isinstance(getattr(spec, name), kind):
                raise BusError(
                    f"service spec: expected {name} to be {kind.__name__}, "
                    f"got {getattr(spec, name)!r}"
                )
        if not isinstance(spec.key, str) or not _KEY.match(spec.key):
            raise BusError("service spec: expected key to be 64 hex digits (the master's)")
        return spec


def one_line(exc: BaseException) -> str:
    """``ZeroDivisionError: unlucky input 13``: an exception in one line."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class ServiceCore:
    """One service's component and what it holds between steps, whoever hosts it.

    The first step initializes the component; each step starts from the outputs held since the
    last one (sample and hold), so every output has a value at every step. Events come out as
    ``[[name, data], ...]`` (what the bus carries as JSON).
    """

    def __init__(
        self,
        name: str,
        class_path: str,
        params: Mapping[str, Any],
        period_ns: int,
        seed: int,
        inputs: Any = (),
    ):
        self.name = name
        self.class_path = class_path
        cls = load_class(class_path)
        self.interface: Interface = cls.describe({"class": class_path, "parameters": dict(params)})
        known = {p.name for p in self.interface.inputs}
        unknown = sorted(set(inputs) - known)
        if unknown:
            names = ", ".join(sorted(known)) or "none"
            raise BusError(
                f"service '{name}': {class_path} has no input "
                f"{', '.join(repr(u) for u in unknown)} (inputs: {names})"
            )
        self.ctx = ComponentContext(name, seed)
        try:
            self.component = cls(name, period_ns, dict(params), self.ctx)
        except Exception as exc:
            raise BusError(
                f"service '{name}': cannot build {class_path}: {one_line(exc)}"
            ) from None
        self._outputs = {p.name: p for p in self.interface.outputs}
        self.held = {p.name: p.initial_value() for p in self.interface.outputs}
        self.initialized = False
        self.terminated = False

    def step(
        self, t_ns: int, phase: str, inputs: Mapping[str, np.ndarray]
    ) -> tuple[dict[str, np.ndarray], list[list[Any]]]:
        """Step at ``t_ns``; return every output (held or new) and the events raised. An
        exception leaves the held outputs as they were."""
        held = dict(self.held)
        if not self.initialized:
            self.initialized = True
            for port_name, start_value in self.component.initialize(t_ns).items():
                held[port_name] = self._output_value(port_name, start_value)
        self.ctx.phase = phase
        for port_name, value in (self.component.step(t_ns, inputs) or {}).items():
            held[port_name] = self._output_value(port_name, value)
        events = [[event, data] for event, data in self.ctx.drain_events()]
        self.held = held
        return held, events

    def failure(self, exc: BaseException) -> str:
        """The reason a step failed, as the master reports it."""
        return f"{one_line(exc)} (in {self.class_path}.step)"

    def _output_value(self, name: str, value: Any) -> np.ndarray:
        port = self._outputs.get(name)
        if port is None:
            outputs = ", ".join(p.name for p in self.interface.outputs) or "none"
            raise PortError(f"{self.name} has no output '{name}' (outputs: {outputs})")
        return as_port_value(port, value, self.name)

    def metrics(self) -> dict[str, float]:
        return {str(k): float(v) for k, v in self.component.metrics().items()}

    def terminate(self) -> None:
        if not self.terminated:
            self.terminated = True
            self.component.terminate()


class _Stop(Exception):
    """The master asked this service to stop."""


class ServiceHost:
    """Runs one component behind the bus until the master stops it or disappears."""

    def __init__(self, spec: ServiceSpec, startup_timeout_s: float = STARTUP_TIMEOUT_S):
        self.spec = spec
        self.startup_timeout_s = startup_timeout_s
        check_name("run id", spec.run_id)
        check_name("service name", spec.name)
        if not isinstance(spec.key, str) or not _KEY.match(spec.key):
            raise BusError(f"service '{spec.name}': expected its 64-hex-digit key in the spec")
        self._key = bytes.fromhex(spec.key)
        self.core = ServiceCore(
            spec.name, spec.class_path, spec.params, spec.period_ns, spec.seed, spec.inputs
        )
        self.interface = self.core.interface
        self._sizes = {p.name: p.size for p in self.interface.inputs}
        self._tick_prefix = signing_prefix(tick_key(spec.run_id, spec.name))
        self._ack_prefix = signing_prefix(ack_key(spec.run_id, spec.name))
        self._last_ns = -1
        self._last_save = 0  # the master numbers its saves from 1
        self._master_seen = False
        self.guard = MessageGuard()  # unsigned, stale, malformed, out-of-schema ticks: counted
        if spec.restore_path:
            self._restore(Path(spec.restore_path))

    def _restore(self, path: Path) -> None:
        """Start from a checkpoint's saved host (the inputs it kept are the master's)."""
        try:
            saved = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise BusError(f"service '{self.spec.name}': cannot read {path}: {exc}") from None
        if not isinstance(saved, dict) or set(saved) != {"host", "keep"}:
            raise BusError(f"service '{self.spec.name}': {path}: expected host and keep")
        core = self.core
        core.held, _, core.initialized = restore_service_host(
            core.component, core.ctx, saved["host"], self.spec.name, frozenset(saved["keep"])
        )

    def _save(self, index: int) -> None:
        """Write the host's state where the master asked, then answer :class:`Saved`."""
        error = None
        try:
            if not self.spec.state_dir:
                raise BusError("this service has no state folder")
            core = self.core
            state = save_service_host(
                core.component, core.ctx, core.held, {}, core.initialized, self.spec.name
            )
            target = Path(self.spec.state_dir) / f"{self.spec.name}.{index}.json"
            tmp = target.with_suffix(".tmp")
            tmp.write_text(json.dumps(state, allow_nan=False), encoding="utf-8")
            os.replace(tmp, target)
        except Exception as exc:
            error = one_line(exc)
        self._reply(_encode(Saved(None, index, error)))

    def run(self) -> None:
        """Serve ticks until a stop message; BusError if the master vanishes or never appears."""
        spec = self.spec
        inbox: Inbox = queue.SimpleQueue()
        security = None
        if spec.security:
            security = BusSecurity.from_mapping(spec.security)
        session, _ = open_session(listen=False, connect=[spec.endpoint], security=security)
        declared: list[Any] = []
        waker = None
        try:
            ticks = tick_key(spec.run_id, spec.name)
            # ticks in a FIFO channel (queued by zenoh's thread without the GIL); the master's
            # liveliness changes through a callback that wakes the loop (twin.bus.Waker)
            tick_channel = session.declare_subscriber(
                ticks, zenoh.handlers.FifoChannel(REPLY_QUEUE)
            )
            declared.append(tick_channel)
            waker = Waker(session, ticks, every_s=WAKE_S)
            liveliness = session.liveliness()
            declared.append(
                liveliness.declare_subscriber(
                    alive_key(spec.run_id, MASTER),
                    enqueue(inbox, "@alive", wake=waker.wake),
                    history=True,
                )
            )
            self._ack = declare_lockstep_publisher(session, ack_key(spec.run_id, spec.name))
            declared.append(self._ack)
            # The token goes last: once the master sees it, the tick subscription is known.
            declared.append(liveliness.declare_token(alive_key(spec.run_id, spec.name)))
            self._loop(tick_channel.handler, inbox, waker)
        finally:
            self.core.terminate()
            if waker is not None:
                waker.close()
            for entity in reversed(declared):
                with contextlib.suppress(zenoh.ZError):
                    entity.undeclare()
            session.close()

    def _loop(self, ticks: Any, inbox: Inbox, waker: Waker) -> None:
        started = time.monotonic()
        while True:
            with contextlib.suppress(queue.Empty):
                while True:
                    self._control(*inbox.get_nowait()[:3])
            if not self._master_seen and time.monotonic() - started > self.startup_timeout_s:
                raise BusError(
                    f"service '{self.spec.name}': no master on {self.spec.endpoint} for run "
                    f"'{self.spec.run_id}' within {self.startup_timeout_s:g} s"
                )
            sample = ticks.try_recv()
            if sample is None:
                # the waker's thread wakes it at least every WAKE_S until the master is seen
                waker.waiting = not self._master_seen
                sample = ticks.recv()
            payload = sample.payload.to_bytes()
            if payload == waker.token:
                continue
            try:
                self._tick(str(sample.key_expr), payload, attachment_bytes(sample))
            except _Stop:
                self._stop()
                return

    def _control(self, tag: str, key: str, kind: zenoh.SampleKind) -> None:
        if kind == zenoh.SampleKind.PUT:
            self._master_seen = True
            return
        raise BusError(
            f"service '{self.spec.name}': the master's liveliness token dropped; exiting"
        )

    def _tick(self, key: str, payload: bytes, attachment: bytes | None) -> None:
        if len(payload) > MAX_PAYLOAD_BYTES:
            self.guard.reject(key, "oversized")
            return
        refused = signed(self._key, self._tick_prefix, payload, attachment)
        if refused is not None:
            self.guard.reject(key, refused)
            return
        if payload == STOP:
            raise _Stop
        try:
            tick = decode_tick(payload)
        except msgspec.ValidationError:
            try:
                save = decode_save(payload)
            except msgspec.DecodeError:
                self.guard.reject(key, "out of schema")
                return
            if save.save <= self._last_save:  # a replayed save: never write a state twice
                self.guard.reject(key, "stale save")
                return
            self._last_save = save.save
            self._save(save.save)  # after every tick before it: the channel keeps their order
            return
        except msgspec.DecodeError:
            self.guard.reject(key, "malformed")
            return
        inputs = self._inputs(tick.inputs)
        if inputs is None or tick.t_ns < 0:
            self.guard.reject(key, "out of schema")
            return
        if tick.t_ns <= self._last_ns:  # a replayed or reordered tick: never step twice
            self.guard.reject(key, "stale tick")
            return
        self._last_ns = tick.t_ns
        self._step(tick.t_ns, tick.phase, inputs)

    def _inputs(self, raw: dict[str, list[Any]]) -> dict[str, np.ndarray] | None:
        """Every input port's value from a tick, or None when the tick does not fit."""
        sizes = self._sizes
        if len(raw) != len(sizes):
            return None
        inputs = {}
        for port, size in sizes.items():
            values = raw.get(port)
            value = None if values is None else read_values(values, size)
            if value is None:
                return None
            inputs[port] = value
        return inputs

    def _step(self, t_ns: int, phase: str, inputs: dict[str, np.ndarray]) -> None:
        try:
            held, events = self.core.step(t_ns, phase, inputs)
            outputs = {port: wire_values(value) for port, value in held.items()}
            reply = _encode(Reply(t_ns, outputs, events, None))
        except Exception as exc:
            reply = _encode(Reply(t_ns, {}, [], self.core.failure(exc)))
        self._reply(reply)

    def _reply(self, payload: bytes) -> None:
        self._ack.put(payload, attachment=signature(self._key, self._ack_prefix, payload))

    def _stop(self) -> None:
        metrics: dict[str, float] = {}
        error = None
        try:
            self.core.terminate()
            metrics = self.core.metrics()
            metrics.update(self.guard.metrics())
        except Exception as exc:
            error = one_line(exc)
        self._reply(_encode(Final(None, True, metrics, error)))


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
    """Run a service as ``python -m twin serve --spec -`` in a child process, the spec (and
    its key) written to the child's stdin, never on its command line (which any local user can
    read in ``/proc``).

    The child gets this process's ``sys.path`` on its PYTHONPATH, so a class importable here is
    importable there, and this process's environment (the private bus's password). ``log``: a
    path or an open file for its stdout and stderr (inherited when None).
    """
    paths = [os.path.abspath(p or os.curdir) for p in sys.path]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        dict.fromkeys([*(p for p in paths if os.path.isdir(p)), env.get("PYTHONPATH", "")])
    ).rstrip(os.pathsep)
    command = [sys.executable, "-m", "twin", "serve", "--spec", "-"]
    handle = None
    if isinstance(log, str | Path):
        handle = open(log, "ab")  # noqa: SIM115 (the child holds it; ours closes below)
        out: Any = handle
    else:
        out = log
    try:
        process = subprocess.Popen(
            command,
            env=env,
            stdin=subprocess.PIPE,
            stdout=out,
            stderr=None if out is None else subprocess.STDOUT,
        )
    finally:
        if handle is not None:
            handle.close()
    assert process.stdin is not None
    with contextlib.suppress(BrokenPipeError):  # a child that died at once: its status says why
        process.stdin.write(spec.to_json().encode("utf-8"))
    with contextlib.suppress(BrokenPipeError):
        process.stdin.close()
    return process
