"""The zenoh bus between the master and its services, in lock-step.

Topology: the master's session is a zenoh peer listening on a free loopback port of its own (one
port per run, multicast scouting off, so parallel runs never hear each other); every service
session is a zenoh *client* of that endpoint. The star is deliberate: a service's subscriptions
travel to the master on the same link, before its liveliness token, and the master forwards them
to every other service before it sends any tick (each link is FIFO). So once :meth:`BusMaster.
wait_alive` returns, a service's output reaches every service that consumes it. In a peer mesh
(services listening, gossip) the service-to-service links come up on their own schedule and the
first messages of a chain are lost now and then (measured: 1 in 20 fresh runs).

Keys, all under ``twin/<run>/``:

- ``<component>/<port>``: a port value, :func:`twin.core.messages.encode_value`, stamped in sim ns;
- ``<service>/@tick``: master to service, ``{"t_ns", "phase", "expect": {input: stamp or null}}``
  or ``{"stop": true}``;
- ``<service>/@ack``: service to master, ``{"t_ns", "events": [[name, data], ...], "error"}``;
  after a stop ``{"t_ns": null, "stopped": true, "metrics": {...}}``;
- ``@alive/<name>``: liveliness tokens of the master (``master``) and of each service.

Zenoh callbacks only copy the payload into one unbounded queue per endpoint (nothing to leave
undrained, nothing that can stall the session); all decoding, stepping and waiting happens in
the owner's loop, which wakes as soon as anything arrives and looks at the clock at least every
``POLL_S``, so a dropped liveliness token ends a wait within milliseconds.
"""

from __future__ import annotations

import contextlib
import json
import queue
import re
import socket
import time
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from twin.bus.safety import MessageGuard
from twin.bus.security import apply_security
from twin.core.component import Interface, PortSpec
from twin.core.errors import BusError
from twin.core.messages import encode_json, encode_value, encoding_tag

MASTER = "master"
"""Name of the master's liveliness token (``twin/<run>/@alive/master``)."""

