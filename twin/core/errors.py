"""One error hierarchy for the whole framework.

Every error the framework raises on purpose subclasses :class:`TwinError`, so the CLI can print
it without a traceback and exit 1.
"""

from __future__ import annotations

from dataclasses import dataclass


class TwinError(Exception):
    """Base of every error that needle-twin raises on purpose."""


@dataclass(frozen=True)
class Problem:
    """One validation finding, located by file line and/or ``component.port``."""

    message: str
    line: int | None = None
    where: str | None = None

    def render(self) -> str:
        prefix = f"line {self.line}: " if self.line is not None else ""
        where = f"'{self.where}': " if self.where else ""
        return f"{prefix}{where}{self.message}"


class ScenarioError(TwinError):
    """A scenario file has one or more problems; all of them are collected before raising."""

    def __init__(self, source: str, problems: list[Problem]):
        self.source = source
        self.problems = list(problems)
        n = len(self.problems)
        lines = [f"{source} has {n} problem{'s' if n != 1 else ''}:"]
        lines += [f"- {p.render()}" for p in self.problems]
        super().__init__("\n".join(lines))


class PortError(TwinError):
    """A value offered to or taken from a port does not fit the port's declaration."""


class FmuError(TwinError):
    """An FMU failed to build, load, validate or step."""


class BusError(TwinError):
    """The zenoh bus failed: a session, a deadline, a lost service."""


class RunAborted(TwinError):
    """A run stopped before completion; ``reason`` says why in one line."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(reason)
