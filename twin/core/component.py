"""Components: blocks that declare ports, parameters and a period, and step at exact instants.

A component is stepped by a host (the master in-process, or ``twin serve`` behind the bus). Its
state lives in the instance; everything random comes from ``ctx.rng``, which the host derives from
the scenario seed and the component's name, so runs repeat exactly.

Values on ports are float64 vectors whose elements are named by the port's ``fields`` (names carry
units: ``x_mm``, ``roll_rad``). A connection joins an output to an input with the same fields.

A port may type its fields (``PortSpec.kinds``, what FMUs with Integer, Boolean, String and
Enumeration variables declare): ``integer``, ``boolean`` and ``enumeration`` fields still travel in
the float64 vector, with whole values (exact up to 2**53) and 0/1 for booleans; a port with a
``string`` field carries an object array whose string fields hold ``str``. Recordings write each
field as its JSON type (``3``, ``true``, ``"text"``).
"""

from __future__ import annotations

import hashlib
import importlib
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from twin.core.errors import PortError, Problem, ScenarioError, TwinError
from twin.core.state import restore_attributes, runs_a_program, save_attributes

PORT_KINDS = ("real", "integer", "boolean", "enumeration", "string")
"""What a port field holds; every field of a port without ``kinds`` is ``real``."""
NUMERIC_KINDS = ("real", "integer", "boolean", "enumeration")
MAX_EXACT_INTEGER = 2**53
"""Largest magnitude an integer field keeps exactly in the float64 vector."""


