"""JSON messages on zenoh keys, for hardware adapters and the gateways (or emulators) they talk to.

Components never touch zenoh: an adapter or an emulator opens a :class:`KeyLink` and gets
publishers that never drop, inboxes that only queue (callbacks copy the payload and return), a
liveliness token, and a watch on someone else's token. The keys and messages of one protocol are
the protocol's business (``docs/hil-protocol.md`` for the transmission gateway).
"""

from __future__ import annotations

import contextlib
import queue
import time
from collections.abc import Callable, Mapping
from typing import Any

import zenoh

from twin.bus.lockstep import declare_json_publisher, open_session
from twin.bus.security import BusSecurity
from twin.core.messages import encode_json


class LivelinessWatch:
    """Whether a liveliness token is alive; ``lost_at`` (perf_counter s) once it dropped."""

    def __init__(self) -> None:
        self.seen = False
        self.alive = False
        self.lost_at: float | None = None

    def callback(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.seen = self.alive = True
        else:
            self.alive = False
            if self.lost_at is None:
                self.lost_at = time.perf_counter()


class KeyLink:
    """A zenoh client session to ``endpoint`` (or an open session) for a device protocol."""

    def __init__(
        self,
        endpoint: str | None = None,
        session: zenoh.Session | None = None,
        security: Mapping[str, Any] | None = None,
    ):
        if session is None:
            if not endpoint:
                raise ValueError("KeyLink needs an endpoint or a session")

            secured = BusSecurity.from_mapping(security) if security else None
            session, _ = open_session(listen=False, connect=[endpoint], security=secured)
            self._owns = True
        else:
            self._owns = False
        self.session = session
        self._declared: list[Any] = []

    def publisher(self, key: str) -> Callable[[Mapping[str, Any]], None]:
        publisher = declare_json_publisher(self.session, key)
        self._declared.append(publisher)

        def put(message: Mapping[str, Any]) -> None:
            publisher.put(encode_json(message))

        return put

    def inbox(self, key: str) -> queue.SimpleQueue[bytes]:
        """Every payload published on ``key``, in arrival order."""
        box: queue.SimpleQueue[bytes] = queue.SimpleQueue()

        def callback(sample: zenoh.Sample) -> None:
            box.put(sample.payload.to_bytes())

        handler = zenoh.handlers.Callback(callback, indirect=False)
        self._declared.append(self.session.declare_subscriber(key, handler))
        return box

    def token(self, key: str) -> None:
        self._declared.append(self.session.liveliness().declare_token(key))

    def watch(self, key: str) -> LivelinessWatch:
        watch = LivelinessWatch()
        self._declared.append(
            self.session.liveliness().declare_subscriber(key, watch.callback, history=True)
        )
        return watch

    def close(self) -> None:
        for entity in reversed(self._declared):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        self._declared.clear()
        if self._owns:
            self.session.close()


def drain(box: queue.SimpleQueue[bytes]) -> list[bytes]:
    out = []
    with contextlib.suppress(queue.Empty):
        while True:
            out.append(box.get_nowait())
    return out
