"""Checkpoints: a run's whole state at an instant, stored in its recording, and resuming from one.

A checkpoint at instant ``T`` is the state after every step at instants up to and including
``T``: the master's (each signal's held history, the phase, the events so far), every
component's (:mod:`twin.state`: its saved state, RNG stream and phase; an FMU's serialized FMU
state), every service host's (its component's, its held outputs and the inputs it keeps), the
Foxglove views', and how many messages the recording held then. Resuming (:class:`Resume`)
rebuilds the run from it and continues with the first instant after ``T``, so that the
continuation records exactly what the original did.

When (:class:`CheckpointPolicy`, the scenario's ``checkpoints:``): at the start of each phase
(the instant the phase began; the default), after given events (``component.event``), every
``N`` s of sim time. A run with hardware or in real time stores none, nor one with an FMU that
cannot save its state; ``twin.checkpoints`` metadata says why.

In the recording each checkpoint is an MCAP attachment ``twin.checkpoint/<n>``: JSON (zstd),
data only (no pickle): numbers, strings, lists, the tagged values of :mod:`twin.state`, an FMU's
state bytes as base64. Reading one back checks it: the attachment's media type and size, the
JSON, the format version, every key and type, that it belongs to this recording's scenario and
components; restoring checks each value again (:class:`twin.state.StateError`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.component import Event
from twin.errors import TwinError
from twin.state import StateError, decode, encode, restore_rng, rng_state

FORMAT = 1
ATTACHMENT_PREFIX = "twin.checkpoint/"
MEDIA_TYPE = "application/vnd.needle-twin.checkpoint+json;compression=zstd"
CHECKPOINTS_METADATA = "twin.checkpoints"
FORK_METADATA = "twin.fork"
MAX_CHECKPOINT_BYTES = 256 << 20
"""Largest checkpoint read back, decompressed (a guard against hostile files)."""


class CheckpointError(TwinError):
    """A checkpoint cannot be taken, read back or resumed from."""


@dataclass(frozen=True)
class CheckpointPolicy:
    """When a run stores checkpoints.

    Parameters
    ----------
    phases : bool
        At the start of every phase after the first (default True).
    events : tuple of str
        After each of these events: ``component.event`` or ``event`` (any source).
    every_ns : int or None
        Every so much sim time, ns.
    at_ns : int or None
        After this one instant (``twin fork`` runs on to its fork instant with it).
    stop_after : str or None
        A label (``"event gate.steer#1"``): the run ends, completed, right after the checkpoint
        of that label is taken (a campaign's shared prefix, ``twin.sweep_fork``).
    """

    phases: bool = True
    events: tuple[str, ...] = ()
    every_ns: int | None = None
    at_ns: int | None = None
    stop_after: str | None = None

    @property
    def enabled(self) -> bool:
        return (
            self.phases or bool(self.events) or self.every_ns is not None or self.at_ns is not None
        )


NO_CHECKPOINTS = CheckpointPolicy(phases=False)


@dataclass(frozen=True)
class Checkpoint:
    """One checkpoint: the state after every step at instants ``<= t_ns``."""

    t_ns: int
    label: str
    messages: int
    data: Mapping[str, Any] = field(repr=False)

    @property
    def components(self) -> Mapping[str, Any]:
        return self.data["components"]

    @property
    def services(self) -> Mapping[str, Any]:
        return self.data["services"]


def scenario_digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --- what one host keeps beside its component ------------------------------------------------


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
    if not isinstance(saved["phase"], str):
        raise CheckpointError(f"{owner}: expected its phase as a string")
    ctx.phase = saved["phase"]


def _default_protocol(component: Any) -> bool:
    from twin.component import Component

    return type(component).restore_state is Component.restore_state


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
        "held": {port: _encode_value(v, owner) for port, v in held.items()},
        "values": {
            port: [[int(stamp), _encode_value(v, owner)] for stamp, v in sorted(kept.items())]
            for port, kept in values.items()
        },
        "initialized": bool(initialized),
    }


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
    held_data, values_data = saved["held"], saved["values"]
    if not isinstance(held_data, Mapping) or not isinstance(values_data, Mapping):
        raise CheckpointError(f"{owner}: expected held outputs and kept inputs as mappings")
    held = {str(port): _decode_value(v, f"{owner}.{port}") for port, v in held_data.items()}
    values: dict[str, dict[int, np.ndarray]] = {}
    for port, kept in values_data.items():
        if not isinstance(kept, list):
            raise CheckpointError(f"{owner}.{port}: expected a list of [stamp, value]")
        values[str(port)] = {}
        for item in kept:
            if not (isinstance(item, list) and len(item) == 2 and _is_stamp(item[0])):
                raise CheckpointError(f"{owner}.{port}: expected [stamp, value], got {item!r:.60}")
            values[str(port)][item[0]] = _decode_value(item[1], f"{owner}.{port}")
    if not isinstance(saved["initialized"], bool):
        raise CheckpointError(f"{owner}: expected 'initialized' to be true or false")
    return held, values, saved["initialized"]


def _is_stamp(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _encode_value(value: np.ndarray, owner: str) -> Any:
    if value.dtype == object:  # a port with string fields
        return {"object": encode(list(value.tolist()), owner)}
    return encode(np.asarray(value), owner)


def _decode_value(data: Any, where: str) -> np.ndarray:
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


# --- the master -------------------------------------------------------------------------------


def save_master(master: Any) -> dict[str, Any]:
    """The master's state between two instants: phase, events, every signal's kept history."""
    from twin.master import LocalNode

    master._fill_all_held()
    signals = {}
    flat = {}
    for node in master.nodes.values():
        for signal in node.outputs.values():
            topic = f"{signal.component}/{signal.port.name}"
            signals[topic] = {
                "stamps": [int(s) for s in signal.stamps],
                "values": [_encode_value(v, topic) for v in signal.values],
            }
        if isinstance(node, LocalNode) and node.flat_stamp is not None:
            flat[node.name] = int(node.flat_stamp)
    events = [
        [e.stamp_ns, e.source, e.name, encode(dict(e.data), "event data")] for e in master.events
    ]
    return {
        "phase_index": int(master.phase_index),
        "events": events,
        "signals": signals,
        "flat_stamps": flat,
    }


def restore_master(master: Any, saved: Any, fresh: frozenset[str]) -> None:
    """Put a :func:`save_master` into a master built for the same scenario (a component in
    ``fresh`` may have other outputs: its signals start empty where the checkpoint has none)."""
    from twin.master import LocalNode

    keys = {"phase_index", "events", "signals", "flat_stamps"}
    if not isinstance(saved, Mapping) or set(saved) != keys:
        raise CheckpointError(f"master: expected a saved master ({', '.join(sorted(keys))})")
    phase_index = saved["phase_index"]
    if not _is_stamp(phase_index) or phase_index >= len(master.scenario.phases):
        raise CheckpointError(f"master: phase index {phase_index!r} out of range")
    signals = saved["signals"]
    if not isinstance(signals, Mapping):
        raise CheckpointError("master: expected the signals as a mapping")
    for node in master.nodes.values():
        for signal in node.outputs.values():
            topic = f"{signal.component}/{signal.port.name}"
            kept = signals.get(topic)
            if kept is None:
                if node.name in fresh:
                    continue
                raise CheckpointError(f"master: the checkpoint has no signal {topic}")
            if not isinstance(kept, Mapping) or set(kept) != {"stamps", "values"}:
                raise CheckpointError(f"master: signal {topic}: expected stamps and values")
            stamps, values = kept["stamps"], kept["values"]
            if not (isinstance(stamps, list) and isinstance(values, list)):
                raise CheckpointError(f"master: signal {topic}: expected lists")
            if len(stamps) != len(values) or not all(_is_stamp(s) for s in stamps):
                raise CheckpointError(f"master: signal {topic}: stamps and values do not match")
            if any(b <= a for a, b in zip(stamps, stamps[1:], strict=False)):
                raise CheckpointError(f"master: signal {topic}: stamps not increasing")
            decoded = [_decode_value(v, topic) for v in values]
            if any(v.shape != (signal.port.size,) for v in decoded):
                raise CheckpointError(
                    f"master: signal {topic}: expected {signal.port.size} values per sample"
                )
            signal.stamps = list(stamps)
            signal.values = decoded
    flat = saved["flat_stamps"]
    if not isinstance(flat, Mapping) or not all(_is_stamp(v) for v in flat.values()):
        raise CheckpointError("master: expected flat stamps as a mapping of stamps")
    for node in master.nodes.values():
        if isinstance(node, LocalNode):
            node.flat_stamp = flat.get(node.name)
            node.held = None
    events = saved["events"]
    if not isinstance(events, list):
        raise CheckpointError("master: expected the events as a list")
    restored = []
    for item in events:
        if not (isinstance(item, list) and len(item) == 4 and _is_stamp(item[0])):
            raise CheckpointError(f"master: malformed event {item!r:.80}")
        if not (isinstance(item[1], str) and isinstance(item[2], str)):
            raise CheckpointError(f"master: malformed event {item!r:.80}")
        try:
            data = decode(item[3], "event data")
        except StateError as exc:
            raise CheckpointError(f"master: {exc}") from None
        if not isinstance(data, dict):
            raise CheckpointError("master: event data must be a mapping")
        restored.append(Event(item[0], item[1], item[2], data))
    master.events = restored
    master.phase_index = phase_index
    for node in master.nodes.values():
        if isinstance(node, LocalNode):
            node.ctx.phase = master.phase


# --- writing and reading ------------------------------------------------------------------------


def to_bytes(checkpoint: Checkpoint) -> bytes:
    import zstandard

    text = json.dumps(dict(checkpoint.data), separators=(",", ":"), allow_nan=False)
    return zstandard.ZstdCompressor(level=3).compress(text.encode("utf-8"))


def write_checkpoint(recorder: Any, index: int, checkpoint: Checkpoint) -> None:
    recorder.add_attachment(
        f"{ATTACHMENT_PREFIX}{index}", MEDIA_TYPE, to_bytes(checkpoint), checkpoint.t_ns
    )


_TOP_KEYS = {
    "format",
    "t_ns",
    "label",
    "messages",
    "scenario_sha256",
    "seed",
    "master",
    "components",
    "services",
    "views",
}


def from_bytes(data: bytes, where: str) -> Checkpoint:
    """Read one checkpoint (its structure checked; values are checked when restored)."""
    import zstandard

    try:
        raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=MAX_CHECKPOINT_BYTES)
    except zstandard.ZstdError as exc:
        raise CheckpointError(f"{where}: not a zstd-compressed checkpoint ({exc})") from None
    if len(raw) > MAX_CHECKPOINT_BYTES:
        raise CheckpointError(f"{where}: larger than {MAX_CHECKPOINT_BYTES >> 20} MiB")
    try:
        content = json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise CheckpointError(f"{where}: not a JSON checkpoint ({exc})") from None
    if not isinstance(content, dict) or set(content) != _TOP_KEYS:
        got = sorted(content) if isinstance(content, dict) else type(content).__name__
        raise CheckpointError(
            f"{where}: expected the keys {', '.join(sorted(_TOP_KEYS))}, got {got}"
        )
    if content["format"] != FORMAT:
        raise CheckpointError(
            f"{where}: checkpoint format {content['format']!r}; this needle-twin reads {FORMAT}"
        )
    for key, kind in (("t_ns", int), ("messages", int), ("seed", int)):
        value = content[key]
        if not isinstance(value, kind) or isinstance(value, bool) or value < 0:
            raise CheckpointError(f"{where}: expected '{key}' to be a non-negative integer")
    for key, kind in (("label", str), ("scenario_sha256", str)):
        if not isinstance(content[key], kind):
            raise CheckpointError(f"{where}: expected '{key}' to be a string")
    for key in ("master", "components", "services"):
        if not isinstance(content[key], dict):
            raise CheckpointError(f"{where}: expected '{key}' to be a mapping")
    return Checkpoint(content["t_ns"], content["label"], content["messages"], content)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def read_checkpoints(path: str | Path) -> list[Checkpoint]:
    """The checkpoints a recording holds, in order of their instants (each checked, see the
    module docstring; a foreign or malformed one raises CheckpointError naming it)."""
    from mcap.reader import make_reader
    from mcap.records import Attachment
    from mcap.stream_reader import StreamReader

    from twin.recording import RUN_METADATA, open_recording

    recording = open_recording(path)
    found: list[tuple[str, str, bytes]] = []
    with recording.path.open("rb") as stream:
        if recording.complete:
            for attachment in make_reader(stream).iter_attachments():
                found.append((attachment.name, attachment.media_type, bytes(attachment.data)))
        else:
            try:
                for record in StreamReader(stream).records:
                    if isinstance(record, Attachment):
                        found.append((record.name, record.media_type, bytes(record.data)))
            except Exception:  # noqa: BLE001 - a torn tail: what was read is kept
                pass
    run = recording.metadata.get(RUN_METADATA, {})
    digest = scenario_digest(run["scenario_text"]) if "scenario_text" in run else None
    out = []
    for name, media_type, data in found:
        if not name.startswith(ATTACHMENT_PREFIX):
            continue
        where = f"{recording.path}: checkpoint {name}"
        if media_type != MEDIA_TYPE:
            raise CheckpointError(f"{where}: expected media type {MEDIA_TYPE}, got {media_type!r}")
        checkpoint = from_bytes(data, where)
        if digest is not None and checkpoint.data["scenario_sha256"] != digest:
            raise CheckpointError(
                f"{where}: it belongs to another scenario (its scenario digest differs from "
                "this recording's)"
            )
        out.append(checkpoint)
    out.sort(key=lambda c: c.t_ns)
    return out


# --- taking them during a run -----------------------------------------------------------------


class Checkpointer:
    """Takes the policy's checkpoints at the end of instants and writes them to the recording.

    The runner builds one when the run can be checkpointed and hands :meth:`after_instant` to
    the master (``Master.after_instant``).
    """

    def __init__(
        self,
        scenario: Any,
        policy: CheckpointPolicy,
        master: Any,
        components: Mapping[str, tuple[Any, Any]],
        bus: Any,
        views: Any,
        recorder: Any,
        start_ns: int = 0,
        first_index: int = 0,
    ):
        self.scenario = scenario
        self.policy = policy
        self.master = master
        self.components = components
        self.bus = bus
        self.views = views
        self.recorder = recorder
        self.written = first_index
        self._phase_index = master.phase_index
        self._events_seen = len(master.events)
        self._event_counts: dict[str, int] = {}
        for event in master.events:
            self._count(event)
        every = policy.every_ns
        self._next_due = None if every is None else (start_ns // every + 1) * every
        self.taken: list[Checkpoint] = []
        self.failed = ""  # why the run stopped taking checkpoints (the run itself goes on)

    def _count(self, event: Event) -> list[str]:
        labels = []
        for key in (f"{event.source}.{event.name}", event.name):
            self._event_counts[key] = self._event_counts.get(key, 0) + 1
            if key in self.policy.events:
                labels.append(f"event {key}#{self._event_counts[key]}")
        return labels

    def after_instant(self, t_ns: int) -> str | None:
        """Take the checkpoint this instant calls for, if any; a stop reason after the policy's
        ``stop_after`` checkpoint."""
        label = None
        if self.master.phase_index != self._phase_index:
            self._phase_index = self.master.phase_index
            if self.policy.phases:
                label = f"phase {self.master.phase}"
        events = self.master.events
        if len(events) != self._events_seen:
            for event in events[self._events_seen :]:
                labels = self._count(event)
                if self.policy.stop_after in labels:
                    label = self.policy.stop_after
                label = label or (labels[0] if labels else None)
            self._events_seen = len(events)
        if self.policy.at_ns == t_ns:
            label = label or f"instant {t_ns} ns"
        if self._next_due is not None and t_ns >= self._next_due:
            every = self.policy.every_ns
            assert every is not None
            label = label or f"time {t_ns / 1e9:g} s"
            self._next_due = (t_ns // every + 1) * every
        if label is not None and not self.failed:
            try:
                self.take(t_ns, label)
            except (TwinError, StateError) as exc:
                # a run never fails for a checkpoint: it goes on without (metadata says why)
                self.failed = f"at {t_ns / 1e9:g} s ({label}): {exc}"
                return None
            if label == self.policy.stop_after:
                return f"checkpoint {label} taken"
        return None

    def capture(self, t_ns: int, label: str) -> Checkpoint:
        """The checkpoint of the run as it is now (between two instants)."""
        components = {
            name: save_component(component, ctx, name)
            for name, (component, ctx) in self.components.items()
        }
        services = {}
        for decl in self.scenario.components:
            if decl.host == "service":
                services[decl.name] = self.bus.save_state(decl.name, timeout_s=30.0)
        data = {
            "format": FORMAT,
            "t_ns": int(t_ns),
            "label": label,
            "messages": self.recorder.message_count if self.recorder is not None else 0,
            "scenario_sha256": scenario_digest(self.scenario.text),
            "seed": int(self.scenario.seed),
            "master": save_master(self.master),
            "components": components,
            "services": services,
            "views": encode(self.views.save_state(), "views") if self.views is not None else None,
        }
        return Checkpoint(int(t_ns), label, data["messages"], data)

    def take(self, t_ns: int, label: str) -> Checkpoint:
        checkpoint = self.capture(t_ns, label)
        if self.recorder is not None:
            write_checkpoint(self.recorder, self.written, checkpoint)
            self.written += 1
        self.taken.append(checkpoint)
        return checkpoint

    def metadata(self) -> dict[str, str]:
        labels = [f"{c.t_ns}:{c.label}" for c in self.taken]
        out = {"count": str(self.written), "taken": "; ".join(labels)}
        if self.failed:
            out["failed"] = self.failed
        return out


def start_checkpoints(
    scenario: Any,
    policy: CheckpointPolicy | None,
    master: Any,
    components: Mapping[str, tuple[Any, Any]],
    bus: Any,
    views: Any,
    recorder: Any,
    start_ns: int,
) -> tuple[Checkpointer | None, str]:
    """The runner's checkpointer, hooked to the master's ``after_instant``; None and why when
    the run takes none (``checkpoints: false``, hardware, an FMU without state)."""
    policy = policy if policy is not None else CheckpointPolicy()
    if not policy.enabled:
        return None, "checkpoints: false"
    why = why_not_checkpointed(scenario, components)
    if why:
        return None, why
    checkpointer = Checkpointer(
        scenario, policy, master, components, bus, views, recorder, start_ns
    )
    master.after_instant = checkpointer.after_instant
    return checkpointer, ""


def index_metadata(checkpointer: Checkpointer | None, note: str) -> dict[str, str]:
    """The ``twin.checkpoints`` record: how many, their instants and labels, or why none."""
    index = checkpointer.metadata() if checkpointer is not None else {"count": "0"}
    if note:
        index["disabled"] = note
    return index


def write_restore_file(
    folder: Path, name: str, restore: Mapping[str, tuple[Any, frozenset[str]]]
) -> str:
    """The file a service host of a resumed run starts from (``ServiceSpec.restore_path``);
    "" for a service not restored."""
    if name not in restore:
        return ""
    saved, keep = restore[name]
    path = folder / f"{name}.restore.json"
    path.write_text(json.dumps({"host": saved, "keep": sorted(keep)}), encoding="utf-8")
    return str(path)


def why_not_checkpointed(scenario: Any, components: Mapping[str, tuple[Any, Any]]) -> str:
    """Why a run cannot store checkpoints ("" when it can)."""
    if scenario.realtime is not None:
        return "the run is in real time"
    for decl in scenario.components:
        if decl.origin.origin in ("hardware", "remote"):
            return f"{decl.name} is {decl.origin.origin}"
    for name, (component, _) in components.items():
        if getattr(component, "can_save_state", True) is False:
            return f"{name}'s FMU does not declare canGetAndSetFMUstate and canSerializeFMUstate"
        if not callable(getattr(component, "save_state", None)):
            return f"{name} ({type(component).__name__}) cannot save its state"
    return ""


def _last_instant(decl: Any, t_ns: int) -> int | None:
    if decl.offset_ns > t_ns:
        return None
    return decl.offset_ns + (t_ns - decl.offset_ns) // decl.period_ns * decl.period_ns


def _hold(signal: Any, stamp: int, value: np.ndarray) -> None:
    """Make ``value`` the signal's value at ``stamp`` (its newest, as the step that published
    it was the last before the fork)."""
    if signal.stamps and signal.stamps[-1] == stamp:
        signal.values[-1] = value
    elif not signal.stamps or signal.stamps[-1] < stamp:
        signal.stamps.append(stamp)
        signal.values.append(value)


def check_policy(raw: Any, components: set[str], problem: Any) -> CheckpointPolicy:
    """The scenario's ``checkpoints:`` (``false``, or ``{phases, events, every}``), checked;
    problems reported through ``problem(message, *yaml_path)``."""
    from twin.timebase import parse_duration

    if raw is None:
        return CheckpointPolicy()
    if raw is False:
        return NO_CHECKPOINTS
    if not isinstance(raw, dict):
        problem(
            "checkpoints: expected false or a mapping such as {phases: true, events: "
            "[gate.steer], every: 5 s}",
            "checkpoints",
        )
        return CheckpointPolicy()
    for key in raw:
        if key not in ("phases", "events", "every"):
            problem(
                f"checkpoints: unknown key '{key}' (expected: phases, events, every)",
                "checkpoints",
                key,
            )
    phases = raw.get("phases", True)
    if not isinstance(phases, bool):
        problem("checkpoints.phases: expected true or false", "checkpoints", "phases")
        phases = True
    events = raw.get("events", []) or []
    if not isinstance(events, list) or not all(isinstance(e, str) and e for e in events):
        problem("checkpoints.events: expected a list of component.event names", "checkpoints")
        events = []
    for name in events:
        source, dot, _ = name.partition(".")
        if dot and source not in components:
            problem(f"checkpoints.events: unknown component '{source}' in {name!r}", "checkpoints")
    every_ns = None
    if "every" in raw:
        try:
            every_ns = parse_duration(raw["every"])
            if every_ns <= 0:
                raise ValueError("expected a positive duration")
        except ValueError as exc:
            problem(f"checkpoints.every: {exc}", "checkpoints", "every")
            every_ns = None
    return CheckpointPolicy(phases, tuple(events), every_ns)


@dataclass(frozen=True)
class Resume:
    """How a run starts from a checkpoint instead of from its initial state.

    Parameters
    ----------
    checkpoint : Checkpoint
        The state to start from; the run continues with the first instant after its ``t_ns``.
    parent : Path or None
        The recording the checkpoint came from: its channels and its first
        ``checkpoint.messages`` messages open the new recording, so the new run's file is a whole
        run. None: the new recording holds only what comes after.
    fresh : frozenset of str
        Components started anew at that instant (swapped in): built, initialized, not restored.
    keep : mapping of str to frozenset of str
        Per component, attributes it keeps as built (parameters changed with ``--set``).
    metadata : mapping of str to str
        Written as the new recording's ``twin.fork`` metadata.
    """

    checkpoint: Checkpoint
    parent: Path | None = None
    fresh: frozenset[str] = frozenset()
    keep: Mapping[str, frozenset[str]] = field(default_factory=dict)
    metadata: Mapping[str, str] = field(default_factory=dict)

    @property
    def start_ns(self) -> int:
        return self.checkpoint.t_ns + 1

    def steps_before(self, scenario: Any) -> int:
        """The steps the original run took up to the checkpoint (every component at every one
        of its instants up to ``t_ns``), for the resumed run's step count."""
        t = self.checkpoint.t_ns
        return sum(
            (t - d.offset_ns) // d.period_ns + 1 for d in scenario.components if d.offset_ns <= t
        )

    def check(self, scenario: Any) -> None:
        """CheckpointError unless the checkpoint holds every component this run restores."""
        names = {d.name for d in scenario.components}
        saved = set(self.checkpoint.components) | set(self.checkpoint.services)
        missing = sorted(names - saved - self.fresh)
        extra = sorted(saved - names)
        if missing or extra:
            raise CheckpointError(
                f"the checkpoint ({self.checkpoint.label}) does not fit this scenario: "
                f"missing {', '.join(missing) or 'none'}; unknown {', '.join(extra) or 'none'}"
            )
        if self.checkpoint.t_ns >= scenario.duration_ns:
            raise CheckpointError(
                f"the checkpoint at {self.checkpoint.t_ns / 1e9:g} s lies past the scenario's "
                f"duration {scenario.duration_ns / 1e9:g} s"
            )

    def services_restore(self) -> dict[str, tuple[Any, frozenset[str]]]:
        """Per service to restore: its saved host and the attributes it keeps."""
        return {
            name: (saved, self.keep.get(name, frozenset()))
            for name, saved in self.checkpoint.services.items()
            if name not in self.fresh
        }

    def copy_prefix(self, recorder: Any) -> None:
        """Open ``recorder`` with the parent's channels and its first messages."""
        if self.parent is None:
            return
        from twin.counterfactual import _schemas
        from twin.recording import open_recording
        from twin.replay import iter_messages

        recording = open_recording(self.parent)
        channels = {}
        for topic, schema_name, encoding, data, message_encoding in _schemas(recording).values():
            channels[topic] = recorder.add_channel(
                topic, schema_name, data, message_encoding, schema_encoding=encoding
            )
        count = self.checkpoint.messages
        copied = 0
        if count:
            for topic, log_time, payload in iter_messages(recording):
                recorder.write(channels[topic], log_time, payload)
                copied += 1
                if copied == count:
                    break
        if copied != count:
            raise CheckpointError(
                f"{self.parent}: the checkpoint follows message {count}, the recording holds "
                f"{copied}"
            )

    def apply(
        self, master: Any, components: Mapping[str, tuple[Any, Any]], views: Any, bus: Any = None
    ) -> int:
        """Restore the master, the in-master components and the views; return the instant to
        run from. Restored components are initialized first (an FMU is instantiated and
        initialized, then set to its saved state); their events from that are dropped. A fresh
        (swapped-in) component takes over: see :meth:`take_over`."""
        saved_components = self.checkpoint.components
        for name in master.scenario.order:
            if name not in components:
                continue
            component, ctx = components[name]
            if name in self.fresh:
                continue
            interface = master.nodes[name].decl.interface
            component.set_initial_inputs({p.name: p.initial_value() for p in interface.inputs})
            component.initialize(0)
            ctx.drain_events()
            restore_component(
                component, ctx, saved_components[name], name, self.keep.get(name, frozenset())
            )
        restore_master(master, self.checkpoint.data["master"], self.fresh)
        for name in master.scenario.order:
            if name in self.fresh:
                self.take_over(master, name, components.get(name), bus)
        saved_views = self.checkpoint.data.get("views")
        if views is not None and saved_views is not None:
            try:
                views.restore_state(decode(saved_views, "views"))
            except (StateError, ValueError, KeyError, TypeError) as exc:
                raise CheckpointError(f"views: cannot restore them: {exc}") from None
        return self.start_ns

    def take_over(self, master: Any, name: str, local: Any, bus: Any) -> None:
        """A swapped-in component takes its place as if it had been there: initialized and
        stepped once at its last instant at or before the fork, on the inputs it would have read
        then, its outputs replacing the recorded component's held ones (not recorded: up to the
        fork the recording is the parent's). So a component that was stateless or idle until
        the fork (a controller its gate had not enabled) continues as a run that had it from the
        start; its events of that step are dropped."""
        from twin.component import as_port_value

        node = master.nodes[name]
        t_last = _last_instant(node.decl, self.checkpoint.t_ns)
        if t_last is None:
            if local is not None:
                component, ctx = local
                component.initialize(self.start_ns)
                ctx.drain_events()
            return
        if local is not None:
            component, ctx = local
            inputs = {p.name: p.initial_value() for p in node.decl.interface.inputs}
            for binding in node.bindings:
                inputs[binding.port] = binding.signal.at(t_last - binding.delay_ns)[1]
            component.set_initial_inputs(inputs)
            started = component.initialize(t_last) or {}
            ctx.phase = master.phase
            outputs = {**started, **(component.step(t_last, inputs) or {})}
            ctx.drain_events()
        else:
            # a fresh service host has none of the values published before the fork: hand it
            # what the master keeps of each input (what its next ticks may still ask for)
            expect = {}
            for binding in node.bindings:
                signal = binding.signal
                for kept_stamp, kept in zip(signal.stamps, signal.values, strict=True):
                    bus.publish(signal.component, signal.port, kept_stamp, kept)
                expect[binding.port] = signal.at(t_last - binding.delay_ns)[0]
            bus.tick(name, t_last, master.phase, expect)
            outputs, _ = bus.wait(name, t_last, 60.0)
        stamp = t_last + node.stamp_offset_ns
        for port_name, value in outputs.items():
            signal = node.outputs.get(port_name)
            if signal is not None:
                _hold(signal, stamp, as_port_value(signal.port, value, name))
