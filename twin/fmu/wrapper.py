"""Any FMI 2.0 or FMI 3.0 co-simulation FMU as a component.

:class:`FmuComponent` derives its interface from the model description, so a third-party FMU
works as well as ours:

- Variables named ``port.field`` (split at the last dot) group into one vector port ``port``
  with fields in declaration order; a name without a dot is a one-field port named after the
  variable, with field ``value``. Causality ``input`` makes input ports, ``output`` output ports.
  Every type is a port field: Real (FMI 3.0: Float32, Float64) as ``real``, Integer (Int8 ...
  UInt64) as ``integer``, Boolean as ``boolean``, String as ``string``, Enumeration as
  ``enumeration`` (its items in the schema); see :class:`twin.component.PortSpec`. An FMI 3.0
  array variable of fixed size n gives n fields ``field[0]`` ... ``field[n-1]``. Integers travel
  exactly up to 2**53. Binary and Clock variables cannot be ports: the FMU is refused, every such
  variable named.
- Causality ``parameter`` makes parameters: Real -> ``float``, Integer -> ``int`` (min and max
  from the model description are checked), Boolean -> ``bool``, String -> ``str``, Enumeration
  -> ``str`` with the item names as choices, an FMI 3.0 numeric array -> ``list``; the start value
  is the default. A ``calculatedParameter`` is computed by the FMU and cannot be set.
- ``doStep(t, h)`` leaves the outputs at ``t + h``: ``output_delay_periods = 1``. The experiment
  starts at the component's first instant (its ``offset``), so strict FMUs see the communication
  points they expect.
- The FMU is a ``.fmu`` file or an extracted FMU folder (``modelDescription.xml`` and the binary
  for this platform); a model description alone describes an interface but cannot run.
- Its role in the truth firewall (:mod:`twin.core.truth`): a ``model`` with every output truth,
  unless a ``<VendorAnnotations><Tool name="twin"><Firewall .../>`` says otherwise.

FMI's camelCase names stay inside this module. Every FMI call goes through one status check that
raises :class:`~twin.core.errors.FmuError` naming the component and the call, with the FMU's last
log messages (logging is on; where the FMU declares log categories, those of errors and
warnings). For an FMI 2.0 FMU with only Real ports the per-step path is one batched
``fmi2SetReal``, ``fmi2DoStep`` and one batched ``fmi2GetReal`` over preallocated ctypes arrays;
other FMUs go through fmpy's typed accessors, one batch per type.

State (:meth:`FmuComponent.save_state`): an FMU that declares ``canGetAndSetFMUstate`` and
``canSerializeFMUstate`` hands out its serialized state bytes; restored into a fresh instance
they continue it exactly.
"""

from __future__ import annotations

import atexit
import base64
import ctypes
import hashlib
import shutil
import tempfile
import threading
import zipfile
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.core.component import (
    MAX_EXACT_INTEGER,
    ComponentContext,
    Interface,
    ParamSpec,
    PortSpec,
    convert_parameter,
)
from twin.core.errors import FmuError
from twin.core.messages import infer_msg_type
from twin.core.truth import FmuFirewall, apply_fmu_firewall, read_fmu_firewall
from twin.fmu.build import ensure_built, fmu_sha256

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_CO_SIMULATION = 1
_FIELD_OF_PLAIN_NAME = "value"
PLATFORM_FOLDERS = {"2.0": "linux64", "3.0": "x86_64-linux"}
"""Where an FMU keeps this platform's binary, by FMI version."""

# FMI type -> the port field kind it becomes
_KINDS = {
    "Real": "real",
    "Float32": "real",
    "Float64": "real",
    "Integer": "integer",
    "Int8": "integer",
    "UInt8": "integer",
    "Int16": "integer",
    "UInt16": "integer",
    "Int32": "integer",
    "UInt32": "integer",
    "Int64": "integer",
    "UInt64": "integer",
    "Boolean": "boolean",
    "String": "string",
    "Enumeration": "enumeration",
}
_INTEGER_RANGE = {
    "Integer": (-(2.0**31), 2.0**31 - 1),  # FMI 2.0's Integer is 32-bit
    "Int8": (-(2.0**7), 2.0**7 - 1),
    "UInt8": (0.0, 2.0**8 - 1),
    "Int16": (-(2.0**15), 2.0**15 - 1),
    "UInt16": (0.0, 2.0**16 - 1),
    "Int32": (-(2.0**31), 2.0**31 - 1),
    "UInt32": (0.0, 2.0**32 - 1),
    "Int64": (-(2.0**63), 2.0**63 - 1),
    "UInt64": (0.0, 2.0**64 - 1),
}
"""The range of each FMI integer type (a parameter's bounds when its variable declares none)."""
_EXACT_INTEGER_RANGE = {
    t: (-(2**31), 2**31 - 1)
    if t == "Integer"
    else (0, 2 ** int(t[4:]) - 1)
    if t.startswith("UInt")
    else (-(2 ** (int(t[3:]) - 1)), 2 ** (int(t[3:]) - 1) - 1)
    for t in _INTEGER_RANGE
}
"""The same ranges as Python integers (2.0**63 - 1 is 2**63 as a float)."""
_PARAM_KINDS = {"real": "float", "integer": "int", "boolean": "bool", "string": "str"}
# The accessor an FMI type is read and written with (FMI 2.0 Enumerations go through Integer).
_ACCESSOR_FMI2 = {
    "Real": "Real",
    "Integer": "Integer",
    "Enumeration": "Integer",
    "Boolean": "Boolean",
    "String": "String",
}
_ACCESSOR_FMI3 = {t: t for t in _KINDS if t not in ("Real", "Integer")} | {"Enumeration": "Int64"}
_LOG_CATEGORY_WORDS = ("error", "warning", "fatal", "discard", "status")


