"""The zenoh bus between the master and its services, in lock-step.

Topology: the master's session is a zenoh peer listening on one endpoint of its own (one per run,
multicast scouting off, so parallel runs never hear each other); every service session is a zenoh
*client* of that endpoint. By default the endpoint is a Unix socket in a folder only this user can
open, and every session needs the run's password (:class:`twin.bus.security.PrivateBus`); a
scenario's ``bus:`` block can put it on TLS instead (:mod:`twin.bus.security`).

The master is the one source of every service's inputs: it keeps, per service input, the values
its producer published (in-master outputs through :meth:`BusMaster.publish`, other services'
outputs from their replies), picks the value of each input for a tick exactly as the direct calls
do (:func:`select_inputs`), and sends them in the tick. A service steps on the tick
alone and replies with all its outputs in one message. So one tick costs one message each way per
service, and a chain of services inside one instant is ordered by the master: a tick whose input
stamp has not arrived yet is held until the reply that carries it (the barrier).

Keys, all under ``twin/<run>/``:

- ``<service>/@tick``: master to service, ``{"t_ns", "phase", "inputs": {input: [values]}}``,
  ``{"stop": true}``, or between two ticks ``{"save": n}`` (a checkpoint: :class:`Save`);
- ``<service>/@ack``: service to master, ``{"t_ns", "outputs": {output: [values]}, "events":
  [[name, data], ...], "error"}``; after a stop ``{"t_ns": null, "stopped": true, "metrics":
  {...}, "error"}``; after a save ``{"t_ns": null, "saved": n, "error"}``;
- ``@alive/<name>``: liveliness tokens of the master (``master``) and of each service;
- ``<component>/<port>``: values that no service reads in lock-step but a device does (the side
  channel of an emulated device, :mod:`twin.hardware.emulation`),
  :func:`twin.core.messages.encode_value`.

Values travel as JSON lists of floats (shortest repr, so float64 values arrive bit for bit;
``"NaN"``, ``"Infinity"``, ``"-Infinity"`` for what JSON cannot carry), in typed messages
(:class:`Tick`, :class:`Reply`, :class:`Final`). Every tick and every reply is signed with the
service's own key (keyed BLAKE2b of the key expression and the payload, in the sample's
attachment), made by the master for this run and handed to the service alone (in memory, or on
its process's stdin). The master takes a reply only when it is signed with that service's key
and answers the tick it is waiting for; a service takes a tick only when it is signed and later
than the last one it stepped. Everything else is dropped and counted by reason
(``bus.rejected.<reason>`` in the run's result, ``<service>.rejected.<reason>`` for what a
service dropped): ``unsigned``, ``bad signature``, ``unasked stamp`` (a reply to a tick the
master did not send: a future or a replayed stamp), ``stale tick``, ``unasked save`` (a state
save's answer other than the one the master waits for), ``stale save`` (at a service: a save not
later than its last), ``unexpected key`` (anything
a remote session puts under a service's keys but its own replies), ``oversized``, ``malformed``,
``out of schema``.

Replies (at the master) and ticks (at a service) are queued by zenoh's own thread in a FIFO
channel, without the GIL; the owner's loop takes them, checks, decodes, steps and waits there.
``Handler.recv`` has no timeout, so a :class:`Waker` ends a wait: a liveliness change (queued by
a callback that never blocks) puts a local wake-up token, and while the master waits its waker
puts one every ``POLL_S``: a dropped token ends a wait within milliseconds, a deadline within
``POLL_S``.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import math
import queue
import re
import secrets
import socket
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np
import zenoh

from twin.bus.safety import MAX_PAYLOAD_BYTES, MessageGuard
from twin.bus.security import PrivateBus, apply_security
from twin.core.component import Interface, PortSpec
from twin.core.errors import BusError
from twin.core.messages import encode_value, encoding_tag
from twin.core.state import save_inputs

MASTER = "master"
"""Name of the master's liveliness token (``twin/<run>/@alive/master``)."""

