"""Any FMI 2.0 co-simulation FMU as a component.

:class:`FmuComponent` derives its interface from the model description, so a third-party FMU
works as well as ours:

- Real variables named ``port.field`` (split at the last dot) group into one vector port
  ``port`` with fields in declaration order; a name without a dot is a one-field port named
  after the variable, with field ``value``. Causality ``input`` makes input ports, ``output``
  output ports; non-Real inputs and outputs are refused.
- Causality ``parameter`` makes parameters: Real -> ``float``, Integer -> ``int``, Boolean ->
  ``bool``, String -> ``str``, Enumeration -> ``str`` with the item names as choices; the start
  value is the default.
- ``doStep(t, h)`` leaves the outputs at ``t + h``: ``output_delay_periods = 1``.
- Its role in the truth firewall (:mod:`twin.core.truth`): a ``model`` with every output truth,
  unless a ``<VendorAnnotations><Tool name="twin"><Firewall .../>`` says otherwise.

FMI's camelCase names stay inside this module. Every FMI call goes through one status check that
raises :class:`~twin.core.errors.FmuError` naming the component and the call, with the FMU's last
log messages. The per-step path is one batched ``fmi2SetReal``, ``fmi2DoStep`` and one batched
``fmi2GetReal`` over preallocated ctypes arrays.
"""

from __future__ import annotations

import atexit
import ctypes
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

from twin.core.component import ComponentContext, Interface, ParamSpec, PortSpec, convert_parameter
from twin.core.errors import FmuError
from twin.core.messages import infer_msg_type
from twin.core.truth import FmuFirewall, apply_fmu_firewall, read_fmu_firewall
from twin.fmu.build import ensure_built, fmu_sha256

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_PARAM_KINDS = {"Real": "float", "Integer": "int", "Boolean": "bool", "String": "str"}
_CO_SIMULATION = 1
_FIELD_OF_PLAIN_NAME = "value"


@dataclass(frozen=True)
class _Port:
    spec: PortSpec
    value_references: tuple[int, ...]
    variables: tuple[str, ...]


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
    guid: str
    model_identifier: str
    inputs: tuple[_Port, ...]
    outputs: tuple[_Port, ...]
    parameters: tuple[_Param, ...]
    firewall: FmuFirewall = FmuFirewall()

    def interface(self) -> Interface:
        plain = Interface(
            inputs=tuple(p.spec for p in self.inputs),
            outputs=tuple(p.spec for p in self.outputs),
            parameters=tuple(p.spec for p in self.parameters),
            output_delay_periods=1,
        )
        return apply_fmu_firewall(plain, self.firewall, self.source)


def _split_name(name: str) -> tuple[str, str]:
    port, dot, field = name.rpartition(".")
    return (port, field) if dot and port and field else (name, _FIELD_OF_PLAIN_NAME)


def _float_or_none(text: Any) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _group_ports(variables: list[Any], causality: str, source: str) -> tuple[_Port, ...]:
    groups: dict[str, list[Any]] = {}
    for var in variables:
        if var.causality != causality:
            continue
        if var.type != "Real":
            raise FmuError(
                f"{source}: {causality} '{var.name}' is {var.type}; only Real inputs and "
                "outputs can be ports (unsupported FMU)"
            )
        groups.setdefault(_split_name(var.name)[0], []).append(var)
    ports = []
    for name, members in groups.items():
        fields = tuple(_split_name(v.name)[1] for v in members)
        if len(set(fields)) != len(fields):
            raise FmuError(f"{source}: {causality} port '{name}' repeats a field: {fields}")
        starts = [_float_or_none(v.start) for v in members]
        known = tuple(s for s in starts if s is not None)
        initial = known if len(known) == len(starts) else None
        descriptions = [v.description for v in members if v.description]
        spec = PortSpec(
            name=name,
            fields=fields,
            msg_type=infer_msg_type(fields),
            initial=initial,
            description=descriptions[0]
            if len(members) == 1 and descriptions
            else name + ": " + ", ".join(fields),
        )
        vrs = tuple(int(v.valueReference) for v in members)
        ports.append(_Port(spec, vrs, tuple(v.name for v in members)))
    return tuple(ports)