@dataclass(frozen=True)
class _Port:
    spec: PortSpec
    value_references: tuple[int, ...]  # one per field; an array variable repeats its own
    variables: tuple[str, ...]  # one per field
    fmi_types: tuple[str, ...]  # one per field


@dataclass(frozen=True)
class _Param:
    spec: ParamSpec
    value_reference: int
    fmi_type: str
    enum_values: Mapping[str, int] | None = None


@dataclass(frozen=True)
class _Description:
    """What the framework needs from one model description."""

    source: str
    fmi_version: str
    guid: str
    model_identifier: str
    inputs: tuple[_Port, ...]
    outputs: tuple[_Port, ...]
    parameters: tuple[_Param, ...]
    read_only: tuple[str, ...] = ()
    log_categories: tuple[str, ...] = ()
    can_save_state: bool = False
    firewall: FmuFirewall = FmuFirewall()

    def interface(self) -> Interface:
        plain = Interface(
            inputs=tuple(p.spec for p in self.inputs),
            outputs=tuple(p.spec for p in self.outputs),
            parameters=tuple(p.spec for p in self.parameters),
            output_delay_periods=1,
        )
        return apply_fmu_firewall(plain, self.firewall, self.source)

    @property
    def real_only(self) -> bool:
        """Every port field is an FMI 2.0 Real (the batched ctypes path)."""
        return self.fmi_version == "2.0" and all(
            t == "Real" for p in (*self.inputs, *self.outputs) for t in p.fmi_types
        )


def _split_name(name: str) -> tuple[str, str]:
    port, dot, field = name.rpartition(".")
    return (port, field) if dot and port and field else (name, _FIELD_OF_PLAIN_NAME)


def _size(var: Any) -> int:
    return int(np.prod(var.shape)) if getattr(var, "shape", None) else 1


def _start_values(var: Any, kind: str) -> list[Any] | None:
    """The start value(s) of a variable as port values (floats; str for strings), or None."""
    start = var.start
    if start is None:
        return None
    n = _size(var)
    if kind == "string":
        return [str(start)] * n if n > 1 else [str(start)]
    words = str(start).split() if isinstance(start, str) else [start]
    try:
        if kind == "boolean":
            values = [1.0 if w in (True, "true", "1", 1) else 0.0 for w in words]
        else:
            values = [float(w) for w in words]
    except ValueError:
        return None
    if len(values) == 1 and n > 1:
        values = values * n
    return values if len(values) == n else None


def _items(var: Any) -> tuple[tuple[str, int], ...]:
    declared = var.declaredType
    return tuple((item.name, int(item.value)) for item in (declared.items if declared else []))


def _group_ports(variables: list[Any], causality: str, source: str) -> tuple[_Port, ...]:
    groups: dict[str, list[Any]] = {}
    for var in variables:
        if var.causality == causality:
            groups.setdefault(_split_name(var.name)[0], []).append(var)
    ports = []
    for name, members in groups.items():
        fields: list[str] = []
        kinds: list[str] = []
        starts: list[Any] = []
        vrs: list[int] = []
        names: list[str] = []
        types: list[str] = []
        items: list[tuple[str, tuple[tuple[str, int], ...]]] = []
        known = True
        for var in members:
            kind = _KINDS[var.type]
            base = _split_name(var.name)[1]
            n = _size(var)
            elements = (
                [base] if not getattr(var, "shape", None) else [f"{base}[{i}]" for i in range(n)]
            )
            values = _start_values(var, kind)
            known = known and values is not None
            for i, element in enumerate(elements):
                fields.append(element)
                kinds.append(kind)
                starts.append(values[i] if values is not None else None)
                vrs.append(int(var.valueReference))
                names.append(var.name)
                types.append(var.type)
                if kind == "enumeration":
                    items.append((element, _items(var)))
        if len(set(fields)) != len(fields):
            raise FmuError(f"{source}: {causality} port '{name}' repeats a field: {tuple(fields)}")
        has_strings = "string" in kinds
        initial = tuple(starts) if known or has_strings else None
        if initial is not None and not has_strings and any(s is None for s in initial):
            initial = None
        descriptions = [v.description for v in members if v.description]
        typed = any(k != "real" for k in kinds)
        spec = PortSpec(
            name=name,
            fields=tuple(fields),
            msg_type=infer_msg_type(tuple(fields)),
            initial=initial,
            description=descriptions[0]
            if len(members) == 1 and descriptions
            else name + ": " + ", ".join(fields),
            kinds=tuple(kinds) if typed else None,
            items=tuple(items),
        )
        ports.append(_Port(spec, tuple(vrs), tuple(names), tuple(types)))
    return tuple(ports)


def _number_or_none(text: Any) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _parameter(var: Any, source: str) -> _Param:
    description = var.description or ""
    unit = var.unit or (var.declaredType.unit if var.declaredType is not None else "") or ""
    vr = int(var.valueReference)
    kind = _KINDS[var.type]
    declared = var.declaredType
    low = _number_or_none(var.min if var.min is not None else getattr(declared, "min", None))
    high = _number_or_none(var.max if var.max is not None else getattr(declared, "max", None))
    if getattr(var, "shape", None):
        if kind not in ("real", "integer"):
            raise FmuError(
                f"{source}: parameter '{var.name}' is an array of {var.type}; only numeric "
                "arrays can be parameters"
            )
        values = _start_values(var, kind)
        spec = ParamSpec(var.name, values, "list", unit, description, None, low, _size(var), high)
        return _Param(spec, vr, var.type)
    if kind == "enumeration":
        values = {name: value for name, value in _items(var)}
        by_value = {v: k for k, v in values.items()}
        choice = by_value.get(int(var.start)) if var.start is not None else None
        spec = ParamSpec(var.name, choice, "str", unit, description, tuple(values))
        return _Param(spec, vr, var.type, values)
    start = var.start
    param_kind = _PARAM_KINDS[kind]
    if start is None:
        default: Any = None
    elif param_kind == "float":
        default = float(start)
    elif param_kind == "int":
        default = int(start)
    elif param_kind == "bool":
        default = start in (True, "true", "1", 1)
    else:
        default = str(start)
    numeric = param_kind in ("float", "int")
    if param_kind == "int":  # without bounds of its own, the integer type's
        type_low, type_high = _INTEGER_RANGE.get(var.type, (None, None))
        low = type_low if low is None else low
        high = type_high if high is None else high
    spec = ParamSpec(
        var.name,
        default,
        param_kind,
        unit,
        description,
        minimum=low if numeric else None,
        maximum=high if numeric else None,
    )
    return _Param(spec, vr, var.type)


