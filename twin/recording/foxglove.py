"""Foxglove views of a run: typed channels in the recording, and the same served live.

From the twin's own signals, with no knowledge of what they mean:

- every Pose port named ``<child>2<parent>`` (``tip2em``: the tip's pose in the EM frame) becomes
  a ``foxglove.FrameTransform`` on ``foxglove/<component>/<port>``, parent ``<parent>``, child
  ``<child>`` for the first component (in scenario order) that publishes that pose and
  ``<child>.<component>`` for the others (``tip.ekf``: the EKF's estimate of the tip);
- each such pose also draws its path: a ``foxglove.SceneUpdate`` on
  ``foxglove/<component>/<port>/path`` adding, every ``path_period_ns`` of sim time, one line
  strip entity with the points since the last one (so the file holds each point once);
- every Point port (``x_mm, y_mm, z_mm``) becomes a sphere on ``foxglove/<component>/<port>``,
  in the scene frame (the most common parent frame of the poses);
- shapes a component declares with ``scene_shapes()`` (lines and spheres in a named frame,
  :class:`Lines`, :class:`Sphere`) go on ``foxglove/scene`` when the run starts, and again
  after every event the component raises (entities of the same name replace the old ones: a
  planner draws its plan once it has one).

Lengths are converted from the twin's mm to Foxglove's metres. Messages are protobuf with the
schemas of ``foxglove.messages`` (one writer per file: the recorder's plain mcap writer writes
them). :class:`LiveServer` logs the same messages to foxglove-sdk's WebSocket server on
127.0.0.1.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from twin.core.messages import decode_json
from twin.recording.foxglove_wire import (
    FrameTransformMessage,
    SceneUpdateMessage,
    frame_ids,
    lines_entity,
    sdk_type,
    sphere_entity,
)

TOPIC_PREFIX = "foxglove/"
SCENE_TOPIC = "foxglove/scene"
PATH_PERIOD_NS = 100_000_000
POSE_FIELDS = ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw")
POINT_FIELDS = ("x_mm", "y_mm", "z_mm")
_POSE_NAME = re.compile(r"^([A-Za-z][A-Za-z0-9_]*?)2([A-Za-z][A-Za-z0-9_]*)$")
MM = 1e-3
_PALETTE = (
    (0.12, 0.47, 0.71),
    (1.0, 0.5, 0.05),
    (0.17, 0.63, 0.17),
    (0.84, 0.15, 0.16),
    (0.58, 0.4, 0.74),
    (0.55, 0.34, 0.29),
)


@dataclass(frozen=True)
class Lines:
    """A polyline in ``frame``: points (N, 3) in mm, RGBA colour, width in mm."""

    name: str
    frame: str
    points_mm: Sequence[Sequence[float]]
    color: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)
    width_mm: float = 0.3
    loop: bool = False


SPHERE_COLOR = (0.84, 0.15, 0.16, 1.0)


@dataclass(frozen=True)
class Sphere:
    """A sphere in ``frame``: centre in mm, diameter in mm, RGBA colour."""

    name: str
    frame: str
    center_mm: Sequence[float]
    diameter_mm: float
    color: tuple[float, float, float, float] = SPHERE_COLOR


Shape = Lines | Sphere


@dataclass
class _PoseSignal:
    topic: str
    parent: str
    child: str
    color: tuple[float, float, float]
    path: list[tuple[float, float, float]] = field(default_factory=list)
    next_path_ns: int = 0
    pieces: int = 0

    def __post_init__(self) -> None:
        self.view_topic = TOPIC_PREFIX + self.topic
        self.frames = frame_ids(self.parent, self.child)


Emit = Callable[[str, Any, int], None]
"""``emit(topic, foxglove message, log_time_ns)``: a message of
:mod:`twin.recording.foxglove_wire` (its ``encode()`` gives the SDK's bytes, its ``to_sdk()``
the SDK's object)."""


class FoxgloveView:
    """Turns the twin's port values into Foxglove messages and hands them to ``emit``.

    Parameters
    ----------
    emit : callable
        ``emit(topic, message, log_time_ns)``; the message is a :mod:`twin.recording.foxglove_wire`
        message (``encode()``: the bytes of the ``foxglove.messages`` object, ``to_sdk()``:
        that object).
    path_period_ns : int
        Sim time between path updates.
    """

    def __init__(self, emit: Emit, path_period_ns: int = PATH_PERIOD_NS):
        self._emit = emit
        self._path_period_ns = path_period_ns
        self._poses: dict[str, _PoseSignal] = {}
        self._points: dict[str, str] = {}
        self._last_point: dict[str, list[float]] = {}
        self._children: set[str] = set()
        self._parents: Counter[str] = Counter()
        self._scene_frame: str | None = None  # scene_frame, until a signal is added
        self._last_ns = 0

    @staticmethod
    def topic_for(topic: str) -> str:
        return TOPIC_PREFIX + topic

    def add_signal(self, topic: str, fields: Sequence[str]) -> bool:
        """Declare a signal (``component/port``); True when the view draws it."""
        component, _, port = topic.partition("/")
        fields = tuple(fields)
        if fields == POSE_FIELDS:
            match = _POSE_NAME.match(port)
            if match is None:
                return False
            child, parent = match.groups()
            frame = child if child not in self._children else f"{child}.{component}"
            self._children.add(child)
            self._parents[parent] += 1
            self._scene_frame = None
            color = _PALETTE[len(self._poses) % len(_PALETTE)]
            self._poses[topic] = _PoseSignal(topic, parent, frame, color)
            return True
        if fields == POINT_FIELDS:
            self._points[topic] = port
            return True
        return False

    @property
    def scene_frame(self) -> str:
        """The frame points and scene shapes default to: the most common parent frame."""
        if self._scene_frame is None:
            self._scene_frame = self._parents.most_common(1)[0][0] if self._parents else "world"
        return self._scene_frame

    def on_value(self, topic: str, t_ns: int, payload: bytes) -> None:
        """A recorded port value (the twin's JSON payload) of a declared signal."""
        message = decode_json(payload)
        fields = POSE_FIELDS if topic in self._poses else POINT_FIELDS
        # a value not known yet is NaN, recorded as null (PortSpec.nan_means_unknown)
        values = [math.nan if message[f] is None else float(message[f]) for f in fields]
        self.on_floats(topic, t_ns, values)

    def on_floats(self, topic: str, t_ns: int, values: list[float]) -> None:
        """A port value of a declared signal as floats in its fields' order (what
        :meth:`on_value` decodes from the payload; the master passes them as they are)."""
        pose = self._poses.get(topic)
        if t_ns > self._last_ns:
            self._last_ns = t_ns
        if pose is not None:
            if not all(map(math.isfinite, values[:7])):
                return  # a pose not known yet (NaN, recorded as null): nothing to draw
            x, y, z = values[0] * MM, values[1] * MM, values[2] * MM
            message = FrameTransformMessage(
                t_ns, pose.parent, pose.child, (x, y, z), values[3:7], pose.frames
            )
            self._emit(pose.view_topic, message, t_ns)
            pose.path.append((x, y, z))
            if t_ns >= pose.next_path_ns:
                self._flush_path(pose, t_ns)
            return
        name = self._points.get(topic)
        if name is not None:
            point = values[:3]
            if not all(map(math.isfinite, point)) or self._last_point.get(topic) == point:
                return
            self._last_point[topic] = point
            frame = self.scene_frame

            def sdk() -> Any:
                return scene_update([Sphere(name, frame, point, 2.0)], t_ns)

            # what scene_update_message([Sphere(name, frame, point, 2.0)]) packs
            center = (point[0] * MM, point[1] * MM, point[2] * MM)
            entity = sphere_entity(t_ns, frame, name, center, 2.0 * MM, SPHERE_COLOR)
            self._emit(TOPIC_PREFIX + topic, SceneUpdateMessage((entity,), sdk), t_ns)

    def add_shapes(self, shapes: Sequence[Shape], t_ns: int) -> None:
        if shapes:
            self._emit(SCENE_TOPIC, scene_update_message(shapes, t_ns), t_ns)

    def save_state(self) -> dict[str, Any]:
        """What the view has drawn so far (paths in progress, last points), for a checkpoint:
        restored into a view with the same signals, it continues with the same messages."""
        return {
            "paths": {
                topic: {
                    "path": [list(p) for p in pose.path],
                    "next": pose.next_path_ns,
                    "pieces": pose.pieces,
                }
                for topic, pose in self._poses.items()
            },
            "points": {topic: list(point) for topic, point in self._last_point.items()},
            "last_ns": self._last_ns,
        }

    def restore_state(self, state: Any) -> None:
        """Put back a :meth:`save_state` (ValueError when it does not fit these signals)."""
        if not isinstance(state, dict) or set(state) != {"paths", "points", "last_ns"}:
            raise ValueError("expected a saved view with paths, points and last_ns")
        paths, points = state["paths"], state["points"]
        if set(paths) != set(self._poses) or not set(points) <= set(self._points):
            raise ValueError("the saved view draws other signals than this run's")
        for topic, saved in paths.items():
            pose = self._poses[topic]
            pose.path = [(float(a), float(b), float(c)) for a, b, c in saved["path"]]
            pose.next_path_ns = int(saved["next"])
            pose.pieces = int(saved["pieces"])
        self._last_point = {topic: [float(v) for v in point] for topic, point in points.items()}
        self._last_ns = int(state["last_ns"])

    def finish(self) -> None:
        """Write the paths' last pieces."""
        for pose in self._poses.values():
            if len(pose.path) > 1:
                self._flush_path(pose, self._last_ns)

    def _flush_path(self, pose: _PoseSignal, t_ns: int) -> None:
        if len(pose.path) > 1:
            shape = Lines(
                f"{pose.child}-path-{pose.pieces}",
                pose.parent,
                [[x / MM for x in p] for p in pose.path],
                (*pose.color, 1.0),
                0.2,
            )
            self._emit(f"{pose.view_topic}/path", scene_update_message([shape], t_ns), t_ns)
            pose.pieces += 1
            pose.path = pose.path[-1:]
        pose.next_path_ns = t_ns + self._path_period_ns


def _timestamp(t_ns: int) -> Any:
    from foxglove.messages import Timestamp

    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def scene_update_message(shapes: Sequence[Shape], t_ns: int) -> SceneUpdateMessage:
    """:func:`scene_update` as :mod:`twin.recording.foxglove_wire` packs it (the same bytes)."""
    entities = []
    for shape in shapes:
        if isinstance(shape, Lines):
            points = [(p[0] * MM, p[1] * MM, p[2] * MM) for p in shape.points_mm]
            entity = lines_entity(
                t_ns, shape.frame, shape.name, points, shape.color, shape.width_mm * MM, shape.loop
            )
        else:
            c = shape.center_mm
            center = (c[0] * MM, c[1] * MM, c[2] * MM)
            d = shape.diameter_mm * MM
            entity = sphere_entity(t_ns, shape.frame, shape.name, center, d, shape.color)
        entities.append(entity)
    shapes = list(shapes)
    return SceneUpdateMessage(entities, lambda: scene_update(shapes, t_ns))


def scene_update(shapes: Sequence[Shape], t_ns: int) -> Any:
    """One SceneUpdate with an entity per shape (its id the shape's name), as the SDK's
    object."""
    from foxglove.messages import (
        Color,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        Pose,
        Quaternion,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        Vector3,
    )

    identity = Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=Quaternion(w=1.0))
    entities = []
    for shape in shapes:
        color = Color(r=shape.color[0], g=shape.color[1], b=shape.color[2], a=shape.color[3])
        lines, spheres = [], []
        if isinstance(shape, Lines):
            kind = LinePrimitiveLineType.LineLoop if shape.loop else LinePrimitiveLineType.LineStrip
            lines.append(
                LinePrimitive(
                    type=kind,
                    pose=identity,
                    thickness=shape.width_mm * MM,
                    scale_invariant=False,
                    points=[Point3(x=p[0] * MM, y=p[1] * MM, z=p[2] * MM) for p in shape.points_mm],
                    color=color,
                )
            )
        else:
            c = shape.center_mm
            d = shape.diameter_mm * MM
            spheres.append(
                SpherePrimitive(
                    pose=Pose(
                        position=Vector3(x=c[0] * MM, y=c[1] * MM, z=c[2] * MM),
                        orientation=Quaternion(w=1.0),
                    ),
                    size=Vector3(x=d, y=d, z=d),
                    color=color,
                )
            )
        entities.append(
            SceneEntity(
                timestamp=_timestamp(t_ns),
                frame_id=shape.frame,
                id=shape.name,
                frame_locked=False,
                lines=lines,
                spheres=spheres,
            )
        )
    return SceneUpdate(entities=entities)


