"""Writing a run to MCAP: one channel per signal, JSON messages with their JSON Schema.

One :class:`Recorder` owns the only mcap ``Writer`` of its file (foxglove-sdk's writer cannot share
a file with it). Messages go into zstd-compressed chunks in the order :meth:`Recorder.write` is
called, which is the master's deterministic schedule order. After a write, once ``flush_interval_s``
of wall time has passed since the last flush, the chunk in progress is closed and the file object
flushed, so a killed writer loses about that much data; :func:`twin.recording.reader.open_recording`
recovers the rest.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import platform
import struct
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from twin.core.messages import ENCODING, schema_bytes
from twin.recording.reader import FMU_SHA256_PREFIX, RUN_METADATA, VERSION_PREFIX, RecordingError

SCHEMA_ENCODING = "jsonschema"
RECORDED_PACKAGES = ("needle-twin", "mcap", "fmpy", "casadi", "eclipse-zenoh", "numpy", "scipy")
_SEQUENCE_MODULUS = 2**32  # MCAP's message sequence field is a uint32
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIXED_BYTES = 2 + 4 + 8 + 8
_MESSAGE_RECORD_BYTES = 1 + 8 + _MESSAGE_FIXED_BYTES  # opcode, length, then the fixed fields
_INDEX_HEAD = struct.Struct("<HI")  # channel, byte length of the (time, offset) records
_MESSAGE_HEAD_DTYPE = np.dtype(
    {
        "names": ["opcode", "length", "channel", "sequence", "log_time", "publish_time"],
        "formats": ["u1", "<u8", "<u2", "<u4", "<u8", "<u8"],
        "offsets": [0, 1, 9, 11, 15, 23],
        "itemsize": _MESSAGE_RECORD_BYTES,
    }
)
"""A Message record's head (opcode, record length, channel, sequence, log and publish time),
as one row of a numpy array."""


class _MessageIndex(MessageIndex):
    """A chunk's message index kept as blocks of ``(log time, offset)`` rows (uint64 arrays,
    :class:`_ChunkAppender` adds one per commit) and written in one piece: the bytes of mcap's
    ``MessageIndex.write``, which packs each record with two calls."""

    def __init__(self, channel_id: int):
        super().__init__(channel_id, [])
        self.blocks: list[np.ndarray] = []

    def write(self, stream: Any) -> None:
        data = np.concatenate(self.blocks).astype("<u8").tobytes() if self.blocks else b""
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write(_INDEX_HEAD.pack(self.channel_id, len(data)))
        stream.write(data)
        stream.finish_record()


class _ChunkAppender:
    """Appends Message records to the chunk of an mcap ``Writer`` without its per-message objects.

    ``Writer.add_message`` builds a record object and packs its fields one by one (about 18 us a
    message here, more than the rest of a 250 Hz tick). This keeps each message's channel, time
    and payload in lists, counts the chunk's bytes, and writes the pending messages into the
    chunk at once (:meth:`commit`: headers, message index, statistics and the chunk's time range
    computed with numpy, one buffer write) when the chunk fills up, before anything else goes
    into the chunk (a channel), and at a flush. The chunks close where ``add_message`` closes
    them and each message gets the sequence number it would have had, so the file is
    byte-identical (``tests/unit/test_recorder.py`` compares both). It reads the writer's private
    state, so it is only used when that state looks as expected (mcap 1.x); otherwise the
    recorder uses ``add_message``.
    """

    def __init__(self, writer: Writer):
        self._stats = writer._Writer__statistics  # type: ignore[attr-defined]
        self._chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
        self.chunk_size = int(writer._Writer__chunk_size)  # type: ignore[attr-defined]
        self._finalize = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
        if self._chunk is None or not hasattr(self._chunk.record_writer, "_buffer"):
            raise AttributeError("the writer has no chunk builder with a buffer")
        # the pending messages; the lists are kept (cleared in place), callers hold them
        self.channels: list[int] = []
        self.times: list[int] = []
        self.payloads: list[bytes] = []
        self.sequence = 0  # the first pending message's
        self.size = 0  # the chunk's bytes, the pending records' included
        self.sync()

    @classmethod
    def attach(cls, writer: Writer) -> _ChunkAppender | None:
        try:
            return cls(writer)
        except AttributeError:
            return None

    def sync(self) -> None:
        """Take the chunk's byte count again after the writer wrote into it (a channel)."""
        self.size = self._chunk.record_writer._buffer.tell() + sum(
            _MESSAGE_RECORD_BYTES + len(p) for p in self.payloads
        )

    def append(self, channel_id: int, time_ns: int, data: bytes) -> None:
        self.channels.append(channel_id)
        self.times.append(time_ns)
        self.payloads.append(data)
        self.size += _MESSAGE_RECORD_BYTES + len(data)
        if self.size > self.chunk_size:
            self.close_chunk()

    def close_chunk(self) -> None:
        """The chunk is full: write the pending messages into it and close it."""
        self.commit()
        self._finalize()
        self.size = self._chunk.record_writer._buffer.tell()

    def commit(self) -> None:
        """Write the pending messages into the chunk, as ``add_message`` would have one by one."""
        payloads = self.payloads
        n = len(payloads)
        if n == 0:
            return
        chunk = self._chunk
        buffer = chunk.record_writer._buffer
        channels = np.array(self.channels, dtype=np.int64)
        times = np.array(self.times, dtype=np.int64)
        lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=n)
        ends = np.cumsum(lengths + _MESSAGE_RECORD_BYTES)
        offsets = buffer.tell() + ends - (lengths + _MESSAGE_RECORD_BYTES)
        heads = np.empty(n, _MESSAGE_HEAD_DTYPE)
        heads["opcode"] = _MESSAGE_OPCODE
        heads["length"] = lengths + _MESSAGE_FIXED_BYTES
        heads["channel"] = channels
        heads["sequence"] = (self.sequence + np.arange(n, dtype=np.int64)) % _SEQUENCE_MODULUS
        heads["log_time"] = times
        heads["publish_time"] = times
        parts: list[Any] = [None] * (2 * n)
        parts[0::2] = heads.view(f"V{_MESSAGE_RECORD_BYTES}").tolist()
        parts[1::2] = payloads
        buffer.write(b"".join(parts))
        # the message index of each channel, channels in the order they first appear
        order = np.argsort(channels, kind="stable")
        ordered = channels[order]
        starts = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]])
        bounds = np.r_[starts, n]
        indices = chunk.message_indices
        counts = self._stats.channel_message_counts
        for g in np.argsort(order[starts], kind="stable").tolist():
            rows = order[bounds[g] : bounds[g + 1]]
            channel_id = int(ordered[bounds[g]])
            index = indices.get(channel_id)
            if index is None:
                index = indices[channel_id] = _MessageIndex(channel_id)
            block = np.empty((len(rows), 2), dtype=np.int64)
            block[:, 0] = times[rows]
            block[:, 1] = offsets[rows]
            index.blocks.append(block)
            counts[channel_id] += len(rows)
        first, last = int(times.min()), int(times.max())
        stats = self._stats
        if stats.message_count == 0 or first < stats.message_start_time:
            stats.message_start_time = first
        if last > stats.message_end_time:
            stats.message_end_time = last
        if chunk.num_messages == 0 or first < chunk.message_start_time:
            chunk.message_start_time = first
        if last > chunk.message_end_time:
            chunk.message_end_time = last
        stats.message_count += n
        chunk.num_messages += n
        self.sequence = (self.sequence + n) % _SEQUENCE_MODULUS
        self.channels.clear()
        self.times.clear()
        payloads.clear()


