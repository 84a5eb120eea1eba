"""Reading MCAP recordings, including ones whose writer died before finishing the file.

A file that :class:`~twin.recording.recorder.Recorder` closed has a summary section (statistics,
channels,
metadata index), which :func:`open_recording` reads without scanning the data. A file whose writer
was killed has no summary: mcap's ``make_reader`` cannot open it, so the data section is scanned
with ``StreamReader`` and every complete chunk is recovered (``Recording.recovered``).

Messages always come back in file order, which is the order the master wrote them in (its
deterministic schedule order), not sorted by log time. From a finished file they are read by
:func:`_fast_messages`: chunks that hold none of the wanted channels (by the summary's chunk
index) are skipped, the others decompressed and their records walked with ``struct``, a payload
sliced only for a wanted message; the same messages as mcap's ``StreamReader`` gives
(``tests/unit/test_recorder.py``), tens of times faster on a long run.
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from twin.core.errors import TwinError
from twin.core.messages import decode_json

MCAP_MAGIC = b"\x89MCAP0\r\n"

RUN_METADATA = "twin.run"
"""Metadata record written when a run starts: scenario, seed, run id, versions, FMU digests."""

RESULT_METADATA = "twin.result"
"""Metadata record written when a run ends: status, reason, targeting error and other numbers."""

VERSION_PREFIX = "version."
FMU_SHA256_PREFIX = "fmu_sha256."

# What a damaged data section can raise while it is parsed record by record: mcap's own errors,
# short or wrong bytes, zstd and lz4 (RuntimeError) errors on a damaged chunk, and the
# allocation (or the index) a damaged size field asks for.
DAMAGE_ERRORS = (
    McapError,
    struct.error,
    ValueError,
    UnicodeDecodeError,
    IndexError,
    KeyError,
    zstandard.ZstdError,
    RuntimeError,
    MemoryError,
    OverflowError,
)

_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start and end time, uncompressed size, crc, name length
_MESSAGE_HEAD = struct.Struct("<HIQ")  # channel, sequence, log time (then publish time, data)
_OP_MESSAGE, _OP_CHUNK, _OP_FOOTER = 0x05, 0x06, 0x02


class RecordingError(TwinError):
    """A recording cannot be written or read: not MCAP, unreadable, or misused."""


class RecordedMessage(NamedTuple):
    topic: str
    log_time_ns: int
    payload: bytes


@dataclass(frozen=True)
class ChannelInfo:
    """One channel of a recording and how many messages it holds."""

    channel_id: int
    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int


@dataclass(frozen=True)
class Recording:
    """An opened recording; see :func:`open_recording`.

    Attributes
    ----------
    path : Path
    size_bytes : int
    complete : bool
        The writer finished the file (it has a summary section).
    recovery_note : str
        For a recovered file, why reading stopped (``"truncated record at byte N"``); else empty.
    metadata : dict of str to dict of str to str
        Metadata records by name; a name written twice keeps its last record.
    channels : tuple of ChannelInfo
        In channel id order.
    message_count : int
    start_time_ns, end_time_ns : int or None
        Log time of the earliest and latest message (sim time, ns); None without messages.
    """

    path: Path
    size_bytes: int
    complete: bool
    recovery_note: str
    metadata: dict[str, dict[str, str]]
    channels: tuple[ChannelInfo, ...]
    message_count: int
    start_time_ns: int | None
    end_time_ns: int | None

    @property
    def recovered(self) -> bool:
        return not self.complete

    @property
    def duration_ns(self) -> int:
        if self.start_time_ns is None or self.end_time_ns is None:
            return 0
        return self.end_time_ns - self.start_time_ns

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(c.topic for c in self.channels)

    def channel(self, topic: str) -> ChannelInfo:
        for info in self.channels:
            if info.topic == topic:
                return info
        raise RecordingError(
            f"{self.path} has no channel {topic!r} (channels: {', '.join(self.topics) or 'none'})"
        )

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
        """Messages in file order, optionally only those of ``topics``.

        Raises
        ------
        RecordingError
            A topic is not in the recording, or a complete file turns out damaged.
        """
        wanted: set[int] | None = None
        if topics is not None:
            wanted = {self.channel(t).channel_id for t in topics}
        topic_of = {c.channel_id: c.topic for c in self.channels}
        if self.complete:
            yield from _fast_messages(self.path, wanted, topic_of)
        else:
            yield from _scanned_messages(self.path, wanted, topic_of, tolerate_truncation=True)

    def decoded_messages(
        self, topics: Iterable[str] | None = None
    ) -> Iterator[tuple[str, int, Any]]:
        """Like :meth:`messages`, with each JSON payload decoded. Without ``topics``: the
        messages of every JSON channel (the twin's own), not the Foxglove views' protobuf ones.

        Raises
        ------
        RecordingError
            A topic is not in the recording, or its messages are not JSON.
        """
        if topics is None:
            topics = [c.topic for c in self.channels if c.message_encoding == "json"]
        else:
            topics = list(topics)
            for topic in topics:
                encoding = self.channel(topic).message_encoding
                if encoding != "json":
                    raise RecordingError(
                        f"{self.path}: channel {topic!r} holds {encoding} messages, not JSON"
                    )
        for topic, log_time_ns, payload in self.messages(topics):
            yield topic, log_time_ns, decode_json(payload)


def open_recording(path: str | Path) -> Recording:
    """Open an MCAP recording, recovering it if its writer never finished it.

    Raises
    ------
    RecordingError
        The path does not exist, is not a file, or does not start with the MCAP magic.
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"recording {path} does not exist")
    if not path.is_file():
        raise RecordingError(f"recording {path}: expected an MCAP file, got a directory")
    size = path.stat().st_size
    with path.open("rb") as stream:
        head = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise RecordingError(
                f"{path} is not an MCAP recording: expected it to start with the MCAP magic "
                f"{MCAP_MAGIC!r}, got {head!r}"
            )
        stream.seek(0)
        summary = _read_summary(stream)
        if summary is not None:
            return _from_summary(path, size, stream, summary)
        stream.seek(0)
        return _from_scan(path, size, stream)


