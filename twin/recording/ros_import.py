"""Importing ROS 1 and ROS 2 bags (read with ``rosbags``) into twin MCAP recordings.

The mapping (docs/import.md):

- topic: ``/a/b/c`` becomes ``a_b/c`` (everything before the last segment joined by ``_`` is the
  component, the last segment the port); ``--map /ROS/TOPIC=component/port`` names it
  explicitly, e.g. ``--map /aurora/tool0/pose=tracker/measured_tip2em``;
- messages: ``geometry_msgs`` PoseStamped, Pose, PoseWithCovarianceStamped, TransformStamped
  become twin Pose (``x_mm, y_mm, z_mm, qx, qy, qz, qw``), PointStamped and Point become Point
  (``x_mm, y_mm, z_mm``), lengths scaled by ``length_scale_to_mm`` (1000: ROS metres to mm);
  ``std_msgs`` Float64, Float32, Int16, Int32, Int64, UInt8, UInt32 and Bool become Scalar
  (``value``). Other types are skipped and listed in the import's result;
- time: a message's ``header.stamp`` when it has one, else the bag's receive time; the
  recording starts at 0 at the bag's first message (the absolute start is in the
  ``twin.import`` metadata). Messages keep the bag's order; a message with a NaN or infinite
  value (a tracker's lost sample) is left out and counted;
- a bag with nothing to convert, a ``--map`` onto a type that cannot be converted, or a damaged
  message is an error, and no recording is left behind (the file is written under a temporary
  name and moved into place when complete); ROS 2 bags that store no message definitions
  (sqlite3 bags of Humble and earlier) are read with the ROS 2 Humble definitions.

The recording carries the Foxglove-typed channels of :mod:`twin.recording.foxglove` too, a
``twin.run`` record without scenario (it cannot be re-simulated) and a ``twin.import`` record.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.bus.lockstep import new_run_id
from twin.core.component import PortSpec
from twin.core.errors import TwinError
from twin.core.messages import encode_value, port_schema
from twin.recording.foxglove import FoxgloveView, RecordingView, ViewSink
from twin.recording.recorder import Recorder, run_metadata

IMPORT_METADATA = "twin.import"
POSE_FIELDS = ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw")
POINT_FIELDS = ("x_mm", "y_mm", "z_mm")
_SCALARS = {"Float64", "Float32", "Int32", "Int64", "UInt8", "Bool", "Int16", "UInt32"}
_NAME = re.compile(r"[^A-Za-z0-9_]")
CONVERTIBLE = (
    "geometry_msgs PoseStamped, Pose, PoseWithCovarianceStamped, TransformStamped, PointStamped, "
    "Point; std_msgs " + ", ".join(sorted(_SCALARS))
)


class BagImportError(TwinError):
    """A bag cannot be imported."""


@dataclass(frozen=True)
class ImportResult:
    out_path: Path
    messages: int
    topics: Mapping[str, str]  # ROS topic -> twin topic
    skipped: Mapping[str, str]  # ROS topic -> its message type
    duration_ns: int
    non_finite_dropped: int = 0  # messages with NaN or infinite values, left out


def twin_topic(ros_topic: str) -> str:
    """The default twin topic of a ROS topic: ``/a/b/c`` -> ``a_b/c``, ``/pose`` -> ``ros/pose``."""
    parts = [_NAME.sub("_", p) for p in ros_topic.strip("/").split("/") if p]
    if not parts:
        raise BagImportError(f"expected a ROS topic name, got {ros_topic!r}")
    if len(parts) == 1:
        return f"ros/{parts[0]}"
    return f"{'_'.join(parts[:-1])}/{parts[-1]}"


def parse_mapping(items: list[str]) -> dict[str, str]:
    """``["/aurora/tool0=tracker/measured_tip2em"]`` -> ``{"/aurora/tool0": "tracker/..."}``."""
    out = {}
    for item in items:
        ros, sep, twin = item.partition("=")
        if not sep or not ros.startswith("/") or twin.count("/") != 1:
            raise BagImportError(f"--map: expected /ROS/TOPIC=component/port, got {item!r}")
        out[ros] = twin
    return out


def _short_type(msgtype: str) -> tuple[str, str]:
    """``geometry_msgs/msg/PoseStamped`` (ROS 2) or ``geometry_msgs/PoseStamped`` (ROS 1)."""
    parts = msgtype.split("/")
    return parts[0], parts[-1]


def _stamp(message: Any) -> int | None:
    header = getattr(message, "header", None)
    if header is None:
        return None
    stamp = header.stamp
    nanos = getattr(stamp, "nanosec", None)
    if nanos is None:
        nanos = getattr(stamp, "nsec", 0)
    value = int(stamp.sec) * 1_000_000_000 + int(nanos)
    return value if value > 0 else None


def _converter(msgtype: str, scale: float) -> tuple[PortSpec, Callable[[Any], list[float]]] | None:
    package, name = _short_type(msgtype)

    def pose(p: Any) -> list[float]:
        o = p.orientation
        return [
            p.position.x * scale,
            p.position.y * scale,
            p.position.z * scale,
            o.x,
            o.y,
            o.z,
            o.w,
        ]

    if package == "geometry_msgs":
        if name == "PoseStamped":
            return PortSpec("pose", POSE_FIELDS, "Pose"), lambda m: pose(m.pose)
        if name == "Pose":
            return PortSpec("pose", POSE_FIELDS, "Pose"), pose
        if name == "PoseWithCovarianceStamped":
            return PortSpec("pose", POSE_FIELDS, "Pose"), lambda m: pose(m.pose.pose)
        if name == "TransformStamped":

            def transform(m: Any) -> list[float]:
                t, r = m.transform.translation, m.transform.rotation
                return [t.x * scale, t.y * scale, t.z * scale, r.x, r.y, r.z, r.w]

            return PortSpec("pose", POSE_FIELDS, "Pose"), transform
        if name in ("PointStamped", "Point"):

            def point(m: Any) -> list[float]:
                p = m.point if name == "PointStamped" else m
                return [p.x * scale, p.y * scale, p.z * scale]

            return PortSpec("point", POINT_FIELDS, "Point"), point
    if package == "std_msgs" and name in _SCALARS:
        return PortSpec("value", ("value",), "Scalar"), lambda m: [float(m.data)]
    return None


def import_bag(
    bag: str | Path,
    out_path: str | Path,
    *,
    mapping: Mapping[str, str] | None = None,
    only_mapped: bool = False,
    length_scale_to_mm: float = 1000.0,
    progress: Callable[[int, int], None] | None = None,
) -> ImportResult:
    """Convert a ROS 1 bag (``.bag``) or ROS 2 bag (its folder) into a twin recording.

    Parameters
    ----------
    mapping : mapping of str to str
        ROS topic -> twin topic (``component/port``); others get :func:`twin_topic`.
    only_mapped : bool
        Import only the topics in ``mapping``.
    length_scale_to_mm : float
        Factor from the bag's length unit to mm (1000 for metres).
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = Path(bag)
    if not bag.exists():
        raise BagImportError(f"bag {bag} does not exist")
    if not (math.isfinite(length_scale_to_mm) and length_scale_to_mm > 0):
        raise BagImportError(
            f"--length-scale-to-mm: expected a finite number > 0, got {length_scale_to_mm!r}"
        )
    mapping = dict(mapping or {})
    try:
        # ROS 2 bags recorded to sqlite3 before Iron store no message definitions: the common
        # messages this import converts are the same in every ROS 2 distribution
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises several unrelated types for unreadable input
        raise BagImportError(f"{bag}: cannot read it as a ROS 1 or ROS 2 bag ({exc})") from None
    try:
        unknown = sorted(set(mapping) - set(reader.topics))
        if unknown:
            raise BagImportError(
                f"--map {', '.join(unknown)}: not in {bag} "
                f"(topics: {', '.join(sorted(reader.topics))})"
            )
        converters: dict[int, tuple[str, PortSpec, Callable[[Any], list[float]]]] = {}
        skipped: dict[str, str] = {}
        topics: dict[str, str] = {}
        for connection in reader.connections:
            if only_mapped and connection.topic not in mapping:
                continue
            found = _converter(connection.msgtype, length_scale_to_mm)
            if found is None and connection.topic in mapping:
                raise BagImportError(
                    f"--map {connection.topic}={mapping[connection.topic]}: its type "
                    f"{connection.msgtype} has no twin message type (convertible: {CONVERTIBLE})"
                )
            if found is None:
                skipped[connection.topic] = connection.msgtype
                continue
            port, convert = found
            target = mapping.get(connection.topic, twin_topic(connection.topic))
            port = PortSpec(target.partition("/")[2], port.fields, port.msg_type)
            converters[connection.id] = (target, port, convert)
            topics[connection.topic] = target
        if not converters:
            found_types = ", ".join(f"{c.topic} ({c.msgtype})" for c in reader.connections)
            raise BagImportError(
                f"{bag}: nothing to import: no topic has a type that becomes a twin signal "
                f"(topics: {found_types or 'none'}; convertible: {CONVERTIBLE})"
            )
        run = run_metadata(
            scenario_name=f"import:{bag.name}",
            scenario_text="",
            seed=0,
            run_id=new_run_id(),
        )
        del run["scenario_text"]
        # written under a temporary name and moved into place only when complete, so that a
        # failed import leaves no recording that looks finished
        out_path = Path(out_path)
        partial = out_path.with_name(f".{out_path.name}.partial")
        recorder = Recorder(partial, metadata=run)
        sink = ViewSink(recorder, FoxgloveView(RecordingView(recorder)))
        channels: dict[int, int] = {}
        start = None
        count = non_finite = 0
        last = 0
        total = reader.message_count
        connections = [c for c in reader.connections if c.id in converters]
        done = False
        try:
            messages = reader.messages(connections=connections)
            while True:
                try:
                    item = next(messages, None)
                    if item is None:
                        break
                    connection, receive_ns, raw = item
                    message = reader.deserialize(raw, connection.msgtype)
                    target, port, convert = converters[connection.id]
                    value = np.asarray(convert(message), dtype=float)
                    stamp = _stamp(message) or receive_ns
                except TwinError:
                    raise
                except Exception as exc:  # a damaged bag: rosbags raises many types
                    raise BagImportError(
                        f"{bag}: cannot read message {count + non_finite + 1} "
                        f"({type(exc).__name__}: {exc})"
                    ) from None
                if not np.all(np.isfinite(value)):
                    non_finite += 1  # a tracker's lost samples: the twin's messages are finite
                    continue
                start = stamp if start is None else start
                t_ns = max(stamp - start, 0)
                if connection.id not in channels:
                    channels[connection.id] = sink.add_channel(
                        target, f"twin.{port.msg_type}", port_schema(port)
                    )
                sink.write(channels[connection.id], t_ns, encode_value(port, t_ns, value))
                count += 1
                last = max(last, t_ns)
                if progress is not None and count % 1000 == 0:
                    progress(count, total)
            if count == 0:
                raise BagImportError(
                    f"{bag}: nothing to import: the topics to convert "
                    f"({', '.join(topics)}) hold no message with finite values"
                )
            sink.finish()
            recorder.add_metadata(
                IMPORT_METADATA,
                {
                    "source": str(bag.resolve()),
                    "start_time_ns": str(start or 0),
                    "length_scale_to_mm": repr(length_scale_to_mm),
                    "non_finite_messages_dropped": str(non_finite),
                    **{f"topic.{ros}": twin for ros, twin in topics.items()},
                    **{f"skipped.{ros}": kind for ros, kind in skipped.items()},
                },
            )
            recorder.add_metadata(
                "twin.result", {"status": "imported", "reason": f"{count} messages from {bag.name}"}
            )
            recorder.close()
            try:
                os.replace(partial, out_path)
            except OSError as exc:
                raise BagImportError(f"cannot write {out_path}: {exc.strerror or exc}") from None
            done = True
        finally:
            recorder.close()
            if not done:
                partial.unlink(missing_ok=True)
    finally:
        reader.close()
    return ImportResult(out_path, count, topics, skipped, last, non_finite)