@dataclass(frozen=True)
class PortSpec:
    """One input or output port.

    Parameters
    ----------
    name : str
        Port name, unique among the component's inputs (or outputs).
    fields : tuple of str
        Names of the vector's elements, with units (``("x_mm", "y_mm", "z_mm")``).
    msg_type : str
        Message type name, used for the JSON schema and the encoding tag ``twin.<msg_type>``.
    initial : tuple or None
        Value held before the first step publishes one (floats; ``str`` for string fields);
        zeros (empty strings) when None.
    description : str
        One line for docs and ``twin info``.
    kinds : tuple of str or None
        Per field, one of :data:`PORT_KINDS`; None: every field ``real``.
    items : tuple of (field, ((name, value), ...))
        The items of each ``enumeration`` field, for the schema and the docs.
    truth : bool or None
        Whether the port carries truth (:mod:`twin.core.truth`); None: the component's role says.
    nan_means_unknown : bool
        NaN is this port's "not known" (a slot left unused, a measurement not made yet): a run
        lets NaN through (recorded as JSON null, read back as NaN) and still aborts on an
        infinity. False (every other port): any non-finite value aborts the run.
    """

    name: str
    fields: tuple[str, ...]
    msg_type: str = "Vector"
    initial: tuple[Any, ...] | None = None
    description: str = ""
    kinds: tuple[str, ...] | None = None
    items: tuple[tuple[str, tuple[tuple[str, int], ...]], ...] = ()
    truth: bool | None = None
    nan_means_unknown: bool = False

    def __post_init__(self) -> None:
        if self.initial is not None and len(self.initial) != len(self.fields):
            raise PortError(
                f"port {self.name}: expected {len(self.fields)} initial values, "
                f"got {len(self.initial)}"
            )
        if self.kinds is not None:
            if len(self.kinds) != len(self.fields):
                raise PortError(
                    f"port {self.name}: expected {len(self.fields)} kinds, got {len(self.kinds)}"
                )
            unknown = [k for k in self.kinds if k not in PORT_KINDS]
            if unknown:
                raise PortError(
                    f"port {self.name}: expected kinds among {', '.join(PORT_KINDS)}, "
                    f"got {', '.join(map(repr, unknown))}"
                )

    @property
    def size(self) -> int:
        return len(self.fields)

    @property
    def field_kinds(self) -> tuple[str, ...]:
        """Each field's kind (``real`` for a port without ``kinds``)."""
        return self.kinds if self.kinds is not None else ("real",) * len(self.fields)

    @property
    def typed(self) -> bool:
        """Whether any field is not ``real``."""
        return self.kinds is not None and any(k != "real" for k in self.kinds)

    @property
    def has_strings(self) -> bool:
        return self.kinds is not None and "string" in self.kinds

    def initial_value(self) -> np.ndarray:
        if self.has_strings:
            start = self.initial if self.initial is not None else (None,) * self.size
            value = np.empty(self.size, dtype=object)
            for i, (kind, x) in enumerate(zip(self.field_kinds, start, strict=True)):
                value[i] = (x if x is not None else "") if kind == "string" else float(x or 0.0)
            return value
        if self.initial is None:
            return np.zeros(self.size)
        return np.asarray(self.initial, dtype=float)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter, with its default, unit and a line of description.

    ``kind`` is one of ``float``, ``int``, ``str``, ``bool``, ``list`` (a list of numbers),
    ``names`` (a list of strings) or ``dict``; values from YAML are checked and converted
    against it, and against ``minimum`` and ``maximum`` (inclusive; numbers, and every element
    of a list) and ``size`` (the length of a list). A number must be finite (no NaN, no
    infinity).
    """

    name: str
    default: Any
    kind: str = "float"
    unit: str = ""
    description: str = ""
    choices: tuple[Any, ...] | None = None
    minimum: float | None = None
    size: int | None = None
    maximum: float | None = None


@dataclass(frozen=True)
class Interface:
    """What a component exposes: its ports and parameters.

    ``output_delay_periods`` is 1 for components whose outputs describe the end of their step
    (FMUs: ``doStep(t, h)`` yields the state at ``t + h``), 0 for those whose outputs are computed
    at the step instant. ``role`` is the component's role in the truth firewall
    (:mod:`twin.core.truth`; empty: ``decision``).
    """

    inputs: tuple[PortSpec, ...] = ()
    outputs: tuple[PortSpec, ...] = ()
    parameters: tuple[ParamSpec, ...] = ()
    output_delay_periods: int = 0
    role: str = ""

    def input(self, name: str) -> PortSpec | None:
        return next((p for p in self.inputs if p.name == name), None)

    def output(self, name: str) -> PortSpec | None:
        return next((p for p in self.outputs if p.name == name), None)

    def parameter(self, name: str) -> ParamSpec | None:
        return next((p for p in self.parameters if p.name == name), None)


@dataclass(frozen=True)
class Event:
    """Something a component or the runner announces: a steer finished, an abort, a phase.

    ``data`` holds JSON-friendly scalars or lists only.
    """

    stamp_ns: int
    source: str
    name: str
    data: Mapping[str, Any] = field(default_factory=dict)


ABORT_EVENT = "abort"
"""An event with this name ends the run with status 'aborted' and its ``reason`` data."""


def stream_seed(seed: int, name: str) -> np.random.SeedSequence:
    """The seed sequence of one component: scenario seed plus a stable digest of its name.

    The digest is SHA-256, not Python's ``hash()``, which differs between processes.
    """
    digest = int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:8], "little")
    return np.random.SeedSequence([int(seed), digest])


@dataclass
class ComponentContext:
    """What a host hands a component: its name, its RNG and a way to raise events."""

    name: str
    seed: int
    phase: str = ""
    rng: np.random.Generator = field(init=False)
    _events: list[tuple[str, dict[str, Any]]] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(stream_seed(self.seed, self.name))

    def raise_event(self, name: str, **data: Any) -> None:
        """Announce an event; the host stamps it with the current step's instant."""
        self._events.append((name, dict(data)))

    def abort(self, reason: str) -> None:
        """Ask the host to end the run as aborted, with a one-line reason."""
        self.raise_event(ABORT_EVENT, reason=reason)

    def drain_events(self) -> list[tuple[str, dict[str, Any]]]:
        events, self._events = self._events, []
        return events


