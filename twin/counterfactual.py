"""Counterfactuals from a recording: another service on the same recorded inputs (open loop), or
the whole run again from its recorded scenario and seed with a service swapped (closed loop).

A swap is ``TARGET=NAME``. ``TARGET`` is a component of the recorded scenario (``ekf``) or a role
(``estimator``, ``controller``): the services whose class lives in a package named after the role
(``components.estimators``, ``components.controllers``); when several match, the one whose
outputs feed another service (the one in the loop). ``NAME`` is, in this order: another
component of the scenario (its class and parameters), a class path ``package.module:Class``, or
a class of the target's package found by name, case-insensitively: the exact name, else the
one class whose name starts with it, else the one that contains it (``AxangNet`` finds
``AxangNetEstimator`` once it exists). Parameters of the original that the new class declares
are kept (all of them for the same class), then ``--set TARGET.param=value`` applies.

Re-estimation (:func:`reestimate`) steps the swapped-in service at exactly the instants the
recorded one stepped, in file order, with the inputs the master gave it: for each connection,
the latest recorded value stamped at or before ``t - delay``, and the phase of the run at that
point of the file. With the same class and parameters it reproduces the recorded outputs bit for
bit (``twin.messages.encode_value`` keeps every float's exact value).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import math
from bisect import bisect_right
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from twin.calibrated import resolve_calibrated
from twin.component import Component, ComponentContext, PortSpec, load_class
from twin.errors import TwinError
from twin.master import PHASE_TOPIC
from twin.messages import decode_json, decode_value, encode_value
from twin.recording import (
    FMU_SHA256_PREFIX,
    RESULT_METADATA,
    RUN_METADATA,
    Recording,
    open_recording,
)
from twin.scenario import ComponentDecl, Scenario, load_scenario_text, parse_yaml

SWAP_METADATA = "twin.swap"
SWAP_PREFIX = "swap/"
"""Topics of the re-estimated outputs: ``swap/<component>/<port>`` beside ``<component>/<port>``."""
POSE_FIELDS = ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw")


class CounterfactualError(TwinError):
    """A swap cannot be resolved or run."""


@dataclass(frozen=True)
class Swap:
    """One resolved swap: which component gets which class and parameters."""

    target: str  # as the user wrote it: a component name or a role
    component: str
    class_path: str
    params: Mapping[str, Any]
    same_as_recorded: bool

    @property
    def text(self) -> str:
        return f"{self.component} -> {self.class_path}"


def parse_swaps(items: Iterable[str]) -> dict[str, str]:
    """``["estimator=TipEKF"]`` -> ``{"estimator": "TipEKF"}``."""
    out: dict[str, str] = {}
    for item in items:
        target, sep, name = item.partition("=")
        if not sep or not target.strip() or not name.strip():
            raise CounterfactualError(f"--swap: expected TARGET=NAME, got {item!r}")
        out[target.strip()] = name.strip()
    return out


def recorded_scenario(
    recording: Recording,
    *,
    text: str | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> Scenario:
    """The scenario a recording was made from, with its seed and ``--set`` overrides.

    ``text`` replaces the recorded scenario text (a swapped one); ``overrides`` replace the
    recorded ones. Paths resolve relative to the recorded scenario file's folder.
    """
    run = recording.metadata.get(RUN_METADATA)
    if not run or "scenario_text" not in run:
        raise CounterfactualError(
            f"{recording.path}: expected a '{RUN_METADATA}' metadata record with the scenario "
            "text (written by `twin run`), found none"
        )
    path = Path(run.get("scenario_path", "scenario.yaml"))
    merged = recorded_overrides(recording) if overrides is None else overrides
    return load_scenario_text(
        run["scenario_text"] if text is None else text,
        path,
        seed=int(run["seed"]),
        overrides=merged,
    )


def recorded_overrides(recording: Recording) -> dict[str, dict[str, Any]]:
    raw = recording.metadata.get(RUN_METADATA, {}).get("overrides", "{}")
    try:
        value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        raise CounterfactualError(
            f"{recording.path}: metadata overrides: expected a dict literal, got {raw!r}"
        ) from None
    return {str(k): dict(v) for k, v in value.items()}


def _yaml_data(recording: Recording) -> dict[str, Any]:
    run = recording.metadata[RUN_METADATA]
    data, _ = parse_yaml(run["scenario_text"], run.get("scenario_path", "scenario.yaml"))
    return data


def _raw_params(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    for section in ("components", "services"):
        block = data.get(section) or {}
        if name in block:
            return dict((block[name] or {}).get("parameters") or {})
    return {}


def _role_candidates(scenario: Scenario, role: str) -> list[ComponentDecl]:
    wanted = {role, role + "s"}
    return [
        d
        for d in scenario.components
        if d.kind == "class"
        and d.host == "service"
        and wanted & set(d.source.partition(":")[0].split("."))
    ]


def resolve_target(scenario: Scenario, target: str) -> ComponentDecl:
    """The component a swap target names (see the module docstring)."""
    names = [d.name for d in scenario.components]
    if target in names:
        return scenario.component(target)
    found = _role_candidates(scenario, target)
    if len(found) > 1:
        services = {d.name for d in scenario.components if d.host == "service"}
        in_loop = [
            d
            for d in found
            if any(c.src == d.name and c.dst in services for c in scenario.connections)
        ]
        found = in_loop if in_loop else found
    if len(found) == 1:
        return found[0]
    if not found:
        raise CounterfactualError(
            f"--swap {target}=...: expected a component of {scenario.name} or a role whose "
            f"services live in a package named {target!r}/{target + 's'!r}; components: "
            f"{', '.join(names)}"
        )
    raise CounterfactualError(
        f"--swap {target}=...: the role matches {', '.join(d.name for d in found)}; "
        "name one of them instead"
    )


def _packages_of(class_path: str, role: str | None) -> list[str]:
    """Where to look a class name up: the role's package, else the class's module and then
    its parent package."""
    module = class_path.partition(":")[0]
    parts = module.split(".")
    if role is not None:
        for i, part in enumerate(parts):
            if part in (role, role + "s"):
                return [".".join(parts[: i + 1])]
    return [module, ".".join(parts[:-1])] if len(parts) > 1 else [module]


def resolve_class(name: str, packages: list[str]) -> str:
    """A class path for ``name``: itself if it has a ``:``, else a Component class of the first
    of ``packages`` that has one by that name (exact, then prefix, then substring;
    case-insensitive). A package may also name classes kept out of its namespace (say, to
    import torch only when used) in a ``SWAP_CLASSES`` mapping of class name to class path."""
    if ":" in name:
        load_class(name)
        return name
    known: list[str] = []
    for package in packages:
        try:
            module = importlib.import_module(package)
        except ImportError as exc:
            raise CounterfactualError(
                f"--swap ...={name}: cannot import {package} ({exc})"
            ) from None
        classes = [
            attr
            for attr, obj in vars(module).items()
            if inspect.isclass(obj) and issubclass(obj, Component) and obj is not Component
        ]
        extra: Mapping[str, str] = getattr(module, "SWAP_CLASSES", {})
        classes += [c for c in extra if c not in classes]
        known += classes
        key = name.casefold()
        for how in ("exact", "prefix", "substring"):
            hits = sorted(a for a in classes if _name_matches(a.casefold(), key, how))
            if len(hits) == 1:
                if hits[0] in extra:
                    load_class(extra[hits[0]])
                    return extra[hits[0]]
                return f"{package}:{hits[0]}"
            if len(hits) > 1:
                raise CounterfactualError(
                    f"--swap ...={name}: matches {', '.join(hits)} in {package}; name one exactly"
                )
    raise CounterfactualError(
        f"--swap ...={name}: expected a component of the scenario, a class path "
        f"'package.module:Class' or a class of {' or '.join(packages)} "
        f"({', '.join(sorted(set(known))) or 'none'})"
    )


def _name_matches(candidate: str, key: str, how: str) -> bool:
    if how == "exact":
        return candidate == key
    return candidate.startswith(key) if how == "prefix" else key in candidate


def resolve_swap(
    recording: Recording,
    scenario: Scenario,
    target: str,
    name: str,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> Swap:
    """Which component gets which class and parameters (see the module docstring)."""
    decl = resolve_target(scenario, target)
    data = _yaml_data(recording)
    original = _raw_params(data, decl.name)
    if name in {d.name for d in scenario.components}:
        other = scenario.component(name)
        class_path = other.source
        params = {**original, **_raw_params(data, other.name)}
        params = _declared(class_path, params) if other.source != decl.source else params
        if other.kind != "class":
            raise CounterfactualError(f"--swap {target}={name}: {name} is an FMU, not a class")
    else:
        role = None if target == decl.name else target
        class_path = resolve_class(name, _packages_of(decl.source, role))
        params = original if class_path == decl.source else _declared(class_path, original)
    recorded = recorded_overrides(recording).get(decl.name, {})
    if class_path == decl.source:
        params = {**params, **recorded}
    for key in {target, decl.name}:
        params = {**params, **dict((overrides or {}).get(key, {}))}
    same = class_path == decl.source and dict(params) == {**original, **recorded}
    return Swap(target, decl.name, class_path, params, same)


def _calibrated(swap: Swap, scenario: Scenario, what: str) -> dict[str, Any]:
    """The swap's parameters with calibration references (twin.calibrated) read, relative to
    the recorded scenario's folder."""
    problems: list[str] = []
    params = resolve_calibrated(
        dict(swap.params),
        scenario.path.parent,
        lambda message, key: problems.append(f"{swap.component}.{key}: {message}"),
        {},
    )
    if problems:
        raise CounterfactualError(f"{what}: {'; '.join(problems)}")
    return params


