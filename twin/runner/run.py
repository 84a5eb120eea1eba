"""The runner: a scenario file in, a finished recording and a result out.

It builds stale FMUs, instantiates components, hosts services (in this process or one OS process
each), opens the bus and the recorder, runs the master through the scenario's phases, and always
finalizes the recording: on completion, on abort, on an exception and on Ctrl-C.
"""

from __future__ import annotations

import json
import math
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.bus.lockstep import BusMaster, source_key
from twin.bus.service_host import ServiceSpec, spawn_service_process, start_service_thread
from twin.core.component import ComponentContext, load_class
from twin.core.errors import TwinError
from twin.core.state import service_inputs
from twin.fmu.build import ensure_built
from twin.fmu.wrapper import FmuComponent, fmu_digest
from twin.hardware.sources import SOURCES_METADATA
from twin.master.direct import DirectBus
from twin.master.scheduler import Master, Outcome
from twin.recording.checkpoints import CHECKPOINTS_METADATA, FORK_METADATA
from twin.recording.foxglove import start_views
from twin.recording.recorder import Recorder, result_metadata, run_metadata
from twin.runner.checkpoints import index_metadata, start_checkpoints, write_restore_file
from twin.runner.hil import HilSession
from twin.scenario.load import load_scenario
from twin.scenario.model import ComponentDecl, Scenario

SERVICE_MODES = ("inprocess", "thread", "process")
ORACLE_METADATA = "oracle_connections"
"""Key of the ``twin.run`` metadata: a JSON list of the scenario's oracle connections."""
CALIBRATION_PREFIX = "calibration:"
"""Keys of the ``twin.run`` metadata holding each calibration file the scenario read (its text)."""
RESULT_KEYS = (
    "scenario",
    "seed",
    "status",
    "reason",
    "targeting_error_mm",
    "sim_time_s",
    "wall_time_s",
    "mcap",
    "oracle_connections",
)


@dataclass(frozen=True)
class RunOptions:
    """How to run a scenario.

    Parameters
    ----------
    seed : int, optional
        Replaces the scenario's seed.
    overrides : mapping
        ``{component: {parameter: value}}``, as ``--set component.param=value``.
    out_dir : path, optional
        Directory of the recording (its file name still comes from ``record.path``).
    services : str
        ``"inprocess"`` (services called directly in this process, no bus: the fast default,
        :mod:`twin.master.direct`), ``"thread"`` (each service in a thread with its own zenoh
        session)
        or ``"process"`` (each service its own OS process, ``twin serve``). All three record the
        same messages.
    record : bool
        Write the MCAP recording.
    foxglove : bool
        Add the Foxglove-typed channels (``twin.recording.foxglove``) to the recording.
    live_port : int or None
        Serve the Foxglove view live on ``ws://127.0.0.1:<port>`` (0: a free port, see
        ``Runner.live_server``); None: no server.
    checkpoints : twin.scenario.checkpoints.CheckpointPolicy or None
        When to store checkpoints in the recording; None: the scenario's ``checkpoints:`` (by
        default at the start of each phase).
    resume : twin.runner.checkpoints.Resume or None
        Start from a checkpoint instead of the initial state (``twin fork``).
    """

    seed: int | None = None
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    out_dir: Path | None = None
    services: str = "inprocess"
    record: bool = True
    foxglove: bool = True
    live_port: int | None = None
    checkpoints: Any = None
    resume: Any = None


@dataclass(frozen=True)
class RunResult:
    """What a run produced; :meth:`to_json` is the stable ``twin run --json`` contract."""

    scenario: str
    seed: int
    status: str
    reason: str
    targeting_error_mm: float | None
    sim_time_s: float
    wall_time_s: float
    mcap: str | None
    run_id: str
    metrics: Mapping[str, float]
    steps: int
    oracle_connections: tuple[str, ...] = ()
    """What the scenario gives a decision of the truth on purpose (``oracle: true``,
    :mod:`twin.core.truth`)."""

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {key: getattr(self, key) for key in RESULT_KEYS}
        out["oracle_connections"] = list(self.oracle_connections)
        out.update(
            run_id=self.run_id,
            real_time_factor=_json_number(self.real_time_factor),
            steps=self.steps,
        )
        out["metrics"] = {k: _json_number(v) for k, v in self.metrics.items()}
        out["targeting_error_mm"] = _json_number(self.targeting_error_mm)
        for name in HEADLINE_METRICS:
            if name not in out:
                found = headline_metric(self.metrics, name)
                if found is not None:
                    out[name] = found
        return out