JSON_ENCODING = "application/json"
POLL_S = 0.05
"""Longest a wait blocks without looking at the clock again."""
STOP_GRACE_S = 1.0
"""How long a stopping service's final ack may trail the drop of its liveliness token."""

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")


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
    """Open a loopback zenoh session.

    Parameters
    ----------
    listen : bool
        True for the master: a peer listening on ``tcp/127.0.0.1:<free port>``. False for a
        service: a client of the ``connect`` endpoints, listening nowhere.
    connect : sequence of str
        Endpoints to connect to (``tcp/127.0.0.1:7447``); required when ``listen`` is False.

    Returns
    -------
    session : zenoh.Session
    endpoint : str
        The endpoint the session listens on, for services to connect to; ``""`` for a client.

    ``security`` (a :class:`twin.bus.security.BusSecurity` with ``listen`` set) replaces the
    loopback port by its endpoint and adds TLS, credentials and, when listening, access control.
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


Inbox = queue.SimpleQueue  # items: (tag, key, kind, payload bytes)


def enqueue(inbox: Inbox, tag: Any) -> zenoh.handlers.Callback:
    """A zenoh callback that only copies the sample into ``inbox``, tagged, and returns.

    It runs on zenoh's own thread (``indirect=False``): it never blocks (an unbounded queue) and
    calls no zenoh API, so it cannot stall the session, and it halves the tick round trip
    against a relay through a per-subscriber Python thread (measured 100 vs 250 us median).
    """

    def callback(sample: zenoh.Sample) -> None:
        inbox.put((tag, str(sample.key_expr), sample.kind, sample.payload.to_bytes()))

    return zenoh.handlers.Callback(callback, indirect=False)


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


@dataclass
class _Service:
    name: str
    interface: Interface
    output_keys: dict[str, PortSpec]
    acks: dict[int, dict[str, Any]] = field(default_factory=dict)
    outputs: dict[str, dict[int, np.ndarray]] = field(default_factory=dict)
    final: dict[str, Any] | None = None
    lost_at: float | None = None
    """When its liveliness token dropped (monotonic s), before any final ack."""


class BusMaster:
    """The master's end of the bus: publishes inputs and ticks, collects outputs and acks.

    Not thread-safe: one thread (the master's loop) calls every method.

    Parameters
    ----------
    run_id : str
        Key chunk that names this run (``twin/<run_id>/...``); :func:`new_run_id` makes one.
    """

    def __init__(self, run_id: str, security: Any = None):
        self.run_id = check_name("run id", run_id)
        self.security = security  # twin.bus.security.BusSecurity when the bus leaves loopback
        self.session, self.endpoint = open_session(listen=True, security=security)
        self._inbox: Inbox = queue.SimpleQueue()
        self._services: dict[str, _Service] = {}
        self._alive: set[str] = set()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._closed = False
        self.guard = MessageGuard()  # service outputs and acks that do not fit: dropped, counted
        self._declared: list[Any] = [
            self.session.liveliness().declare_token(alive_key(run_id, MASTER)),
            self.session.liveliness().declare_subscriber(
                alive_key(run_id, "*"), enqueue(self._inbox, "@alive"), history=True
            ),
        ]

    def __enter__(self) -> BusMaster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def publish(self, component: str, port: PortSpec, stamp_ns: int, value: np.ndarray) -> None:
        """Publish an in-master output on ``twin/<run>/<component>/<port>`` stamped ``stamp_ns``."""
        key = source_key(self.run_id, component, port.name)
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = declare_value_publisher(self.session, key, port)
            self._publishers[key] = publisher
        publisher.put(encode_value(port, stamp_ns, np.asarray(value, dtype=float)))

    def register_service(self, name: str, interface: Interface) -> None:
        """Listen to a service's outputs and acks; call before its first tick."""
        check_name("service name", name)
        if name in self._services:
            raise BusError(f"service '{name}' is registered twice")
        outputs = {source_key(self.run_id, name, p.name): p for p in interface.outputs}
        service = _Service(
            name, interface, outputs, outputs={p.name: {} for p in interface.outputs}
        )
        self._services[name] = service
        for key in outputs:
            self._declared.append(self.session.declare_subscriber(key, enqueue(self._inbox, name)))
        self._declared.append(
            self.session.declare_subscriber(ack_key(self.run_id, name), enqueue(self._inbox, name))
        )
        self._publishers[tick_key(self.run_id, name)] = declare_json_publisher(
            self.session, tick_key(self.run_id, name)
        )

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
        """Ask a service to step at ``t_ns`` with, per input, the exact stamp to use (or None)."""
        self._service(name)
        message = {"t_ns": int(t_ns), "phase": phase, "expect": dict(expect)}
        self._publishers[tick_key(self.run_id, name)].put(encode_json(message))

    def wait(
        self, name: str, t_ns: int, deadline_s: float
    ) -> tuple[dict[str, np.ndarray], list[tuple[str, dict[str, Any]]]]:
        """Wait for a service's ack of tick ``t_ns`` and all its outputs stamped ``t_ns``.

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
        service = self._service(name)
        deadline = time.monotonic() + deadline_s
        while True:
            ack = service.acks.get(t_ns)
            if ack is not None and ack.get("error"):
                raise BusError(f"service '{name}' failed at {sim_time(t_ns)}: {ack['error']}")
            if ack is not None and all(t_ns in v for v in service.outputs.values()):
                outputs = {port: values[t_ns] for port, values in service.outputs.items()}
                self._forget_until(service, t_ns)
                return outputs, [(str(e[0]), dict(e[1])) for e in ack.get("events", [])]
            if service.lost_at is not None:
                raise BusError(
                    f"service '{name}' lost (liveliness token dropped) at {sim_time(t_ns)}"
                )
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise BusError(
                    f"service '{name}' missed its {deadline_s:g} s deadline at {sim_time(t_ns)}"
                )
            self._pump(remaining)

    def stop(self, name: str, timeout_s: float) -> dict[str, float]:
        """Ask a service to terminate; return its metrics. BusError if it does not answer."""
        service = self._service(name)
        self._publishers[tick_key(self.run_id, name)].put(encode_json({"stop": True}))
        deadline = time.monotonic() + timeout_s
        while service.final is None:
            now = time.monotonic()
            # The token's drop is a declaration and may overtake the final ack (data): grace.
            if service.lost_at is not None and now > service.lost_at + STOP_GRACE_S:
                raise BusError(f"service '{name}' lost (liveliness token dropped) while stopping")
            if now > deadline:
                raise BusError(f"service '{name}' did not stop within {timeout_s:g} s")
            self._pump(deadline - now)
        if service.final.get("error"):
            raise BusError(f"service '{name}' failed while stopping: {service.final['error']}")
        return {str(k): float(v) for k, v in (service.final.get("metrics") or {}).items()}

    def close(self) -> None:
        """Drop the master's token (services then exit) and close the session; idempotent."""
        if self._closed:
            return
        self._closed = True
        for entity in reversed([*self._declared, *self._publishers.values()]):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        self._declared.clear()
        self._publishers.clear()
        self.session.close()

    def _service(self, name: str) -> _Service:
        service = self._services.get(name)
        if service is None:
            known = ", ".join(self._services) or "none"
            raise BusError(f"unknown service '{name}' (registered: {known})")
        return service

    def _forget_until(self, service: _Service, t_ns: int) -> None:
        service.acks = {t: a for t, a in service.acks.items() if t > t_ns}
        for port, values in service.outputs.items():
            service.outputs[port] = {t: v for t, v in values.items() if t > t_ns}

    def _drain(self) -> None:
        with contextlib.suppress(queue.Empty):
            while True:
                self._handle(self._inbox.get_nowait())

    def _pump(self, remaining_s: float) -> None:
        """Handle whatever arrives within ``remaining_s`` (at most POLL_S), then all queued."""
        try:
            self._handle(self._inbox.get(timeout=max(0.0, min(remaining_s, POLL_S))))
        except queue.Empty:
            return
        self._drain()

    def _handle(self, item: tuple[Any, str, zenoh.SampleKind, bytes]) -> None:
        tag, key, kind, payload = item
        if tag == "@alive":
            name = key.rsplit("/", 1)[-1]
            if kind == zenoh.SampleKind.PUT:
                self._alive.add(name)
                return
            self._alive.discard(name)
            service = self._services.get(name)
            if service is not None and service.final is None:
                service.lost_at = time.monotonic()
            return
        service = self._services[tag]
        if key.endswith("/@ack"):
            ack = self.guard.decode(key, payload)
            if ack is None:
                return
            t_ns = ack.get("t_ns")
            if ack.get("stopped") is True:
                service.final = ack
            elif isinstance(t_ns, int) and not isinstance(t_ns, bool) and _valid_ack(ack):
                service.acks[t_ns] = ack
            else:
                self.guard.reject(key, "out of schema")
            return
        port = service.output_keys[key]
        checked = self.guard.value(key, port.fields, payload)
        if checked is not None:
            service.outputs[port.name][checked[0]] = checked[1]


def _valid_ack(ack: Mapping[str, Any]) -> bool:
    """``{"t_ns", "events": [[name, {data}], ...], "error": str or null}``."""
    events, error = ack.get("events"), ack.get("error")
    if set(ack) != {"t_ns", "events", "error"} or not (error is None or isinstance(error, str)):
        return False
    return isinstance(events, list) and all(
        isinstance(e, list) and len(e) == 2 and isinstance(e[0], str) and isinstance(e[1], dict)
        for e in events
    )