def _declared(class_path: str, params: Mapping[str, Any]) -> dict[str, Any]:
    interface = load_class(class_path).describe({"class": class_path, "parameters": {}})
    known = {p.name for p in interface.parameters}
    return {k: v for k, v in params.items() if k in known}


# ---------------------------------------------------------------------------------------------
# Re-estimation (open loop)


@dataclass
class _History:
    port: PortSpec
    stamps: list[int] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)

    def add(self, payload: bytes) -> None:
        stamp, value = decode_value(self.port, payload)
        if self.stamps and stamp == self.stamps[-1]:
            self.values[-1] = value
            return
        self.stamps.append(stamp)
        self.values.append(value)

    def at(self, t_ns: int) -> tuple[int | None, np.ndarray]:
        i = bisect_right(self.stamps, t_ns) - 1
        if i < 0:
            return None, self.port.initial_value()
        return self.stamps[i], self.values[i]


@dataclass(frozen=True)
class PortDifference:
    """How a re-estimated output differs from the recorded one, over the common stamps."""

    topic: str
    samples: int
    identical: int
    max_abs_difference: Mapping[str, float]
    position_difference_mm: tuple[float, float] | None = None  # mean, max
    angle_difference_deg: tuple[float, float] | None = None  # mean, max


@dataclass(frozen=True)
class TruthError:
    """Error of the recorded and the re-estimated pose against a truth topic."""

    truth_topic: str
    port: str
    recorded_angle_deg: tuple[float, float]  # mean, max
    swapped_angle_deg: tuple[float, float]
    recorded_position_mm: tuple[float, float]
    swapped_position_mm: tuple[float, float]


