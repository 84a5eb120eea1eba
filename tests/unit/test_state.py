"""The state protocol and its codec (twin.state): plain values to JSON data and back, exactly;
hostile data refused with where it is wrong."""

import json
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pytest
from toys import Counter

from components.planning.planner import NeedleLimits
from twin.core.component import Component, ComponentContext, PortSpec
from twin.core.state import (
    CheckpointError,
    StateError,
    decode,
    encode,
    restore_component,
    restore_rng,
    rng_state,
    save_component,
)


def roundtrip(value):
    return decode(json.loads(json.dumps(encode(value), allow_nan=False)))


def test_plain_values_come_back_exactly_with_their_types():
    value = {
        "none": None,
        "flag": True,
        "n": 2**100,
        "x": 0.1 + 0.2,
        "nan": math.nan,
        "inf": -math.inf,
        "text": "é",
        "list": [1, [2.5, "a"]],
        "tuple": (1, (2, 3)),
        "set": {3, 1},
        "frozen": frozenset({"a"}),
        "int keys": {1: "a", (2, 3): "b"},
        "array": np.arange(6, dtype=np.float32).reshape(2, 3) / 7,
        "ints": np.array([-(2**62), 5], dtype=np.int64),
        "bools": np.array([True, False]),
        "scalar": np.float64(1 / 3),
        "empty": np.zeros((0, 7)),
        "window": deque([1.5, 2.5], maxlen=3),
    }
    back = roundtrip(value)
    assert back.keys() == value.keys()
    assert math.isnan(back.pop("nan")) and math.isnan(value.pop("nan"))
    for key in ("array", "ints", "bools", "empty"):
        a, b = value.pop(key), back.pop(key)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
    assert type(back["scalar"]) is np.float64 and back.pop("scalar") == value.pop("scalar")
    assert back == value
    assert type(back["tuple"][1]) is tuple and type(back["frozen"]) is frozenset
    assert back["window"].maxlen == 3


def test_a_generator_continues_its_stream_and_restores_in_place():
    rng = np.random.default_rng(7)
    rng.normal(size=5)
    saved = rng_state(rng)
    copy = roundtrip(rng)
    expected = rng.normal(size=3)
    assert np.array_equal(copy.normal(size=3), expected)
    shared = rng  # a component's self.rng = ctx.rng
    restore_rng(rng, json.loads(json.dumps(saved)), "rng")
    assert np.array_equal(shared.normal(size=3), expected)


def test_project_dataclasses_are_rebuilt_from_their_fields():
    limits = NeedleLimits(min_radius_mm=80.0, max_insertion_mm=75.0)
    assert roundtrip(limits) == limits


@dataclass
class Foreign:
    x: float = 1.0


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (object(), r"state: cannot save a object \(builtins\)"),
        (Foreign(), r"state: cannot save a Foreign from test_state"),
        (np.array(["a"]), "state: cannot save an array of dtype str32"),
        ({"a": [lambda: 1]}, r"state.a\[0\]: cannot save a function"),
    ],
)
def test_what_the_codec_does_not_know_is_refused_with_its_path(value, message):
    with pytest.raises(StateError, match=message):
        encode(value)


def ndarray(**over):
    data = encode(np.arange(3.0))
    return {**data, **over}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"$": "pickle", "v": "gASV"}, "state: unknown tag 'pickle'"),
        ({"x": 1}, "state: expected a value or a tagged object, got dict"),
        (ndarray(dtype="object"), "array dtype 'object' is not one of"),
        (ndarray(shape=[4]), "expected 32 bytes for a float64 array of shape"),
        (ndarray(shape=[-1]), "expected a shape of non-negative integers"),
        (ndarray(b64="!!"), "malformed ndarray"),
        ({"$": "record", "class": "os:system", "v": {}}, "class 'os:system' is outside"),
        (
            {"$": "record", "class": "twin.core.component:Component", "v": {}},
            "twin.core.component:Component is not a dataclass or named tuple",
        ),
        (
            {"$": "record", "class": "components.planning.planner:NeedleLimits", "v": {"x": 1}},
            "NeedleLimits has fields",
        ),
        ({"$": "float", "v": "1e999"}, "expected nan, inf or -inf"),
        ({"$": "rng", "v": {"$": "dict", "v": {"bit_generator": "Evil"}}}, "expected a bit"),
        ({"$": "set", "v": [[1]]}, "not hashable"),
        # importing a __main__ runs its program: twin.__main__ would run the CLI (SystemExit)
        ({"$": "record", "class": "twin.__main__:X", "v": {}}, "a __main__ module holds no"),
        ({"$": "record", "class": "components.__main__:X", "v": {}}, "a __main__ module"),
        # a walk through what a twin module imported reaches a foreign named tuple
        (
            {"$": "record", "class": "twin.core.state:np.linalg._linalg.SVDResult", "v": {}},
            "is defined outside twin, components",
        ),
    ],
)
def test_malformed_or_hostile_data_is_refused_saying_where(data, message):
    with pytest.raises(StateError, match=message):
        decode(data)