class Recorder:
    """Writes one MCAP file.

    Parameters
    ----------
    path : str or Path
        Written in place (parent folders created), so a killed run leaves a recoverable file.
    metadata : dict of str to str, optional
        Written at once as the :data:`~twin.recording.reader.RUN_METADATA` record.
    flush_interval_s : float
        Wall time after which a write closes the chunk in progress and flushes the file; 0 flushes
        after every write.
    clock : callable returning float seconds
        Wall clock for the flush interval (``time.monotonic``); tests pass a fake one.
    fast : bool
        Append messages to the chunk directly (:class:`_ChunkAppender`, the same bytes about 4x
        faster); False goes through ``Writer.add_message``.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: Mapping[str, str] | None = None,
        flush_interval_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        fast: bool = True,
    ):
        if flush_interval_s < 0:
            raise RecordingError(f"flush_interval_s: expected >= 0, got {flush_interval_s}")
        self.path = Path(path)
        self.failure: RecordingError | None = None
        self._last_time_ns: int | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = self.path.open("wb")
        except OSError as exc:
            raise RecordingError(
                f"cannot write the recording {self.path}: {exc.strerror or exc}"
                + (
                    f" ({exc.filename})"
                    if exc.filename and str(exc.filename) != str(self.path)
                    else ""
                )
            ) from None
        self._writer = Writer(self._file, compression=CompressionType.ZSTD, use_chunking=True)
        self._appender = _ChunkAppender.attach(self._writer) if fast else None
        self._flush_interval_s = flush_interval_s
        self._clock = clock
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[str, tuple[int, tuple[str, str, bytes, str]]] = {}
        self._channel_ids: set[int] = set()
        self._sequence = 0
        self._closed = False
        self._last_flush = clock()
        try:
            self._writer.start(profile="", library="needle-twin")
            if metadata is not None:
                self.add_metadata(RUN_METADATA, metadata)
            self.flush()
        except BaseException:
            self.close()
            raise

    def add_channel(
        self,
        topic: str,
        schema_name: str,
        schema: Mapping[str, Any] | bytes,
        message_encoding: str = ENCODING,
        *,
        schema_encoding: str = SCHEMA_ENCODING,
    ) -> int:
        """Register a channel and return its id; the same topic and schema again give the same id.

        ``schema`` is a JSON Schema (a mapping, stored with sorted keys) or, for another
        ``schema_encoding``, the schema's bytes.

        Raises
        ------
        RecordingError
            The topic is already registered with another schema or encoding, or the recorder is
            closed.
        """
        self._check_open()
        data = schema if isinstance(schema, bytes) else schema_bytes(schema)
        key = (schema_name, schema_encoding, data)
        signature = (*key, message_encoding)
        known = self._channels.get(topic)
        if known is not None:
            channel_id, known_signature = known
            if known_signature != signature:
                raise RecordingError(
                    f"{self.path}: topic {topic!r} is already recorded with schema "
                    f"{known_signature[0]!r} ({known_signature[1]}, {known_signature[3]}); "
                    f"expected the same schema again, got {schema_name!r} "
                    f"({schema_encoding}, {message_encoding}) with different content"
                )
            return channel_id
        if self._appender is not None:
            self._appender.commit()  # the messages so far come before the channel record
        schema_id = self._schemas.get(key)
        try:
            if schema_id is None:
                schema_id = self._writer.register_schema(schema_name, schema_encoding, data)
                self._schemas[key] = schema_id
            channel_id = self._writer.register_channel(topic, message_encoding, schema_id)
        except OSError as exc:
            raise self._failed(exc) from None
        if self._appender is not None:
            self._appender.sync()
        self._channels[topic] = (channel_id, signature)
        self._channel_ids.add(channel_id)
        return channel_id

    def write(self, channel_id: int, log_time_ns: int, payload: bytes) -> None:
        """Append one message; ``log_time_ns`` (sim time) is both its log and publish time.

        The message's sequence number counts every message of the file, in write order.
        """
        if channel_id not in self._channel_ids:
            self._check_open()
            raise RecordingError(
                f"{self.path}: expected a channel id from add_channel "
                f"({sorted(self._channel_ids)}), got {channel_id!r}"
            )
        if log_time_ns < 0:
            raise RecordingError(f"{self.path}: expected log_time_ns >= 0, got {log_time_ns}")
        if self.failure is not None:  # the first failure stays the one reported
            raise self.failure
        if not isinstance(payload, bytes | bytearray | memoryview):
            # checked here: the batched appender would only meet it as the chunk closes
            raise RecordingError(
                f"{self.path}: expected the message payload as bytes, got {type(payload).__name__}"
            )
        self._last_time_ns = log_time_ns
        try:
            if self._appender is not None:
                self._appender.append(channel_id, log_time_ns, payload)
            else:
                self._writer.add_message(
                    channel_id,
                    log_time=log_time_ns,
                    data=payload,
                    publish_time=log_time_ns,
                    sequence=self._sequence,
                )
                self._sequence = (self._sequence + 1) % _SEQUENCE_MODULUS
        except OSError as exc:  # a full chunk is written out as it closes
            raise self._failed(exc) from None
        if self._clock() - self._last_flush >= self._flush_interval_s:
            self.flush()

    @property
    def message_count(self) -> int:
        """Messages written so far (what the next message's sequence number counts)."""
        if self._appender is not None:  # its committed messages and the pending ones
            return self._appender.sequence + len(self._appender.times)
        return self._sequence

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int) -> None:
        """Write an attachment (a checkpoint, :mod:`twin.recording.checkpoints`) after the chunk in
        progress, so the file holds it beside the messages written before it."""
        self._check_open()
        try:
            if self._appender is not None:
                self._appender.commit()
            self._writer.flush()
            self._writer.add_attachment(
                create_time=log_time_ns,
                log_time=log_time_ns,
                name=name,
                media_type=media_type,
                data=data,
            )
            self._file.flush()
        except OSError as exc:
            raise self._failed(exc) from None
        if self._appender is not None:
            self._appender.sync()  # the chunk was closed
        self._last_flush = self._clock()

    def port_writer(
        self, channel_id: int, encode: Callable[[int, Any], bytes]
    ) -> Callable[[int, Any], None]:
        """``writer(stamp_ns, value)``: :meth:`write` of ``encode(stamp_ns, value)`` on a channel
        (the master's port writer, ``twin.master.scheduler.Sink``)."""
        if channel_id not in self._channel_ids:
            self.write(channel_id, 0, b"")  # raises, saying what was expected
        appender = self._appender
        write = self.write
        if appender is None:

            def record_plain(stamp_ns: int, value: Any) -> None:
                write(channel_id, stamp_ns, encode(stamp_ns, value))

            return record_plain
        # write() without its calls, for the master's hot path: the same checks and steps
        channels, times, payloads = appender.channels, appender.times, appender.payloads
        clock, interval = self._clock, self._flush_interval_s

        def record(stamp_ns: int, value: Any) -> None:
            if stamp_ns < 0 or self._closed or self.failure is not None:
                self._check_open()  # raises a closed recorder's or a failed write's error
                write(channel_id, stamp_ns, b"")  # raises, saying what was expected
            payload = encode(stamp_ns, value)
            self._last_time_ns = stamp_ns
            channels.append(channel_id)
            times.append(stamp_ns)
            payloads.append(payload)
            appender.size += _MESSAGE_RECORD_BYTES + len(payload)
            if appender.size > appender.chunk_size:
                try:
                    appender.close_chunk()
                except OSError as exc:  # the full chunk is written out as it closes
                    raise self._failed(exc) from None
            if clock() - self._last_flush >= interval:
                self.flush()

        return record

    def add_metadata(self, name: str, metadata: Mapping[str, str]) -> None:
        """Write a metadata record at once (``twin.run``, ``twin.result``...).

        Raises
        ------
        RecordingError
            A key or value is not a string, or the recorder is closed.
        """
        self._check_open()
        wrong = [
            f"{k!r}: {type(v).__name__}" for k, v in metadata.items() if not isinstance(v, str)
        ]
        wrong += [f"key {k!r}" for k in metadata if not isinstance(k, str)]
        if wrong:
            raise RecordingError(
                f"{self.path}: metadata {name!r}: expected str keys and values, got "
                + ", ".join(wrong)
            )
        try:
            self._writer.add_metadata(name, dict(metadata))
            self._file.flush()
        except OSError as exc:
            raise self._failed(exc) from None

    def flush(self) -> None:
        """Close the chunk in progress and push everything written so far to the OS.

        Survives the writer process being killed, not the machine losing power (no fsync).
        """
        self._check_open()
        try:
            if self._appender is not None:
                self._appender.commit()
            self._writer.flush()
        except OSError as exc:
            raise self._failed(exc) from None
        if self._appender is not None:
            self._appender.sync()  # the chunk was closed
        self._last_flush = self._clock()

    def close(self) -> None:
        """Finish the file (summary, indexes, footer) and close it; later calls do nothing."""
        if self._closed:
            return
        self._closed = True
        self._channel_ids = set()
        if self.failure is not None:
            # what the OS took is on disk; the rest cannot be written (closing retries it)
            with contextlib.suppress(OSError):
                self._file.close()
            return
        try:
            if self._appender is not None:
                self._appender.commit()
            self._writer.finish()
        except OSError as exc:
            raise self._failed(exc) from None
        finally:
            with contextlib.suppress(OSError):
                self._file.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.failure is not None:
            raise self.failure
        if self._closed:
            raise RecordingError(f"{self.path}: the recorder is closed")

    def _failed(self, exc: OSError) -> RecordingError:
        """Remember a write failure (disk full, device gone) as a one-line error; later calls
        raise it again and :meth:`close` only closes the file. The first failure is kept."""
        if self.failure is not None:
            return self.failure
        try:
            kept = self.path.stat().st_size
        except OSError:
            kept = 0
        at = (
            f" at sim time {self._last_time_ns / 1e9:.3f} s"
            if self._last_time_ns is not None
            else ""
        )
        self.failure = RecordingError(
            f"cannot write the recording {self.path}{at}: {exc.strerror or exc}; what was "
            f"written before is kept ({kept:,} bytes, `twin info` recovers it)"
        )
        return self.failure


