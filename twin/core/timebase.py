"""Integer-nanosecond time.

Every instant in the framework is an ``int`` number of nanoseconds; an instant of a periodic
component is ``offset + n * period`` and is never accumulated as a running sum. Float seconds
appear only at the physics boundary (:func:`to_seconds`).
"""

from __future__ import annotations

import re
from fractions import Fraction

NS_PER_S = 1_000_000_000

_UNITS_NS = {
    "ns": 1,
    "us": 1_000,
    "ms": 1_000_000,
    "s": NS_PER_S,
    "min": 60 * NS_PER_S,
}

_DURATION = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*(ns|us|ms|s|min)\s*$")


def parse_duration(text: str | int | float) -> int:
    """Parse ``"25 ms"``, ``"30 s"``, ``"1.5 s"`` into integer nanoseconds.

    Parameters
    ----------
    text : str
        A non-negative number followed by one of ``ns``, ``us``, ``ms``, ``s``, ``min``.

    Returns
    -------
    int
        Nanoseconds, exact: decimal fractions are converted with rational arithmetic.

    Raises
    ------
    ValueError
        If the text is not a number with a unit, or names a fraction of a nanosecond.
    """
    if isinstance(text, bool) or not isinstance(text, str):
        raise ValueError(f"Expected a duration with a unit such as '25 ms', got {text!r}")
    match = _DURATION.match(text)
    if match is None:
        raise ValueError(
            f"Expected a duration with a unit (ns, us, ms, s, min) such as '25 ms', got {text!r}"
        )
    value = Fraction(match.group(1)) * _UNITS_NS[match.group(2)]
    if value.denominator != 1:
        raise ValueError(f"Expected a whole number of nanoseconds, got {text!r}")
    return int(value)


def to_seconds(t_ns: int) -> float:
    """Nanoseconds to float seconds, for the physics boundary only."""
    return t_ns / NS_PER_S


def format_duration(t_ns: int) -> str:
    """Short human form of a duration in nanoseconds (``"25 ms"``, ``"1.5 s"``)."""
    for unit in ("s", "ms", "us"):
        scale = _UNITS_NS[unit]
        if t_ns % scale == 0 or (unit == "s" and abs(t_ns) >= NS_PER_S):
            value = t_ns / scale
            return f"{value:g} {unit}"
    return f"{t_ns} ns"


def instant(offset_ns: int, period_ns: int, n: int) -> int:
    """The n-th instant of a periodic schedule: ``offset + n * period``."""
    return offset_ns + n * period_ns
