"""Replaying a recording onto the zenoh bus: rate, loop, topic filter, time window, clock, pause.

Each message goes out on ``twin/<run>/<topic>`` (the recording's topic under the replay's run id)
with its channel's encoding, in file order (the master's schedule order). Pacing follows the
largest log time seen so far: a recording's file order is not sorted by log time (an FMU's
outputs are stamped one step ahead), and a replay must never wait for a time it has passed.

A finished recording is read by :func:`iter_messages`, a direct parse of its chunks (about three
times the rate of mcap's record reader, which builds an object per record); a recovered one goes
through :meth:`twin.recording.reader.Recording.messages`.
"""

from __future__ import annotations

import fnmatch
import math
import mmap
import re
import struct
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import zenoh

from twin.bus.lockstep import _config, check_name, open_session
from twin.core.messages import encode_json
from twin.recording.reader import (
    DAMAGE_ERRORS,
    MCAP_MAGIC,
    RecordedMessage,
    Recording,
    RecordingError,
)

_RESERVED = re.compile(r"[*$#?]")
MIN_CLOCK_PERIOD_NS = 1_000_000  # a faster sim-time clock would flood the bus
CLOCK_TOPIC = "@clock"
"""Key under ``twin/<run>/`` of the replay clock: ``{"t_ns": <sim time>}``."""

_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_OP_DATA_END = 0x0F
_OP_FOOTER = 0x02
_RECORD_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def iter_messages(
    recording: Recording, channel_ids: Iterable[int] | None = None
) -> Iterator[RecordedMessage]:
    """The messages of a recording in file order, optionally only those of ``channel_ids``."""
    topic_of = {c.channel_id: c.topic for c in recording.channels}
    for batch in iter_batches(recording, channel_ids):
        for channel_id, log_time, payload in batch:
            yield RecordedMessage(topic_of[channel_id], log_time, payload)


def iter_batches(
    recording: Recording, channel_ids: Iterable[int] | None = None
) -> Iterator[list[tuple[int, int, bytes]]]:
    """``(channel_id, log_time_ns, payload)`` lists in file order, one per chunk of the file."""
    topic_of = {c.channel_id: c.topic for c in recording.channels}
    wanted = set(topic_of if channel_ids is None else channel_ids)
    if not recording.complete:
        id_of = {c.topic: c.channel_id for c in recording.channels}
        topics = [topic_of[i] for i in sorted(wanted)]
        batch: list[tuple[int, int, bytes]] = []
        for topic, log_time, payload in recording.messages(topics):
            batch.append((id_of[topic], log_time, payload))
            if len(batch) >= 4096:
                yield batch
                batch = []
        yield batch
        return
    with (
        recording.path.open("rb") as handle,
        mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) as data,
    ):
        pos = len(MCAP_MAGIC)
        size = len(data)
        while pos + _RECORD_HEAD.size <= size:
            start = pos
            try:
                opcode, length = _RECORD_HEAD.unpack_from(data, pos)
                body = pos + _RECORD_HEAD.size
                pos = body + length
                if pos > size:
                    raise ValueError(f"a record of {length} bytes runs past the end of the file")
                if opcode == _OP_CHUNK:
                    batch = _chunk_batch(recording, data, body, pos, wanted)
                elif opcode == _OP_MESSAGE:
                    batch = _chunk_messages(bytes(data[start:pos]), wanted)
                elif opcode in (_OP_DATA_END, _OP_FOOTER):
                    return
                else:
                    continue
            except DAMAGE_ERRORS as exc:
                raise RecordingError(
                    f"{recording.path}: damaged record at byte {start} ({type(exc).__name__}: "
                    f"{exc}); the messages before it were read"
                ) from None
            yield batch


_MAX_CHUNK_BYTES = 1 << 31


def _chunk_batch(
    recording: Recording, data: Any, body: int, end: int, wanted: set[int]
) -> list[tuple[int, int, bytes]]:
    import zstandard

    _, _, raw_size, _, n = _CHUNK_HEAD.unpack_from(data, body)
    at = body + _CHUNK_HEAD.size
    compression = bytes(data[at : at + n]).decode()
    records = data[at + n + 8 : end]
    if raw_size > _MAX_CHUNK_BYTES:
        raise ValueError(f"a chunk claims {raw_size} bytes uncompressed")
    if compression == "zstd":
        declared = zstandard.frame_content_size(records)
        if declared > raw_size:
            raise ValueError(f"the zstd frame claims {declared} bytes, the chunk {raw_size}")
        records = zstandard.ZstdDecompressor().decompress(records, max_output_size=raw_size)
    elif compression == "lz4":
        import lz4.frame

        records = lz4.frame.decompress(records)
    elif compression:
        raise RecordingError(
            f"{recording.path}: chunk compression {compression!r} is not supported"
        )
    return _chunk_messages(bytes(records), wanted)


