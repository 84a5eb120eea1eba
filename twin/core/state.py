"""State of components as data: the protocol, and a codec of plain values to JSON and back.

A run's checkpoint (:mod:`twin.runner.checkpoints`) holds the state of every component. The
protocol:

- :meth:`twin.core.component.Component.save_state` returns the component's state as plain values;
  :meth:`~twin.core.component.Component.restore_state` puts it back into an instance built with the
  same name, period and parameters (and initialized) by the host. The default saves every
  instance attribute except the framework's (``name``, ``period_ns``, ``params``, ``ctx``) and
  those a class lists in ``STATIC``: what it builds from its parameters and never changes
  (models, compiled functions, lookup tables, networks). A component whose state needs more
  (a device, a file position) overrides both methods.
- The host saves what it owns beside it: the component's RNG stream (``ctx.rng``, by its bit
  generator's state), its phase, and a service host's held outputs and received inputs.
- :class:`twin.fmu.wrapper.FmuComponent` saves the FMU's serialized state
  (``fmi2SerializeFMUstate``).

Plain values are what :func:`encode` turns into JSON data and :func:`decode` back, exactly:
``None``, ``bool``, ``int``, ``float`` (NaN and infinities included), ``str``, ``list``,
``tuple``, ``set``, ``frozenset``, ``collections.deque`` (with its ``maxlen``), ``dict`` (any
of these as keys), numpy arrays and scalars of numeric or boolean dtype (their bytes, base64),
``numpy.random.Generator`` (its bit generator and state), and instances of dataclasses and
named tuples defined in the ``twin`` and ``components`` packages (by their fields). Anything
else is refused with the path of the value and its class (``TipEKF.model: cannot save a
NeedleModel (components.needle.model); a component lists what it builds from its parameters in
STATIC, or implements save_state``). A
checkpoint is read back as data: a class is only looked up by name inside those two packages
and only a dataclass or named tuple is rebuilt, from its fields, without running its code; every
array is checked against its dtype and shape; every unknown tag, malformed value or excess
nesting raises :class:`StateError` saying where.
"""

from __future__ import annotations

import base64
import dataclasses
import importlib
import math
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from twin.core.errors import TwinError

FRAMEWORK_ATTRIBUTES = frozenset({"name", "period_ns", "params", "ctx"})
"""Attributes every component has that its host owns; never part of its saved state."""
ALLOWED_PACKAGES = ("twin", "components")
"""Packages whose dataclasses and named tuples a checkpoint may hold."""
MAX_DEPTH = 64
_DTYPES = {
    name: np.dtype(name)
    for name in (
        "float64",
        "float32",
        "int64",
        "int32",
        "int16",
        "int8",
        "uint64",
        "uint32",
        "uint16",
        "uint8",
        "bool",
        "complex128",
    )
}
_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")
_TAG = "$"


class StateError(TwinError):
    """A state cannot be saved (a value the codec does not know) or read back (malformed)."""


def runs_a_program(module_name: str) -> bool:
    """Whether importing ``module_name`` would run a program: a ``__main__`` module
    (``twin.__main__`` runs the CLI). Neither a class path nor a checkpoint may name one."""
    return "__main__" in module_name.split(".")


def encode(value: Any, where: str = "state") -> Any:
    """Plain values (see the module doc) as JSON data; StateError naming ``where`` otherwise."""
    return _encode(value, where, 0)