def _schema_of(message: Any) -> Any:
    return sdk_type(message).get_schema()


class RecordingView:
    """Writes a :class:`FoxgloveView`'s messages into a recording through its recorder."""

    def __init__(self, recorder: Any):
        self._recorder = recorder
        self._channels: dict[str, int] = {}

    def __call__(self, topic: str, message: Any, t_ns: int) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            schema = _schema_of(message)
            channel = self._recorder.add_channel(
                topic, schema.name, bytes(schema.data), "protobuf", schema_encoding="protobuf"
            )
            self._channels[topic] = channel
        self._recorder.write(channel, t_ns, message.encode())


class LiveServer:
    """foxglove-sdk's WebSocket server on 127.0.0.1 with a context of its own.

    ``port`` 0 takes a free port (read it back from :attr:`port`).
    """

    def __init__(self, port: int = 8765, host: str = "127.0.0.1"):
        import foxglove

        self._foxglove = foxglove
        self.context = foxglove.Context()
        self.server = foxglove.start_server(
            name="needle-twin", host=host, port=port, context=self.context
        )
        self._channels: dict[str, Any] = {}

    @property
    def port(self) -> int:
        return int(self.server.port)

    def __call__(self, topic: str, message: Any, t_ns: int) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            import foxglove.channels as channels

            kind = getattr(channels, f"{sdk_type(message).__name__}Channel")
            channel = kind(topic, context=self.context)
            self._channels[topic] = channel
        to_sdk = getattr(message, "to_sdk", None)
        channel.log(to_sdk() if to_sdk is not None else message, log_time=t_ns)

    def close(self) -> None:
        for channel in self._channels.values():
            channel.close()
        self.server.stop()