class Component:
    """Base class of Python components.

    Subclasses set ``INPUTS``, ``OUTPUTS`` and ``PARAMETERS`` and implement :meth:`step`. The
    docstring of each subclass states its Inputs, Outputs, Rate and parameters with units.
    ``ROLE`` places it in the truth firewall (:mod:`twin.core.truth`): ``model``, ``sensor``,
    ``scorer`` or ``decision`` (the default: it reads no truth).
    """

    INPUTS: ClassVar[tuple[PortSpec, ...]] = ()
    OUTPUTS: ClassVar[tuple[PortSpec, ...]] = ()
    PARAMETERS: ClassVar[tuple[ParamSpec, ...]] = ()
    STATIC: ClassVar[tuple[str, ...]] = ()
    """Attributes built from the parameters and never changed (models, compiled functions,
    tables): a checkpoint leaves them out (:mod:`twin.core.state`); every other attribute is
    state."""
    ROLE: ClassVar[str] = "decision"

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        resolved, problems = resolve_parameters(self.describe(), params, name)
        if not problems:
            problems = [f"{name}.{p}" for p in self.check_parameters(resolved)]
        if problems:
            raise ScenarioError(f"component {name}", [Problem(p) for p in problems])
        self.name = name
        self.period_ns = period_ns
        self.params = resolved
        self.ctx = ctx

    @classmethod
    def describe(cls, spec: Mapping[str, Any] | None = None) -> Interface:
        """The interface, known before any instance exists (for validation)."""
        return Interface(
            inputs=cls.INPUTS, outputs=cls.OUTPUTS, parameters=cls.PARAMETERS, role=cls.ROLE
        )

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        """Checks across parameters beyond each one's kind and bounds, run at validation time.

        Returns one message per problem, each starting with the parameter's name
        (``"insertion_mm: expected ..."``); the caller prefixes the component's name.
        """
        return []

    def set_initial_inputs(self, inputs: Mapping[str, np.ndarray]) -> None:
        """The values the connected producers start at, given just before :meth:`initialize`."""

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        """Prepare for the first step; return output values that differ from the ports' initials."""
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        """Advance one period from ``t_ns``; return a value for each output (missing: held)."""
        raise NotImplementedError

    def metrics(self) -> dict[str, float]:
        """Figures of merit at the end of a run (merged into the run's result)."""
        return {}

    def save_state(self) -> dict[str, Any]:
        """The component's state as JSON data, for a checkpoint (:mod:`twin.core.state`): by default
        every attribute but the framework's and those in ``STATIC``."""
        return save_attributes(self)

    def restore_state(self, state: Mapping[str, Any]) -> None:
        """Put back a state from :meth:`save_state` into an instance built with the same name
        and period, after its ``initialize``; StateError when it does not fit."""
        restore_attributes(self, state)

    def terminate(self) -> None:
        """Release resources; called once, also after an error."""


def resolve_parameters(
    interface: Interface, given: Mapping[str, Any], owner: str
) -> tuple[dict[str, Any], list[str]]:
    """Merge given parameters over the defaults and check them.

    Returns
    -------
    params : dict
        Defaults overridden by ``given``, converted to each parameter's kind.
    problems : list of str
        One message per unknown name or badly typed value (empty when all is well).
    """
    params = {p.name: p.default for p in interface.parameters}
    problems: list[str] = []
    known = ", ".join(p.name for p in interface.parameters) or "none"
    for key, value in given.items():
        spec = interface.parameter(key)
        if spec is None:
            problems.append(f"{owner} has no parameter '{key}' (parameters: {known})")
            continue
        try:
            params[key] = convert_parameter(spec, value)
        except (TypeError, ValueError) as exc:
            problems.append(f"{owner}.{key}: {exc}")
    return params, problems


def convert_parameter(spec: ParamSpec, value: Any) -> Any:
    """Check one parameter value against its spec and convert it."""
    unit = f" ({spec.unit})" if spec.unit else ""
    if spec.choices is not None and value not in spec.choices:
        raise ValueError(f"expected one of {', '.join(map(str, spec.choices))}, got {value!r}")
    if spec.kind == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"expected a number{unit}, got {value!r}")
        out: Any = _finite(value, unit)
    elif spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"expected an integer{unit}, got {value!r}")
        out = int(value)
    elif spec.kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"expected true or false, got {value!r}")
        out = value
    elif spec.kind == "str":
        if not isinstance(value, str):
            raise ValueError(f"expected a string, got {value!r}")
        out = value
    elif spec.kind == "list":
        if not isinstance(value, list | tuple) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise ValueError(f"expected a list of numbers{unit}, got {value!r}")
        out = [_finite(v, unit) for v in value]
        if spec.size is not None and len(out) != spec.size:
            raise ValueError(f"expected {spec.size} numbers{unit}, got {value!r}")
    elif spec.kind == "names":
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"expected a list of names, got {value!r}")
        out = [str(v) for v in value]
    elif spec.kind == "dict":
        if not isinstance(value, Mapping):
            raise ValueError(f"expected a mapping, got {value!r}")
        out = dict(value)
    else:
        raise ValueError(f"unknown parameter kind {spec.kind!r}")
    if spec.kind in ("float", "int", "list"):
        values = out if isinstance(out, list) else [out]
        low, high = spec.minimum, spec.maximum
        if (low is not None and not all(v >= low for v in values)) or (
            high is not None and not all(v <= high for v in values)
        ):
            if low is not None and high is not None:
                expected = f"a number in [{low:g}, {high:g}]"
            else:
                expected = f"a number >= {low:g}" if low is not None else f"a number <= {high:g}"
            raise ValueError(f"expected {expected}{unit}, got {value!r}")
    return out


