"""twin.foxglove_wire packs the bytes the foxglove SDK encodes, for the messages the view writes."""

import math

import numpy as np
import pytest

from twin.foxglove import Lines, Sphere, scene_update, scene_update_message
from twin.foxglove_wire import FrameTransformMessage, sdk_type, varint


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