def _read_summary(stream: Any) -> Any:
    """The summary section of a finished file, or None for a file without one."""
    try:
        return make_reader(stream).get_summary()
    except (*DAMAGE_ERRORS, OSError):
        return None


def _from_summary(path: Path, size: int, stream: Any, summary: Any) -> Recording:
    stats = summary.statistics
    counts = dict(stats.channel_message_counts) if stats is not None else {}
    message_count = stats.message_count if stats is not None else sum(counts.values())
    channels = tuple(
        _channel_info(channel, summary.schemas.get(channel.schema_id), counts.get(cid, 0))
        for cid, channel in sorted(summary.channels.items())
    )
    metadata: dict[str, dict[str, str]] = {}
    try:
        for record in make_reader(stream).iter_metadata():
            metadata[record.name] = dict(record.metadata)
    except DAMAGE_ERRORS as exc:
        raise RecordingError(f"{path}: damaged metadata section ({exc})") from exc
    has_messages = message_count > 0 and stats is not None
    return Recording(
        path=path,
        size_bytes=size,
        complete=True,
        recovery_note="",
        metadata=metadata,
        channels=channels,
        message_count=message_count,
        start_time_ns=stats.message_start_time if has_messages else None,
        end_time_ns=stats.message_end_time if has_messages else None,
    )


def _from_scan(path: Path, size: int, stream: Any) -> Recording:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    metadata: dict[str, dict[str, str]] = {}
    start: int | None = None
    end: int | None = None
    scan = _Scan(stream)
    for record in scan.records():
        if isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            start = record.log_time if start is None else min(start, record.log_time)
            end = record.log_time if end is None else max(end, record.log_time)
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
    return Recording(
        path=path,
        size_bytes=size,
        complete=scan.stop_note == "",
        recovery_note=scan.stop_note,
        metadata=metadata,
        channels=tuple(
            _channel_info(channel, schemas.get(channel.schema_id), counts.get(cid, 0))
            for cid, channel in sorted(channels.items())
        ),
        message_count=sum(counts.values()),
        start_time_ns=start,
        end_time_ns=end,
    )


def channel_schemas(recording: Recording) -> dict[int, tuple[str, str, str, bytes, str]]:
    """``channel id -> (topic, schema name, schema encoding, schema bytes, message encoding)``,
    from the summary of a finished file or a scan of a recovered one.

    Raises
    ------
    RecordingError
        The file cannot be read again (it changed or vanished since it was opened).
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    try:
        with recording.path.open("rb") as stream:
            summary = _read_summary(stream) if recording.complete else None
            if summary is not None:
                schemas, channels = dict(summary.schemas), dict(summary.channels)
            else:
                stream.seek(0)
                for record in _Scan(stream).records():
                    if isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Schema):
                        schemas[record.id] = record
    except OSError as exc:
        raise RecordingError(f"cannot read {recording.path}: {exc.strerror or exc}") from None
    out = {}
    for channel_id, channel in sorted(channels.items()):
        schema = schemas.get(channel.schema_id)
        out[channel_id] = (
            channel.topic,
            schema.name if schema else "",
            schema.encoding if schema else "",
            bytes(schema.data) if schema else b"",
            channel.message_encoding,
        )
    return out


def _channel_info(channel: Channel, schema: Schema | None, count: int) -> ChannelInfo:
    return ChannelInfo(
        channel_id=channel.id,
        topic=channel.topic,
        schema_name=schema.name if schema is not None else "",
        schema_encoding=schema.encoding if schema is not None else "",
        message_encoding=channel.message_encoding,
        message_count=count,
    )


class _Scan:
    """Records of a data section in file order; stops quietly where the file is cut or damaged
    and says where in ``stop_note`` (empty when the file ended with its footer)."""

    def __init__(self, stream: Any):
        self.stream = stream
        self.stop_note = ""

    def records(self) -> Iterator[Any]:
        reader = StreamReader(self.stream)
        try:
            yield from reader.records
        except EndOfFile:
            self.stop_note = f"truncated record at byte {self.stream.tell()}"
        except DAMAGE_ERRORS as exc:
            self.stop_note = f"damaged record before byte {self.stream.tell()} ({exc})"


def _scanned_messages(
    path: Path, wanted: set[int] | None, topic_of: dict[int, str], *, tolerate_truncation: bool
) -> Iterator[RecordedMessage]:
    """The messages of ``wanted`` channels (None: all) through mcap's ``StreamReader``."""
    with path.open("rb") as stream:
        for record in _records(path, stream, tolerate_truncation=tolerate_truncation):
            if isinstance(record, Message) and (wanted is None or record.channel_id in wanted):
                yield RecordedMessage(topic_of[record.channel_id], record.log_time, record.data)