def _unsupported(variables: list[Any]) -> list[str]:
    """Inputs, outputs and parameters of a type the twin cannot carry, as ``name (Type)``."""
    return [
        f"{v.causality} '{v.name}' ({v.type})"
        for v in variables
        if v.causality in ("input", "output", "parameter") and v.type not in _KINDS
    ]


_DESCRIPTIONS: dict[str, _Description] = {}


def folder_digest(folder: Path) -> str:
    """SHA-256 over an extracted FMU folder's files (relative names and contents)."""
    digest = hashlib.sha256()
    for file in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest.update(b"\0" + file.relative_to(folder).as_posix().encode() + b"\0")
        digest.update(file.read_bytes())
    return digest.hexdigest()


def fmu_digest(path: Path) -> str:
    """The digest recordings store for an FMU: of the ``.fmu`` file, or of an FMU folder."""
    return folder_digest(path) if path.is_dir() else fmu_sha256(path)


def _log_categories(md: Any) -> tuple[str, ...]:
    names = [c.name for c in md.logCategories if c.name]
    wanted = [n for n in names if any(w in n.lower() for w in _LOG_CATEGORY_WORDS)]
    return tuple(wanted)


def _describe_file(path: Path) -> _Description:
    from fmpy import read_model_description  # type: ignore[import-untyped]

    key = fmu_sha256(path) if path.is_file() else str(path.resolve())
    cached = _DESCRIPTIONS.get(key)
    if cached is not None:
        return cached
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:
        raise FmuError(f"cannot read the model description of {path}: {exc}") from None
    source = str(path)
    if md.fmiVersion not in PLATFORM_FOLDERS or md.coSimulation is None:
        raise FmuError(
            f"{source}: expected an FMI 2.0 or 3.0 co-simulation FMU, got FMI {md.fmiVersion} "
            f"{'co-simulation' if md.coSimulation is not None else 'without co-simulation'}"
        )
    variables = list(md.modelVariables)
    unsupported = _unsupported(variables)
    if unsupported:
        raise FmuError(
            f"{source}: {len(unsupported)} variable(s) of a type the twin cannot carry "
            f"(Binary and Clock): {', '.join(unsupported)} (unsupported FMU)"
        )
    cs = md.coSimulation
    description = _Description(
        source=source,
        fmi_version=md.fmiVersion,
        guid=md.guid if md.fmiVersion == "2.0" else md.instantiationToken,
        model_identifier=cs.modelIdentifier,
        inputs=_group_ports(variables, "input", source),
        outputs=_group_ports(variables, "output", source),
        parameters=tuple(_parameter(v, source) for v in variables if v.causality == "parameter"),
        read_only=tuple(v.name for v in variables if v.causality == "calculatedParameter"),
        log_categories=_log_categories(md),
        can_save_state=bool(cs.canGetAndSetFMUstate and cs.canSerializeFMUstate),
        firewall=read_fmu_firewall(path),
    )
    _DESCRIPTIONS[key] = description
    return description


def binary_path(folder: Path, description: Any) -> Path:
    """Where an extracted FMU keeps the shared library for this platform."""
    platform = PLATFORM_FOLDERS[description.fmi_version]
    return folder / "binaries" / platform / f"{description.model_identifier}.so"


def check_runnable(path: Path) -> None:
    """Raise FmuError unless ``path`` is an FMU the twin can run: a ``.fmu`` file or an
    extracted FMU folder with this platform's binary (a model description alone cannot run)."""
    if path.is_file() and path.suffix == ".xml":
        raise FmuError(
            f"{path}: a model description alone cannot run; expected the .fmu file or the "
            "extracted FMU folder (modelDescription.xml with binaries/)"
        )
    if path.is_dir():
        if not (path / "modelDescription.xml").is_file():
            raise FmuError(f"{path}: expected an FMU folder with a modelDescription.xml")
        description = _describe_file(path)
        binary = binary_path(path, description)
        if not binary.is_file():
            hint = (
                "; it looks like FMU sources: build them (twin fmus build) and use the .fmu"
                if (path / "sources").is_dir()
                else ""
            )
            raise FmuError(
                f"{path}: an FMU folder must hold this platform's binary "
                f"{binary.relative_to(path)}, it does not{hint}"
            )


