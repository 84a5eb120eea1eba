"""Caps on what a scenario or campaign file may ask for, so that no input runs away.

A file over a cap is refused at validation with one line naming the cap; the caps are listed in
docs/limits.md. They are generous for any real scenario (the shipped ones are a few kB, a few
hundred YAML nodes, under ten levels deep, tens of seconds long) and small enough that checking
a hostile file takes well under a second and a few MB.
"""

from __future__ import annotations

MAX_FILE_BYTES = 1_000_000
"""Largest scenario, campaign or bus-config file read (1 MB)."""

MAX_YAML_NODES = 100_000
"""Most YAML nodes a file may expand to, each use of an alias counted again (alias bombs)."""

MAX_YAML_DEPTH = 64
"""Deepest nesting of mappings and lists in a file."""

MAX_RUNS = 100_000
"""Most runs a campaign may expand to (grid points x random draws x seeds)."""

MAX_DRAWS = 10_000
"""Most random draws a campaign may ask for (each draw is checked against the scenario)."""

NS_PER_S = 1_000_000_000

MAX_DURATION_NS = 7 * 24 * 3600 * NS_PER_S
"""Longest scenario duration, bus deadline or connection delay (7 days)."""

MIN_PERIOD_NS = 1_000
"""Shortest period of a component (1 us): below it a run would take hours per second."""


def describe_ns(t_ns: int) -> str:
    """A duration for an error message, also for an integer too large for a float."""
    try:
        seconds = t_ns / NS_PER_S
    except OverflowError:
        return f"about 1e{len(str(abs(t_ns))) - 10} s"
    if abs(seconds) >= 1e6:
        return f"{seconds:.3g} s"
    if t_ns % NS_PER_S == 0:
        return f"{t_ns // NS_PER_S} s"
    if t_ns >= NS_PER_S:
        return f"{seconds:g} s"
    if t_ns % 1_000_000 == 0:
        return f"{t_ns // 1_000_000} ms"
    if t_ns % 1_000 == 0:
        return f"{t_ns // 1_000} us"
    return f"{t_ns} ns"