JSON_ENCODING = "application/json"
POLL_S = 0.05
"""Longest a wait blocks without looking at the clock again."""
STOP_GRACE_S = 1.0
"""How long a stopping service's final ack may trail the drop of its liveliness token."""
KEY_BYTES = 32
"""Length of a service's signing key."""
SIGNATURE_BYTES = 32

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_NON_FINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def new_run_id() -> str:
    """A fresh run id: 12 hex digits, safe as a zenoh key chunk."""
    return uuid.uuid4().hex[:12]


def check_name(kind: str, name: str) -> str:
    """Return ``name`` if it can be one zenoh key chunk; raise BusError otherwise."""
    if not isinstance(name, str) or not _NAME.match(name) or name == MASTER:
        raise BusError(
            f"expected a {kind} made of letters, digits, '_', '-', '.' (not '{MASTER}'), "
            f"got {name!r}"
        )
    return name


def source_key(run_id: str, component: str, port: str) -> str:
    return f"twin/{run_id}/{component}/{port}"


def tick_key(run_id: str, service: str) -> str:
    return f"twin/{run_id}/{service}/@tick"


def ack_key(run_id: str, service: str) -> str:
    return f"twin/{run_id}/{service}/@ack"


def alive_key(run_id: str, name: str) -> str:
    return f"twin/{run_id}/@alive/{name}"


def sim_time(t_ns: int | None) -> str:
    """``t=1.225 s`` for messages."""
    return "t=?" if t_ns is None else f"t={t_ns / 1e9:.9g} s"


def new_service_key() -> str:
    """A fresh signing key for one service of one run, as hex."""
    return secrets.token_hex(KEY_BYTES)


def signature(key: bytes, prefix: bytes, payload: bytes) -> bytes:
    """Keyed BLAKE2b (a MAC by design, RFC 7693; about 3x faster here than OpenSSL's HMAC-SHA256
    one-shot) over ``prefix`` (the key expression and a NUL) and the payload: a message signed
    for one key expression is no good on another (a tick is no reply)."""
    return hashlib.blake2b(prefix + payload, key=key, digest_size=SIGNATURE_BYTES).digest()


def signing_prefix(key_expr: str) -> bytes:
    return key_expr.encode("utf-8") + b"\0"


def signed(key: bytes, prefix: bytes, payload: bytes, attachment: bytes | None) -> str | None:
    """None when ``attachment`` is ``payload``'s signature, else the reason to drop it."""
    if attachment is None:
        return "unsigned"
    if not hmac.compare_digest(signature(key, prefix, payload), attachment):
        return "bad signature"
    return None


def wire_values(value: np.ndarray) -> list[Any]:
    """A port value as a JSON list: floats as they are, non-finite ones named."""
    values = value.tolist()
    if math.isfinite(sum(values)):  # all finite (an overflowing sum only takes the long way)
        return values
    return [
        x if math.isfinite(x) else ("NaN" if x != x else "Infinity" if x > 0 else "-Infinity")
        for x in values
    ]


def read_values(raw: list[float | str], size: int) -> np.ndarray | None:
    """Inverse of :func:`wire_values` for a port of ``size`` fields (``raw`` as a
    :class:`Tick` or :class:`Reply` decodes it); None when it does not fit."""
    if len(raw) != size:
        return None
    for x in raw:
        if type(x) is str:
            if not all(type(y) is not str or y in _NON_FINITE for y in raw):
                return None
            return np.array([_NON_FINITE[y] if type(y) is str else y for y in raw])
    return np.array(raw, dtype=float)


class Tick(msgspec.Struct, forbid_unknown_fields=True):
    """Master to service: step at ``t_ns`` in ``phase`` with these inputs (every input port)."""

    t_ns: int
    phase: str
    inputs: dict[str, list[float | str]]


class Reply(msgspec.Struct, forbid_unknown_fields=True):
    """Service to master: the tick's outputs (every output port) and events, or its error."""

    t_ns: int
    outputs: dict[str, list[float | str]]
    events: list[tuple[str, dict[str, Any]]]
    error: str | None


class Final(msgspec.Struct, forbid_unknown_fields=True):
    """Service to master, after a stop: its metrics, or why it could not give them."""

    t_ns: None
    stopped: bool
    metrics: dict[str, float]
    error: str | None


class Save(msgspec.Struct, forbid_unknown_fields=True):
    """Master to service, between two ticks: write the host's state (a checkpoint,
    :mod:`twin.runner.checkpoints`) to ``<state_dir>/<name>.<save>.json``."""

    save: int