def run_metadata(
    *,
    scenario_name: str,
    scenario_text: str,
    seed: int,
    run_id: str,
    fmu_sha256: Mapping[str, str] | None = None,
    extra: Mapping[str, str] | None = None,
) -> dict[str, str]:
    """The ``twin.run`` metadata record: scenario, seed, run id, package versions, FMU digests.

    ``fmu_sha256`` maps a component name to its FMU's sha256 hex digest.
    """
    record = {
        "scenario_name": scenario_name,
        "scenario_text": scenario_text,
        "seed": str(seed),
        "run_id": run_id,
    }
    record |= {VERSION_PREFIX + name: version for name, version in package_versions().items()}
    record |= {FMU_SHA256_PREFIX + name: digest for name, digest in (fmu_sha256 or {}).items()}
    record |= dict(extra or {})
    return record


def result_metadata(status: str, reason: str, **values: float | int | str) -> dict[str, str]:
    """The ``twin.result`` metadata record, e.g. ``result_metadata("completed", "target plane
    passed", targeting_error_mm=0.43)``; numbers are written with ``repr`` so they read back
    exactly."""
    record = {"status": status, "reason": reason}
    record |= {k: v if isinstance(v, str) else repr(v) for k, v in values.items()}
    return record


def package_versions(names: tuple[str, ...] = RECORDED_PACKAGES) -> dict[str, str]:
    """Installed versions of ``names``, ``"not installed"`` for a missing one, plus Python's."""
    versions = {"python": platform.python_version()}
    for name in names:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions
