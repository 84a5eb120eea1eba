"""The protobuf bytes of the Foxglove messages that :mod:`twin.foxglove` writes, without the SDK.

Building a ``foxglove.messages`` object and encoding it costs about ten times what packing its
few fields does, and a recorded run writes one FrameTransform per drawn pose value (tens of
thousands). :class:`FrameTransformMessage` and :class:`SceneUpdateMessage` hold the fields and
pack them as the SDK does (proto3: fields in number order, zero numbers, empty strings and false
booleans left out, every set sub-message written, even an empty one): the same bytes, which
``tests/unit/test_foxglove_wire.py`` checks against the SDK. :meth:`to_sdk` builds the SDK
object for the live server's typed channels.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

_DOUBLE = struct.Struct("<d")
# fields 1-3 and 1-4 of doubles, none zero (the common case): key, value, key, value...
_THREE = struct.Struct("<BdBdBd")
_FOUR = struct.Struct("<BdBdBdBd")


def varint(value: int) -> bytes:
    """A protobuf varint; negative values as 64-bit two's complement (int32/int64 fields)."""
    if value < 0:
        value += 1 << 64
    if value < 0x80:
        return bytes((value,))
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _key(number: int, wire: int) -> bytes:
    return varint(number << 3 | wire)


def _doubles(values: Sequence[float]) -> bytes:
    """Fields 1.. of doubles (Vector3, Point3, Quaternion, Color), zeros left out."""
    if len(values) == 3:
        x, y, z = values
        if x != 0.0 and y != 0.0 and z != 0.0:
            return _THREE.pack(9, x, 17, y, 25, z)
    elif len(values) == 4:
        x, y, z, w = values
        if x != 0.0 and y != 0.0 and z != 0.0 and w != 0.0:
            return _FOUR.pack(9, x, 17, y, 25, z, 33, w)
    pack = _DOUBLE.pack
    return b"".join(
        bytes((number << 3 | 1,)) + pack(v) for number, v in enumerate(values, 1) if v != 0.0
    )


def _sub(number: int, payload: bytes) -> bytes:
    if number < 16 and len(payload) < 0x80:  # one-byte key and length
        return bytes((number << 3 | 2, len(payload))) + payload
    return _key(number, 2) + varint(len(payload)) + payload


def _string(number: int, text: str) -> bytes:
    return _sub(number, text.encode("utf-8")) if text else b""


def _timestamp(number: int, t_ns: int) -> bytes:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    body = (b"\x08" + varint(sec) if sec else b"") + (b"\x10" + varint(nsec) if nsec else b"")
    return _sub(number, body)


def frame_ids(parent: str, child: str) -> bytes:
    """The parent and child frame fields of a FrameTransform, packed (the same for every
    message of one pose channel: :class:`FrameTransformMessage` takes them ready)."""
    return _string(2, parent) + _string(3, child)


class FrameTransformMessage:
    """A ``foxglove.FrameTransform``: translation (m) and rotation quaternion of ``child`` in
    ``parent`` at ``t_ns`` (``frames``: :func:`frame_ids` of the two, when known)."""

    __slots__ = ("t_ns", "parent", "child", "translation", "rotation", "frames")

    sdk_name = "FrameTransform"

    def __init__(
        self,
        t_ns: int,
        parent: str,
        child: str,
        translation: Sequence[float],
        rotation: Sequence[float],
        frames: bytes | None = None,
    ):
        self.t_ns = t_ns
        self.parent = parent
        self.child = child
        self.translation = translation
        self.rotation = rotation
        self.frames = frame_ids(parent, child) if frames is None else frames

    def encode(self) -> bytes:
        return (
            _timestamp(1, self.t_ns)
            + self.frames
            + _sub(4, _doubles(self.translation))
            + _sub(5, _doubles(self.rotation))
        )

    def to_sdk(self) -> Any:
        from foxglove.messages import FrameTransform, Quaternion, Timestamp, Vector3

        x, y, z = self.translation
        qx, qy, qz, qw = self.rotation
        sec, nsec = divmod(self.t_ns, 1_000_000_000)
        return FrameTransform(
            timestamp=Timestamp(sec=sec, nsec=nsec),
            parent_frame_id=self.parent,
            child_frame_id=self.child,
            translation=Vector3(x=x, y=y, z=z),
            rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
        )


_IDENTITY_ORIENTATION = _sub(2, _doubles((0.0, 0.0, 0.0, 1.0)))
_LINE_TYPES = {"strip": 0, "loop": 1}


def sphere_entity(
    t_ns: int,
    frame: str,
    name: str,
    center_m: Sequence[float],
    diameter_m: float,
    color: Sequence[float],
) -> bytes:
    """A ``SceneEntity`` holding one sphere (identity orientation), as bytes."""
    pose = _sub(1, _doubles(center_m)) + _IDENTITY_ORIENTATION
    sphere = _sub(1, pose) + _sub(2, _doubles((diameter_m,) * 3)) + _sub(3, _doubles(color))
    return _entity(t_ns, frame, name, _sub(9, sphere))


def lines_entity(
    t_ns: int,
    frame: str,
    name: str,
    points_m: Sequence[Sequence[float]],
    color: Sequence[float],
    thickness_m: float,
    loop: bool,
) -> bytes:
    """A ``SceneEntity`` holding one line strip (or loop) at the identity pose, as bytes."""
    kind = _LINE_TYPES["loop" if loop else "strip"]
    body = [
        b"\x08" + varint(kind) if kind else b"",
        _sub(2, _sub(1, b"") + _IDENTITY_ORIENTATION),
        bytes((3 << 3 | 1,)) + _DOUBLE.pack(thickness_m) if thickness_m != 0.0 else b"",
    ]
    body.extend(_sub(5, _doubles(p)) for p in points_m)
    body.append(_sub(6, _doubles(color)))
    return _entity(t_ns, frame, name, _sub(11, b"".join(body)))


def _entity(t_ns: int, frame: str, name: str, primitive: bytes) -> bytes:
    return _timestamp(1, t_ns) + _string(2, frame) + _string(3, name) + primitive


class SceneUpdateMessage:
    """A ``foxglove.SceneUpdate`` of entities already packed (:func:`sphere_entity`,
    :func:`lines_entity`); ``sdk`` builds the same message with the SDK's objects."""

    __slots__ = ("entities", "_sdk")

    sdk_name = "SceneUpdate"

    def __init__(self, entities: Sequence[bytes], sdk: Any):
        self.entities = entities
        self._sdk = sdk

    def encode(self) -> bytes:
        return b"".join(_sub(2, entity) for entity in self.entities)

    def to_sdk(self) -> Any:
        return self._sdk()


def sdk_type(message: Any) -> Any:
    """The ``foxglove.messages`` class of a message (an SDK object or one of this module's)."""
    name = getattr(message, "sdk_name", None)
    if name is None:
        return type(message)
    import foxglove.messages

    return getattr(foxglove.messages, name)
