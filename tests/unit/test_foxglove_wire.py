"""twin.recording.foxglove_wire packs the bytes that the foxglove SDK encodes."""

import math

import numpy as np
import pytest

from twin.recording.foxglove import (
    POINT_FIELDS,
    POSE_FIELDS,
    FoxgloveView,
    Lines,
    Sphere,
    scene_update,
    scene_update_message,
)
from twin.recording.foxglove_wire import FrameTransformMessage, sdk_type, varint


def _awkward(rng, n):
    """Floats of every size with zeros of both signs, NaN and infinities among them."""
    values = rng.normal(size=n) * np.exp(rng.uniform(-40, 40, size=n))
    specials = [0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, 1.0]
    for i in np.flatnonzero(rng.random(n) < 0.3):
        values[i] = specials[int(rng.integers(len(specials)))]
    return values.tolist()


def test_varint_is_protobufs():
    assert varint(0) == b"\x00"
    assert varint(1) == b"\x01"
    assert varint(300) == b"\xac\x02"
    assert varint(-1) == b"\xff" * 9 + b"\x01"


@pytest.mark.parametrize("seed", range(3))
def test_frame_transforms_pack_the_sdks_bytes(seed):
    rng = np.random.default_rng(seed)
    for _ in range(300):
        values = _awkward(rng, 7)
        t_ns = int(rng.choice([0, 999_999_999, 1_000_000_000, int(rng.integers(0, 10**15))]))
        parent = str(rng.choice(["em", "", "ct-é"]))
        child = str(rng.choice(["tip", "tip.ekf", ""]))
        message = FrameTransformMessage(t_ns, parent, child, values[:3], values[3:])
        assert message.encode() == message.to_sdk().encode()
        assert sdk_type(message).__name__ == "FrameTransform"


@pytest.mark.parametrize("seed", range(3))
def test_scene_updates_pack_the_sdks_bytes(seed):
    rng = np.random.default_rng(100 + seed)
    for _ in range(100):
        shapes = []
        for k in range(int(rng.integers(1, 4))):
            color = tuple(_awkward(rng, 4))
            if rng.random() < 0.5:
                center = _awkward(rng, 3)
                shapes.append(Sphere(f"s{k}", "em", center, _awkward(rng, 1)[0], color))
            else:
                points = [_awkward(rng, 3) for _ in range(int(rng.integers(0, 6)))]
                width = _awkward(rng, 1)[0]
                shapes.append(Lines(f"l{k}", "", points, color, width, bool(rng.random() < 0.5)))
        t_ns = int(rng.integers(0, 10**12))
        message = scene_update_message(shapes, t_ns)
        assert message.encode() == scene_update(shapes, t_ns).encode()
        assert message.to_sdk().encode() == message.encode()
        assert sdk_type(message).__name__ == "SceneUpdate"


def test_the_views_messages_pack_the_sdks_bytes():
    emitted = []
    view = FoxgloveView(lambda topic, message, t_ns: emitted.append((topic, message, t_ns)))
    assert view.add_signal("needle/tip2em", POSE_FIELDS)
    assert view.add_signal("target/target", POINT_FIELDS)
    view.on_floats("needle/tip2em", 4_000_000, [1.0, -0.0, 2.5, 0.0, 0.0, 0.6, 0.8])
    view.on_floats("target/target", 4_000_000, [1.5, -0.0, 60.25])
    view.on_floats("target/target", 8_000_000, [1.5, -0.0, 60.25])  # unchanged: not drawn again
    topics = [topic for topic, _, _ in emitted]
    assert topics == ["foxglove/needle/tip2em", "foxglove/target/target"]
    for _, message, _ in emitted:
        assert message.to_sdk().encode() == message.encode()
    sphere = Sphere("target", "em", [1.5, -0.0, 60.25], 2.0)
    assert emitted[1][1].encode() == scene_update([sphere], 4_000_000).encode()