def _parameter(var: Any, source: str) -> _Param:
    description = var.description or ""
    unit = var.unit or (var.declaredType.unit if var.declaredType is not None else "") or ""
    vr = int(var.valueReference)
    if var.type == "Enumeration":
        items = var.declaredType.items if var.declaredType is not None else []
        values = {item.name: int(item.value) for item in items}
        by_value = {v: k for k, v in values.items()}
        choice = by_value.get(int(var.start)) if var.start is not None else None
        spec = ParamSpec(var.name, choice, "str", unit, description, tuple(values))
        return _Param(spec, vr, "Integer", values)
    kind = _PARAM_KINDS.get(var.type)
    if kind is None:
        raise FmuError(f"{source}: parameter '{var.name}' has unsupported type {var.type}")
    start = var.start
    if start is None:
        default: Any = None
    elif kind == "float":
        default = float(start)
    elif kind == "int":
        default = int(start)
    elif kind == "bool":
        default = start in (True, "true", "1", 1)
    else:
        default = str(start)
    minimum = maximum = None
    if kind in ("float", "int"):
        # the variable's own bounds, else its declared type's; FMI Integer is 32-bit
        declared = var.declaredType
        minimum = _float_or_none(var.min if var.min is not None else getattr(declared, "min", None))
        maximum = _float_or_none(var.max if var.max is not None else getattr(declared, "max", None))
        if kind == "int":
            minimum = -(2.0**31) if minimum is None else minimum
            maximum = 2.0**31 - 1 if maximum is None else maximum
    spec = ParamSpec(var.name, default, kind, unit, description, minimum=minimum, maximum=maximum)
    return _Param(spec, vr, var.type)


_DESCRIPTIONS: dict[str, _Description] = {}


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
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise FmuError(
            f"{source}: expected an FMI 2.0 co-simulation FMU, got FMI {md.fmiVersion} "
            f"{'co-simulation' if md.coSimulation is not None else 'without co-simulation'}"
        )
    variables = list(md.modelVariables)
    description = _Description(
        source=source,
        guid=md.guid,
        model_identifier=md.coSimulation.modelIdentifier,
        inputs=_group_ports(variables, "input", source),
        outputs=_group_ports(variables, "output", source),
        parameters=tuple(_parameter(v, source) for v in variables if v.causality == "parameter"),
        firewall=read_fmu_firewall(path),
    )
    _DESCRIPTIONS[key] = description
    return description


class _Extracted:
    """FMUs unzipped once per process, shared by content digest and removed with the last user."""

    _lock = threading.Lock()
    _dirs: dict[str, tuple[Path, int]] = {}

    @classmethod
    def acquire(cls, fmu: Path) -> tuple[str, Path]:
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