class Saved(msgspec.Struct, forbid_unknown_fields=True):
    """Service to master: the state of save ``saved`` is written, or why it is not."""

    t_ns: None
    saved: int
    error: str | None


STOP = b'{"stop":true}'
"""Master to service: terminate."""
_encode = msgspec.json.Encoder().encode
decode_tick = msgspec.json.Decoder(Tick).decode
_decode_reply = msgspec.json.Decoder(Reply).decode
_decode_final = msgspec.json.Decoder(Final).decode
decode_save = msgspec.json.Decoder(Save).decode
_decode_saved = msgspec.json.Decoder(Saved).decode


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
    that the next tick may hold it (sample and hold). Shared by the bus master and the direct
    calls (:mod:`twin.direct`), so that both give a service the same inputs and errors.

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


def _free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _zenoh_reason(exc: Exception) -> str:
    """The first clause of a zenoh error, without its Rust source locations."""
    return str(exc).split(" at /")[0].strip()


def _config(mode: str, listen: Sequence[str], connect: Sequence[str]) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "true")
    config.insert_json5("timestamping/enabled", "true")
    return config


def open_session(
    listen: bool, connect: Sequence[str] = (), security: Any = None
) -> tuple[zenoh.Session, str]:
    """Open a zenoh session.

    Parameters
    ----------
    listen : bool
        True for a listening peer (the master, ``twin replay``). False for a client of the
        ``connect`` endpoints, listening nowhere (services, devices).
    connect : sequence of str
        Endpoints to connect to (``tcp/127.0.0.1:7447``); required when ``listen`` is False.
    security : twin.bus.security.BusSecurity, optional
        Where to listen (its ``listen`` endpoint instead of a free loopback TCP port) and how to
        authenticate: TLS, credentials and, when listening, access control. Without it a
        listening session is a public one on ``tcp/127.0.0.1:<free port>``.

    Returns
    -------
    session : zenoh.Session
    endpoint : str
        The endpoint the session listens on, for others to connect to; ``""`` for a client.
    """
    if security is not None and security.enabled:
        endpoint = security.listen if listen else ""
        config = _config("peer" if listen else "client", [endpoint] if listen else [], connect)
        apply_security(config, security, listening=listen)
        try:
            session = zenoh.open(config)
        except zenoh.ZError as exc:
            where = endpoint or ", ".join(connect)
            reason = _zenoh_reason(exc)
            raise BusError(f"cannot open a secured zenoh session on {where}: {reason}") from None
        return session, endpoint.replace("/0.0.0.0:", "/127.0.0.1:")
    if listen:
        last = ""
        for _ in range(5):
            endpoint = f"tcp/127.0.0.1:{_free_loopback_port()}"
            try:
                return zenoh.open(_config("peer", [endpoint], list(connect))), endpoint
            except zenoh.ZError as exc:  # the port was taken between probe and bind: retry
                last = _zenoh_reason(exc)
        raise BusError(f"cannot open a listening zenoh session on 127.0.0.1: {last}")
    if not connect:
        raise BusError("expected at least one endpoint to connect to, got none")
    try:
        return zenoh.open(_config("client", [], list(connect))), ""
    except zenoh.ZError as exc:
        raise BusError(f"cannot connect to {', '.join(connect)}: {_zenoh_reason(exc)}") from None


def declare_value_publisher(session: zenoh.Session, key: str, port: PortSpec) -> zenoh.Publisher:
    """A publisher that never drops (congestion control BLOCK, reliable)."""
    return session.declare_publisher(
        key,
        encoding=encoding_tag(port.msg_type),
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )


def declare_json_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    return session.declare_publisher(
        key,
        encoding=JSON_ENCODING,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )


