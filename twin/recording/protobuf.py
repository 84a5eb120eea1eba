"""Decoding protobuf messages from the schema an MCAP file carries (a FileDescriptorSet), without
the protobuf package: enough to read Foxglove-typed channels back (``twin.recording.foxglove``) and
check them. Messages decode to dicts keyed by field name; repeated fields to lists; enums to ints.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

from twin.core.errors import TwinError

_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _FIXED64, _FIXED32, _BOOL, _STRING = range(1, 10)
_MESSAGE, _BYTES, _UINT32, _ENUM, _SFIXED32, _SFIXED64, _SINT32, _SINT64 = range(11, 19)
_REPEATED = 3


class ProtobufError(TwinError):
    """A payload or schema is not valid protobuf."""


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if pos >= len(data):
            raise ProtobufError(f"truncated varint at byte {pos}")
        byte = data[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7


def _fields(data: bytes) -> list[tuple[int, int, Any]]:
    """``(field number, wire type, raw value)`` in order: ints for varints, bytes otherwise."""
    out = []
    pos = 0
    while pos < len(data):
        key, pos = _varint(data, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _varint(data, pos)
        elif wire == 1:
            value, pos = data[pos : pos + 8], pos + 8
        elif wire == 2:
            length, pos = _varint(data, pos)
            value, pos = data[pos : pos + length], pos + length
        elif wire == 5:
            value, pos = data[pos : pos + 4], pos + 4
        else:
            raise ProtobufError(f"unsupported wire type {wire} for field {number}")
        if pos > len(data):
            raise ProtobufError(f"field {number} runs past the end of the message")
        out.append((number, wire, value))
    return out


@dataclass(frozen=True)
class _Field:
    name: str
    number: int
    label: int
    type: int
    type_name: str


def _signed(value: int, bits: int) -> int:
    return value - (1 << bits) if value >= 1 << (bits - 1) else value


def _scalar(kind: int, wire: int, raw: Any) -> Any:
    if kind == _DOUBLE:
        return struct.unpack("<d", raw)[0]
    if kind == _FLOAT:
        return struct.unpack("<f", raw)[0]
    if kind in (_FIXED64, _SFIXED64):
        return struct.unpack("<Q" if kind == _FIXED64 else "<q", raw)[0]
    if kind in (_FIXED32, _SFIXED32):
        return struct.unpack("<I" if kind == _FIXED32 else "<i", raw)[0]
    if kind == _BOOL:
        return bool(raw)
    if kind in (_INT64, _INT32):
        return _signed(raw, 64)
    if kind in (_SINT32, _SINT64):
        return (raw >> 1) ^ -(raw & 1)
    return raw  # uint32, uint64, enum


_PACKED_SIZE = {_DOUBLE: 8, _FIXED64: 8, _SFIXED64: 8, _FLOAT: 4, _FIXED32: 4, _SFIXED32: 4}


class Schema:
    """The message types of a serialized FileDescriptorSet, by full name (``foxglove.Pose``)."""

    def __init__(self, descriptor_set: bytes):
        self.types: dict[str, list[_Field]] = {}
        for number, _, file_bytes in _fields(descriptor_set):
            if number != 1:
                continue
            package = ""
            messages = []
            for n, _, value in _fields(file_bytes):
                if n == 2:
                    package = value.decode()
                elif n == 4:
                    messages.append(value)
            for message in messages:
                self._add(message, package)

    def _add(self, message: bytes, scope: str) -> None:
        name = ""
        fields: list[_Field] = []
        nested = []
        for n, _, value in _fields(message):
            if n == 1:
                name = value.decode()
            elif n == 2:
                fields.append(self._field(value))
            elif n == 3:
                nested.append(value)
        full = f"{scope}.{name}" if scope else name
        self.types[full] = fields
        for inner in nested:
            self._add(inner, full)

    @staticmethod
    def _field(data: bytes) -> _Field:
        values: dict[int, Any] = {}
        for n, _, value in _fields(data):
            values[n] = value
        return _Field(
            name=values.get(1, b"").decode(),
            number=int(values.get(3, 0)),
            label=int(values.get(4, 1)),
            type=int(values.get(5, 0)),
            type_name=values.get(6, b"").decode().lstrip("."),
        )

    def decode(self, type_name: str, payload: bytes) -> dict[str, Any]:
        """One message as a dict; fields absent from the payload take proto3 defaults
        (0, "", [], or an empty dict for a message)."""
        fields = self.types.get(type_name)
        if fields is None:
            raise ProtobufError(
                f"expected a message type of the schema ({', '.join(sorted(self.types))}), "
                f"got {type_name!r}"
            )
        by_number = {f.number: f for f in fields}
        out: dict[str, Any] = {}
        for f in fields:
            if f.label == _REPEATED:
                out[f.name] = []
            elif f.type == _MESSAGE:
                out[f.name] = {}
            elif f.type in (_STRING,):
                out[f.name] = ""
            elif f.type == _BYTES:
                out[f.name] = b""
            else:
                out[f.name] = 0
        for number, wire, raw in _fields(payload):
            f = by_number.get(number)
            if f is None:
                continue
            if f.type == _MESSAGE:
                value: Any = self.decode(f.type_name, raw)
            elif f.type == _STRING:
                value = raw.decode()
            elif f.type == _BYTES:
                value = bytes(raw)
            elif wire == 2 and f.label == _REPEATED:
                out[f.name].extend(self._packed(f.type, raw))
                continue
            else:
                value = _scalar(f.type, wire, raw)
            if f.label == _REPEATED:
                out[f.name].append(value)
            else:
                out[f.name] = value
        return out

    @staticmethod
    def _packed(kind: int, raw: bytes) -> list[Any]:
        size = _PACKED_SIZE.get(kind)
        if size is not None:
            return [_scalar(kind, 1, raw[i : i + size]) for i in range(0, len(raw), size)]
        values = []
        pos = 0
        while pos < len(raw):
            value, pos = _varint(raw, pos)
            values.append(_scalar(kind, 0, value))
        return values