class _Extracted:
    """FMUs unzipped once per process, shared by content digest and removed with the last user.
    An extracted FMU folder is used where it is."""

    _lock = threading.Lock()
    _dirs: dict[str, tuple[Path, int]] = {}

    @classmethod
    def acquire(cls, fmu: Path) -> tuple[str, Path]:
        if fmu.is_dir():
            return "", fmu
        digest = fmu_sha256(fmu)
        with cls._lock:
            entry = cls._dirs.get(digest)
            if entry is None:
                folder = Path(tempfile.mkdtemp(prefix=f"twin-fmu-{digest[:12]}-"))
                try:
                    with zipfile.ZipFile(fmu) as zf:
                        zf.extractall(folder)
                except (OSError, zipfile.BadZipFile) as exc:
                    shutil.rmtree(folder, ignore_errors=True)
                    raise FmuError(f"cannot extract {fmu}: {exc}") from None
                entry = (folder, 0)
            cls._dirs[digest] = (entry[0], entry[1] + 1)
            return digest, entry[0]

    @classmethod
    def release(cls, digest: str) -> None:
        with cls._lock:
            folder, users = cls._dirs[digest]
            if users > 1:
                cls._dirs[digest] = (folder, users - 1)
                return
            del cls._dirs[digest]
        shutil.rmtree(folder, ignore_errors=True)

    @classmethod
    def release_all(cls) -> None:
        with cls._lock:
            folders = [folder for folder, _ in cls._dirs.values()]
            cls._dirs.clear()
        for folder in folders:
            shutil.rmtree(folder, ignore_errors=True)


atexit.register(_Extracted.release_all)


def _fmu_path(spec: Mapping[str, Any] | None, owner: str) -> Path:
    if not spec or "fmu" not in spec:
        raise FmuError(f"{owner}: expected a spec with key 'fmu' (the path of the .fmu file)")
    return Path(spec["fmu"])


def first_instant(offset_ns: int, period_ns: int, start_ns: int) -> int:
    """The first instant ``offset + n * period`` at or after ``start_ns`` (n >= 0)."""
    if start_ns <= offset_ns:
        return offset_ns
    return offset_ns + -(-(start_ns - offset_ns) // period_ns) * period_ns


@dataclass(frozen=True)
class _Batch:
    """One typed accessor call: its FMI type, value references, how many values, and where
    each value goes (port, field index)."""

    accessor: str
    value_references: tuple[int, ...]
    n_values: int
    targets: tuple[tuple[str, int], ...]
    kinds: tuple[str, ...]


def _batches(ports: tuple[_Port, ...], version: str) -> tuple[_Batch, ...]:
    table = _ACCESSOR_FMI2 if version == "2.0" else _ACCESSOR_FMI3
    grouped: dict[str, list[tuple[int, str, str, int, str]]] = {}
    for port in ports:
        for index, (vr, variable, fmi_type, kind) in enumerate(
            zip(
                port.value_references,
                port.variables,
                port.fmi_types,
                port.spec.field_kinds,
                strict=True,
            )
        ):
            grouped.setdefault(table[fmi_type], []).append(
                (vr, variable, port.spec.name, index, kind)
            )
    out = []
    for accessor, entries in grouped.items():
        # one value reference per variable: the elements of an array variable share theirs
        vrs: list[int] = []
        last: str | None = None
        for vr, variable, _, _, _ in entries:
            if variable != last:
                vrs.append(vr)
                last = variable
        out.append(
            _Batch(
                accessor,
                tuple(vrs),
                len(entries),
                tuple((name, index) for _, _, name, index, _ in entries),
                tuple(kind for _, _, _, _, kind in entries),
            )
        )
    return tuple(out)


def _to_fmi(kind: str, value: Any, where: str, accessor: str = "") -> Any:
    """A port field's value as the FMI accessor takes it; an integer outside the accessor's
    type (``Integer``, ``Int8`` ... ``UInt64``) is refused: ctypes would wrap it silently."""
    if kind == "string":
        if not isinstance(value, str):
            raise FmuError(f"{where}: expected a string, got {value!r}")
        return value
    number = float(value)
    if kind == "real":
        return number
    if kind == "boolean":
        if number not in (0.0, 1.0):
            raise FmuError(f"{where}: expected 0 or 1 for a Boolean, got {value!r}")
        return number == 1.0
    if not number.is_integer():
        raise FmuError(f"{where}: expected a whole number for an {kind}, got {value!r}")
    return _in_range(int(number), accessor, where)


def _in_range(number: int, fmi_type: str, where: str) -> int:
    bounds = _EXACT_INTEGER_RANGE.get(fmi_type)
    if bounds is not None and not bounds[0] <= number <= bounds[1]:
        raise FmuError(
            f"{where}: {number} is outside the FMU's {fmi_type} range ({bounds[0]} to {bounds[1]})"
        )
    return number


def _from_fmi(kind: str, value: Any, where: str) -> Any:
    if kind == "string":
        return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value or "")
    if kind in ("integer", "enumeration") and abs(int(value)) > MAX_EXACT_INTEGER:
        raise FmuError(f"{where}: {value} is beyond 2**53, which a port cannot hold exactly")
    return float(value)