def _finite(value: int | float, unit: str) -> float:
    """``value`` as a float, refusing NaN, infinities and integers too large for a float."""
    try:
        out = float(value)
    except OverflowError:
        raise ValueError(
            f"expected a finite number{unit}, got an integer of {len(str(value))} digits"
        ) from None
    if not math.isfinite(out):
        raise ValueError(f"expected a finite number{unit}, got {value!r}")
    return out


def as_port_value(port: PortSpec, value: Sequence[Any], owner: str) -> np.ndarray:
    """Convert a step's output to a float vector (an object array for a port with string
    fields), with a clear error when it does not fit."""
    if port.has_strings:
        return _typed_value(port, value, owner)
    if (
        type(value) is np.ndarray
        and value.dtype == np.float64
        and value.shape == (len(port.fields),)
    ):
        return value  # what FMUs return: the conversion below would give this very array
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PortError(
            f"{owner}.{port.name}: expected {port.size} numbers ({', '.join(port.fields)}), "
            f"got {value!r}"
        ) from None
    if array.ndim != 1:
        array = array.reshape(-1)
    if array.shape[0] != port.size:
        raise PortError(
            f"{owner}.{port.name}: expected {port.size} values ({', '.join(port.fields)}), "
            f"got {array.shape[0]}"
        )
    return array


def _typed_value(port: PortSpec, value: Sequence[Any], owner: str) -> np.ndarray:
    items = list(value.tolist() if isinstance(value, np.ndarray) else value)
    if len(items) != port.size:
        raise PortError(
            f"{owner}.{port.name}: expected {port.size} values ({', '.join(port.fields)}), "
            f"got {len(items)}"
        )
    out = np.empty(port.size, dtype=object)
    for i, (field_name, kind, x) in enumerate(
        zip(port.fields, port.field_kinds, items, strict=True)
    ):
        if kind == "string":
            if not isinstance(x, str):
                raise PortError(f"{owner}.{port.name}.{field_name}: expected a string, got {x!r}")
            out[i] = x
        elif isinstance(x, str) or isinstance(x, bool) and kind == "real":
            raise PortError(f"{owner}.{port.name}.{field_name}: expected a number, got {x!r}")
        else:
            out[i] = float(x)
    return out


CLASS_PATH_RE = re.compile(r"^[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")


def load_class(path: str) -> type[Component]:
    """Import ``package.module:Class``; raise TwinError saying what was expected."""
    if not isinstance(path, str) or not CLASS_PATH_RE.match(path):
        raise TwinError(f"expected a class path 'package.module:Class', got {path!r}")
    module_name, _, attr = path.partition(":")
    if runs_a_program(module_name):
        # importing a __main__ module runs its program (twin.__main__ would run the CLI again)
        raise TwinError(f"'{path}': a __main__ module holds no component classes")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise TwinError(
            f"unknown component class '{path}': cannot import {module_name} ({exc})"
        ) from None
    cls = getattr(module, attr, None)
    if cls is None:
        raise TwinError(f"unknown component class '{path}': {module_name} has no '{attr}'")
    if not (isinstance(cls, type) and issubclass(cls, Component)):
        raise TwinError(f"'{path}' is not a twin.core.component.Component subclass")
    return cls
