"""Services called directly in the master's process: the lock-step protocol without the bus.

When every service runs in the master's process (``--services inprocess``, the default), a tick
needs no zenoh round trip: :class:`DirectBus` implements the master's
:class:`~twin.master.scheduler.Bus` protocol by stepping each service's component in place. It
shares with the bus what decides a step: the input selection
(:func:`twin.bus.lockstep.select_inputs`: each input is looked up by the stamp the master
expects; the master's bus does the same before it sends a tick) and the stepping
(:class:`twin.bus.service_host.ServiceCore`: outputs held between steps, the first tick
initializes the component, a failing step aborts with the same message). Values and events are
what the bus would have carried (port values are float64 vectors, which survive the bus's JSON
unchanged; event data is passed through the same JSON round trip). So a run records
byte-identical messages with ``inprocess``, ``thread`` (the bus, services on threads) and
``process`` (the bus, one OS process per service); ``tests/scenarios/test_gelatin.py`` checks it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.bus.lockstep import check_name, select_inputs, sim_time
from twin.bus.service_host import ServiceCore, one_line
from twin.core.component import PortSpec
from twin.core.errors import BusError
from twin.core.messages import decode_json, encode_json
from twin.core.state import restore_service_host, save_service_host
from twin.scenario.model import ComponentDecl, Scenario


@dataclass
class _DirectService:
    name: str
    core: ServiceCore
    sources: dict[str, tuple[str, str]]
    """input port -> (producing component, its output port)"""
    values: dict[str, dict[int, np.ndarray]] = field(default_factory=dict)
    result: tuple[dict[str, np.ndarray], list[tuple[str, dict[str, Any]]]] | None = None
    error: str | None = None


class DirectBus:
    """The master's bus when the services live in its own process: direct calls, no zenoh.

    Parameters
    ----------
    scenario : Scenario
        Its services (``host == "service"``) are built here, each with the context
        (name, seed) a service host would give it.
    restore : mapping, optional
        Service name -> (its saved host, the attributes it keeps): a run resumed from a
        checkpoint (:mod:`twin.runner.checkpoints`).
    """

    def __init__(
        self, scenario: Scenario, restore: Mapping[str, tuple[Any, frozenset[str]]] | None = None
    ):
        self._services: dict[str, _DirectService] = {}
        self._consumers: dict[tuple[str, str], list[tuple[_DirectService, str]]] = {}
        for decl in scenario.components:
            if decl.host == "service":
                self._add(decl, scenario)
        for name, (saved, keep) in (restore or {}).items():
            service = self._service(name)
            core = service.core
            core.held, service.values, core.initialized = restore_service_host(
                core.component, core.ctx, saved, name, keep
            )
        for service in self._services.values():
            for port_name, source in service.sources.items():
                self._consumers.setdefault(source, []).append((service, port_name))

    def _add(self, decl: ComponentDecl, scenario: Scenario) -> None:
        check_name("service name", decl.name)
        sources = {
            c.dst_port: (c.src, c.src_port) for c in scenario.connections if c.dst == decl.name
        }
        core = ServiceCore(
            decl.name, decl.source, decl.params, decl.period_ns, scenario.seed, sources
        )
        self._services[decl.name] = _DirectService(
            name=decl.name, core=core, sources=sources, values={port: {} for port in sources}
        )

    def __enter__(self) -> DirectBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def publish(self, component: str, port: PortSpec, stamp_ns: int, value: np.ndarray) -> None:
        """Hand an in-master output to the services that read it."""
        for service, input_name in self._consumers.get((component, port.name), ()):
            service.values[input_name][int(stamp_ns)] = value

    def tick(self, name: str, t_ns: int, phase: str, expect: Mapping[str, int | None]) -> None:
        """Step service ``name`` at ``t_ns`` now; :meth:`wait` returns what it produced."""
        service = self._service(name)
        service.result = service.error = None
        try:
            service.result = self._step(service, t_ns, phase, expect)
        except Exception as exc:
            service.error = service.core.failure(exc)

    def wait(
        self, name: str, t_ns: int, deadline_s: float
    ) -> tuple[dict[str, np.ndarray], list[tuple[str, dict[str, Any]]]]:
        """The outputs (each stamped ``t_ns``) and events of the tick just stepped.

        Raises
        ------
        BusError
            The step failed (the same message the bus gives), or no tick was sent.
        """
        service = self._service(name)
        if service.error is not None:
            raise BusError(f"service '{name}' failed at {sim_time(t_ns)}: {service.error}")
        if service.result is None:
            raise BusError(f"service '{name}': no tick at {sim_time(t_ns)} to wait for")
        outputs, events = service.result
        service.result = None
        return outputs, events

    def _step(
        self, service: _DirectService, t_ns: int, phase: str, expect: Mapping[str, int | None]
    ) -> tuple[dict[str, np.ndarray], list[tuple[str, dict[str, Any]]]]:
        core = service.core
        inputs = select_inputs(service.name, core.interface, service.values, t_ns, expect)
        held, raised = core.step(t_ns, phase, inputs)
        # The bus carries events as JSON: the same round trip gives the same data (lists, not
        # tuples; an unencodable value fails the step as it would on the bus).
        events = decode_json(encode_json({"events": raised}))["events"]
        for port_name, value in held.items():
            for consumer, input_name in self._consumers.get((service.name, port_name), ()):
                consumer.values[input_name][t_ns] = value
        return dict(held), [(str(e[0]), dict(e[1])) for e in events]

    def save_state(self, name: str, timeout_s: float) -> dict[str, Any]:
        """Service ``name``'s host state for a checkpoint (:mod:`twin.runner.checkpoints`)."""
        s = self._service(name)
        core = s.core
        return save_service_host(
            core.component, core.ctx, core.held, s.values, core.initialized, name
        )

    def stop(self, name: str, timeout_s: float) -> dict[str, float]:
        """Terminate a service; return its metrics (as floats, as over the bus)."""
        service = self._service(name)
        try:
            service.core.terminate()
            return service.core.metrics()
        except Exception as exc:
            raise BusError(f"service '{name}' failed while stopping: {one_line(exc)}") from None

    def close(self) -> None:
        """Terminate every service not stopped yet; idempotent."""
        for service in self._services.values():
            service.core.terminate()

    def _service(self, name: str) -> _DirectService:
        service = self._services.get(name)
        if service is None:
            known = ", ".join(self._services) or "none"
            raise BusError(f"unknown service '{name}' (registered: {known})")
        return service