class ViewSink:
    """A master sink that passes everything on to ``inner`` (the recorder, or None) and feeds a
    :class:`FoxgloveView` with the values of the signals it draws."""

    def __init__(self, inner: Any, view: FoxgloveView):
        self.inner = inner
        self.view = view
        self._topics: dict[int, str] = {}
        self._drawn: set[int] = set()
        self._next_id = 0
        self._components: Mapping[str, Any] = {}
        self._events_channel: int | None = None

    def add_channel(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        if self.inner is not None:
            channel = self.inner.add_channel(topic, schema_name, schema)
        else:
            channel = self._next_id
            self._next_id += 1
        self._topics[channel] = topic
        if topic == "events":
            self._events_channel = channel
        fields = [f for f in schema.get("required", ()) if f != "stamp_ns"]
        if self.view.add_signal(topic, fields):
            self._drawn.add(channel)
        return channel

    def port_writer(
        self, channel_id: int, encode: Callable[[int, Any], bytes]
    ) -> Callable[[int, Any], None]:
        """What records one value of a port channel (``twin.master.scheduler.Sink``): the
        payload to the inner sink, the numbers themselves (not decoded again) to the view when it
        draws them."""
        inner = self.inner
        record_inner: Callable[[int, Any], None] | None = None
        if inner is not None:
            make = getattr(inner, "port_writer", None)
            if make is not None:
                record_inner = make(channel_id, encode)
            else:
                write = inner.write

                def record_inner(stamp_ns: int, value: Any) -> None:
                    write(channel_id, stamp_ns, encode(stamp_ns, value))

        if channel_id not in self._drawn:
            return record_inner or _ignore
        topic, on_floats = self._topics[channel_id], self.view.on_floats
        if record_inner is None:

            def record(stamp_ns: int, value: Any) -> None:
                on_floats(topic, stamp_ns, value.tolist())

            return record
        record_payload = record_inner

        def record_drawn(stamp_ns: int, value: Any) -> None:
            record_payload(stamp_ns, value)
            on_floats(topic, stamp_ns, value.tolist())

        return record_drawn

    def write(self, channel_id: int, log_time_ns: int, payload: bytes) -> None:
        if self.inner is not None:
            self.inner.write(channel_id, log_time_ns, payload)
        if channel_id in self._drawn:
            self.view.on_value(self._topics[channel_id], log_time_ns, payload)
        elif channel_id == self._events_channel and self._components:
            source = decode_json(payload).get("source")
            component = self._components.get(source)
            if component is not None and callable(getattr(component, "scene_shapes", None)):
                shapes = component_shapes({source: component}, self.view.scene_frame)
                if shapes:
                    self.view.add_shapes(shapes, log_time_ns)

    def finish(self) -> None:
        self.view.finish()

    def add_component_shapes(self, components: Mapping[str, Any], draw: bool = True) -> None:
        """Draw the shapes of components that declare ``scene_shapes(default_frame)``; they
        are drawn again after each event such a component raises. ``draw`` False: only watch
        for those events (a run resumed from a checkpoint has drawn them already)."""
        self._components = dict(components)
        if draw:
            self.view.add_shapes(component_shapes(components, self.view.scene_frame), 0)

    def save_state(self) -> dict[str, Any]:
        return self.view.save_state()

    def restore_state(self, state: Any) -> None:
        self.view.restore_state(state)


def _ignore(stamp_ns: int, value: Any) -> None:
    """The port writer of a channel that goes nowhere (a live view that does not draw it)."""


def start_views(
    recorder: Any, live_port: int | None, *, record: bool = True
) -> tuple[ViewSink, LiveServer | None]:
    """The runner's sink: the recorder (may be None) plus the Foxglove view, written into it
    when ``record`` and, with ``live_port``, served live."""
    emits: list[Emit] = []
    if recorder is not None and record:
        emits.append(RecordingView(recorder))
    live = LiveServer(port=live_port) if live_port is not None else None
    if live is not None:
        emits.append(live)
    return ViewSink(recorder, FoxgloveView(fan_out(*emits))), live


def fan_out(*emits: Emit) -> Emit:
    if len(emits) == 1:
        return emits[0]

    def emit(topic: str, message: Any, t_ns: int) -> None:
        for each in emits:
            each(topic, message, t_ns)

    return emit


def component_shapes(components: Mapping[str, Any], default_frame: str) -> list[Shape]:
    """Shapes of components that have ``scene_shapes(default_frame)``, in scenario order."""
    shapes: list[Shape] = []
    for component in components.values():
        method = getattr(component, "scene_shapes", None)
        if callable(method):
            shapes.extend(method(default_frame))
    return shapes
