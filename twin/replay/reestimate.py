"""Counterfactuals from a recording: another service on the same recorded inputs (open loop), or
the whole run again from its recorded scenario and seed with a service swapped (closed loop).

This module holds the open loop; the closed loop is :mod:`twin.replay.resimulate`, and the
swaps are parsed and resolved by :mod:`twin.replay.swaps`.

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
bit (``twin.core.messages.encode_value`` keeps every float's exact value).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.core.component import ComponentContext, PortSpec, as_port_value, load_class
from twin.core.errors import TwinError
from twin.core.messages import decode_json, decode_value, encode_value, port_schema
from twin.master.scheduler import PHASE_TOPIC
from twin.recording.reader import (
    RESULT_METADATA,
    RUN_METADATA,
    Recording,
    channel_schemas,
    open_recording,
)
from twin.recording.recorder import Recorder
from twin.replay.bus_replay import iter_messages
from twin.replay.swaps import CounterfactualError, Swap, recorded_scenario, resolve_swap
from twin.scenario.calibrated import resolve_calibrated
from twin.scenario.model import ComponentDecl, Scenario

SWAP_METADATA = "twin.swap"
SWAP_PREFIX = "swap/"
"""Topics of the re-estimated outputs: ``swap/<component>/<port>`` beside ``<component>/<port>``."""
POSE_FIELDS = ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw")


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


def _calibrated(swap: Swap, scenario: Scenario, what: str) -> dict[str, Any]:
    """The swap's parameters with calibration references (:mod:`twin.scenario.calibrated`)
    read, relative to the recorded scenario's folder."""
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

    try:
        for topic, log_time, payload in iter_messages(recording):
            if writer is not None:
                writer.copy(topic, log_time, payload)
            if topic == PHASE_TOPIC:
                phase = _phase(payload, recording.path, log_time)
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


def _phase(payload: bytes, path: Path, log_time: int) -> str:
    try:
        return str(decode_json(payload)["phase"])
    except (ValueError, TypeError, KeyError, IndexError):
        raise CounterfactualError(
            f"{path}: {PHASE_TOPIC} at {log_time / 1e9:.3f} s: expected a phase message, got "
            f"{bytes(payload[:60])!r}"
        ) from None


def _as_value(interface: Any, name: str, value: Any, owner: str) -> np.ndarray:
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
        if Path(out_path).resolve() == recording.path.resolve():
            raise CounterfactualError(f"--out {out_path}: expected another file than the recording")
        metadata = dict(recording.metadata.get(RUN_METADATA, {}))
        self.recorder = Recorder(out_path, metadata=metadata)
        self.channels: dict[str, int] = {}
        for topic, schema_name, encoding, data, message_encoding in channel_schemas(
            recording
        ).values():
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
