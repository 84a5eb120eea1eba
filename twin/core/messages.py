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

from twin.core.component import MAX_EXACT_INTEGER, Event, PortSpec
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


_JSON_TYPES = {
    "real": "number",
    "integer": "integer",
    "enumeration": "integer",
    "boolean": "boolean",
    "string": "string",
}


def port_schema(port: PortSpec) -> dict[str, Any]:
    """JSON Schema of a port's message (a typed field as its JSON type; an enumeration lists its
    item values and names them in its description)."""
    properties: dict[str, Any] = {"stamp_ns": {"type": "integer", "description": "sim time, ns"}}
    items = dict(port.items)
    for name, kind in zip(port.fields, port.field_kinds, strict=True):
        properties[name] = {"type": _JSON_TYPES[kind]}
        if kind == "enumeration" and name in items:
            properties[name]["enum"] = [value for _, value in items[name]]
            properties[name]["description"] = ", ".join(f"{v} {n}" for n, v in items[name])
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


def typed_values(port: PortSpec, values: list[Any]) -> list[Any]:
    """A typed port's field values as their JSON types: ``int`` for integer and enumeration
    fields, ``bool`` for boolean ones, ``str`` for strings, ``float`` else.

    Raises
    ------
    PortError
        An integer field holds a fraction or more than 2**53, a boolean one neither 0 nor 1.
    """
    out: list[Any] = []
    for name, kind, x in zip(port.fields, port.field_kinds, values, strict=True):
        if kind in ("integer", "enumeration"):
            if not (isinstance(x, float | int) and float(x).is_integer()) or (
                abs(x) > MAX_EXACT_INTEGER
            ):
                raise PortError(f"{port.name}.{name}: expected a whole number, got {x!r}")
            out.append(int(x))
        elif kind == "boolean":
            if x not in (0, 1):
                raise PortError(f"{port.name}.{name}: expected 0 or 1 (a boolean), got {x!r}")
            out.append(bool(x))
        elif kind == "string":
            out.append(str(x))
        else:
            out.append(float(x))
    return out


def encode_value(port: PortSpec, stamp_ns: int, value: np.ndarray) -> bytes:
    """One port value as JSON bytes; floats keep their exact value (shortest repr), typed fields
    are written as their JSON types (:func:`typed_values`)."""
    message: dict[str, Any] = {"stamp_ns": int(stamp_ns)}
    values = value.tolist()
    if port.typed:
        values = typed_values(port, values)
    for name, x in zip(port.fields, values, strict=True):
        message[name] = x
    return _encoder.encode(message)


def value_encoder(port: PortSpec) -> Callable[[int, np.ndarray], bytes]:
    """:func:`encode_value` for one port, the same bytes about twice as fast: the message is a
    msgspec Struct of the port's fields (encoded in declaration order, as the dict is), so no
    dict is built per message. The master makes one per recorded signal."""
    names = ("stamp_ns", *port.fields)
    if len(set(names)) != len(names) or port.typed:
        # a field named stamp_ns (the dict's last value wins), or typed fields to convert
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
    """Inverse of :func:`encode_value` (an object array for a port with string fields).

    Raises
    ------
    PortError
        The payload is not such a message (damaged, or of another type), or holds a value that
        is not a finite number (a null is NaN on a port whose NaN means "not known",
        ``PortSpec.nan_means_unknown``; in a string field, not a string).
    """
    try:
        message = _decoder.decode(payload)
        stamp = message["stamp_ns"]
        if type(stamp) is not int:
            raise ValueError("expected an integer stamp_ns")
        if port.has_strings:
            value = np.empty(port.size, dtype=object)
            for i, (name, kind) in enumerate(zip(port.fields, port.field_kinds, strict=True)):
                x = message[name]
                if kind == "string":
                    if not isinstance(x, str):
                        raise ValueError(f"expected a string in {name}")
                    value[i] = x
                else:
                    value[i] = _finite(x)
            return stamp, value
        if port.nan_means_unknown:
            values = [math.nan if message[f] is None else float(message[f]) for f in port.fields]
            finite = not any(math.isinf(v) for v in values)
        else:
            values = [float(message[f]) for f in port.fields]
            finite = all(math.isfinite(v) for v in values)
        if not finite:
            raise ValueError("expected finite numbers")
    except (ValueError, TypeError, KeyError, IndexError) as exc:
        raise PortError(
            f"{port.name}: expected a message with stamp_ns and {', '.join(port.fields)}, got "
            f"{bytes(payload[:60])!r}{'...' if len(payload) > 60 else ''} ({exc})"
        ) from None
    return stamp, np.array(values)


def _finite(x: Any) -> float:
    value = float(x)
    if not math.isfinite(value):
        raise ValueError("expected finite numbers")
    return value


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
