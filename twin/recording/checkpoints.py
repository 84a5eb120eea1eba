"""Checkpoints in a recording: MCAP attachments ``twin.checkpoint/<n>``, JSON compressed with
zstd, data only (no pickle), read back checked (see :mod:`twin.runner.checkpoints` for what they
hold and how a run resumes from one).

Reading one back checks the attachment's media type and size, the JSON (no NaN constants), the
format version, every top-level key and type, and that it belongs to the recording's scenario;
restoring checks every value again (:mod:`twin.core.state`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.core.state import CheckpointError
from twin.recording.reader import RUN_METADATA, open_recording

FORMAT = 1
ATTACHMENT_PREFIX = "twin.checkpoint/"
MEDIA_TYPE = "application/vnd.needle-twin.checkpoint+json;compression=zstd"
CHECKPOINTS_METADATA = "twin.checkpoints"
FORK_METADATA = "twin.fork"
MAX_CHECKPOINT_BYTES = 256 << 20
"""Largest checkpoint read back, decompressed (a guard against hostile files)."""


@dataclass(frozen=True)
class Checkpoint:
    """One checkpoint: the state after every step at instants ``<= t_ns``."""

    t_ns: int
    label: str
    messages: int
    data: Mapping[str, Any] = field(repr=False)

    @property
    def components(self) -> Mapping[str, Any]:
        return self.data["components"]

    @property
    def services(self) -> Mapping[str, Any]:
        return self.data["services"]


def scenario_digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def to_bytes(checkpoint: Checkpoint) -> bytes:
    import zstandard

    text = json.dumps(dict(checkpoint.data), separators=(",", ":"), allow_nan=False)
    return zstandard.ZstdCompressor(level=3).compress(text.encode("utf-8"))


def write_checkpoint(recorder: Any, index: int, checkpoint: Checkpoint) -> None:
    recorder.add_attachment(
        f"{ATTACHMENT_PREFIX}{index}", MEDIA_TYPE, to_bytes(checkpoint), checkpoint.t_ns
    )


_TOP_KEYS = {
    "format",
    "t_ns",
    "label",
    "messages",
    "scenario_sha256",
    "seed",
    "master",
    "components",
    "services",
    "views",
}


def from_bytes(data: bytes, where: str) -> Checkpoint:
    """Read one checkpoint (its structure checked; values are checked when restored)."""
    import zstandard

    try:
        raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=MAX_CHECKPOINT_BYTES)
    except zstandard.ZstdError as exc:
        raise CheckpointError(f"{where}: not a zstd-compressed checkpoint ({exc})") from None
    if len(raw) > MAX_CHECKPOINT_BYTES:
        raise CheckpointError(f"{where}: larger than {MAX_CHECKPOINT_BYTES >> 20} MiB")
    try:
        content = json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise CheckpointError(f"{where}: not a JSON checkpoint ({exc})") from None
    if not isinstance(content, dict) or set(content) != _TOP_KEYS:
        got = sorted(content) if isinstance(content, dict) else type(content).__name__
        raise CheckpointError(
            f"{where}: expected the keys {', '.join(sorted(_TOP_KEYS))}, got {got}"
        )
    if content["format"] != FORMAT:
        raise CheckpointError(
            f"{where}: checkpoint format {content['format']!r}; this needle-twin reads {FORMAT}"
        )
    for key, kind in (("t_ns", int), ("messages", int), ("seed", int)):
        value = content[key]
        if not isinstance(value, kind) or isinstance(value, bool) or value < 0:
            raise CheckpointError(f"{where}: expected '{key}' to be a non-negative integer")
    for key, kind in (("label", str), ("scenario_sha256", str)):
        if not isinstance(content[key], kind):
            raise CheckpointError(f"{where}: expected '{key}' to be a string")
    for key in ("master", "components", "services"):
        if not isinstance(content[key], dict):
            raise CheckpointError(f"{where}: expected '{key}' to be a mapping")
    return Checkpoint(content["t_ns"], content["label"], content["messages"], content)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def read_checkpoints(path: str | Path) -> list[Checkpoint]:
    """The checkpoints a recording holds, in order of their instants (each checked, see the
    module docstring; a foreign or malformed one raises CheckpointError naming it)."""
    from mcap.reader import make_reader
    from mcap.records import Attachment
    from mcap.stream_reader import StreamReader

    recording = open_recording(path)
    found: list[tuple[str, str, bytes]] = []
    with recording.path.open("rb") as stream:
        summary_read = False
        if recording.complete:
            try:
                for attachment in make_reader(stream).iter_attachments():
                    found.append((attachment.name, attachment.media_type, bytes(attachment.data)))
                summary_read = True
            except Exception:  # noqa: BLE001 - a damaged summary or index: scan the file instead
                found = []
        if not summary_read:
            stream.seek(0)
            try:
                for record in StreamReader(stream).records:
                    if isinstance(record, Attachment):
                        found.append((record.name, record.media_type, bytes(record.data)))
            except Exception:  # noqa: BLE001 - a torn tail: what was read is kept
                pass
    run = recording.metadata.get(RUN_METADATA, {})
    digest = scenario_digest(run["scenario_text"]) if "scenario_text" in run else None
    out = []
    for name, media_type, data in found:
        if not name.startswith(ATTACHMENT_PREFIX):
            continue
        where = f"{recording.path}: checkpoint {name}"
        if media_type != MEDIA_TYPE:
            raise CheckpointError(f"{where}: expected media type {MEDIA_TYPE}, got {media_type!r}")
        checkpoint = from_bytes(data, where)
        if digest is not None and checkpoint.data["scenario_sha256"] != digest:
            raise CheckpointError(
                f"{where}: it belongs to another scenario (its scenario digest differs from "
                "this recording's)"
            )
        out.append(checkpoint)
    out.sort(key=lambda c: c.t_ns)
    return out
