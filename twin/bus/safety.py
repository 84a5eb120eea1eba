"""Safety at the edges of the twin: what comes in is checked, what goes out is limited.

- :class:`MessageGuard`: every message that arrives from the bus is checked against its schema
  before anyone uses it. Malformed JSON, a wrong or missing field, an extra field, a non-number,
  a boolean posing as a number, NaN or infinity, a negative or non-integer stamp, an oversized
  payload: the message is dropped (never forwarded) and counted by key and by reason.
- :class:`CommandLimits`: position setpoints for an actuator, limited before they leave: each
  field stays in its travel range and moves at most its speed limit per second from the last
  setpoint sent. A setpoint that had to be limited is counted; a non-finite one is replaced by
  the last safe setpoint (hold) and counted.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

MAX_PAYLOAD_BYTES = 65_536
_decoder = msgspec.json.Decoder()


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class MessageGuard:
    """Checks incoming messages; ``rejected`` counts drops by key, ``reasons`` by reason."""

    def __init__(self) -> None:
        self.rejected: Counter[str] = Counter()
        self.reasons: Counter[str] = Counter()
        self.accepted = 0

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())

    def reject(self, key: str, reason: str) -> None:
        self.rejected[key] += 1
        self.reasons[reason] += 1

    def decode(self, key: str, payload: bytes) -> dict[str, Any] | None:
        """The JSON object in ``payload``, or None (counted) when it is not one."""
        if len(payload) > MAX_PAYLOAD_BYTES:
            self.reject(key, "oversized")
            return None
        try:
            message = _decoder.decode(payload)
        except (msgspec.DecodeError, UnicodeDecodeError):
            self.reject(key, "malformed")
            return None
        if not isinstance(message, dict):
            self.reject(key, "not an object")
            return None
        return message

    def value(
        self, key: str, fields: Sequence[str], payload: bytes
    ) -> tuple[int, np.ndarray] | None:
        """A port value ``{"stamp_ns": int >= 0, <field>: finite number, ...}`` with exactly
        those keys, as ``(stamp_ns, values)``; None (counted) otherwise."""
        message = self.decode(key, payload)
        if message is None:
            return None
        expected = {"stamp_ns", *fields}
        if set(message) != expected:
            self.reject(key, "out of schema")
            return None
        stamp = message["stamp_ns"]
        if not isinstance(stamp, int) or isinstance(stamp, bool) or stamp < 0:
            self.reject(key, "bad stamp")
            return None
        values = [message[f] for f in fields]
        if not all(_is_number(v) for v in values):
            self.reject(key, "out of schema")
            return None
        array = np.array(values, dtype=float)
        if not np.all(np.isfinite(array)):
            self.reject(key, "not finite")
            return None
        self.accepted += 1
        return stamp, array

    def record(
        self, key: str, payload: bytes, schema: Mapping[str, type | tuple[type, ...]]
    ) -> dict[str, Any] | None:
        """A JSON object with exactly the keys of ``schema``, each of its type (numbers finite,
        booleans never taken for numbers); None (counted) otherwise."""
        message = self.decode(key, payload)
        if message is None:
            return None
        if set(message) != set(schema):
            self.reject(key, "out of schema")
            return None
        for name, kind in schema.items():
            value = message[name]
            if kind in (int, float, (int, float)):
                if not _is_number(value) or (kind is int and not isinstance(value, int)):
                    self.reject(key, "out of schema")
                    return None
                if not math.isfinite(value):
                    self.reject(key, "not finite")
                    return None
            elif not isinstance(value, kind):
                self.reject(key, "out of schema")
                return None
        self.accepted += 1
        return message

    def metrics(self, prefix: str = "") -> dict[str, float]:
        """``rejected_messages`` and a count per reason; empty when nothing was rejected."""
        if not self.total_rejected:
            return {}
        out = {f"{prefix}rejected_messages": float(self.total_rejected)}
        for reason, count in sorted(self.reasons.items()):
            out[f"{prefix}rejected.{reason.replace(' ', '_')}"] = float(count)
        return out


@dataclass(frozen=True)
class AxisLimit:
    """Travel range (``low``, ``high``) and speed limit (units per second) of one setpoint."""

    low: float = -math.inf
    high: float = math.inf
    max_speed_per_s: float = math.inf


class CommandLimits:
    """Limits cumulative position setpoints before they reach an actuator.

    Parameters
    ----------
    limits : mapping
        ``field -> AxisLimit``.
    start : mapping
        The position each field starts at (the actuator's, before the first setpoint).
    """

    def __init__(self, limits: Mapping[str, AxisLimit], start: Mapping[str, float]):
        self.limits = dict(limits)
        self.last = {name: float(start.get(name, 0.0)) for name in self.limits}
        self.limited = 0
        self.non_finite = 0

    def apply(self, values: Mapping[str, float], dt_s: float) -> dict[str, float]:
        """The setpoints to send after ``dt_s`` seconds, each within its range and speed."""
        out: dict[str, float] = {}
        for name, limit in self.limits.items():
            wanted = float(values[name])
            last = self.last[name]
            if not math.isfinite(wanted):
                self.non_finite += 1
                out[name] = last
                continue
            step = limit.max_speed_per_s * dt_s
            safe = min(max(wanted, last - step), last + step)
            safe = min(max(safe, limit.low), limit.high)
            if safe != wanted:
                self.limited += 1
            out[name] = safe
        self.last = dict(out)
        return out
