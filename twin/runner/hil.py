"""The runner's side of non-simulated sources: hardware adapters, their emulators, replays.

:class:`HilSession` builds the component of each ``hardware`` and ``replay`` source, starts the
emulator processes (``hardware: {emulate: true}``), connects the adapters, feeds the emulators
the truth over the side channel (:mod:`twin.hardware.emulation`), makes the real-time pacer, holds
every device when a run aborts, and describes each component's source for the recording.
"""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Mapping
from typing import Any

import numpy as np

from twin.core.component import Component, ComponentContext, Interface
from twin.core.errors import TwinError
from twin.hardware.emulation import EmulatorSpec, read_ready, spawn_emulator
from twin.hardware.realtime import Pacer, apply_priority
from twin.hardware.sources import HardwareAdapter, ReplaySource, adapter_class
from twin.scenario.model import ComponentDecl, Scenario


class TruthTap(Component):
    """Wraps an emulated device's adapter: each step first publishes the adapter's inputs (the
    truth the real device would sense) on the side channel, then steps the adapter."""

    def __init__(self, adapter: HardwareAdapter, interface: Interface, bus: Any):
        self.adapter = adapter
        self.truth = set(adapter.TRUTH_INPUTS)
        self.name = adapter.name
        self.period_ns = adapter.period_ns
        self.params = adapter.params
        self.ctx = adapter.ctx
        self.bus = bus
        self.ports = {p.name: p for p in interface.inputs}

    def _publish(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> None:
        for name, value in inputs.items():
            port = self.ports.get(name)
            if port is not None and name in self.truth:
                self.bus.publish(f"{self.name}/@truth", port, t_ns, value)

    def set_initial_inputs(self, inputs: Mapping[str, np.ndarray]) -> None:
        self._publish(0, inputs)
        self.adapter.set_initial_inputs(inputs)

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        return self.adapter.initialize(start_ns)

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Any]:
        self._publish(t_ns, inputs)
        return self.adapter.step(t_ns, inputs)

    def metrics(self) -> dict[str, float]:
        return self.adapter.metrics()

    def terminate(self) -> None:
        self.adapter.terminate()


class HilSession:
    """Hardware, emulators and replays of one run (see the module docstring)."""

    def __init__(self, scenario: Scenario, run_id: str):
        self.scenario = scenario
        self.run_id = run_id
        self.adapters: dict[str, HardwareAdapter] = {}
        self.emulators: dict[str, subprocess.Popen[bytes]] = {}
        self.emulator_pids: dict[str, int] = {}
        self.pacer: Pacer | None = None
        self.held = False
        self.priority_applied: bool | None = None

    def prepare(self) -> None:
        """Before any session or process starts: the real-time scheduling priority, if asked."""
        spec = self.scenario.realtime
        if spec is not None and spec.priority > 0:
            self.priority_applied = apply_priority(spec.priority)

    @property
    def needs_bus(self) -> bool:
        return any(d.origin.emulate for d in self.scenario.components)

    @staticmethod
    def hosts(decl: ComponentDecl) -> bool:
        return decl.origin.origin in ("hardware", "replay")

    def instantiate(self, decl: ComponentDecl, seed: int) -> tuple[Any, ComponentContext]:
        ctx = ComponentContext(decl.name, seed)
        if decl.origin.origin == "replay":
            replay = ReplaySource(
                decl.name, decl.period_ns, decl.interface, decl.origin, ctx, decl.offset_ns
            )
            return replay, ctx
        cls = adapter_class(decl.origin.adapter)
        adapter = cls(decl.name, decl.period_ns, decl.params, ctx)
        self.adapters[decl.name] = adapter
        return adapter, ctx

    def start(self, bus: Any, components: dict[str, tuple[Any, ComponentContext]]) -> None:
        """Start the emulators, connect every adapter (wrapping emulated ones in a truth tap)."""
        for decl in self.scenario.components:
            if decl.origin.origin != "hardware":
                continue
            adapter = self.adapters[decl.name]
            settings = dict(decl.origin.settings)
            if bus is not None:
                settings.update(run_id=self.run_id, bus_endpoint=bus.endpoint)
                if bus.security is not None:
                    settings["bus_security"] = bus.security.to_mapping()
            if decl.origin.emulate:
                settings.update(self._start_emulator(decl, adapter, bus))
                components[decl.name] = (TruthTap(adapter, decl.interface, bus), adapter.ctx)
            try:
                adapter.connect(settings)
            except TwinError as exc:
                raise TwinError(
                    f"{decl.name}: cannot connect to {adapter.device()}: {exc}"
                ) from exc

    def _start_emulator(self, decl: ComponentDecl, adapter: HardwareAdapter, bus: Any) -> dict:
        assert adapter.EMULATOR is not None and bus is not None
        spec = EmulatorSpec(
            emulator=adapter.EMULATOR,
            run_id=self.run_id,
            endpoint=bus.endpoint,
            component=decl.name,
            params=dict(decl.params),
            period_ns=decl.period_ns,
            seed=self.scenario.seed,
            truth_ports={
                p.name: list(p.fields)
                for p in decl.interface.inputs
                if p.name in adapter.TRUTH_INPUTS
            },
            settings={"simulated": decl.source, **decl.origin.settings},
            security=bus.security.to_mapping() if bus.security is not None else {},
        )
        process = spawn_emulator(spec)
        self.emulators[decl.name] = process
        self.emulator_pids[decl.name] = process.pid
        return read_ready(process, decl.name, timeout_s=20.0)

    def make_pacer(self, sink: Any) -> Pacer | None:
        spec = self.scenario.realtime
        if spec is None:
            return None
        periods = {d.name: d.period_ns for d in self.scenario.components}
        self.pacer = Pacer(spec, periods, sink)
        return self.pacer

    def hold(self, reason: str) -> None:
        """Tell every device to hold (once)."""
        if self.held:
            return
        self.held = True
        for adapter in self.adapters.values():
            with contextlib.suppress(Exception):
                adapter.hold(reason)

    def sources(self) -> dict[str, str]:
        out = {}
        for decl in self.scenario.components:
            text = decl.origin.describe(decl.source)
            adapter = self.adapters.get(decl.name)
            if adapter is not None:
                text += f" on {adapter.device()}"
            out[decl.name] = text
        return out

    def metrics(self) -> dict[str, float]:
        out = self.pacer.metrics() if self.pacer is not None else {}
        if self.priority_applied is not None:
            out["realtime.priority_applied"] = float(self.priority_applied)
        return out

    def close(self) -> None:
        """Stop the emulators (they also exit when the master's token drops); back to the
        normal scheduler."""
        if self.priority_applied:
            apply_priority(0)
        if self.pacer is not None and self.pacer.started:
            import gc

            gc.unfreeze()
        for process in self.emulators.values():
            try:  # a device emulator may report a little longer once the master is gone
                process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                process.terminate()
            try:
                process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=5.0)
            if process.stdout is not None:
                process.stdout.close()