class FmuComponent:
    """An FMI 2.0 or 3.0 co-simulation FMU stepped as a component.

    Parameters
    ----------
    name : str
        Component name (also the FMU instance name).
    period_ns : int
        Communication step, ns: each :meth:`step` is ``doStep(t, period)``.
    params : mapping
        Parameter values by variable name; the key ``fmu`` (the path of the ``.fmu``) is taken
        out when ``spec`` is not given.
    ctx : ComponentContext
    spec : mapping, optional
        ``{"fmu": path}``, as for :meth:`describe`.
    offset_ns : int
        The component's first instant (its ``offset:``): the experiment starts at the first
        ``offset + n * period`` at or after the run's start.

    Inputs, Outputs, parameters: from the model description (see the module doc). Rate: the
    period. Outputs after a step at ``t`` describe ``t + period``.
    """

    def __init__(
        self,
        name: str,
        period_ns: int,
        params: Mapping[str, Any],
        ctx: ComponentContext,
        spec: Mapping[str, Any] | None = None,
        offset_ns: int = 0,
    ):
        self.name = name
        self.period_ns = int(period_ns)
        self.offset_ns = int(offset_ns)
        self.ctx = ctx
        params = dict(params)
        path = _fmu_path(spec if spec is not None else params, name)
        params.pop("fmu", None)
        if self.period_ns <= 0:
            raise FmuError(f"{name}: expected a period > 0 ns, got {period_ns}")
        self.fmu_path = ensure_built(path) if not path.is_dir() else path
        check_runnable(self.fmu_path)
        self._desc = _describe_file(self.fmu_path)
        self.interface = self._desc.interface()
        self.params = self._check_params(params)
        self._log: deque[str] = deque(maxlen=20)
        self._component: int | None = None
        self._component_p = ctypes.c_void_p()  # the same, for the raw calls of step_flat
        self._slave: Any = None
        self._initialized = False
        self._failed = False
        self._fast = self._desc.real_only
        self._digest, self._unzip_dir = _Extracted.acquire(self.fmu_path)
        try:
            self._load()
        except BaseException:
            if self._digest:
                _Extracted.release(self._digest)
            self._digest = ""
            raise
        self._prepare_buffers()

    @classmethod
    def describe(cls, spec: Mapping[str, Any] | None = None) -> Interface:
        """The interface of ``spec["fmu"]``: a ``.fmu`` (built first when it is one of ours and
        stale), an extracted folder or a ``modelDescription.xml``."""
        path = _fmu_path(spec, cls.__name__)
        if path.suffix == ".fmu":
            path = ensure_built(path)
        elif not path.exists():
            raise FmuError(f"FMU not found: {path}")
        return _describe_file(path).interface()

    @property
    def fmi_version(self) -> str:
        return self._desc.fmi_version

    @property
    def can_save_state(self) -> bool:
        """Whether the FMU declares canGetAndSetFMUstate and canSerializeFMUstate."""
        return self._desc.can_save_state

    def _check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        known = {p.spec.name: p for p in self._desc.parameters}
        checked = {}
        for key, value in params.items():
            param = known.get(key)
            if param is None and key in self._desc.read_only:
                raise FmuError(
                    f"{self.name}.{key} is a calculatedParameter: the FMU computes it, it "
                    "cannot be set"
                )
            if param is None:
                names = ", ".join(known) or "none"
                raise FmuError(f"{self.name} has no parameter '{key}' (parameters: {names})")
            try:
                checked[key] = convert_parameter(param.spec, value)
            except ValueError as exc:
                raise FmuError(f"{self.name}.{key}: {exc}") from None
        return checked

    def _load(self) -> None:
        if self._desc.fmi_version == "3.0":
            self._load_fmi3()
            return
        from fmpy import calloc, free  # type: ignore[import-untyped]
        from fmpy.fmi2 import (  # type: ignore[import-untyped]
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy  # type: ignore[import-untyped]

        try:
            self._slave = FMU2Slave(
                guid=self._desc.guid,
                unzipDirectory=str(self._unzip_dir),
                modelIdentifier=self._desc.model_identifier,
                instanceName=self.name,
            )
        except Exception as exc:
            raise FmuError(f"{self.name}: cannot load {self.fmu_path}: {exc}") from None
        dll = self._slave.dll
        c_double, c_void_p, c_int = ctypes.c_double, ctypes.c_void_p, ctypes.c_int
        vr_p, size = ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t

        def fn(fmi_name: str, argtypes: list[Any], restype: Any = c_int) -> Any:
            # A private function object: fmpy's wrappers keep their own argtypes.
            f = dll._FuncPtr((fmi_name, dll))
            f.argtypes, f.restype = argtypes, restype
            return f

        self._fmi = {
            "fmi2Instantiate": fn(
                "fmi2Instantiate",
                [ctypes.c_char_p, c_int, ctypes.c_char_p, ctypes.c_char_p, c_void_p, c_int, c_int],
                c_void_p,
            ),
            "fmi2SetDebugLogging": fn(
                "fmi2SetDebugLogging",
                [c_void_p, c_int, size, ctypes.POINTER(ctypes.c_char_p)],
            ),
            "fmi2SetupExperiment": fn(
                "fmi2SetupExperiment", [c_void_p, c_int, c_double, c_double, c_int, c_double]
            ),
            "fmi2EnterInitializationMode": fn("fmi2EnterInitializationMode", [c_void_p]),
            "fmi2ExitInitializationMode": fn("fmi2ExitInitializationMode", [c_void_p]),
            "fmi2Terminate": fn("fmi2Terminate", [c_void_p]),
            "fmi2FreeInstance": fn("fmi2FreeInstance", [c_void_p], None),
            "fmi2SetReal": fn("fmi2SetReal", [c_void_p, vr_p, size, ctypes.POINTER(c_double)]),
            "fmi2GetReal": fn("fmi2GetReal", [c_void_p, vr_p, size, ctypes.POINTER(c_double)]),
            "fmi2SetInteger": fn(
                "fmi2SetInteger", [c_void_p, vr_p, size, ctypes.POINTER(ctypes.c_int)]
            ),
            "fmi2SetBoolean": fn(
                "fmi2SetBoolean", [c_void_p, vr_p, size, ctypes.POINTER(ctypes.c_int)]
            ),
            "fmi2SetString": fn(
                "fmi2SetString", [c_void_p, vr_p, size, ctypes.POINTER(ctypes.c_char_p)]
            ),
            "fmi2DoStep": fn("fmi2DoStep", [c_void_p, c_double, c_double, c_int]),
        }
        # The step loop's three calls without argtypes, given ctypes objects made once
        # (initialize): converting the arguments of a call with argtypes costs several times
        # the call itself. The same values reach the FMU.
        self._set_real, self._do_step, self._get_real = (
            fn(name, None) for name in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
        )
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))
        self._callbacks = callbacks

    def _load_fmi3(self) -> None:
        from fmpy.fmi3 import FMU3Slave  # type: ignore[import-untyped]

        try:
            self._slave = FMU3Slave(
                guid=self._desc.guid,
                unzipDirectory=str(self._unzip_dir),
                modelIdentifier=self._desc.model_identifier,
                instanceName=self.name,
            )
        except Exception as exc:
            raise FmuError(f"{self.name}: cannot load {self.fmu_path}: {exc}") from None

    def _on_log(self, env: Any, instance: bytes, status: int, category: bytes, message: bytes):
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        text = message.decode("utf-8", "replace") if message else ""
        self._log.append(f"[{label}] {text}")

    def _on_log3(self, env: Any, status: int, category: bytes, message: bytes) -> None:
        self._on_log(env, b"", status, category, message)

    @property
    def log_messages(self) -> tuple[str, ...]:
        """The FMU's last log messages (at most 20), oldest first, as ``[Status] text``."""
        return tuple(self._log)

    def _prepare_buffers(self) -> None:
        def layout(ports: tuple[_Port, ...]) -> tuple[Any, Any, dict[str, slice], int]:
            vrs = [vr for p in ports for vr in p.value_references]
            n = len(vrs)
            vr_array = (ctypes.c_uint * max(n, 1))(*vrs)
            values = (ctypes.c_double * max(n, 1))()
            slices, start = {}, 0
            for p in ports:
                slices[p.spec.name] = slice(start, start + p.spec.size)
                start += p.spec.size
            return vr_array, values, slices, n

        self._in_vr, self._in_buf, self._in_slices, self._n_in = layout(self._desc.inputs)
        self._out_vr, self._out_buf, self._out_slices, self._n_out = layout(self._desc.outputs)
        self._in_np = np.ctypeslib.as_array(self._in_buf)
        self._out_np = np.ctypeslib.as_array(self._out_buf)
        # ports of one value, by index into the input buffer (step_flat's fast path)
        self._in_scalars = {n: s.start for n, s in self._in_slices.items() if s.stop - s.start == 1}
        self._n_in_c, self._n_out_c = ctypes.c_size_t(self._n_in), ctypes.c_size_t(self._n_out)
        self._h_s = self.period_ns / 1e9
        self._h_c = ctypes.c_double(self._h_s)
        self._in_names = ", ".join(self._in_slices) or "none"
        if self._fast:
            for port in self._desc.inputs:
                self._in_np[self._in_slices[port.spec.name]] = port.spec.initial_value()
            self._out_items = tuple(self._out_slices.items())
            return
        self._inputs_now = {p.spec.name: p.spec.initial_value() for p in self._desc.inputs}
        self._in_batches = _batches(self._desc.inputs, self._desc.fmi_version)
        self._out_batches = _batches(self._desc.outputs, self._desc.fmi_version)
        self._out_ports = {p.spec.name: p.spec for p in self._desc.outputs}

    def _fail(self, call: str, status: int | None, t_ns: int | None = None) -> FmuError:
        self._failed = True
        if status is None:
            label = "an error"
        else:
            label = _STATUS[status] if 0 <= status < len(_STATUS) else f"illegal status {status}"
        at = f" at t = {t_ns / 1e9:g} s" if t_ns is not None else ""
        log = "".join(f"\n  {line}" for line in self._log)
        if not log:
            log = "\n  (the FMU logged nothing)"
        return FmuError(f"{self.name}: {call} returned {label}{at}{log}")

    def _call(self, call: str, *args: Any) -> None:
        status = self._fmi[call](self._component, *args)
        if status != 0:
            raise self._fail(call, status)

    def _slave_call(self, call: str, t_ns: int | None, *args: Any) -> Any:
        """A call through fmpy's wrapper (typed accessors, FMI 3.0, state), its failure as
        :meth:`_fail` reports it."""
        from fmpy.fmi1 import FMICallException  # type: ignore[import-untyped]

        try:
            return getattr(self._slave, call)(*args)
        except FMICallException as exc:
            text = str(exc)
            status = next(
                (code for code, name in enumerate(_STATUS) if f"({name.lower()})" in text), None
            )
            fmi_name = f"fmi{self.fmi_version[0]}{call[0].upper()}{call[1:]}"
            raise self._fail(fmi_name, status, t_ns) from None

    def _set_parameters(self) -> None:
        by_name = {p.spec.name: p for p in self._desc.parameters}
        if self._desc.fmi_version == "3.0":
            for key, value in self.params.items():
                param = by_name[key]
                if param.enum_values is not None:
                    value = param.enum_values[value]
                values = value if isinstance(value, list) else [value]
                accessor = _ACCESSOR_FMI3[param.fmi_type]
                kind = _KINDS[param.fmi_type]
                converted = [_to_fmi(kind, v, f"{self.name}.{key}", accessor) for v in values]
                self._slave_call(f"set{accessor}", None, [param.value_reference], converted)
            return
        for key, value in self.params.items():
            param = by_name[key]
            vr = (ctypes.c_uint * 1)(param.value_reference)
            if param.fmi_type == "Real":
                self._call("fmi2SetReal", vr, 1, (ctypes.c_double * 1)(value))
            elif param.fmi_type in ("Integer", "Enumeration"):
                number = param.enum_values[value] if param.enum_values is not None else value
                number = _in_range(number, "Integer", f"{self.name}.{key}")
                self._call("fmi2SetInteger", vr, 1, (ctypes.c_int * 1)(number))
            elif param.fmi_type == "Boolean":
                self._call("fmi2SetBoolean", vr, 1, (ctypes.c_int * 1)(1 if value else 0))
            else:
                self._call("fmi2SetString", vr, 1, (ctypes.c_char_p * 1)(value.encode("utf-8")))

    def _debug_categories(self) -> Any:
        names = self._desc.log_categories
        array = (ctypes.c_char_p * max(len(names), 1))(*(n.encode("utf-8") for n in names))
        return len(names), array

    def initialize(self, start_ns: int) -> dict[str, np.ndarray]:
        """Instantiate, set the parameters, initialize at the component's first instant at or
        after ``start_ns``; return the initial outputs."""
        t0_ns = first_instant(self.offset_ns, self.period_ns, start_ns)
        if self._desc.fmi_version == "3.0":
            return self._initialize_fmi3(t0_ns)
        resources = (self._unzip_dir / "resources").as_uri().encode("utf-8")
        component = self._fmi["fmi2Instantiate"](
            self.name.encode("utf-8"),
            _CO_SIMULATION,
            self._desc.guid.encode("utf-8"),
            resources,
            ctypes.byref(self._callbacks),
            0,
            1,
        )
        if not component:
            log = "".join(f"\n  {line}" for line in self._log)
            raise FmuError(f"{self.name}: fmi2Instantiate failed for {self.fmu_path}{log}")
        self._component = component
        self._component_p = ctypes.c_void_p(component)  # for the raw calls of step_flat
        self._slave.component = component  # fmpy's typed accessors and state calls
        if self._desc.log_categories:
            n, categories = self._debug_categories()
            self._call("fmi2SetDebugLogging", 1, n, categories)
        self._call("fmi2SetupExperiment", 0, 0.0, t0_ns / 1e9, 0, 0.0)
        self._set_parameters()
        self._call("fmi2EnterInitializationMode")
        self._write_inputs(t0_ns)
        self._call("fmi2ExitInitializationMode")
        self._initialized = True
        return self._read_outputs(t0_ns)

    def _initialize_fmi3(self, t0_ns: int) -> dict[str, np.ndarray]:
        try:
            self._slave.instantiate(loggingOn=True, logMessage=self._on_log3)
        except Exception:
            log = "".join(f"\n  {line}" for line in self._log)
            raise FmuError(
                f"{self.name}: fmi3InstantiateCoSimulation failed for {self.fmu_path}{log}"
            ) from None
        self._component = self._slave.component
        if self._desc.log_categories:
            self._slave_call("setDebugLogging", None, True, list(self._desc.log_categories))
        self._slave_call("enterInitializationMode", t0_ns, None, t0_ns / 1e9)
        self._set_parameters()
        self._write_inputs(t0_ns)
        self._slave_call("exitInitializationMode", t0_ns)
        self._initialized = True
        return self._read_outputs(t0_ns)

    def _write_inputs(self, t_ns: int) -> None:
        if self._fast:
            if self._n_in:
                status = self._fmi["fmi2SetReal"](
                    self._component, self._in_vr, self._n_in, self._in_buf
                )
                if status != 0:
                    raise self._fail("fmi2SetReal", status, t_ns)
            return
        for batch in self._in_batches:
            values = [
                _to_fmi(kind, self._inputs_now[port][index], f"{self.name}.{port}", batch.accessor)
                for (port, index), kind in zip(batch.targets, batch.kinds, strict=True)
            ]
            self._slave_call(f"set{batch.accessor}", t_ns, list(batch.value_references), values)

    def set_initial_inputs(self, inputs: Mapping[str, np.ndarray]) -> None:
        """Input values to set during initialization (what the connected producers start at),
        so the first ``doStep`` sees no jump from the FMU's own start values."""
        for port, value in inputs.items():
            s = self._in_slices.get(port)
            if s is None:
                raise FmuError(f"{self.name} has no input '{port}' (inputs: {self._in_names})")
            if self._fast:
                self._in_np[s] = value
            else:
                self._inputs_now[port] = value

    @property
    def output_slices(self) -> tuple[tuple[str, slice], ...] | None:
        """Each output port and its slice of :meth:`step_flat`'s vector, in interface order;
        None for an FMU with typed ports (its outputs come from :meth:`step` only)."""
        return self._out_items if self._fast else None

    def _read_flat(self, t_ns: int) -> np.ndarray:
        if self._n_out:
            status = self._get_real(self._component_p, self._out_vr, self._n_out_c, self._out_buf)
            if status != 0:
                raise self._fail("fmi2GetReal", status, t_ns)
        return self._out_np.copy()

    def _read_outputs(self, t_ns: int) -> dict[str, np.ndarray]:
        if self._fast:
            values = self._read_flat(t_ns)
            return {name: values[s] for name, s in self._out_items}
        outputs = {name: spec.initial_value() for name, spec in self._out_ports.items()}
        for batch in self._out_batches:
            if self._desc.fmi_version == "3.0":
                got = self._slave_call(
                    f"get{batch.accessor}", t_ns, list(batch.value_references), batch.n_values
                )
            else:
                got = self._slave_call(f"get{batch.accessor}", t_ns, list(batch.value_references))
            for (port, index), kind, value in zip(batch.targets, batch.kinds, got, strict=True):
                outputs[port][index] = _from_fmi(kind, value, f"{self.name}.{port}")
        return outputs

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``doStep(t, period)`` with the given inputs; returns the outputs at ``t + period``."""
        if not self._fast:
            return self._step_typed(t_ns, inputs)
        values = self.step_flat(t_ns, inputs)
        return {name: values[s] for name, s in self._out_items}

    def _step_typed(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        for port, value in inputs.items():
            if port not in self._inputs_now:
                raise FmuError(f"{self.name} has no input '{port}' (inputs: {self._in_names})")
            self._inputs_now[port] = value
        self._write_inputs(t_ns)
        if self._desc.fmi_version == "3.0":
            result = self._slave_call("doStep", t_ns, t_ns / 1e9, self._h_s)
            if result[1]:
                raise self._fail("fmi3DoStep (terminateSimulation)", None, t_ns)
        else:
            status = self._fmi["fmi2DoStep"](self._component, t_ns / 1e9, self._h_s, 1)
            if status != 0:
                raise self._fail("fmi2DoStep", status, t_ns)
        return self._read_outputs(t_ns)

    def step_flat(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> np.ndarray:
        """:meth:`step`, with every output in one fresh vector (sliced as
        :attr:`output_slices` says): a caller that needs a few ports makes only their views.
        FMI 2.0 FMUs with only Real ports."""
        buf, in_buf = self._in_np, self._in_buf
        scalars, slices = self._in_scalars, self._in_slices
        for port, value in inputs.items():
            i = scalars.get(port)
            if i is not None and type(value) is np.ndarray and value.shape == (1,):
                in_buf[i] = value.item()  # a one-value port: what buf[s] = value stores
                continue
            s = slices.get(port)
            if s is None:
                raise FmuError(f"{self.name} has no input '{port}' (inputs: {self._in_names})")
            buf[s] = value
        component = self._component_p
        if self._n_in:
            status = self._set_real(component, self._in_vr, self._n_in_c, in_buf)
            if status != 0:
                raise self._fail("fmi2SetReal", status, t_ns)
        status = self._do_step(component, ctypes.c_double(t_ns / 1e9), self._h_c, 1)
        if status != 0:
            raise self._fail("fmi2DoStep", status, t_ns)
        return self._read_flat(t_ns)

    def save_state(self) -> dict[str, Any]:
        """The FMU's serialized state (``fmi2GetFMUstate`` + ``fmi2SerializeFMUstate``, or
        FMI 3.0's) as ``{"fmi_version", "guid", "state_b64"}``; JSON data.

        Raises
        ------
        FmuError
            The FMU does not declare canGetAndSetFMUstate and canSerializeFMUstate, or a call
            failed.
        """
        self._require_state("save")
        state = self._slave_call("getFMUState", None)
        try:
            data = self._slave_call(
                "serializeFMUstate" if self.fmi_version == "2.0" else "serializeFMUState",
                None,
                state,
            )
        finally:
            self._slave_call("freeFMUState", None, state)
        return {
            "fmi_version": self.fmi_version,
            "guid": self._desc.guid,
            "state_b64": base64.b64encode(bytes(data)).decode("ascii"),
        }

    def restore_state(self, saved: Mapping[str, Any]) -> None:
        """Put an initialized instance into a state from :meth:`save_state`.

        Raises
        ------
        FmuError
            The state is of another FMU (version, GUID), not base64, or the FMU refuses it
            (its log says why).
        """
        self._require_state("restore")
        if not isinstance(saved, Mapping) or set(saved) != {"fmi_version", "guid", "state_b64"}:
            raise FmuError(
                f"{self.name}: expected a saved FMU state with fmi_version, guid and state_b64, "
                f"got {type(saved).__name__}"
            )
        if saved["fmi_version"] != self.fmi_version or saved["guid"] != self._desc.guid:
            raise FmuError(
                f"{self.name}: the saved state is of FMI {saved['fmi_version']} GUID "
                f"{saved['guid']}, expected FMI {self.fmi_version} GUID {self._desc.guid} "
                f"({self.fmu_path})"
            )
        try:
            data = base64.b64decode(str(saved["state_b64"]), validate=True)
        except ValueError:
            raise FmuError(f"{self.name}: the saved state is not base64") from None
        call = "deSerializeFMUstate" if self.fmi_version == "2.0" else "deserializeFMUState"
        state = self._slave_call(call, None, data)
        try:
            self._slave_call("setFMUState", None, state)
        finally:
            self._slave_call("freeFMUState", None, state)

    def _require_state(self, what: str) -> None:
        if not self._desc.can_save_state:
            raise FmuError(
                f"{self.name}: cannot {what} its state: {self.fmu_path.name} does not declare "
                "canGetAndSetFMUstate and canSerializeFMUstate"
            )
        if not self._initialized:
            raise FmuError(f"{self.name}: cannot {what} its state before initialization")

    def metrics(self) -> dict[str, float]:
        return {}

    def terminate(self) -> None:
        """Terminate and free the instance, unload the library, remove the extraction."""
        status = 0
        try:
            if self._desc.fmi_version == "3.0":
                self._terminate_fmi3()
            else:
                if self._component is not None:
                    if self._initialized and not self._failed:
                        status = self._fmi["fmi2Terminate"](self._component)
                    self._fmi["fmi2FreeInstance"](self._component)
                    self._component = None
                if self._slave is not None:
                    self._slave.freeLibrary()
                    self._slave = None
        finally:
            if self._digest:
                _Extracted.release(self._digest)
                self._digest = ""
        if status != 0:
            raise self._fail("fmi2Terminate", status)

    def _terminate_fmi3(self) -> None:
        if self._slave is None:
            return
        slave, self._slave = self._slave, None
        try:
            if self._component is not None and self._initialized and not self._failed:
                try:
                    slave.terminate()
                except Exception:
                    raise self._fail("fmi3Terminate", None) from None
        finally:
            if self._component is not None:
                slave.fmi3FreeInstance(slave.component)
                self._component = None
            slave.freeLibrary()

    def value_reference(self, variable: str) -> int:
        """The value reference of an input, output or parameter, by variable name."""
        for port in (*self._desc.inputs, *self._desc.outputs):
            if variable in port.variables:
                return port.value_references[port.variables.index(variable)]
        for param in self._desc.parameters:
            if param.spec.name == variable:
                return param.value_reference
        raise FmuError(f"{self.name} has no variable '{variable}' ({self.fmu_path})")