def _encode(value: Any, where: str, depth: int) -> Any:
    if depth > MAX_DEPTH:
        raise StateError(f"{where}: nested deeper than {MAX_DEPTH} levels")
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int) and not isinstance(value, np.integer):
        return value
    if isinstance(value, float) and not isinstance(value, np.floating):
        return value if math.isfinite(value) else {_TAG: "float", "v": repr(value)}
    if isinstance(value, list):
        return [_encode(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value)]
    if isinstance(value, np.ndarray | np.generic):
        return _encode_array(value, where)
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        return _encode_record(value, where, depth, value._fields)
    if isinstance(value, tuple):
        items = [_encode(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value)]
        return {_TAG: "tuple", "v": items}
    if isinstance(value, deque):
        items = [_encode(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value)]
        return {_TAG: "deque", "v": items, "maxlen": value.maxlen}
    if isinstance(value, set | frozenset):
        items = [_encode(v, f"{where}{{}}", depth + 1) for v in value]
        items.sort(key=repr)
        return {_TAG: "frozenset" if isinstance(value, frozenset) else "set", "v": items}
    if isinstance(value, dict):
        if all(isinstance(k, str) for k in value):
            return {
                _TAG: "dict",
                "v": {k: _encode(v, f"{where}.{k}", depth + 1) for k, v in value.items()},
            }
        pairs = [
            [_encode(k, f"{where} key", depth + 1), _encode(v, f"{where}[{k!r}]", depth + 1)]
            for k, v in value.items()
        ]
        return {_TAG: "pairs", "v": pairs}
    if isinstance(value, np.random.Generator):
        state = value.bit_generator.state
        return {_TAG: "rng", "v": _encode(state, f"{where} (rng)", depth + 1)}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        names = tuple(f.name for f in dataclasses.fields(value))
        return _encode_record(value, where, depth, names)
    raise StateError(
        f"{where}: cannot save a {type(value).__name__} ({type(value).__module__}); a component "
        "lists what it builds from its parameters in STATIC, or implements save_state"
    )


def _encode_array(value: np.ndarray | np.generic, where: str) -> dict[str, Any]:
    array = np.asarray(value)
    dtype = array.dtype.name
    if dtype not in _DTYPES:
        raise StateError(f"{where}: cannot save an array of dtype {dtype}")
    data = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<")).tobytes()
    return {
        _TAG: "scalar" if isinstance(value, np.generic) else "ndarray",
        "dtype": dtype,
        "shape": list(array.shape),
        "b64": base64.b64encode(data).decode("ascii"),
    }


def _encode_record(value: Any, where: str, depth: int, names: tuple[str, ...]) -> dict[str, Any]:
    cls = type(value)
    module = cls.__module__
    if module.partition(".")[0] not in ALLOWED_PACKAGES:
        raise StateError(
            f"{where}: cannot save a {cls.__name__} from {module} (only dataclasses and named "
            f"tuples of {', '.join(ALLOWED_PACKAGES)})"
        )
    fields = {n: _encode(getattr(value, n), f"{where}.{n}", depth + 1) for n in names}
    return {_TAG: "record", "class": f"{module}:{cls.__qualname__}", "v": fields}


def decode(data: Any, where: str = "state") -> Any:
    """Inverse of :func:`encode`; StateError naming where the data is malformed."""
    return _decode(data, where, 0)