def _json_number(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def recording_path(scenario: Scenario, run_id: str, out_dir: Path | None) -> Path:
    """``record.path`` with ``{name}``, ``{seed}``, ``{run_id}`` filled in.

    Relative paths resolve against the current directory (where the user runs ``twin``), or
    against ``out_dir`` when given, in which case only the file name of the template is kept.
    """
    try:
        name = scenario.record_path.format(name=scenario.name, seed=scenario.seed, run_id=run_id)
    except (KeyError, IndexError, ValueError) as exc:
        raise TwinError(
            f"record.path {scenario.record_path!r}: expected only {{name}}, {{seed}}, "
            f"{{run_id}} placeholders ({exc})"
        ) from None
    path = Path(name)
    if out_dir is not None:
        path = Path(out_dir) / path.name
    return path.resolve()


def _instantiate(decl: ComponentDecl, seed: int) -> tuple[Any, ComponentContext]:
    ctx = ComponentContext(decl.name, seed)
    if decl.kind == "fmu":
        params = {"fmu": decl.source, **decl.params}
        component = FmuComponent(decl.name, decl.period_ns, params, ctx, offset_ns=decl.offset_ns)
        return component, ctx
    cls = load_class(decl.source)
    return cls(decl.name, decl.period_ns, decl.params, ctx), ctx


class Runner:
    """One run of one scenario. Use :func:`run_scenario` unless you need the hooks.

    ``on_progress(t_ns, runner)`` is called about every 100 ms of sim time; tests use it to
    inject faults (``service_pids`` names each service process).
    """

    def __init__(
        self,
        scenario: Scenario,
        options: RunOptions,
        on_progress: Callable[[int, Runner], None] | None = None,
    ):
        if options.services not in SERVICE_MODES:
            raise TwinError(
                f"--services: expected one of {', '.join(SERVICE_MODES)}, got {options.services!r}"
            )
        self.scenario = scenario
        self.options = options
        self.on_progress = on_progress
        self.run_id = uuid.uuid4().hex[:12]
        self.mcap_path = (
            recording_path(scenario, self.run_id, options.out_dir) if options.record else None
        )
        self.service_pids: dict[str, int] = {}
        self.master: Master | None = None
        self.outcome: Outcome | None = None
        self.hil = HilSession(scenario, self.run_id)  # hardware, emulators, replays, real time
        self.live_server: Any = None
        self.checkpointer: Any = None  # a twin.runner.checkpoints.Checkpointer, or None
        self._state_folder: Path | None = None
        self.checkpoint_note = ""  # why the run takes no checkpoints ("" when it does)
        if options.resume is not None:
            options.resume.check(scenario)

    def run(self) -> RunResult:
        scenario = self.scenario
        fmu_hashes = {}
        for decl in scenario.components:
            if decl.kind == "fmu":
                source = Path(decl.source)
                built = source if source.is_dir() else ensure_built(source)
                fmu_hashes[decl.name] = fmu_digest(built)
        components: dict[str, tuple[Any, ComponentContext]] = {}
        recorder = bus = view_sink = None
        hosts: list[Any] = []
        outcome: Outcome | None = None
        metrics: dict[str, float] = {}
        resume = self.options.resume
        checkpointer = None
        checkpoint_note = ""
        wall_start = time.perf_counter()
        self.hil.prepare()
        try:
            if self.mcap_path is not None:
                recorder = Recorder(
                    self.mcap_path,
                    # real time: flush small chunks often, so that one flush never takes a tick
                    flush_interval_s=0.1 if scenario.realtime is not None else 1.0,
                    metadata=run_metadata(
                        scenario_name=scenario.name,
                        scenario_text=scenario.text,
                        seed=scenario.seed,
                        run_id=self.run_id,
                        fmu_sha256=fmu_hashes,
                        extra={
                            "scenario_path": str(scenario.path),
                            "services": self.options.services,
                            "overrides": repr(dict(self.options.overrides)),
                            ORACLE_METADATA: json.dumps(list(scenario.oracle_connections)),
                            **{
                                CALIBRATION_PREFIX + str(f.path): f.text
                                for f in scenario.calibrations
                            },
                        },
                    ),
                )
                if resume is not None:
                    recorder.add_metadata(FORK_METADATA, dict(resume.metadata))
                    resume.copy_prefix(recorder)
            for decl in scenario.components:
                if decl.host == "master" and HilSession.hosts(decl):
                    components[decl.name] = self.hil.instantiate(decl, scenario.seed)
                elif decl.host == "master":
                    components[decl.name] = _instantiate(decl, scenario.seed)
            services = [d for d in scenario.components if d.host == "service"]
            if services or self.hil.needs_bus:
                bus, hosts = self._start_services(services)
            self.hil.start(bus, components)
            if recorder is not None:
                recorder.add_metadata(SOURCES_METADATA, self.hil.sources())
            if (
                recorder is not None and self.options.foxglove
            ) or self.options.live_port is not None:
                view_sink, self.live_server = start_views(
                    recorder, self.options.live_port, record=self.options.foxglove
                )
            sink = view_sink or recorder
            pacer = self.hil.make_pacer(recorder)
            self.master = Master(scenario, components, bus=bus, sink=sink, pacer=pacer)
            start_ns = 0
            if resume is not None:
                start_ns = resume.apply(self.master, components, view_sink, bus)
            else:
                self.master.initialize(0)
            if view_sink is not None:
                shapes = {n: c for n, (c, _) in components.items()}
                view_sink.add_component_shapes(shapes, draw=resume is None)
            checkpointer, checkpoint_note = self._checkpointer(
                components, bus, view_sink, recorder, start_ns
            )
            self.checkpoint_note = checkpoint_note
            progress = None
            if self.on_progress is not None:
                hook = self.on_progress

                def progress(t_ns: int) -> None:
                    hook(t_ns, self)

            try:
                outcome = self.master.run(start_ns, progress=progress, end_ns=scenario.duration_ns)
            except KeyboardInterrupt:
                outcome = self.master.interrupted("interrupted (Ctrl-C)")
            if outcome.status == "aborted":
                self.hil.hold(outcome.reason)
            metrics.update(self.hil.metrics())
            if bus is not None:
                for decl in services:
                    metrics.update(self._stop_service(bus, decl.name, outcome))
                if hasattr(bus, "guard"):  # the zenoh bus (the direct one decodes nothing)
                    metrics.update(bus.guard.metrics("bus."))
        finally:
            self.hil.hold(outcome.reason if outcome else "error")
            for name, (component, _) in components.items():
                try:
                    metrics.update({f"{name}.{k}": v for k, v in component.metrics().items()})
                except Exception:
                    # The run failed before it ended (no outcome): a component that never
                    # started may have no metrics, and that must not hide the first error.
                    if outcome is not None:
                        raise
                finally:
                    component.terminate()
            if bus is not None:
                bus.close()
            for host in hosts:
                _reap(host)
            if self._state_folder is not None:
                import shutil

                shutil.rmtree(self._state_folder, ignore_errors=True)
            self.hil.close()
            wall = time.perf_counter() - wall_start
            # a recorder that failed (disk full) keeps what it wrote; nothing more goes in
            recording = recorder is not None and recorder.failure is None
            try:
                if view_sink is not None and (recorder is None or recording):
                    view_sink.finish()
            finally:
                if self.live_server is not None:
                    self.live_server.close()
                if recorder is not None:
                    try:
                        if recorder.failure is None:
                            index = index_metadata(checkpointer, checkpoint_note)
                            recorder.add_metadata(CHECKPOINTS_METADATA, index)
                            recorder.add_metadata(
                                "twin.result",
                                result_metadata(
                                    outcome.status if outcome else "aborted",
                                    outcome.reason if outcome else "error",
                                    sim_time_s=outcome.end_ns / 1e9 if outcome else 0.0,
                                    wall_time_s=wall,
                                    targeting_error_mm=repr(_targeting_error(metrics)),
                                    **metrics,
                                ),
                            )
                    finally:
                        recorder.close()
        assert outcome is not None
        self.outcome = outcome
        return RunResult(
            scenario=scenario.name,
            seed=scenario.seed,
            status=outcome.status,
            reason=outcome.reason,
            targeting_error_mm=_targeting_error(metrics),
            sim_time_s=outcome.end_ns / 1e9,
            wall_time_s=wall,
            mcap=str(self.mcap_path) if self.mcap_path else None,
            run_id=self.run_id,
            metrics=metrics,
            steps=outcome.steps + (resume.steps_before(scenario) if resume is not None else 0),
            oracle_connections=scenario.oracle_connections,
        )

    def _checkpointer(
        self, components: Any, bus: Any, views: Any, recorder: Any, start_ns: int
    ) -> tuple[Any, str]:
        """The run's checkpointer, hooked to the master (None, and why, when it has none)."""
        policy = self.options.checkpoints or self.scenario.checkpoints
        self.checkpointer, note = start_checkpoints(
            self.scenario, policy, self.master, components, bus, views, recorder, start_ns
        )
        return self.checkpointer, note

    def _start_services(self, services: list[ComponentDecl]) -> tuple[Any, list[Any]]:
        # in-process services are called directly, unless something else needs the zenoh bus:
        # a remote service, a device emulator, or a secured bus
        if (
            self.options.services == "inprocess"
            and not self.hil.needs_bus
            and self.scenario.bus_security is None
            and all(d.origin.origin != "remote" for d in services)
        ):
            resume = self.options.resume
            return DirectBus(self.scenario, resume.services_restore() if resume else None), []

        bus = BusMaster(self.run_id, security=self.scenario.bus_security)
        hosts: list[Any] = []
        state_dir = self._state_dir()
        bus.state_dir = state_dir
        restore = self.options.resume.services_restore() if self.options.resume else {}
        try:
            for decl in services:
                sources = {
                    c.dst_port: (c.src, c.src_port)
                    for c in self.scenario.connections
                    if c.dst == decl.name
                }
                key = bus.register_service(decl.name, decl.interface, sources)
                if decl.name in restore:  # the inputs it kept are the master's
                    kept = service_inputs(restore[decl.name][0], decl.name)
                    bus.restore_inputs(decl.name, kept)
                inputs = {port: source_key(self.run_id, *src) for port, src in sources.items()}
                spec = ServiceSpec(
                    run_id=self.run_id,
                    endpoint=bus.endpoint,
                    name=decl.name,
                    class_path=decl.source,
                    params=dict(decl.params),
                    period_ns=decl.period_ns,
                    seed=self.scenario.seed,
                    inputs=inputs,
                    security=bus.security.to_mapping(),
                    key=key,
                    state_dir=str(state_dir),
                    restore_path=self._restore_file(state_dir, decl.name, restore),
                )
                if self.options.services == "process" or decl.origin.origin == "remote":
                    proc = spawn_service_process(spec)
                    self.service_pids[decl.name] = proc.pid
                    hosts.append(proc)
                else:
                    hosts.append(start_service_thread(spec))
            names = [d.name for d in services]
            bus.wait_alive(names, timeout_s=60.0, hosts=dict(zip(names, hosts, strict=True)))
        except BaseException:
            bus.close()
            for host in hosts:
                _reap(host)
            raise
        return bus, hosts

    def _state_dir(self) -> Path:
        """A private folder for the service hosts' saved states (removed when the run ends)."""
        import tempfile

        folder = Path(tempfile.mkdtemp(prefix=f"twin-state-{self.run_id}-"))
        self._state_folder = folder
        return folder

    @staticmethod
    def _restore_file(folder: Path, name: str, restore: Mapping[str, Any]) -> str:
        return write_restore_file(folder, name, restore)

    def _stop_service(self, bus: Any, name: str, outcome: Outcome) -> dict[str, float]:
        try:
            found = bus.stop(name, timeout_s=5.0) or {}
        except TwinError:
            return {}
        return {f"{name}.{k}": v for k, v in found.items()}


def _reap(host: Any) -> None:
    """Wait briefly for a service host (thread or process) to end; kill a process that lingers."""
    if hasattr(host, "poll"):
        try:
            host.wait(timeout=5.0)
        except Exception:
            host.kill()
            host.wait(timeout=5.0)
    elif hasattr(host, "join"):
        host.join(timeout=5.0)


HEADLINE_METRICS = (
    "targeting_error_mm",
    "mean_angular_error_deg",
    "targeting_error_tracker_mm",
    "targeting_error_ct_mm",
    "trajectory_length_mm",
    "breath_holds",
    "fre_mm",
)
"""Metrics that ``twin run --json`` lifts to the top level when a component reports them."""


def headline_metric(metrics: Mapping[str, float], name: str) -> float | None:
    """The first component metric called ``name`` (``"monitor.targeting_error_mm"``), if finite."""
    for key, value in metrics.items():
        if key.endswith(f".{name}") and isinstance(value, int | float):
            return None if not math.isfinite(value) else float(value)
    return None


def _targeting_error(metrics: Mapping[str, float]) -> float | None:
    return headline_metric(metrics, "targeting_error_mm")


def run_scenario(
    path: str | Path,
    options: RunOptions | None = None,
    on_progress: Callable[[int, Runner], None] | None = None,
) -> RunResult:
    """Load, validate and run a scenario file; see :class:`RunOptions`."""
    options = options or RunOptions()
    scenario = load_scenario(path, seed=options.seed, overrides=options.overrides)
    return Runner(scenario, options, on_progress).run()
