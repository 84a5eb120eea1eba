"""Messages on the bus and in recordings: JSON objects with a JSON Schema per message type.

A port value travels as ``{"stamp_ns": <int>, <field>: <float>, ...}``. The schema of a port is
derived from its :class:`~twin.core.component.PortSpec`, so one declaration is the single source of
the type; encoding tag ``application/json;twin.<msg_type>``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from typing import Any

import msgspec
import numpy as np

from twin.core.component import Event, PortSpec
from twin.core.errors import PortError

ENCODING = "json"

KNOWN_TYPES: dict[tuple[str, ...], str] = {
    ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw"): "Pose",
    ("x_mm", "y_mm", "z_mm"): "Point",
}
"""Message types recognised from a port's fields, for ports that do not name one (FMU ports)."""


def infer_msg_type(fields: tuple[str, ...]) -> str:
    """``Pose``/``Point`` for their exact fields, ``Scalar`` for one field, else ``Vector``."""
    if fields in KNOWN_TYPES:
        return KNOWN_TYPES[fields]
    return "Scalar" if len(fields) == 1 else "Vector"


_encoder = msgspec.json.Encoder()
_decoder = msgspec.json.Decoder()


def encoding_tag(msg_type: str) -> str:
    return f"application/json;twin.{msg_type}"


def port_schema(port: PortSpec) -> dict[str, Any]:
    """JSON Schema of a port's message."""
    properties: dict[str, Any] = {"stamp_ns": {"type": "integer", "description": "sim time, ns"}}
    for name in port.fields:
        properties[name] = {"type": "number"}
    return {
        "title": f"twin.{port.msg_type}",
        "type": "object",
        "properties": properties,
        "required": ["stamp_ns", *port.fields],
        "additionalProperties": False,
    }


EVENT_SCHEMA: dict[str, Any] = {
    "title": "twin.Event",
    "type": "object",
    "properties": {
        "stamp_ns": {"type": "integer"},
        "source": {"type": "string"},
        "name": {"type": "string"},
        "data": {"type": "object"},
    },
    "required": ["stamp_ns", "source", "name", "data"],
}

PHASE_SCHEMA: dict[str, Any] = {
    "title": "twin.Phase",
    "type": "object",
    "properties": {
        "stamp_ns": {"type": "integer"},
        "phase": {"type": "string"},
        "reason": {"type": "string"},
    },
    "required": ["stamp_ns", "phase", "reason"],
}


def encode_value(port: PortSpec, stamp_ns: int, value: np.ndarray) -> bytes:
    """One port value as JSON bytes; floats keep their exact value (shortest repr)."""
    message: dict[str, Any] = {"stamp_ns": int(stamp_ns)}
    for name, x in zip(port.fields, value.tolist(), strict=True):
        message[name] = x
    return _encoder.encode(message)


def value_encoder(port: PortSpec) -> Callable[[int, np.ndarray], bytes]:
    """:func:`encode_value` for one port, the same bytes about twice as fast: the message is a
    msgspec Struct of the port's fields (encoded in declaration order, as the dict is), so no
    dict is built per message. The master makes one per recorded signal."""
    names = ("stamp_ns", *port.fields)
    if len(set(names)) != len(names):  # a field named stamp_ns: the dict's last value wins
        return lambda stamp_ns, value: encode_value(port, stamp_ns, value)
    message = msgspec.defstruct(
        f"{port.msg_type}Message",
        [(f"f{i}", Any) for i in range(len(names))],
        rename={f"f{i}": name for i, name in enumerate(names)},
    )
    encode = _encoder.encode
    size = len(port.fields)

    def encode_port_value(stamp_ns: int, value: np.ndarray) -> bytes:
        values = value.tolist()
        if len(values) != size:
            raise ValueError(f"{port.name}: expected {size} values, got {len(values)}")
        return encode(message(int(stamp_ns), *values))

    return encode_port_value


def decode_value(port: PortSpec, payload: bytes) -> tuple[int, np.ndarray]:
    """Inverse of :func:`encode_value`.

    Raises
    ------
    PortError
        The payload is not such a message (damaged, or of another type), or holds a value that
        is not a finite number (a null is NaN on a port whose NaN means "not known",
        ``PortSpec.nan_means_unknown``).
    """
    try:
        message = _decoder.decode(payload)
        stamp = message["stamp_ns"]
        if port.nan_means_unknown:
            values = [math.nan if message[f] is None else float(message[f]) for f in port.fields]
            finite = not any(math.isinf(v) for v in values)
        else:
            values = [float(message[f]) for f in port.fields]
            finite = all(math.isfinite(v) for v in values)
        if type(stamp) is not int or not finite:
            raise ValueError("expected an integer stamp_ns and finite numbers")
    except (ValueError, TypeError, KeyError, IndexError) as exc:
        raise PortError(
            f"{port.name}: expected a message with stamp_ns and {', '.join(port.fields)}, got "
            f"{bytes(payload[:60])!r}{'...' if len(payload) > 60 else ''} ({exc})"
        ) from None
    return stamp, np.array(values)


def encode_event(event: Event) -> bytes:
    return _encoder.encode(
        {
            "stamp_ns": event.stamp_ns,
            "source": event.source,
            "name": event.name,
            "data": dict(event.data),
        }
    )


def decode_event(payload: bytes) -> Event:
    try:
        message = _decoder.decode(payload)
        return Event(message["stamp_ns"], message["source"], message["name"], message["data"])
    except (ValueError, TypeError, KeyError, IndexError) as exc:
        raise PortError(f"expected an event message, got {bytes(payload[:60])!r} ({exc})") from None


def encode_json(obj: Mapping[str, Any]) -> bytes:
    return _encoder.encode(obj)


def decode_json(payload: bytes) -> Any:
    return _decoder.decode(payload)


def schema_bytes(schema: Mapping[str, Any]) -> bytes:
    return json.dumps(schema, sort_keys=True).encode("utf-8")
