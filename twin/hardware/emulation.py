"""Device emulators in their own process, and the side channel that feeds them the truth.

A real tracker senses a real needle; an emulated one must be told where the simulated needle is.
The runner publishes the inputs of an emulated hardware component (its ``true_tip2em``) on the
side channel ``twin/<run>/<component>/@truth/<port>`` at each of its steps; the emulator process
(``twin emulate``) subscribes to them, and speaks to the adapter only through the device's own
interface (a serial port, a zenoh key protocol), never through the twin.

The emulator function is ``package.module:function`` with the signature
``function(spec: EmulatorSpec, truth: TruthFeed, ready: Callable[[dict], None]) -> None``; it
calls ``ready(settings)`` once the device can be reached (settings for the adapter's
:meth:`~twin.hardware.sources.HardwareAdapter.connect`, e.g. ``{"serial_port": "/dev/pts/3"}``),
then runs
until ``truth.stopped`` (the master's liveliness token dropped) or it is killed. The host prints
the settings as one JSON line on stdout: the runner reads it to connect the adapter.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import json
import os
import select
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from twin.bus.lockstep import MASTER, alive_key, open_session
from twin.bus.security import BusSecurity
from twin.core.errors import BusError, TwinError

READY_TIMEOUT_S = 20.0


def truth_key(run_id: str, component: str, port: str) -> str:
    return f"twin/{run_id}/{component}/@truth/{port}"


@dataclass(frozen=True)
class EmulatorSpec:
    """What an emulator process needs; JSON-serializable (``twin emulate --spec-json``)."""

    emulator: str
    run_id: str
    endpoint: str
    component: str
    params: dict[str, Any] = field(default_factory=dict)
    period_ns: int = 0
    seed: int = 0
    truth_ports: dict[str, list[str]] = field(default_factory=dict)
    """``port -> fields`` of each side-channel input."""
    settings: dict[str, Any] = field(default_factory=dict)
    security: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> EmulatorSpec:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise TwinError(f"emulator spec: expected JSON, got {text[:60]!r} ({exc})") from None
        names = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(data, dict) or set(data) - names:
            raise TwinError(
                f"emulator spec: expected an object with keys {', '.join(sorted(names))}"
            )
        return cls(**data)


class TruthFeed:
    """The latest side-channel value of each truth port, updated by zenoh callbacks.

    ``latest(port)`` returns ``(stamp_ns, value)`` (``(None, None)`` before the first); it is
    thread-safe. ``stopped`` becomes True when the master's liveliness token drops.
    """

    def __init__(self, spec: EmulatorSpec):
        self._lock = threading.Lock()
        self._values: dict[str, tuple[int, np.ndarray]] = {}
        self._fields = {port: tuple(fields) for port, fields in spec.truth_ports.items()}
        self.received = 0
        self.rejected = 0
        self.stopped = False
        self._master_seen = False

        security = BusSecurity.from_mapping(spec.security) if spec.security else None
        self.session, _ = open_session(listen=False, connect=[spec.endpoint], security=security)
        self._declared: list[Any] = []
        for port in self._fields:
            key = truth_key(spec.run_id, spec.component, port)
            self._declared.append(self.session.declare_subscriber(key, self._on_value(port)))

        def on_alive(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                self._master_seen = True
            else:
                self.stopped = True

        liveliness = self.session.liveliness()
        self._declared.append(
            liveliness.declare_subscriber(alive_key(spec.run_id, MASTER), on_alive, history=True)
        )
        self._declared.append(
            liveliness.declare_token(alive_key(spec.run_id, f"{spec.component}.device"))
        )

    def _on_value(self, port: str) -> Callable[[Any], None]:
        fields = self._fields[port]

        def callback(sample: Any) -> None:
            try:
                message = json.loads(sample.payload.to_bytes())
                value = np.array([float(message[f]) for f in fields])
                stamp = int(message["stamp_ns"])
            except (ValueError, KeyError, TypeError):
                self.rejected += 1
                return
            if not np.all(np.isfinite(value)):
                self.rejected += 1
                return
            with self._lock:
                self._values[port] = (stamp, value)
                self.received += 1

        return callback

    def latest(self, port: str) -> tuple[int | None, np.ndarray | None]:
        with self._lock:
            return self._values.get(port, (None, None))

    def close(self) -> None:
        for entity in reversed(self._declared):
            with contextlib.suppress(Exception):
                entity.undeclare()
        self.session.close()


def load_emulator(path: str) -> Callable[..., None]:
    module_name, _, attr = path.partition(":")
    try:
        function = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise TwinError(f"unknown emulator '{path}': {exc}") from None
    return function


def serve_emulator(spec: EmulatorSpec) -> None:
    """Run one emulator in this process (``twin emulate``); prints its ready line on stdout."""
    function = load_emulator(spec.emulator)
    truth = TruthFeed(spec)

    def ready(settings: Mapping[str, Any]) -> None:
        sys.stdout.write(json.dumps(dict(settings)) + "\n")
        sys.stdout.flush()

    try:
        function(spec, truth, ready)
    finally:
        truth.close()


def spawn_emulator(spec: EmulatorSpec) -> subprocess.Popen[bytes]:
    """Start ``python -m twin emulate --spec-json ...`` with this process's ``sys.path``."""
    paths = [os.path.abspath(p or os.curdir) for p in sys.path]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        dict.fromkeys([*(p for p in paths if os.path.isdir(p)), env.get("PYTHONPATH", "")])
    ).rstrip(os.pathsep)
    command = [sys.executable, "-m", "twin", "emulate", "--spec-json", spec.to_json()]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE)


def read_ready(process: subprocess.Popen[bytes], name: str, timeout_s: float) -> dict[str, Any]:
    """The settings an emulator prints once ready; BusError if it dies or stays silent."""
    assert process.stdout is not None
    deadline = time.monotonic() + timeout_s
    line = b""
    while not line.endswith(b"\n"):
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise BusError(f"emulator of '{name}' was not ready within {timeout_s:g} s")
        ready, _, _ = select.select([process.stdout], [], [], min(remaining, 0.1))
        if ready:
            chunk = os.read(process.stdout.fileno(), 4096)
            if not chunk:
                status = process.wait(timeout=5.0)
                raise BusError(f"emulator of '{name}' exited with status {status} before ready")
            line += chunk
        elif process.poll() is not None:
            raise BusError(
                f"emulator of '{name}' exited with status {process.returncode} before ready"
            )
    try:
        settings = json.loads(line.decode().strip().splitlines()[-1])
    except (ValueError, IndexError):
        raise BusError(f"emulator of '{name}': expected a JSON ready line, got {line!r}") from None
    if not isinstance(settings, dict):
        raise BusError(f"emulator of '{name}': expected a JSON object, got {settings!r}")
    return settings