def _chunk_messages(records: bytes, wanted: set[int]) -> list[tuple[int, int, bytes]]:
    out: list[tuple[int, int, bytes]] = []
    append = out.append
    unpack_record = _RECORD_HEAD.unpack_from
    unpack_message = _MESSAGE_HEAD.unpack_from
    pos = 0
    size = len(records)
    while pos < size:
        opcode, length = unpack_record(records, pos)
        body = pos + 9
        pos = body + length
        if pos > size:
            raise ValueError(f"a record of {length} bytes runs past the end of its chunk")
        if opcode == _OP_MESSAGE:
            channel_id, _, log_time, _ = unpack_message(records, body)
            if channel_id in wanted:
                append((channel_id, log_time, records[body + 22 : pos]))
    return out


@dataclass(frozen=True)
class TopicFilter:
    """Which topics a replay publishes: any of ``globs`` (fnmatch), or ``regex`` (re.search).

    Neither given: every topic.
    """

    globs: tuple[str, ...] = ()
    regex: str | None = None

    def __post_init__(self) -> None:
        if self.regex is not None:
            try:
                re.compile(self.regex)
            except re.error as exc:
                raise RecordingError(f"--regex {self.regex!r}: not a valid regex ({exc})") from None

    def matches(self, topic: str) -> bool:
        if not self.globs and self.regex is None:
            return True
        if any(fnmatch.fnmatchcase(topic, g) for g in self.globs):
            return True
        return self.regex is not None and re.search(self.regex, topic) is not None


@dataclass(frozen=True)
class ReplayOptions:
    """How to replay.

    Parameters
    ----------
    rate : float
        Sim seconds per wall second (1: real time, 10: ten times faster); 0 as fast as possible.
    loop : bool
        Start again from the window's start after its end (until stopped).
    topics : TopicFilter
    start_offset_ns : int
        Start of the half-open window ``[start, end)``, from the recording's first log time.
    end_ns : int or None
        End of the window, also from the recording's first log time; None: the recording's end.
    clock_period_ns : int
        Sim-time period of the ``@clock`` messages; 0: no clock.
    loops : int or None
        With ``loop``, stop after this many passes (None: never; tests and benchmarks).
    """

    rate: float = 1.0
    loop: bool = False
    topics: TopicFilter = TopicFilter()
    start_offset_ns: int = 0
    end_ns: int | None = None
    clock_period_ns: int = 10_000_000
    loops: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate >= 0):
            raise RecordingError(
                f"--rate: expected a finite number >= 0 (0: as fast as possible), got {self.rate}"
            )
        if 0 < self.clock_period_ns < MIN_CLOCK_PERIOD_NS:
            raise RecordingError(
                f"--clock-period: expected at least 1 ms (or --no-clock), got "
                f"{self.clock_period_ns} ns"
            )
        if self.start_offset_ns < 0:
            raise RecordingError(f"--start: expected >= 0, got {self.start_offset_ns} ns")
        if self.end_ns is not None and self.end_ns <= self.start_offset_ns:
            raise RecordingError(
                f"--end: expected after --start ({self.start_offset_ns / 1e9:g} s), "
                f"got {self.end_ns / 1e9:g} s"
            )


@dataclass(frozen=True)
class ReplayStats:
    """What a replay published."""

    messages: int
    passes: int
    sim_span_ns: int
    wall_s: float
    paused_s: float
    cpu_s: float = 0.0
    """CPU time of this process (all its threads, zenoh's included) during the replay."""

    @property
    def real_time_factor(self) -> float:
        active = self.wall_s - self.paused_s
        return self.sim_span_ns / 1e9 / active if active > 0 else float("inf")


class PauseControl:
    """Pause and resume a replay from another thread (the keyboard); ``stop`` ends it."""

    def __init__(self) -> None:
        self._running = threading.Event()
        self._running.set()
        self.stopped = False

    @property
    def paused(self) -> bool:
        return not self._running.is_set()

    def toggle(self) -> bool:
        """Pause if running, resume if paused; return the new paused state."""
        if self._running.is_set():
            self._running.clear()
        else:
            self._running.set()
        return self.paused

    def stop(self) -> None:
        self.stopped = True
        self._running.set()

    def wait_running(self) -> float:
        """Block while paused; return how long (s)."""
        if self._running.is_set():
            return 0.0
        started = time.perf_counter()
        self._running.wait()
        return time.perf_counter() - started


class ReplayTarget(Protocol):
    """Where a replay sends messages: the bus (:class:`BusPublisher`) or a list in tests."""

    def channel(self, topic: str) -> Callable[[bytes], None]:
        """A function that publishes one payload on ``topic``."""
        ...

    def clock(self, t_ns: int) -> None:
        """Publish the replay clock."""
        ...


