"""The master's part of a checkpoint: each signal's held history, the phase, the events so
far (:mod:`twin.runner.checkpoints`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from twin.core.component import Event
from twin.core.state import (
    CheckpointError,
    StateError,
    decode,
    decode_port_value,
    encode,
    encode_port_value,
    is_stamp,
)
from twin.master.scheduler import LocalNode


def save_master(master: Any) -> dict[str, Any]:
    """The master's state between two instants: phase, events, every signal's kept history."""
    master._fill_all_held()
    signals = {}
    flat = {}
    for node in master.nodes.values():
        for signal in node.outputs.values():
            topic = f"{signal.component}/{signal.port.name}"
            signals[topic] = {
                "stamps": [int(s) for s in signal.stamps],
                "values": [encode_port_value(v, topic) for v in signal.values],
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
    keys = {"phase_index", "events", "signals", "flat_stamps"}
    if not isinstance(saved, Mapping) or set(saved) != keys:
        raise CheckpointError(f"master: expected a saved master ({', '.join(sorted(keys))})")
    phase_index = saved["phase_index"]
    if not is_stamp(phase_index) or phase_index >= len(master.scenario.phases):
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
            if len(stamps) != len(values) or not all(is_stamp(s) for s in stamps):
                raise CheckpointError(f"master: signal {topic}: stamps and values do not match")
            if any(b <= a for a, b in zip(stamps, stamps[1:], strict=False)):
                raise CheckpointError(f"master: signal {topic}: stamps not increasing")
            decoded = [decode_port_value(v, topic) for v in values]
            if any(v.shape != (signal.port.size,) for v in decoded):
                raise CheckpointError(
                    f"master: signal {topic}: expected {signal.port.size} values per sample"
                )
            signal.stamps = list(stamps)
            signal.values = decoded
    flat = saved["flat_stamps"]
    if not isinstance(flat, Mapping) or not all(is_stamp(v) for v in flat.values()):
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
        if not (isinstance(item, list) and len(item) == 4 and is_stamp(item[0])):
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