def _decode(data: Any, where: str, depth: int) -> Any:
    if depth > MAX_DEPTH:
        raise StateError(f"{where}: nested deeper than {MAX_DEPTH} levels")
    if data is None or isinstance(data, bool | str | int | float):
        if isinstance(data, float) and not math.isfinite(data):
            raise StateError(f"{where}: a non-finite number outside its tag")
        return data
    if isinstance(data, list):
        return [_decode(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(data)]
    if not isinstance(data, dict) or not isinstance(data.get(_TAG), str):
        raise StateError(f"{where}: expected a value or a tagged object, got {type(data).__name__}")
    tag = data[_TAG]
    try:
        if tag == "dict":
            items = _field(data, "v", dict, where)
            return {str(k): _decode(v, f"{where}.{k}", depth + 1) for k, v in items.items()}
        if tag == "pairs":
            out = {}
            for i, pair in enumerate(_field(data, "v", list, where)):
                if not isinstance(pair, list) or len(pair) != 2:
                    raise StateError(f"{where}[{i}]: expected a [key, value] pair")
                key = _decode(pair[0], f"{where} key", depth + 1)
                out[_hashable(key, where)] = _decode(pair[1], f"{where}[{key!r}]", depth + 1)
            return out
        if tag in ("tuple", "set", "frozenset"):
            items = [
                _decode(v, f"{where}[{i}]", depth + 1)
                for i, v in enumerate(_field(data, "v", list, where))
            ]
            if tag == "tuple":
                return tuple(items)
            hashable = [_hashable(v, where) for v in items]
            return set(hashable) if tag == "set" else frozenset(hashable)
        if tag == "deque":
            maxlen = data.get("maxlen")
            if maxlen is not None and not (isinstance(maxlen, int) and maxlen >= 0):
                raise StateError(f"{where}: expected maxlen to be null or a count")
            items = _field(data, "v", list, where)
            return deque(
                (_decode(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(items)), maxlen
            )
        if tag == "float":
            text = _field(data, "v", str, where)
            if text not in ("nan", "inf", "-inf"):
                raise StateError(f"{where}: expected nan, inf or -inf, got {text!r}")
            return float(text)
        if tag in ("ndarray", "scalar"):
            return _decode_array(data, tag, where)
        if tag == "rng":
            return _decode_rng(_decode(data.get("v"), f"{where} (rng)", depth + 1), where)
        if tag == "record":
            return _decode_record(data, where, depth)
    except (TypeError, ValueError, KeyError) as exc:
        raise StateError(f"{where}: malformed {tag} ({exc})") from None
    raise StateError(f"{where}: unknown tag {tag!r}")


def _field(data: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    value = data.get(key)
    if not isinstance(value, kind):
        raise StateError(f"{where}: expected '{key}' to be {kind.__name__}")
    return value


def _hashable(value: Any, where: str) -> Any:
    try:
        hash(value)
    except TypeError:
        raise StateError(f"{where}: a key or set member that is not hashable") from None
    return value


def _decode_array(data: Mapping[str, Any], tag: str, where: str) -> Any:
    dtype = _DTYPES.get(_field(data, "dtype", str, where))
    if dtype is None:
        raise StateError(
            f"{where}: array dtype {data['dtype']!r} is not one of {', '.join(_DTYPES)}"
        )
    shape = _field(data, "shape", list, where)
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
        raise StateError(f"{where}: expected a shape of non-negative integers, got {shape!r}")
    raw = base64.b64decode(_field(data, "b64", str, where), validate=True)
    count = math.prod(shape)
    if len(raw) != count * dtype.itemsize:
        raise StateError(
            f"{where}: expected {count * dtype.itemsize} bytes for a {dtype.name} array of shape "
            f"{tuple(shape)}, got {len(raw)}"
        )
    array = np.frombuffer(raw, dtype=dtype.newbyteorder("<")).astype(dtype).reshape(shape)
    if tag == "scalar":
        if shape:
            raise StateError(f"{where}: a scalar with shape {tuple(shape)}")
        return array[()]
    return array.copy()


def _decode_rng(state: Any, where: str) -> np.random.Generator:
    name = state.get("bit_generator") if isinstance(state, dict) else None
    if name not in _BIT_GENERATORS:
        raise StateError(f"{where}: expected a bit generator among {', '.join(_BIT_GENERATORS)}")
    bit_generator = getattr(np.random, name)()
    try:
        bit_generator.state = state
    except (TypeError, ValueError, KeyError) as exc:
        raise StateError(f"{where}: malformed {name} state ({exc})") from None
    return np.random.Generator(bit_generator)


def _decode_record(data: Mapping[str, Any], where: str, depth: int) -> Any:
    path = _field(data, "class", str, where)
    module_name, _, qualname = path.partition(":")
    if not _allowed_module(module_name) or not qualname:
        raise StateError(f"{where}: class {path!r} is outside {', '.join(ALLOWED_PACKAGES)}")
    if runs_a_program(module_name):
        raise StateError(f"{where}: class {path!r}: a __main__ module holds no saved classes")
    try:
        cls: Any = importlib.import_module(module_name)
        for part in qualname.split("."):
            cls = getattr(cls, part)
    except (ImportError, AttributeError):
        raise StateError(f"{where}: unknown class {path!r}") from None
    # the walk may reach what a module imported (``twin.x:np.linalg...``): its own module counts
    if isinstance(cls, type) and not _allowed_module(cls.__module__):
        raise StateError(
            f"{where}: class {path!r} is defined outside {', '.join(ALLOWED_PACKAGES)}"
        )
    fields = _field(data, "v", dict, where)
    values = {str(k): _decode(v, f"{where}.{k}", depth + 1) for k, v in fields.items()}
    if isinstance(cls, type) and issubclass(cls, tuple) and hasattr(cls, "_fields"):
        if set(values) != set(cls._fields):
            raise StateError(f"{where}: {path} has fields {', '.join(cls._fields)}")
        return tuple.__new__(cls, [values[n] for n in cls._fields])
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise StateError(f"{where}: {path} is not a dataclass or named tuple")
    names = {f.name for f in dataclasses.fields(cls)}
    if set(values) != names:
        raise StateError(f"{where}: {path} has fields {', '.join(sorted(names))}")
    instance = object.__new__(cls)
    for name, value in values.items():
        object.__setattr__(instance, name, value)
    return instance


def _allowed_module(module_name: Any) -> bool:
    return isinstance(module_name, str) and module_name.partition(".")[0] in ALLOWED_PACKAGES


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """An RNG stream's position as JSON data."""
    return encode(rng.bit_generator.state, "rng")


def restore_rng(rng: np.random.Generator, data: Any, where: str) -> None:
    """Put a stream back where :func:`rng_state` saw it (in place: whoever shares the
    generator, say a component's ``self.rng = ctx.rng``, shares the restored one)."""
    state = decode(data, where)
    if (
        not isinstance(state, dict)
        or state.get("bit_generator") != type(rng.bit_generator).__name__
    ):
        raise StateError(
            f"{where}: expected a {type(rng.bit_generator).__name__} state, got "
            f"{state.get('bit_generator') if isinstance(state, dict) else type(state).__name__}"
        )
    try:
        rng.bit_generator.state = state
    except (TypeError, ValueError, KeyError) as exc:
        raise StateError(f"{where}: malformed RNG state ({exc})") from None


def state_attributes(component: Any) -> list[str]:
    """The attributes the default protocol saves: all but the framework's and ``STATIC``."""
    static = set(getattr(type(component), "STATIC", ()))
    return [k for k in vars(component) if k not in FRAMEWORK_ATTRIBUTES and k not in static]


def save_attributes(component: Any) -> dict[str, Any]:
    """The default :meth:`Component.save_state`: every state attribute, as plain values."""
    name = type(component).__name__
    return {k: encode(getattr(component, k), f"{name}.{k}") for k in state_attributes(component)}


def restore_attributes(component: Any, state: Any, keep: frozenset[str] = frozenset()) -> None:
    """The default :meth:`Component.restore_state`: put each saved attribute back (a Generator
    in place, so that shared streams stay shared), except those named in ``keep``.

    Raises
    ------
    StateError
        ``state`` is not a mapping of this class's state attributes, or a value is malformed.
    """
    name = type(component).__name__
    if not isinstance(state, Mapping):
        raise StateError(f"{name}: expected a mapping of attributes, got {type(state).__name__}")
    static = sorted(
        set(state) & (set(getattr(type(component), "STATIC", ())) | FRAMEWORK_ATTRIBUTES)
    )
    if static:
        raise StateError(f"{name}: the saved state holds {', '.join(static)}, which it never saves")
    unknown = sorted(map(str, set(state) - set(state_attributes(component))))
    if unknown:
        raise StateError(
            f"{name}: the saved state holds {', '.join(unknown)}, which is not one of its state "
            f"attributes ({', '.join(state_attributes(component)) or 'none'})"
        )
    for key, data in state.items():
        if key in keep:
            continue
        value = decode(data, f"{name}.{key}")
        current = getattr(component, key, None)
        if isinstance(current, np.random.Generator) and isinstance(value, np.random.Generator):
            current.bit_generator.state = value.bit_generator.state
        else:
            setattr(component, key, value)


def parts(state: Any, keys: tuple[str, ...], owner: str) -> list[Any]:
    """The values of a saved state made of named parts (a component that saves more than its
    attributes); StateError unless ``state`` is a mapping of exactly those keys."""
    if not isinstance(state, Mapping) or set(state) != set(keys):
        got = ", ".join(sorted(map(str, state))) if isinstance(state, Mapping) else type(state)
        raise StateError(f"{owner}: expected a saved state of {', '.join(keys)}, got {got}")
    return [state[k] for k in keys]


# --- what a host keeps beside its component (twin.runner.checkpoints takes it) -----------------


class CheckpointError(TwinError):
    """A checkpoint cannot be taken, read back or resumed from."""


def save_component(component: Any, ctx: Any, owner: str) -> dict[str, Any]:
    """A component's state (its own, its RNG stream, its phase) as JSON data."""
    save = getattr(component, "save_state", None)
    if save is None:
        raise CheckpointError(f"{owner}: {type(component).__name__} cannot save its state")
    try:
        state = save()
    except StateError as exc:
        raise CheckpointError(f"{owner}: {exc}") from None
    return {
        "class": f"{type(component).__module__}:{type(component).__qualname__}",
        "state": state,
        "rng": rng_state(ctx.rng),
        "phase": ctx.phase,
    }


def restore_component(
    component: Any, ctx: Any, saved: Any, owner: str, keep: frozenset[str] = frozenset()
) -> None:
    """Put a :func:`save_component` back into an initialized component of the same class.

    ``keep``: attributes left as the component built them (from changed parameters); only for
    components on the default protocol (attributes), others restore everything."""
    if not isinstance(saved, Mapping) or set(saved) != {"class", "state", "rng", "phase"}:
        raise CheckpointError(f"{owner}: expected a saved component (class, state, rng, phase)")
    here = f"{type(component).__module__}:{type(component).__qualname__}"
    if saved["class"] != here:
        raise CheckpointError(
            f"{owner}: the checkpoint holds a {saved['class']}, the run has a {here}"
        )
    state = saved["state"]
    if keep and isinstance(state, Mapping) and _default_protocol(component):
        state = {k: v for k, v in state.items() if k not in keep}
    try:
        component.restore_state(state)
        restore_rng(ctx.rng, saved["rng"], f"{owner} rng")
    except (StateError, TwinError) as exc:
        raise CheckpointError(f"{owner}: cannot restore its state: {exc}") from None
    except (TypeError, ValueError, RuntimeError) as exc:
        # a component's own restore_state meeting a value it cannot take (a forged checkpoint)
        raise CheckpointError(
            f"{owner}: cannot restore its state: {type(exc).__name__}: {exc}"
        ) from None
    if not isinstance(saved["phase"], str):
        raise CheckpointError(f"{owner}: expected its phase as a string")
    ctx.phase = saved["phase"]


def _default_protocol(component: Any) -> bool:
    """Whether the component restores by the default protocol (its attributes)."""
    method = getattr(type(component), "restore_state", None)
    return getattr(method, "__qualname__", "") == "Component.restore_state"


def save_service_host(
    component: Any,
    ctx: Any,
    held: Mapping[str, np.ndarray],
    values: Mapping[str, Mapping[int, np.ndarray]],
    initialized: bool,
    owner: str,
) -> dict[str, Any]:
    """A service host's state: its component's, the outputs it holds, the inputs it keeps (by
    stamp) and whether it initialized its component. The same for the bus host and the direct
    calls, so a checkpoint of one mode resumes in any other."""
    return {
        "component": save_component(component, ctx, owner),
        "held": {port: encode_port_value(v, owner) for port, v in held.items()},
        "values": save_inputs(values, owner),
        "initialized": bool(initialized),
    }


def save_inputs(values: Mapping[str, Mapping[int, np.ndarray]], owner: str) -> dict[str, Any]:
    """A service's kept inputs (input -> stamp -> value) as ``{input: [[stamp, value], ...]}``:
    what the direct calls and the bus master keep for it (sample and hold)."""
    return {
        port: [[int(stamp), encode_port_value(v, owner)] for stamp, v in sorted(kept.items())]
        for port, kept in values.items()
    }


def restore_inputs(data: Any, owner: str) -> dict[str, dict[int, np.ndarray]]:
    """Inverse of :func:`save_inputs`; CheckpointError on anything else."""
    if not isinstance(data, Mapping):
        raise CheckpointError(f"{owner}: expected its kept inputs as a mapping")
    values: dict[str, dict[int, np.ndarray]] = {}
    for port, kept in data.items():
        if not isinstance(kept, list):
            raise CheckpointError(f"{owner}.{port}: expected a list of [stamp, value]")
        values[str(port)] = {}
        for item in kept:
            if not (isinstance(item, list) and len(item) == 2 and is_stamp(item[0])):
                raise CheckpointError(f"{owner}.{port}: expected [stamp, value], got {item!r:.60}")
            values[str(port)][item[0]] = decode_port_value(item[1], f"{owner}.{port}")
    return values


def restore_service_host(
    component: Any, ctx: Any, saved: Any, owner: str, keep: frozenset[str] = frozenset()
) -> tuple[dict[str, np.ndarray], dict[str, dict[int, np.ndarray]], bool]:
    """Restore a :func:`save_service_host` into a built service component; returns its held
    outputs, kept inputs and initialized flag for the host (``keep`` as for
    :func:`restore_component`)."""
    keys = {"component", "held", "values", "initialized"}
    if not isinstance(saved, Mapping) or set(saved) != keys:
        raise CheckpointError(f"{owner}: expected a saved service host ({', '.join(sorted(keys))})")
    restore_component(component, ctx, saved["component"], owner, keep)
    held_data = saved["held"]
    if not isinstance(held_data, Mapping):
        raise CheckpointError(f"{owner}: expected its held outputs as a mapping")
    held = {str(port): decode_port_value(v, f"{owner}.{port}") for port, v in held_data.items()}
    values = restore_inputs(saved["values"], owner)
    if not isinstance(saved["initialized"], bool):
        raise CheckpointError(f"{owner}: expected 'initialized' to be true or false")
    return held, values, saved["initialized"]


def service_inputs(saved: Any, owner: str) -> dict[str, dict[int, np.ndarray]]:
    """The kept inputs of a :func:`save_service_host` (what a bus master restores while the
    service host restores the rest)."""
    if not isinstance(saved, Mapping) or "values" not in saved:
        raise CheckpointError(f"{owner}: expected a saved service host with its kept inputs")
    return restore_inputs(saved["values"], owner)


def is_stamp(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def encode_port_value(value: np.ndarray, owner: str) -> Any:
    if value.dtype == object:  # a port with string fields
        return {"object": encode(list(value.tolist()), owner)}
    return encode(np.asarray(value), owner)


def decode_port_value(data: Any, where: str) -> np.ndarray:
    try:
        if isinstance(data, dict) and set(data) == {"object"}:
            items = decode(data["object"], where)
            if not isinstance(items, list):
                raise CheckpointError(f"{where}: expected a list of field values")
            out = np.empty(len(items), dtype=object)
            for i, item in enumerate(items):
                if not isinstance(item, str | int | float) or isinstance(item, bool):
                    raise CheckpointError(f"{where}: a field holds a {type(item).__name__}")
                out[i] = item if isinstance(item, str) else float(item)
            return out
        value = decode(data, where)
    except StateError as exc:
        raise CheckpointError(str(exc)) from None
    if not isinstance(value, np.ndarray) or value.ndim != 1 or value.dtype != np.float64:
        raise CheckpointError(f"{where}: expected a port value (a float64 vector)")
    return value