@dataclass(frozen=True)
class ReestimateResult:
    swap: Swap
    out_path: Path | None
    steps: int
    differences: tuple[PortDifference, ...]
    truth: tuple[TruthError, ...]
    events: tuple[tuple[int, str, Mapping[str, Any]], ...]

    @property
    def identical(self) -> bool:
        return all(d.identical == d.samples and d.samples > 0 for d in self.differences)


def reestimate(
    path: str | Path,
    target: str,
    name: str,
    *,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    out_path: str | Path | None = None,
    truth: Mapping[str, str] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ReestimateResult:
    """Run a swapped-in service open loop on a recording's inputs (see the module docstring).

    Parameters
    ----------
    path : path-like
        The recording.
    target, name : str
        The swap, ``TARGET=NAME``.
    overrides : mapping
        ``{component or target: {parameter: value}}`` for the swapped-in service.
    out_path : path-like, optional
        A copy of the recording with the new outputs on ``swap/<component>/<port>`` written
        after the recorded outputs of each step; None: nothing is written.
    truth : mapping of str to str, optional
        ``{output port: truth topic}`` for Pose outputs; by default, the other Pose input of a
        component that consumes the output (a monitor comparing it with the truth).
    progress : callable
        ``progress(done_steps, expected_steps)`` now and then.
    """
    recording = open_recording(path)
    scenario = recorded_scenario(recording)
    swap = resolve_swap(recording, scenario, target, name, overrides)
    decl = scenario.component(swap.component)
    if decl.host != "service":
        raise CounterfactualError(
            f"--swap {target}={name}: {decl.name} runs in the master; re-estimation swaps "
            "services (estimators, controllers); use --resimulate"
        )
    cls = load_class(swap.class_path)
    params = _calibrated(swap, scenario, f"--swap {target}={name}")
    interface = cls.describe({"class": swap.class_path, "parameters": params})
    old_outputs = {p.name: p for p in decl.interface.outputs}
    ctx = ComponentContext(decl.name, scenario.seed)
    try:
        component = cls(decl.name, decl.period_ns, params, ctx)
    except TwinError as exc:
        raise CounterfactualError(f"--swap {target}={name}: {exc}") from None
    bindings: list[tuple[str, str, int]] = []
    histories: dict[str, _History] = {}
    for conn in scenario.connections:
        if conn.dst != decl.name:
            continue
        port = interface.input(conn.dst_port)
        if port is None:
            inputs = ", ".join(p.name for p in interface.inputs) or "none"
            raise CounterfactualError(
                f"--swap {target}={name}: the recording feeds {decl.name}.{conn.dst_port} "
                f"({conn.text}) but {swap.class_path} has no such input (inputs: {inputs})"
            )
        topic = f"{conn.src}/{conn.src_port}"
        producer = scenario.component(conn.src).interface.output(conn.src_port)
        assert producer is not None
        histories.setdefault(topic, _History(producer))
        bindings.append((conn.dst_port, topic, conn.delay_ns))
    trigger_port = next(iter(old_outputs), None)
    if trigger_port is None:
        raise CounterfactualError(f"{decl.name} has no outputs to re-estimate")
    trigger = f"{decl.name}/{trigger_port}"
    truth = dict(truth) if truth is not None else _default_truth(scenario, decl)
    for topic in truth.values():
        if topic not in histories:
            port = _port_of_topic(scenario, topic)
            histories[topic] = _History(port)
    recorded: dict[str, _History] = {
        f"{decl.name}/{p.name}": _History(p) for p in decl.interface.outputs
    }
    swapped: dict[str, dict[int, np.ndarray]] = {p.name: {} for p in interface.outputs}
    truth_at: dict[str, dict[int, np.ndarray]] = {topic: {} for topic in truth.values()}

    writer = _CopyWriter(recording, out_path, decl.name, interface, swap) if out_path else None
    held = {p.name: p.initial_value() for p in interface.outputs}
    initialized = False
    phase = ""
    steps = 0
    last_t: int | None = None
    expected = recording.channel(trigger).message_count
    events: list[tuple[int, str, Mapping[str, Any]]] = []
    from twin.replay import iter_messages

    try:
        for topic, log_time, payload in iter_messages(recording):
            if writer is not None:
                writer.copy(topic, log_time, payload)
            if topic == PHASE_TOPIC:
                phase = str(decode_json(payload)["phase"])
                continue
            history = histories.get(topic)
            if history is not None:
                history.add(payload)
            own = recorded.get(topic)
            if own is not None:
                own.add(payload)
            if topic != trigger:
                continue
            t_ns = decode_value(old_outputs[trigger_port], payload)[0]
            if t_ns == last_t:
                continue
            last_t = t_ns
            inputs = {p.name: p.initial_value() for p in interface.inputs}
            for port_name, source, delay in bindings:
                inputs[port_name] = histories[source].at(t_ns - delay)[1]
            if not initialized:
                initialized = True
                for key, value in (component.initialize(t_ns) or {}).items():
                    held[key] = _as_value(interface, key, value, decl.name)
            ctx.phase = phase
            for key, value in (component.step(t_ns, inputs) or {}).items():
                held[key] = _as_value(interface, key, value, decl.name)
            events.extend((t_ns, n, d) for n, d in ctx.drain_events())
            for key, value in held.items():
                swapped[key][t_ns] = value
            for topic_truth in truth.values():
                truth_at[topic_truth][t_ns] = histories[topic_truth].at(t_ns)[1]
            if writer is not None:
                writer.write_step(t_ns, held)
            steps += 1
            if progress is not None and steps % 200 == 0:
                progress(steps, expected)
    finally:
        component.terminate()
        if writer is not None:
            writer.close()
    # ports of the same name and layout are compared (AxangNet's uncertainty is not the EKF's)
    differences = tuple(
        _difference(f"{decl.name}/{p}", recorded[f"{decl.name}/{p}"], swapped[p])
        for p in old_outputs
        if p in swapped
        and all(
            len(v) == len(recorded[f"{decl.name}/{p}"].port.fields) for v in swapped[p].values()
        )
    )
    truth_errors = tuple(
        _truth_error(port, topic, recorded[f"{decl.name}/{port}"], swapped[port], truth_at[topic])
        for port, topic in truth.items()
        if port in swapped and f"{decl.name}/{port}" in recorded
    )
    result = ReestimateResult(
        swap, Path(out_path) if out_path else None, steps, differences, truth_errors, tuple(events)
    )
    return result


def _as_value(interface: Any, name: str, value: Any, owner: str) -> np.ndarray:
    from twin.component import as_port_value

    port = interface.output(name)
    if port is None:
        outputs = ", ".join(p.name for p in interface.outputs) or "none"
        raise CounterfactualError(f"{owner} has no output '{name}' (outputs: {outputs})")
    return as_port_value(port, value, owner)


def _port_of_topic(scenario: Scenario, topic: str) -> PortSpec:
    component, _, port = topic.partition("/")
    names = [d.name for d in scenario.components]
    if component not in names:
        raise CounterfactualError(
            f"--truth {topic}: expected COMPONENT/PORT of {scenario.name} "
            f"(components: {', '.join(names)})"
        )
    spec = scenario.component(component).interface.output(port)
    if spec is None:
        raise CounterfactualError(f"--truth {topic}: {component} has no output '{port}'")
    return spec


def _default_truth(scenario: Scenario, decl: ComponentDecl) -> dict[str, str]:
    """For each Pose output, the other Pose input of a component it feeds, if any."""
    out: dict[str, str] = {}
    for port in decl.interface.outputs:
        if port.fields != POSE_FIELDS:
            continue
        for conn in scenario.connections:
            if conn.src != decl.name or conn.src_port != port.name:
                continue
            consumer = scenario.component(conn.dst)
            for other in scenario.connections:
                if other.dst != consumer.name or other.dst_port == conn.dst_port:
                    continue
                spec = consumer.interface.input(other.dst_port)
                if spec is not None and spec.fields == POSE_FIELDS and other.src != decl.name:
                    out.setdefault(port.name, f"{other.src}/{other.src_port}")
    return out


def _difference(
    topic: str, recorded: _History, swapped: Mapping[int, np.ndarray]
) -> PortDifference:
    stamps = [s for s in recorded.stamps if s in swapped]
    index = {s: i for i, s in enumerate(recorded.stamps)}
    if not stamps:
        return PortDifference(topic, 0, 0, {})
    old = np.array([recorded.values[index[s]] for s in stamps])
    new = np.array([swapped[s] for s in stamps])
    identical = int(np.sum(np.all(old == new, axis=1)))
    diff = np.abs(old - new)
    fields = recorded.port.fields
    max_abs = {f: float(diff[:, i].max()) for i, f in enumerate(fields)}
    if fields != POSE_FIELDS:
        return PortDifference(topic, len(stamps), identical, max_abs)
    position = np.linalg.norm(old[:, :3] - new[:, :3], axis=1)
    angle = quaternion_angle_deg(old[:, 3:], new[:, 3:])
    return PortDifference(
        topic,
        len(stamps),
        identical,
        max_abs,
        (float(position.mean()), float(position.max())),
        (float(angle.mean()), float(angle.max())),
    )


def quaternion_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (deg) of the rotation between unit quaternions ``a`` and ``b`` (N, 4), q ~ -q."""
    dot = np.abs(np.sum(a * b, axis=1)) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def _truth_error(
    port: str,
    topic: str,
    recorded: _History,
    swapped: Mapping[int, np.ndarray],
    truth: Mapping[int, np.ndarray],
) -> TruthError:
    stamps = [s for s in recorded.stamps if s in swapped and s in truth]
    index = {s: i for i, s in enumerate(recorded.stamps)}
    old = np.array([recorded.values[index[s]] for s in stamps]).reshape(-1, 7)
    new = np.array([swapped[s] for s in stamps]).reshape(-1, 7)
    true = np.array([truth[s] for s in stamps]).reshape(-1, 7)

    def stats(x: np.ndarray) -> tuple[float, float]:
        return (float(x.mean()), float(x.max())) if x.size else (math.nan, math.nan)

    return TruthError(
        topic,
        port,
        stats(quaternion_angle_deg(old[:, 3:], true[:, 3:])),
        stats(quaternion_angle_deg(new[:, 3:], true[:, 3:])),
        stats(np.linalg.norm(old[:, :3] - true[:, :3], axis=1)),
        stats(np.linalg.norm(new[:, :3] - true[:, :3], axis=1)),
    )


class _CopyWriter:
    """A copy of a recording with the swapped-in outputs beside the recorded ones."""

    def __init__(
        self, recording: Recording, out_path: str | Path, component: str, interface: Any, swap: Swap
    ):
        from twin.messages import port_schema
        from twin.recorder import Recorder

        if Path(out_path).resolve() == recording.path.resolve():
            raise CounterfactualError(f"--out {out_path}: expected another file than the recording")
        metadata = dict(recording.metadata.get(RUN_METADATA, {}))
        self.recorder = Recorder(out_path, metadata=metadata)
        self.channels: dict[str, int] = {}
        for topic, schema_name, encoding, data, message_encoding in _schemas(recording).values():
            self.channels[topic] = self.recorder.add_channel(
                topic, schema_name, data, message_encoding, schema_encoding=encoding
            )
        self.ports = {p.name: p for p in interface.outputs}
        self.swapped = {
            p.name: self.recorder.add_channel(
                f"{SWAP_PREFIX}{component}/{p.name}", f"twin.{p.msg_type}", port_schema(p)
            )
            for p in interface.outputs
        }
        self.recorder.add_metadata(
            SWAP_METADATA,
            {
                "mode": "re-estimation",
                "target": swap.target,
                "component": swap.component,
                "class": swap.class_path,
                "parameters": repr(dict(swap.params)),
                "source_recording": str(recording.path),
            },
        )
        result = recording.metadata.get(RESULT_METADATA)
        if result:
            self.recorder.add_metadata(RESULT_METADATA, result)

    def copy(self, topic: str, log_time: int, payload: bytes) -> None:
        self.recorder.write(self.channels[topic], log_time, payload)

    def write_step(self, t_ns: int, held: Mapping[str, np.ndarray]) -> None:
        for name, value in held.items():
            self.recorder.write(
                self.swapped[name], t_ns, encode_value(self.ports[name], t_ns, value)
            )

    def close(self) -> None:
        self.recorder.close()


def _schemas(recording: Recording) -> dict[int, tuple[str, str, str, bytes, str]]:
    """``channel id -> (topic, schema name, schema encoding, schema bytes, message encoding)``."""
    from mcap.reader import make_reader

    with recording.path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None:
        raise CounterfactualError(f"{recording.path}: expected a finished recording")
    out = {}
    for channel_id, channel in sorted(summary.channels.items()):
        schema = summary.schemas.get(channel.schema_id)
        out[channel_id] = (
            channel.topic,
            schema.name if schema else "",
            schema.encoding if schema else "",
            schema.data if schema else b"",
            channel.message_encoding,
        )
    return out


def format_reestimate(result: ReestimateResult) -> str:
    """The human summary: the swap, then per output how far the new values are from the old."""
    swap = result.swap
    kind = "same class and parameters as recorded" if swap.same_as_recorded else "counterfactual"
    lines = [
        f"swap       {swap.component}: {swap.class_path} ({kind})",
        f"steps      {result.steps} (open loop on the recorded inputs)",
    ]
    for d in result.differences:
        line = f"{d.topic:<28} {d.identical}/{d.samples} identical"
        if d.position_difference_mm is not None and d.angle_difference_deg is not None:
            line += (
                f", position diff mean {d.position_difference_mm[0]:.4g} / max "
                f"{d.position_difference_mm[1]:.4g} mm, angle diff mean "
                f"{d.angle_difference_deg[0]:.4g} / max {d.angle_difference_deg[1]:.4g} deg"
            )
        elif d.max_abs_difference:
            worst = max(d.max_abs_difference, key=lambda k: d.max_abs_difference[k])
            line += f", max |diff| {d.max_abs_difference[worst]:.4g} ({worst})"
        lines.append(line)
    for t in result.truth:
        lines.append(
            f"vs truth   {t.port} against {t.truth_topic}: angular error mean/max recorded "
            f"{t.recorded_angle_deg[0]:.3f}/{t.recorded_angle_deg[1]:.3f} deg, swapped "
            f"{t.swapped_angle_deg[0]:.3f}/{t.swapped_angle_deg[1]:.3f} deg; position error "
            f"mean recorded {t.recorded_position_mm[0]:.4f} mm, swapped "
            f"{t.swapped_position_mm[0]:.4f} mm"
        )
    if result.out_path is not None:
        lines.append(f"recording  {result.out_path}")
    return "\n".join(lines)


def swapped_scenario_text(recording: Recording, swaps: Iterable[Swap]) -> str:
    """The recorded scenario text with each swap's class and parameters written in."""
    run = recording.metadata[RUN_METADATA]
    swaps = list(swaps)
    if all(s.same_as_recorded for s in swaps):
        return run["scenario_text"]
    data = _yaml_data(recording)
    for swap in swaps:
        for section in ("components", "services"):
            block = data.get(section) or {}
            if swap.component in block:
                entry = dict(block[swap.component] or {})
                entry["class"] = swap.class_path
                entry["parameters"] = dict(swap.params)
                block[swap.component] = entry
    header = "# resimulated from {} with {}\n".format(
        recording.path.name, ", ".join(s.text for s in swaps)
    )
    return header + yaml.safe_dump(data, sort_keys=False)


# ---------------------------------------------------------------------------------------------
# Re-simulation (closed loop)


@dataclass(frozen=True)
class ResimulateResult:
    """The recorded run and its re-simulation side by side."""

    swaps: tuple[Swap, ...]
    recorded_path: Path
    out_path: Path
    recorded_result: Mapping[str, str]
    new_result: Mapping[str, str]
    recorded_messages: int
    new_messages: int
    identical: bool
    first_difference: str
    fmu_changes: tuple[str, ...]


def resimulate(
    path: str | Path,
    swaps: Mapping[str, str],
    *,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    out_path: str | Path | None = None,
    services: str | None = None,
    on_progress: Callable[[int, Any], None] | None = None,
) -> ResimulateResult:
    """Run a recording's scenario again, with its seed and overrides, with ``swaps`` applied.

    Parameters
    ----------
    swaps : mapping
        ``{target: name}`` (may be empty: the same run again).
    overrides : mapping
        ``--set`` values: for a swapped target they go to its new class; others apply over the
        recorded overrides.
    out_path : path-like, optional
        The new recording; by default ``<recording stem>.resim.mcap`` beside it.
    services : str, optional
        ``inprocess`` or ``process``; by default as recorded.
    """
    from twin.runner import Runner, RunOptions

    recording = open_recording(path)
    scenario = recorded_scenario(recording)
    resolved = tuple(resolve_swap(recording, scenario, t, n, overrides) for t, n in swaps.items())
    swapped = {s.component for s in resolved} | {s.target for s in resolved}
    final = {k: dict(v) for k, v in recorded_overrides(recording).items() if k not in swapped}
    for name, values in (overrides or {}).items():
        if name not in swapped:
            final.setdefault(name, {}).update(values)
    if all(s.same_as_recorded for s in resolved):
        final = recorded_overrides(recording)
    text = swapped_scenario_text(recording, resolved)
    new_scenario = recorded_scenario(recording, text=text, overrides=final)
    run = recording.metadata[RUN_METADATA]
    out = Path(out_path) if out_path else recording.path.with_suffix(".resim.mcap")
    if out.resolve() == recording.path.resolve():
        raise CounterfactualError(f"--out {out}: expected another file than the recording")
    options = RunOptions(
        seed=new_scenario.seed,
        overrides=final,
        services=services or run.get("services", "inprocess"),
    )
    runner = Runner(new_scenario, options, on_progress)
    runner.mcap_path = out.resolve()
    runner.run()
    new = open_recording(out)
    identical, first, count_old, count_new = compare_messages(recording, new)
    old_run, new_run = recording.metadata[RUN_METADATA], new.metadata.get(RUN_METADATA, {})
    changes = tuple(
        f"{k[len(FMU_SHA256_PREFIX) :]}: recorded {v[:12]}, now {new_run.get(k, 'none')[:12]}"
        for k, v in old_run.items()
        if k.startswith(FMU_SHA256_PREFIX) and new_run.get(k) != v
    )
    return ResimulateResult(
        resolved,
        recording.path,
        out,
        recording.metadata.get(RESULT_METADATA, {}),
        new.metadata.get(RESULT_METADATA, {}),
        count_old,
        count_new,
        identical,
        first,
        changes,
    )


def compare_messages(a: Recording, b: Recording) -> tuple[bool, str, int, int]:
    """Whether two recordings hold the same messages (topic, log time, payload) in the same
    order; the first difference; and both message counts."""
    from itertools import zip_longest

    from twin.replay import iter_messages

    count_a = count_b = 0
    first = ""
    for index, (x, y) in enumerate(zip_longest(iter_messages(a), iter_messages(b))):
        count_a += x is not None
        count_b += y is not None
        if not first and x != y:
            if x is None or y is None:
                first = (
                    f"message {index}: only in {'the new run' if x is None else 'the recording'}"
                )
            else:
                first = (
                    f"message {index}: recorded {x.topic} at {x.log_time_ns} ns, "
                    f"new {y.topic} at {y.log_time_ns} ns"
                    + (" (payload differs)" if x[:2] == y[:2] else "")
                )
    return not first, first, count_a, count_b


def format_resimulate(result: ResimulateResult) -> str:
    """The two runs side by side: result metadata, message counts, whether they are equal."""
    swaps = ", ".join(s.text for s in result.swaps) or "none (same scenario and seed)"
    lines = [f"swap       {swaps}", f"{'':<34} {'recorded':>18} {'re-simulated':>18}"]
    keys = ["status", "reason"] + sorted(
        set(result.recorded_result) | set(result.new_result) - {"status", "reason", "wall_time_s"}
    )
    for key in dict.fromkeys(keys):
        if key == "wall_time_s":
            continue
        old = _short(result.recorded_result.get(key, "-"))
        new = _short(result.new_result.get(key, "-"))
        lines.append(f"{key:<34} {old:>18} {new:>18}")
    lines.append(f"{'messages':<34} {result.recorded_messages:>18} {result.new_messages:>18}")
    lines.append(
        "identical  every message (topic, time, payload) and their order"
        if result.identical
        else f"different  {result.first_difference}"
    )
    for change in result.fmu_changes:
        lines.append(f"FMU changed since the recording: {change}")
    lines.append(f"recording  {result.out_path}")
    return "\n".join(lines)


def _short(value: str) -> str:
    try:
        number = float(value)
    except ValueError:
        return value[:18]
    return f"{number:.6g}"