def declare_lockstep_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A tick's or a reply's publisher: never drops, and never delivers to its own session
    (the master listens under its services' keys for what other sessions put there)."""
    return session.declare_publisher(
        key,
        encoding=JSON_ENCODING,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        allowed_destination=zenoh.Locality.REMOTE,
    )


Inbox = queue.SimpleQueue  # items: (tag, key, kind, payload bytes, attachment bytes or None)


def enqueue(
    inbox: Inbox, tag: Any, wake: Callable[[], None] | None = None
) -> zenoh.handlers.Callback:
    """A zenoh callback that only copies the sample into ``inbox``, tagged, and returns (and
    with ``wake``, wakes the loop that waits on a FIFO channel: :class:`Waker`).

    It runs on zenoh's own thread (``indirect=False``): it never blocks (an unbounded queue; a
    wake is a put delivered within the session) and so cannot stall the session.
    """

    def callback(sample: zenoh.Sample) -> None:
        inbox.put(
            (
                tag,
                str(sample.key_expr),
                sample.kind,
                sample.payload.to_bytes(),
                attachment_bytes(sample),
            )
        )
        if wake is not None:
            wake()

    return zenoh.handlers.Callback(callback, indirect=False)


REPLY_QUEUE = 1 << 16
"""Capacity of a FIFO channel of lock-step messages (an undrained full one would stall the
session: far more than a run ever has in flight)."""


class Waker:
    """Wakes a loop blocked on a FIFO channel (``Handler.recv`` has no timeout): a put of a
    token only this object knows, delivered within this session alone, on a key the channel's
    subscriber matches. With ``every_s``, a daemon thread also wakes it that often while
    :attr:`waiting` is set, so that a loop can look at the clock."""

    def __init__(self, session: zenoh.Session, key: str, every_s: float | None = None):
        self.token = secrets.token_bytes(16)
        self.waiting = False
        self._closed = threading.Event()
        # a zenoh Publisher object is not to be used from two threads at once (its undeclare
        # raises "Already borrowed" under a put): zenoh's callback thread, the waker's thread and
        # the owner's close all go through this lock
        self._lock = threading.Lock()
        self._publisher = session.declare_publisher(
            key, allowed_destination=zenoh.Locality.SESSION_LOCAL
        )
        self._thread = None
        if every_s is not None:
            self._thread = threading.Thread(
                target=self._tick, args=(every_s,), name="twin-bus-waker", daemon=True
            )
            self._thread.start()

    def wake(self) -> None:
        with self._lock:
            if not self._closed.is_set():
                self._publisher.put(self.token)

    def _tick(self, every_s: float) -> None:
        while not self._closed.wait(every_s):
            if self.waiting:
                self.wake()

    def close(self) -> None:
        with self._lock:
            self._closed.set()
            with contextlib.suppress(zenoh.ZError):
                self._publisher.undeclare()
        if self._thread is not None:
            self._thread.join(timeout=1.0)


def attachment_bytes(sample: zenoh.Sample) -> bytes | None:
    attachment = sample.attachment
    return None if attachment is None else attachment.to_bytes()


def _host_ended(host: Any) -> str:
    """How a service host ended (``"exited with status 1"``), or "" while it runs."""
    if host is None:
        return ""
    if hasattr(host, "poll"):
        status = host.poll()
        return "" if status is None else f"exited with status {status}"
    if not host.is_alive():
        error = getattr(host, "error", None)
        return f"ended ({error})" if error is not None else "ended"
    return ""


TickResult = tuple[dict[str, np.ndarray], list[tuple[str, dict[str, Any]]]]
"""A service's outputs at a tick (one value per output port) and the events it raised."""


@dataclass
class _Service:
    name: str
    interface: Interface
    key: bytes
    tick_prefix: bytes
    ack_prefix: bytes
    publisher: zenoh.Publisher
    values: dict[str, dict[int, np.ndarray]]
    """input -> stamp -> value: what its producers published (pruned as select_inputs does)."""
    initial: dict[str, list[Any]]
    """input -> its initial value, on the wire: what an input without a stamp gets."""
    sizes: dict[str, int]
    """output -> number of fields"""
    pending: tuple[int, str, dict[str, int | None]] | None = None
    """A tick not sent yet: an input stamp it names has not arrived."""
    outstanding: int | None = None
    """The stamp of the tick sent whose reply has not been taken."""
    reply: tuple[int, TickResult] | None = None
    error: tuple[int, str] | None = None
    final: Final | None = None
    saved: dict[int, Saved] = field(default_factory=dict)
    """Answers to state saves (:meth:`BusMaster.save_state`), by the save's index."""
    saving: int | None = None
    """The index of the save asked for and not answered yet: any other answer is dropped."""
    lost_at: float | None = None
    """When its liveliness token dropped (monotonic s), before any final ack."""


class BusMaster:
    """The master's end of the bus: sends ticks with their inputs, takes the signed replies.

    Not thread-safe: one thread (the master's loop) calls every method.

    Parameters
    ----------
    run_id : str
        Key chunk that names this run (``twin/<run_id>/...``); :func:`new_run_id` makes one.
    security : twin.bus.security.BusSecurity, optional
        A bus that leaves the machine (TLS, auth, ACL). None: the run's private bus
        (:class:`twin.bus.security.PrivateBus`), whose settings are then ``self.security``.
    """

    def __init__(self, run_id: str, security: Any = None):
        self.run_id = check_name("run id", run_id)
        self._private = None
        if security is None:
            self._private = PrivateBus(run_id)
            security = self._private.security
        self.security = security  # how every session of this run connects (no secret in it)
        try:
            self.session, self.endpoint = open_session(listen=True, security=security)
        except BaseException:
            if self._private is not None:
                self._private.close()
            raise
        if self._private is not None:
            self._private.opened()
        self._inbox: Inbox = queue.SimpleQueue()  # liveliness and forged keys (callbacks)
        self._services: dict[str, _Service] = {}
        self._consumers: dict[tuple[str, str], list[tuple[_Service, str]]] = {}
        self._alive: set[str] = set()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._closed = False
        self.guard = MessageGuard()  # replies and messages that do not fit: dropped, counted
        self._saves = 0
        self.state_dir: Any = None  # where services write their state when asked (a Path)
        # Every service's replies in one FIFO channel: zenoh's thread queues them without the
        # GIL, the master's loop takes them (measured 41-45 against 65-72 us of this
        # process's CPU per reply through a Python callback and a queue)
        self._replies = self.session.declare_subscriber(
            f"twin/{run_id}/*/@ack", zenoh.handlers.FifoChannel(REPLY_QUEUE)
        )
        self._waker = Waker(self.session, ack_key(run_id, MASTER), every_s=POLL_S)
        on_alive = enqueue(self._inbox, "@alive", wake=self._waker.wake)
        self._declared: list[Any] = [
            self._replies,
            self.session.liveliness().declare_token(alive_key(run_id, MASTER)),
            self.session.liveliness().declare_subscriber(
                alive_key(run_id, "*"), on_alive, history=True
            ),
        ]

    def __enter__(self) -> BusMaster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def publish(self, component: str, port: PortSpec, stamp_ns: int, value: np.ndarray) -> None:
        """Hand an in-master output stamped ``stamp_ns`` to the services that read it; one that
        no service reads goes on ``twin/<run>/<component>/<port>`` (a device's side channel)."""
        consumers = self._consumers.get((component, port.name))
        if consumers is None:
            key = source_key(self.run_id, component, port.name)
            publisher = self._publishers.get(key)
            if publisher is None:
                publisher = declare_value_publisher(self.session, key, port)
                self._publishers[key] = publisher
            publisher.put(encode_value(port, stamp_ns, np.asarray(value, dtype=float)))
            return
        stamp = int(stamp_ns)
        for service, input_name in consumers:
            service.values[input_name][stamp] = value
            if service.pending is not None:
                self._send_ready(service)

    def register_service(
        self,
        name: str,
        interface: Interface,
        sources: Mapping[str, tuple[str, str]] | None = None,
    ) -> str:
        """Listen to a service's replies; call before its first tick.

        ``sources`` maps each connected input to its producer ``(component, port)``; the others
        hold their initial value. Returns the service's signing key (hex), for its
        :class:`twin.bus.service_host.ServiceSpec` and for nobody else.
        """
        check_name("service name", name)
        if name in self._services:
            raise BusError(f"service '{name}' is registered twice")
        key = new_service_key()
        sources = dict(sources or {})
        unknown = sorted(set(sources) - {p.name for p in interface.inputs})
        if unknown:
            inputs = ", ".join(p.name for p in interface.inputs) or "none"
            raise BusError(
                f"service '{name}' has no input {', '.join(repr(u) for u in unknown)} "
                f"(inputs: {inputs})"
            )
        ticks, acks = tick_key(self.run_id, name), ack_key(self.run_id, name)
        service = _Service(
            name=name,
            interface=interface,
            key=bytes.fromhex(key),
            tick_prefix=signing_prefix(ticks),
            ack_prefix=signing_prefix(acks),
            publisher=declare_lockstep_publisher(self.session, ticks),
            values={port: {} for port in sources},
            initial={p.name: wire_values(p.initial_value()) for p in interface.inputs},
            sizes={p.name: p.size for p in interface.outputs},
        )
        self._services[name] = service
        self._publishers[ticks] = service.publisher
        for input_name, source in sources.items():
            self._consumers.setdefault(source, []).append((service, input_name))
        # anything another session puts under the service's keys but its replies is forged:
        # counted (the service counts what others put on its tick key)
        self._declared.append(
            self.session.declare_subscriber(
                f"twin/{self.run_id}/{name}/**",
                enqueue(self._inbox, "@forged"),
                allowed_origin=zenoh.Locality.REMOTE,
            )
        )
        return key

    def wait_alive(
        self, names: Iterable[str], timeout_s: float, hosts: Mapping[str, Any] | None = None
    ) -> None:
        """Return once every named service's liveliness token is seen; BusError naming the rest.

        ``hosts`` maps names to their hosts (``subprocess.Popen`` or
        :class:`twin.bus.service_host.ServiceThread`): one that ends before its token appears fails
        the wait at once, with its exit status or error, instead of at the timeout.
        """
        wanted = list(names)
        deadline = time.monotonic() + timeout_s
        while True:
            missing = [n for n in wanted if n not in self._alive]
            if not missing:
                return
            for name in missing:
                ended = _host_ended((hosts or {}).get(name))
                if ended:
                    raise BusError(f"service '{name}' {ended} before appearing on the bus")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise BusError(
                    f"service{'s' if len(missing) > 1 else ''} "
                    f"{', '.join(repr(n) for n in missing)} never appeared on the bus within "
                    f"{timeout_s:g} s"
                )
            self._pump(remaining)

    def tick(self, name: str, t_ns: int, phase: str, expect: Mapping[str, int | None]) -> None:
        """Ask a service to step at ``t_ns`` with, per input, the value of the exact stamp
        named (None: the port's initial value). Sent at once, or as soon as the reply that
        carries a stamp not arrived yet comes in."""
        service = self._services.get(name) or self._service(name)
        if service.pending is not None or service.outstanding is not None:
            busy = service.pending[0] if service.pending is not None else service.outstanding
            raise BusError(
                f"service '{name}' ticked at {sim_time(t_ns)} before its tick at "
                f"{sim_time(busy)} was answered"
            )
        if expect.keys() != service.values.keys():
            select_inputs(name, service.interface, service.values, t_ns, expect)  # raises
        service.pending = (int(t_ns), phase, dict(expect))
        service.reply = service.error = None
        self._send_ready(service)

    def wait(self, name: str, t_ns: int, deadline_s: float) -> TickResult:
        """Wait for a service's reply to its tick at ``t_ns``.

        Returns
        -------
        outputs : dict of str to ndarray
            One value per output port of the service, each stamped exactly ``t_ns``.
        events : list of (name, data)
            Events the service raised in that step.

        Raises
        ------
        BusError
            The deadline passed, the service's liveliness token dropped, or its step failed.
        """
        service = self._services.get(name) or self._service(name)
        deadline = 0.0
        while True:
            reply = service.reply
            if reply is not None and reply[0] == t_ns:
                service.reply = None
                return reply[1]
            if service.error is not None and service.error[0] == t_ns:
                raise BusError(f"service '{name}' failed at {sim_time(t_ns)}: {service.error[1]}")
            if service.outstanding != t_ns and (
                service.pending is None or service.pending[0] != t_ns
            ):
                raise BusError(f"service '{name}': no tick at {sim_time(t_ns)} to wait for")
            if service.lost_at is not None:
                raise BusError(
                    f"service '{name}' lost (liveliness token dropped) at {sim_time(t_ns)}"
                )
            now = time.monotonic()
            if not deadline:
                deadline = now + deadline_s
            elif now >= deadline:
                raise BusError(
                    f"service '{name}' missed its {deadline_s:g} s deadline at {sim_time(t_ns)}"
                )
            self._pump(deadline - now)

    def save_state(self, name: str, timeout_s: float) -> dict[str, Any]:
        """A service's state between two ticks (a checkpoint, :mod:`twin.runner.checkpoints`):
        its host writes its component's ``<state_dir>/<name>.<n>.json`` and answers; the
        inputs the master keeps for it are added (``values``), as the direct calls save them."""
        service = self._service(name)
        if self.state_dir is None:
            raise BusError(f"service '{name}': no state folder to save into")
        self._saves += 1
        index = self._saves
        service.saving = index
        self._put(service, _encode(Save(index)))
        deadline = time.monotonic() + timeout_s
        try:
            while index not in service.saved:
                if service.lost_at is not None:
                    raise BusError(f"service '{name}' lost (liveliness token dropped) while saving")
                now = time.monotonic()
                if now > deadline:
                    raise BusError(
                        f"service '{name}' did not save its state within {timeout_s:g} s"
                    )
                self._pump(deadline - now)
        finally:
            service.saving = None
        answer = service.saved.pop(index)
        if answer.error:
            raise BusError(f"service '{name}' failed to save its state: {answer.error}")
        path = self.state_dir / f"{name}.{index}.json"
        try:
            state = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise BusError(f"service '{name}': cannot read its saved state {path}: {exc}") from None
        path.unlink(missing_ok=True)
        if not isinstance(state, dict):
            raise BusError(f"service '{name}': its saved state {path} is not an object")
        state["values"] = save_inputs(service.values, name)
        return state

    def restore_inputs(self, name: str, values: Mapping[str, Mapping[int, np.ndarray]]) -> None:
        """Give a service the inputs it kept at a checkpoint (a resumed run)."""
        service = self._service(name)
        unknown = sorted(set(values) - set(service.values))
        if unknown:
            raise BusError(f"service '{name}': no connected input {', '.join(unknown)}")
        for port, kept in values.items():
            service.values[port] = dict(kept)

    def stop(self, name: str, timeout_s: float) -> dict[str, float]:
        """Ask a service to terminate; return its metrics. BusError if it does not answer."""
        service = self._service(name)
        self._put(service, STOP)
        deadline = time.monotonic() + timeout_s
        while service.final is None:
            now = time.monotonic()
            # The token's drop is a declaration and may overtake the final ack (data): grace.
            if service.lost_at is not None and now > service.lost_at + STOP_GRACE_S:
                raise BusError(f"service '{name}' lost (liveliness token dropped) while stopping")
            if now > deadline:
                raise BusError(f"service '{name}' did not stop within {timeout_s:g} s")
            self._pump(deadline - now)
        if service.final.error:
            raise BusError(f"service '{name}' failed while stopping: {service.final.error}")
        return {str(k): float(v) for k, v in service.final.metrics.items()}

    def close(self) -> None:
        """Drop the master's token (services then exit), close the session and remove the
        private bus's folder; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._waker.close()
        for entity in reversed([*self._declared, *self._publishers.values()]):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        self._declared.clear()
        self._publishers.clear()
        self.session.close()
        if self._private is not None:
            self._private.close()

    def _service(self, name: str) -> _Service:
        service = self._services.get(name)
        if service is None:
            known = ", ".join(self._services) or "none"
            raise BusError(f"unknown service '{name}' (registered: {known})")
        return service

    def _put(self, service: _Service, payload: bytes) -> None:
        service.publisher.put(
            payload, attachment=signature(service.key, service.tick_prefix, payload)
        )

    def _send_ready(self, service: _Service) -> None:
        """Send the service's pending tick once every stamp it names has arrived: per input,
        the value :func:`select_inputs` would give it (and the same pruning)."""
        assert service.pending is not None
        t_ns, phase, expect = service.pending
        values = service.values
        inputs = dict(service.initial)
        for port, stamp in expect.items():
            if stamp is None:
                continue
            arrived = values[port]
            value = arrived.get(stamp)
            if value is None:
                return  # not yet: the reply that carries it sends the tick (_route)
            inputs[port] = wire_values(value)
            if len(arrived) > 1:
                values[port] = {s: v for s, v in arrived.items() if s >= stamp}
        self._put(service, _encode(Tick(t_ns, phase, inputs)))
        service.pending = None
        service.outstanding = t_ns

    def _pump(self, remaining_s: float) -> None:
        """Handle what arrives: at least one reply, a liveliness change or a wake of the
        waker (at most POLL_S away while waiting, so the caller looks at the clock again),
        then everything queued. ``remaining_s`` is the caller's; the waker bounds the wait."""
        self._controls()
        replies = self._replies.handler
        sample = replies.try_recv()
        if sample is None:
            self._waker.waiting = True
            try:
                sample = replies.recv()
            finally:
                self._waker.waiting = False
        while sample is not None:
            self._reply(sample)
            sample = replies.try_recv()
        self._controls()

    def _controls(self) -> None:
        with contextlib.suppress(queue.Empty):
            while True:
                tag, key, kind, _, _ = self._inbox.get_nowait()
                self._control(tag, key, kind)

    def _reply(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        name = key.split("/")[2]
        guard = self.guard
        service = self._services.get(name)
        if service is None:
            if not (name == MASTER and payload == self._waker.token):
                guard.reject(key, "unexpected key")  # not a service of this run
            return
        if len(payload) > MAX_PAYLOAD_BYTES:
            guard.reject(key, "oversized")
            return
        refused = signed(service.key, service.ack_prefix, payload, attachment_bytes(sample))
        if refused is not None:
            guard.reject(key, refused)
            return
        try:
            reply = _decode_reply(payload)
        except msgspec.ValidationError:
            self._final(service, key, payload)
            return
        except msgspec.DecodeError:
            guard.reject(key, "malformed")
            return
        t_ns = reply.t_ns
        if t_ns != service.outstanding:
            guard.reject(key, "unasked stamp")
            return
        if reply.error is not None:
            service.outstanding = None
            service.error = (t_ns, reply.error)
            return
        outputs = self._outputs(service, reply.outputs)
        if outputs is None:
            guard.reject(key, "out of schema")
            return
        service.outstanding = None
        service.reply = (t_ns, (outputs, reply.events))
        guard.accepted += 1
        self._route(service, t_ns, outputs)

    def _control(self, tag: str, key: str, kind: zenoh.SampleKind) -> None:
        """A liveliness change, or something put where only a service may put."""
        if tag == "@forged":
            self.guard.reject(key, "unexpected key")
            return
        name = key.rsplit("/", 1)[-1]
        if kind == zenoh.SampleKind.PUT:
            self._alive.add(name)
            return
        self._alive.discard(name)
        service = self._services.get(name)
        if service is not None and service.final is None:
            service.lost_at = time.monotonic()

    def _final(self, service: _Service, key: str, payload: bytes) -> None:
        try:
            final = _decode_final(payload)
        except msgspec.DecodeError:
            try:
                saved = _decode_saved(payload)
            except msgspec.DecodeError:
                self.guard.reject(key, "out of schema")
                return
            if saved.saved != service.saving or saved.saved in service.saved:
                self.guard.reject(key, "unasked save")  # a replayed, future or repeated answer
                return
            service.saved[saved.saved] = saved
            return
        if final.stopped:
            service.final = final
        else:
            self.guard.reject(key, "out of schema")

    def _route(self, service: _Service, t_ns: int, outputs: dict[str, np.ndarray]) -> None:
        """A reply's outputs become their consumers' inputs (and may release a held tick)."""
        consumers = self._consumers
        for port, value in outputs.items():
            for consumer, input_name in consumers.get((service.name, port), ()):
                consumer.values[input_name][t_ns] = value
                if consumer.pending is not None:
                    self._send_ready(consumer)

    @staticmethod
    def _outputs(service: _Service, raw: dict[str, list[Any]]) -> dict[str, np.ndarray] | None:
        sizes = service.sizes
        if len(raw) != len(sizes):
            return None
        outputs = {}
        for port, size in sizes.items():
            values = raw.get(port)
            value = None if values is None else read_values(values, size)
            if value is None:
                return None
            outputs[port] = value
        return outputs