def replay(
    recording: Recording,
    target: ReplayTarget,
    options: ReplayOptions,
    *,
    control: PauseControl | None = None,
    progress: Callable[[int], None] | None = None,
) -> ReplayStats:
    """Publish a recording's messages, paced by ``options.rate``; see :class:`ReplayOptions`.

    ``target.clock(t_ns)`` is called every ``clock_period_ns`` of sim time, ``progress(t_ns)``
    about every 100 ms of wall time.
    """
    if recording.start_time_ns is None:
        raise RecordingError(f"{recording.path} has no messages to replay")
    origin = recording.start_time_ns
    window_start = origin + options.start_offset_ns
    window_end = origin + options.end_ns if options.end_ns is not None else 2**63
    channels = [c for c in recording.channels if options.topics.matches(c.topic)]
    if not channels:
        raise RecordingError(
            f"{recording.path}: no topic matches the filter (topics: {', '.join(recording.topics)})"
        )
    put = {c.channel_id: target.channel(c.topic) for c in channels}
    control = control or PauseControl()
    rate = options.rate
    clock_period = options.clock_period_ns
    count = passes = 0
    paused = 0.0
    span = 0
    wall_start = time.perf_counter()
    cpu_start = time.process_time()
    next_progress = wall_start
    perf = time.perf_counter
    while True:
        passes += 1
        pass_wall = perf()
        pass_paused = paused
        latest = window_start
        next_clock = window_start if clock_period > 0 else 2**63
        for batch in iter_batches(recording, put):
            for channel_id, log_time, payload in batch:
                if log_time < window_start or log_time >= window_end:
                    continue
                if log_time > latest:
                    latest = log_time
                    if control.paused or control.stopped:
                        paused += control.wait_running()
                        if control.stopped:
                            break
                    if rate > 0:
                        due = pass_wall + (latest - window_start) / 1e9 / rate
                        ahead = due + (paused - pass_paused) - perf()
                        if ahead > 0.001:
                            time.sleep(ahead)
                    while next_clock <= latest:
                        target.clock(next_clock)
                        next_clock += clock_period
                put[channel_id](payload)
                count += 1
            if control.stopped:
                break
            if progress is not None and perf() >= next_progress:
                progress(latest)
                next_progress = perf() + 0.1
        span += latest - window_start
        if control.stopped or not options.loop:
            break
        if options.loops is not None and passes >= options.loops:
            break
    return ReplayStats(
        count, passes, span, perf() - wall_start, paused, time.process_time() - cpu_start
    )


class BusPublisher:
    """Publishes replayed messages on a zenoh session under ``twin/<run_id>/``.

    Parameters
    ----------
    recording : Recording
        Gives each topic's encoding (``application/json;twin.<Type>`` for the twin's JSON
        channels, ``application/<encoding>;<schema>`` otherwise).
    run_id : str
    listen : str or None
        Endpoint to listen on (``tcp/127.0.0.1:7447``); None: a free loopback port.
    connect : sequence of str
        Endpoints to connect to as well (another peer or a router).
    """

    def __init__(
        self,
        recording: Recording,
        run_id: str,
        listen: str | None = None,
        connect: Iterable[str] = (),
    ):
        self.run_id = check_name("run id", run_id)
        self._zenoh = zenoh
        if listen is None:
            self.session, self.endpoint = open_session(listen=True, connect=list(connect))
        else:
            try:
                self.session = zenoh.open(_config("peer", [listen], list(connect)))
            except zenoh.ZError as exc:
                raise RecordingError(f"--listen {listen}: cannot open it ({exc})") from None
            self.endpoint = listen
        self._encodings = {
            c.topic: _encoding(c.message_encoding, c.schema_name) for c in recording.channels
        }
        self._publishers: dict[str, Any] = {}

    def key(self, topic: str) -> str:
        """``twin/<run>/<topic>``, with the topic made a valid zenoh key: empty chunks dropped
        (``/aurora/pose``, a ROS topic, becomes ``aurora/pose``) and the characters zenoh
        reserves (``* $ # ?``) replaced by ``_``."""
        chunks = [_RESERVED.sub("_", c) for c in topic.split("/") if c]
        return f"twin/{self.run_id}/{'/'.join(chunks) or '_'}"

    def _publisher(self, topic: str) -> Any:
        publisher = self._publishers.get(topic)
        if publisher is None:
            try:
                publisher = self.session.declare_publisher(
                    self.key(topic),
                    encoding=self._encodings.get(topic, "application/json"),
                    congestion_control=self._zenoh.CongestionControl.BLOCK,
                    reliability=self._zenoh.Reliability.RELIABLE,
                )
            except self._zenoh.ZError as exc:
                raise RecordingError(
                    f"topic {topic!r} cannot be published as {self.key(topic)!r} ({exc})"
                ) from None
            self._publishers[topic] = publisher
        return publisher

    def channel(self, topic: str) -> Callable[[bytes], None]:
        return self._publisher(topic).put

    def clock(self, t_ns: int) -> None:
        self._publisher(CLOCK_TOPIC).put(encode_json({"t_ns": int(t_ns)}))

    def close(self) -> None:
        for publisher in self._publishers.values():
            publisher.undeclare()
        self._publishers = {}
        self.session.close()

    def __enter__(self) -> BusPublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _encoding(message_encoding: str, schema_name: str) -> str:
    if message_encoding == "json" and schema_name.startswith("twin."):
        return f"application/json;{schema_name}"
    return f"application/{message_encoding or 'octet-stream'};{schema_name}"
