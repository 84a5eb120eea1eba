"""A validated scenario as data: its components, connections, phases and settings.

Made by :func:`twin.scenario.load.load_scenario`; read by the master, the runner and the tools.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.bus.security import BusSecurity
from twin.core.component import Interface
from twin.core.truth import Firewall
from twin.hardware.realtime import RealtimeSpec
from twin.hardware.sources import SourceSpec
from twin.scenario.calibrated import CalibrationFile


@dataclass(frozen=True)
class ComponentDecl:
    """One component or service as the scenario declares it, resolved and checked."""

    name: str
    host: str  # "master" (stepped in the master's process) or "service" (behind the bus)
    kind: str  # "class" or "fmu"
    source: str  # "package.module:Class" or the absolute path of the .fmu
    period_ns: int
    offset_ns: int
    params: Mapping[str, Any]
    interface: Interface
    # Where its samples come from (twin.hardware.sources): fmu, class, remote, hardware or replay.
    origin: SourceSpec = field(default_factory=lambda: SourceSpec("class"))
    # Its role in the truth firewall and which outputs are truth (twin.core.truth).
    firewall: Firewall = field(default_factory=Firewall)


@dataclass(frozen=True)
class Connection:
    """``src.port -> dst.port`` with an optional delay (ns); ``oracle``: it gives a decision
    the truth on purpose (an ablation, :mod:`twin.core.truth`)."""

    src: str
    src_port: str
    dst: str
    dst_port: str
    delay_ns: int = 0
    line: int | None = None
    oracle: bool = False

    @property
    def text(self) -> str:
        return f"{self.src}.{self.src_port} -> {self.dst}.{self.dst_port}"


@dataclass(frozen=True)
class SignalCondition:
    """``component.port <op> threshold`` on the first field of a port's latest value."""

    component: str
    port: str
    op: str
    threshold: float

    @property
    def text(self) -> str:
        return f"{self.component}.{self.port} {self.op} {self.threshold:g}"

    def holds(self, value: float) -> bool:
        return bool(_OPS[self.op](value, self.threshold))


_OPS = {
    ">=": lambda a, b: a >= b,
    "<=": lambda a, b: a <= b,
    ">": lambda a, b: a > b,
    "<": lambda a, b: a < b,
    "==": lambda a, b: a == b,
}


@dataclass(frozen=True)
class PhaseDecl:
    """A named phase that lasts until a ``component.event`` is raised, or until a signal
    condition such as ``transmission.homed >= 1`` holds (or the run ends)."""

    name: str
    until: tuple[str, str] | None = None
    until_signal: SignalCondition | None = None
    oracle: bool = False


@dataclass(frozen=True)
class Scenario:
    """A validated scenario, ready for the runner."""

    path: Path
    text: str
    name: str
    description: str
    duration_ns: int
    seed: int
    components: tuple[ComponentDecl, ...]
    connections: tuple[Connection, ...]
    phases: tuple[PhaseDecl, ...]
    record_path: str
    deadline_ns: int
    order: tuple[str, ...] = field(default=())
    realtime: RealtimeSpec | None = None
    bus_security: BusSecurity | None = None
    checkpoints: Any = None  # twin.scenario.checkpoints.CheckpointPolicy (None: the default)
    oracle_connections: tuple[str, ...] = ()
    """Connections (and phases) marked ``oracle: true``: the truth they give a decision."""
    truth_timed_phases: tuple[str, ...] = ()
    """Phases before the last that end on the truth (an experiment's protocol, allowed)."""
    calibrations: tuple[CalibrationFile, ...] = ()
    """The calibration files its parameters were read from (:mod:`twin.scenario.calibrated`)."""

    def component(self, name: str) -> ComponentDecl:
        return next(c for c in self.components if c.name == name)