class FmuComponent:
    """An FMI 2.0 co-simulation FMU stepped as a component.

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
    ):
        self.name = name
        self.period_ns = int(period_ns)
        self.ctx = ctx
        params = dict(params)
        path = _fmu_path(spec if spec is not None else params, name)
        params.pop("fmu", None)
        if self.period_ns <= 0:
            raise FmuError(f"{name}: expected a period > 0 ns, got {period_ns}")
        self.fmu_path = ensure_built(path)
        self._desc = _describe_file(self.fmu_path)
        self.interface = self._desc.interface()
        self.params = self._check_params(params)
        self._log: deque[str] = deque(maxlen=20)
        self._component: int | None = None
        self._component_p = ctypes.c_void_p()  # the same, for the raw calls of step_flat
        self._slave: Any = None
        self._initialized = False
        self._failed = False
        self._digest, self._unzip_dir = _Extracted.acquire(self.fmu_path)
        try:
            self._load()
        except BaseException:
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

    def _check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        known = {p.spec.name: p for p in self._desc.parameters}
        checked = {}
        for key, value in params.items():
            param = known.get(key)
            if param is None:
                names = ", ".join(known) or "none"
                raise FmuError(f"{self.name} has no parameter '{key}' (parameters: {names})")
            try:
                checked[key] = convert_parameter(param.spec, value)
            except ValueError as exc:
                raise FmuError(f"{self.name}.{key}: {exc}") from None
        return checked

    def _load(self) -> None:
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

    def _on_log(self, env: Any, instance: bytes, status: int, category: bytes, message: bytes):
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        text = message.decode("utf-8", "replace") if message else ""
        self._log.append(f"[{label}] {text}")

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
        for port in self._desc.inputs:
            self._in_np[self._in_slices[port.spec.name]] = port.spec.initial_value()
        self._out_items = tuple(self._out_slices.items())
        # ports of one value, by index into the input buffer (step_flat's fast path)
        self._in_scalars = {n: s.start for n, s in self._in_slices.items() if s.stop - s.start == 1}
        self._n_in_c, self._n_out_c = ctypes.c_size_t(self._n_in), ctypes.c_size_t(self._n_out)
        self._h_s = self.period_ns / 1e9
        self._h_c = ctypes.c_double(self._h_s)
        self._in_names = ", ".join(self._in_slices) or "none"

    def _fail(self, call: str, status: int, t_ns: int | None = None) -> FmuError:
        self._failed = True
        label = _STATUS[status] if 0 <= status < len(_STATUS) else f"illegal status {status}"
        at = f" at t = {t_ns / 1e9:g} s" if t_ns is not None else ""
        log = "".join(f"\n  {line}" for line in self._log)
        return FmuError(f"{self.name}: {call} returned {label}{at}{log}")

    def _call(self, call: str, *args: Any) -> None:
        status = self._fmi[call](self._component, *args)
        if status != 0:
            raise self._fail(call, status)

    def _set_parameters(self) -> None:
        by_name = {p.spec.name: p for p in self._desc.parameters}
        for key, value in self.params.items():
            param = by_name[key]
            vr = (ctypes.c_uint * 1)(param.value_reference)
            if param.fmi_type == "Real":
                self._call("fmi2SetReal", vr, 1, (ctypes.c_double * 1)(value))
            elif param.fmi_type == "Integer":
                number = param.enum_values[value] if param.enum_values is not None else value
                self._call("fmi2SetInteger", vr, 1, (ctypes.c_int * 1)(number))
            elif param.fmi_type == "Boolean":
                self._call("fmi2SetBoolean", vr, 1, (ctypes.c_int * 1)(1 if value else 0))
            else:
                self._call("fmi2SetString", vr, 1, (ctypes.c_char_p * 1)(value.encode("utf-8")))

    def initialize(self, start_ns: int) -> dict[str, np.ndarray]:
        """Instantiate, set the parameters, initialize; return the initial outputs."""
        resources = (self._unzip_dir / "resources").as_uri().encode("utf-8")
        component = self._fmi["fmi2Instantiate"](
            self.name.encode("utf-8"),
            _CO_SIMULATION,
            self._desc.guid.encode("utf-8"),
            resources,
            ctypes.byref(self._callbacks),
            0,
            0,
        )
        if not component:
            log = "".join(f"\n  {line}" for line in self._log)
            raise FmuError(f"{self.name}: fmi2Instantiate failed for {self.fmu_path}{log}")
        self._component = component
        self._component_p = ctypes.c_void_p(component)
        self._call("fmi2SetupExperiment", 0, 0.0, start_ns / 1e9, 0, 0.0)
        self._set_parameters()
        self._call("fmi2EnterInitializationMode")
        if self._n_in:
            status = self._fmi["fmi2SetReal"](
                self._component, self._in_vr, self._n_in, self._in_buf
            )
            if status != 0:
                raise self._fail("fmi2SetReal", status, start_ns)
        self._call("fmi2ExitInitializationMode")
        self._initialized = True
        return self._read_outputs(start_ns)

    def set_initial_inputs(self, inputs: Mapping[str, np.ndarray]) -> None:
        """Input values to set during initialization (what the connected producers start at),
        so the first ``doStep`` sees no jump from the FMU's own start values."""
        for port, value in inputs.items():
            s = self._in_slices.get(port)
            if s is None:
                raise FmuError(f"{self.name} has no input '{port}' (inputs: {self._in_names})")
            self._in_np[s] = value

    @property
    def output_slices(self) -> tuple[tuple[str, slice], ...]:
        """Each output port and its slice of :meth:`step_flat`'s vector, in interface order."""
        return self._out_items

    def _read_flat(self, t_ns: int) -> np.ndarray:
        if self._n_out:
            status = self._get_real(self._component_p, self._out_vr, self._n_out_c, self._out_buf)
            if status != 0:
                raise self._fail("fmi2GetReal", status, t_ns)
        return self._out_np.copy()

    def _read_outputs(self, t_ns: int) -> dict[str, np.ndarray]:
        values = self._read_flat(t_ns)
        return {name: values[s] for name, s in self._out_items}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``doStep(t, period)`` with the given inputs; returns the outputs at ``t + period``."""
        values = self.step_flat(t_ns, inputs)
        return {name: values[s] for name, s in self._out_items}

    def step_flat(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> np.ndarray:
        """:meth:`step`, with every output in one fresh vector (sliced as
        :attr:`output_slices` says): a caller that needs a few ports makes only their views."""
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

    def metrics(self) -> dict[str, float]:
        return {}

    def terminate(self) -> None:
        """Terminate and free the instance, unload the library, remove the extraction."""
        status = 0
        try:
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

    def value_reference(self, variable: str) -> int:
        """The value reference of an input, output or parameter, by variable name."""
        for port in (*self._desc.inputs, *self._desc.outputs):
            if variable in port.variables:
                return port.value_references[port.variables.index(variable)]
        for param in self._desc.parameters:
            if param.spec.name == variable:
                return param.value_reference
        raise FmuError(f"{self.name} has no variable '{variable}' ({self.fmu_path})")