def test_nesting_is_bounded():
    data = 1
    for _ in range(100):
        data = [data]
    with pytest.raises(StateError, match="nested deeper than 64 levels"):
        decode(data)


class Stateful(Component):
    """A toy whose state is a count, a list and its own generator; ``table`` is STATIC."""

    OUTPUTS = (PortSpec("count", ("value",), "Scalar"),)
    STATIC = ("table",)

    def __init__(self, name, period_ns, params, ctx):
        super().__init__(name, period_ns, params, ctx)
        self.table = lambda x: x  # built from the parameters, not serializable
        self.count = 0
        self.history = []
        self.noise = np.random.default_rng(3)

    def step(self, t_ns, inputs):
        self.count += 1
        self.history.append(self.noise.normal())
        return {"count": [self.count]}


def test_the_default_protocol_saves_every_attribute_but_the_framework_s_and_static():
    a = Stateful("a", 1, {}, ComponentContext("a", 1))
    for t in range(3):
        a.step(t, {})
    saved = json.loads(json.dumps(a.save_state()))
    assert sorted(saved) == ["count", "history", "noise"]
    b = Stateful("a", 1, {}, ComponentContext("a", 1))
    b.restore_state(saved)
    a.step(3, {}), b.step(3, {})
    assert (b.count, b.history) == (a.count, a.history)


def test_a_state_holding_framework_or_static_attributes_is_refused():
    c = Counter("c", 1, {}, ComponentContext("c", 1))
    with pytest.raises(StateError, match="Counter: the saved state holds params, which it never"):
        c.restore_state({"params": encode({})})
    s = Stateful("s", 1, {}, ComponentContext("s", 1))
    with pytest.raises(StateError, match="Stateful: expected a mapping of attributes, got list"):
        s.restore_state([])


@pytest.mark.parametrize("key", ["__dict__", "__class__", "step", "not_an_attribute"])
def test_a_state_naming_anything_but_a_state_attribute_is_refused(key):
    s = Stateful("s", 1, {}, ComponentContext("s", 1))
    with pytest.raises(StateError, match=rf"Stateful: the saved state holds {key}, which is not"):
        s.restore_state({"count": encode(2), key: encode(1)})
    assert s.count == 0 and type(s) is Stateful


class Picky(Component):
    """A toy whose own restore_state takes a length-3 vector and fails with numpy's ValueError."""

    OUTPUTS = (PortSpec("x", ("value",), "Scalar"),)

    def __init__(self, name, period_ns, params, ctx):
        super().__init__(name, period_ns, params, ctx)
        self.x = np.zeros(3)

    def step(self, t_ns, inputs):
        return {"x": [self.x[0]]}

    def restore_state(self, state):
        self.x = np.asarray(decode(state["x"]), dtype=float).reshape(3)


def test_a_component_s_own_restore_failing_on_a_forged_value_is_one_checkpoint_error():
    ctx = ComponentContext("p", 1)
    p = Picky("p", 1, {}, ctx)
    saved = save_component(p, ctx, "p")
    saved["state"] = {"x": encode(np.arange(5.0))}
    with pytest.raises(CheckpointError, match="p: cannot restore its state: ValueError: cannot"):
        restore_component(Picky("p", 1, {}, ctx), ctx, saved, "p")