def _chunk_channels(path: Path) -> dict[int, set[int]]:
    """Channel ids in each chunk, by the chunk's file offset (the summary's chunk index)."""
    with path.open("rb") as stream:
        summary = _read_summary(stream)
    if summary is None:
        return {}
    return {c.chunk_start_offset: set(c.message_index_offsets) for c in summary.chunk_indexes}


def _decompress(compression: str, data: Any, size: int) -> Any:
    if compression == "":
        return data
    try:
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.decompress(data)
    except Exception as exc:  # each library raises its own error types
        raise McapError(f"cannot decompress a {compression} chunk: {exc}") from None
    raise McapError(f"unknown chunk compression {compression!r}")


def _fast_messages(
    path: Path, wanted: set[int] | None, topic_of: dict[int, str]
) -> Iterator[RecordedMessage]:
    """The messages of ``wanted`` channels (None: all) of a finished file, in file order.

    Raises
    ------
    RecordingError
        The data section is cut or damaged although the file has a summary.
    """
    chunks = _chunk_channels(path) if wanted is not None else {}
    with path.open("rb") as stream:
        size = path.stat().st_size
        if size <= len(MCAP_MAGIC):
            return
        data = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
    record_head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    pos = len(MCAP_MAGIC)
    try:
        while pos + 9 <= size:
            opcode, length = record_head(data, pos)
            end = pos + 9 + length
            if end > size:
                raise McapError(f"truncated record at byte {pos}")
            if opcode == _OP_FOOTER:
                return
            if opcode == _OP_MESSAGE:
                channel, _, log_time = message_head(data, pos + 9)
                if wanted is None or channel in wanted:
                    yield RecordedMessage(topic_of[channel], log_time, data[pos + 31 : end])
            elif opcode == _OP_CHUNK:
                held = chunks.get(pos)
                if held is None or wanted is None or not held.isdisjoint(wanted):
                    yield from _chunk_messages(data, pos + 9, end, wanted, topic_of)
            pos = end
    except DAMAGE_ERRORS as exc:
        raise RecordingError(
            f"{path}: damaged record before byte {pos} ({exc}), although the file has a summary"
        ) from exc
    finally:
        data.close()


def _chunk_messages(
    data: Any, pos: int, end: int, wanted: set[int] | None, topic_of: dict[int, str]
) -> Iterator[RecordedMessage]:
    """The wanted messages of one Chunk record (its body is ``data[pos:end]``)."""
    _, _, uncompressed_size, _, name_length = _CHUNK_HEAD.unpack_from(data, pos)
    pos += _CHUNK_HEAD.size
    compression = bytes(data[pos : pos + name_length]).decode("utf-8")
    pos += name_length
    (records_length,) = struct.unpack_from("<Q", data, pos)
    pos += 8
    if pos + records_length > end:
        raise McapError("chunk records run past the chunk")
    records = _decompress(compression, data[pos : pos + records_length], uncompressed_size)
    record_head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    at, stop = 0, len(records)
    while at < stop:
        opcode, length = record_head(records, at)
        record_end = at + 9 + length
        if record_end > stop:
            raise McapError("a record runs past its chunk")
        if opcode == _OP_MESSAGE:
            channel, _, log_time = message_head(records, at + 9)
            if wanted is None or channel in wanted:
                yield RecordedMessage(topic_of[channel], log_time, records[at + 31 : record_end])
        at = record_end


def _records(path: Path, stream: Any, *, tolerate_truncation: bool) -> Iterator[Any]:
    scan = _Scan(stream)
    yield from scan.records()
    if scan.stop_note and not tolerate_truncation:
        raise RecordingError(f"{path}: {scan.stop_note}, although the file has a summary")
