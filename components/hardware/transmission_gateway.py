"""The robot transmission as hardware: a zenoh key protocol a microcontroller gateway can speak.

The protocol is in ``docs/hil-protocol.md``. In short, under a prefix ``<p>`` (default
``twin/<run>/<component>/gw``):

- ``<p>/setpoint``, host to gateway, every 4 ms (250 Hz): ``{"seq", "stamp_ns",
  "needle_insertion_mm", "needle_roll_rad"}``, cumulative positions relative to home;
- ``<p>/hold``, host to gateway, once: ``{"reason"}``; the gateway stops applying setpoints and
  holds its position until it is power-cycled;
- ``<p>/state``, gateway to host, every 4 ms: ``{"seq", "stamp_ns", "needle_insertion_mm",
  "needle_roll_rad", "homed", "holding", "limit", "rejected"}``: the last applied setpoint, the
  encoders, homing, hold and end-of-travel state, and how many messages it rejected;
- ``<p>/@alive``, the gateway's liveliness token; ``twin/<run>/@alive/master`` the host's.

:class:`TransmissionGateway` is the host's adapter; :func:`run_emulator` a gateway in its own
process that wraps the transmission FMU and steps it on its own 250 Hz clock, with jitter.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twin.bus.device_link import KeyLink, drain
from twin.bus.safety import AxisLimit, CommandLimits, MessageGuard
from twin.core.component import ComponentContext, Interface, PortSpec
from twin.core.errors import RunAborted, TwinError
from twin.hardware.sources import HardwareAdapter

SETPOINT_SCHEMA = {
    "seq": int,
    "stamp_ns": int,
    "needle_insertion_mm": (int, float),
    "needle_roll_rad": (int, float),
}
STATE_SCHEMA = {
    "seq": int,
    "stamp_ns": int,
    "needle_insertion_mm": (int, float),
    "needle_roll_rad": (int, float),
    "homed": int,
    "holding": int,
    "limit": int,
    "rejected": int,
}
HOLD_SCHEMA = {"reason": str}
DEFAULT_WATCHDOG_S = 0.1
DEFAULT_LIMITS = {
    "insertion_mm": [0.0, 120.0],
    "insertion_speed_mm_per_s": 10.0,
    "rotation_speed_rad_per_s": 4.0 * math.pi,
}


def protocol_prefix(settings: Mapping[str, Any], name: str) -> str:
    prefix = settings.get("prefix")
    if prefix:
        return str(prefix)
    return f"twin/{settings['run_id']}/{name}/gw"


def _scalar(name: str, description: str) -> PortSpec:
    return PortSpec(name, ("value",), "Scalar", (0.0,), description)


class TransmissionGateway(HardwareAdapter):
    """The host's end of the transmission gateway protocol (``docs/hil-protocol.md``).

    Inputs
    ------
    needle_insertion_setpoint_mm, needle_roll_setpoint_rad : Scalar (value,)
        Cumulative needle-carriage setpoints from the host's setpoint generator, mm and rad.
    host_heartbeat : Scalar (value,)
        Accepted for wiring compatibility with the FMU; the protocol's ``seq`` is the heartbeat.

    Outputs
    -------
    needle_insertion_mm, needle_roll_rad : Scalar (value,)
        The gateway's encoder readings, mm and rad, held between state messages.
    homed, holding : Scalar (value,)
        1 once homed; 1 while the gateway holds.

    Rate
    ----
    250 Hz (the scenario's period, 4 ms): one setpoint message per step.

    Safety
    ------
    Before a setpoint leaves, :class:`twin.bus.safety.CommandLimits` keeps the insertion in its
    travel range and both axes under their speed limits (``settings.limits``: ``insertion_mm``
    [low, high], ``insertion_speed_mm_per_s``, ``rotation_speed_rad_per_s``). State messages are
    checked by a :class:`twin.bus.safety.MessageGuard`. A step aborts the run when the gateway's
    liveliness token drops or no state arrived for ``watchdog_s`` (default 0.1 s); :meth:`hold`
    sends the hold message.
    """

    ROLE = "sensor"
    INPUTS = (
        _scalar("needle_insertion_setpoint_mm", "needle carriage insertion setpoint, mm"),
        _scalar("needle_roll_setpoint_rad", "needle carriage roll setpoint, rad"),
        _scalar("host_heartbeat", "setpoint counter (the protocol's seq replaces it)"),
    )
    OUTPUTS = (
        _scalar("needle_insertion_mm", "encoder: needle carriage insertion, mm"),
        _scalar("needle_roll_rad", "encoder: needle carriage roll, rad"),
        _scalar("homed", "1 once the gateway has homed"),
        _scalar("holding", "1 while the gateway holds"),
    )
    EMULATOR = "components.hardware.transmission_gateway:run_emulator"

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        # The parameters are the simulated transmission's (the FMU's): the emulator uses them.
        self.name, self.period_ns, self.params, self.ctx = name, period_ns, dict(params), ctx
        self.link: KeyLink | None = None
        self.guard = MessageGuard()
        self.limits: CommandLimits | None = None
        self.seq = 0
        self.sent_at: list[float] = []
        self.state: dict[str, Any] | None = None
        self.state_at = 0.0
        self.prefix = ""
        self.watchdog_s = DEFAULT_WATCHDOG_S
        self.lost_at_perf_s = math.nan

    @classmethod
    def describe(cls, spec: Mapping[str, Any] | None = None) -> Interface:
        return Interface(cls.INPUTS, cls.OUTPUTS, (), role=cls.ROLE)

    def device(self) -> str:
        return f"transmission gateway at {self.prefix or '?'}"

    def connect(self, settings: Mapping[str, Any]) -> None:
        endpoint = settings.get("bus_endpoint") or settings.get("endpoint")
        if not endpoint:
            raise TwinError(f"{self.name}: expected a zenoh endpoint (settings.endpoint)")
        self.prefix = protocol_prefix(settings, self.name)
        self.watchdog_s = float(settings.get("watchdog_s", DEFAULT_WATCHDOG_S))
        limits = {**DEFAULT_LIMITS, **dict(settings.get("limits", {}) or {})}
        low, high = (float(v) for v in limits["insertion_mm"])
        self.limits = CommandLimits(
            {
                "needle_insertion_mm": AxisLimit(
                    low, high, float(limits["insertion_speed_mm_per_s"])
                ),
                "needle_roll_rad": AxisLimit(
                    max_speed_per_s=float(limits["rotation_speed_rad_per_s"])
                ),
            },
            {"needle_insertion_mm": 0.0, "needle_roll_rad": 0.0},
        )
        self.link = KeyLink(str(endpoint), security=settings.get("bus_security"))
        self._put_setpoint = self.link.publisher(f"{self.prefix}/setpoint")
        self._put_hold = self.link.publisher(f"{self.prefix}/hold")
        self._state_box = self.link.inbox(f"{self.prefix}/state")
        self._alive = self.link.watch(f"{self.prefix}/@alive")
        deadline = time.monotonic() + 10.0
        while not self._alive.seen or self.state is None:
            self._read_state()
            if time.monotonic() > deadline:
                raise TwinError(f"{self.name}: no gateway state on {self.prefix}/state in 10 s")
            time.sleep(0.005)

    def _read_state(self) -> None:
        for payload in drain(self._state_box):
            state = self.guard.record(f"{self.prefix}/state", payload, STATE_SCHEMA)
            if state is not None:
                self.state, self.state_at = state, time.perf_counter()

    def _lost(self, why: str) -> RunAborted:
        self.lost_at_perf_s = time.perf_counter()
        return RunAborted(f"{self.name}: lost the transmission gateway at {self.prefix}: {why}")

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        assert self.limits is not None and self.state is not None
        self._read_state()
        if not self._alive.alive:
            raise self._lost("its liveliness token dropped")
        age = time.perf_counter() - self.state_at
        if age > self.watchdog_s:
            raise self._lost(f"no state for {age * 1e3:.0f} ms")
        wanted = {
            "needle_insertion_mm": float(inputs["needle_insertion_setpoint_mm"][0]),
            "needle_roll_rad": float(inputs["needle_roll_setpoint_rad"][0]),
        }
        safe = self.limits.apply(wanted, self.period_ns / 1e9)
        self.seq += 1
        self._put_setpoint({"seq": self.seq, "stamp_ns": int(t_ns), **safe})
        self.sent_at.append(time.perf_counter())
        state = self.state
        return {
            "needle_insertion_mm": [float(state["needle_insertion_mm"])],
            "needle_roll_rad": [float(state["needle_roll_rad"])],
            "homed": [float(state["homed"])],
            "holding": [float(state["holding"])],
        }

    def hold(self, reason: str) -> None:
        if self.link is not None:
            self._put_hold({"reason": reason})

    def metrics(self) -> dict[str, float]:
        assert self.limits is not None or self.link is None
        out = {"setpoints_sent": float(self.seq)}
        if self.limits is not None:
            out["setpoints_limited"] = float(self.limits.limited + self.limits.non_finite)
        if self.state is not None:
            out["gateway_rejected"] = float(self.state["rejected"])
        out.update(self.guard.metrics())
        return out

    def terminate(self) -> None:
        link, self.link = self.link, None
        if link is not None:
            link.close()


def run_emulator(spec: Any, truth: Any, ready: Callable[[Mapping[str, Any]], None]) -> None:
    """A transmission gateway: the transmission FMU on its own 250 Hz clock, with jitter.

    Each tick applies the newest valid setpoint (seq above the last applied; checked against the
    schema, finite; anything else is rejected and counted), steps the FMU 4 ms, and publishes
    the state. A hold message, the host's liveliness token dropping, or no setpoint for
    ``link_timeout_s`` of the FMU holds the axes: no setpoint is applied again. Once the host is
    gone and the axes hold, it goes on holding and reporting for ``hold_report_s`` (default
    0.5 s), then exits. Settings: ``jitter_ms`` (default 0.5), ``log_path`` (JSON lines: every
    applied setpoint, the hold and every state sent after it, with ``time.perf_counter()``).
    """
    from twin.bus.lockstep import MASTER, alive_key
    from twin.fmu.wrapper import FmuComponent

    settings = dict(spec.settings)
    prefix = protocol_prefix({"run_id": spec.run_id, **settings}, spec.component)
    period_ns = spec.period_ns or 4_000_000
    fmu = FmuComponent(
        f"{spec.component}.gateway",
        period_ns,
        {"fmu": settings["simulated"], **spec.params},
        ComponentContext(spec.component, spec.seed),
    )
    names = {p.name for p in fmu.describe({"fmu": settings["simulated"]}).outputs}
    assert {"encoder", "homed", "holding", "limit_switch"} <= names
    rng = np.random.default_rng(spec.seed + 2)
    jitter_s = float(settings.get("jitter_ms", 0.5)) / 1e3
    log_path = Path(settings["log_path"]) if settings.get("log_path") else None
    link = KeyLink(session=truth.session)
    setpoints = link.inbox(f"{prefix}/setpoint")
    holds = link.inbox(f"{prefix}/hold")
    put_state = link.publisher(f"{prefix}/state")
    host = link.watch(alive_key(spec.run_id, MASTER))
    guard = MessageGuard()
    applied = {"seq": 0, "stamp_ns": 0, "needle_insertion_mm": 0.0, "needle_roll_rad": 0.0}
    holding = ""
    inputs = {
        p.name: p.initial_value() for p in fmu.describe({"fmu": settings["simulated"]}).inputs
    }
    fmu.set_initial_inputs(inputs)
    out = dict(fmu.initialize(0) or {})

    def write_log(record: Mapping[str, Any]) -> None:
        if log_path is not None:
            with log_path.open("a", encoding="utf-8") as log:
                log.write(json.dumps(record) + "\n")

    def state_message() -> dict[str, Any]:
        encoder = np.asarray(out["encoder"], dtype=float)
        fields = fmu.describe({"fmu": settings["simulated"]}).output("encoder").fields
        limit = np.asarray(out.get("limit_switch", [0.0] * 4), dtype=float)
        limit_fields = fmu.describe({"fmu": settings["simulated"]}).output("limit_switch").fields
        return {
            "seq": applied["seq"],
            "stamp_ns": applied["stamp_ns"],
            "needle_insertion_mm": float(encoder[fields.index("needle_insertion")]),
            "needle_roll_rad": float(encoder[fields.index("needle_roll")]),
            "homed": int(float(np.asarray(out["homed"])[0]) >= 1.0),
            "holding": int(bool(holding) or float(np.asarray(out["holding"])[0]) >= 1.0),
            "limit": int(limit[limit_fields.index("needle_insertion")] >= 1.0),
            "rejected": guard.total_rejected,
        }

    link.token(f"{prefix}/@alive")
    put_state(state_message())
    ready({"prefix": prefix})
    start = time.perf_counter()
    n = 0
    last_setpoint_wall = start
    report_s = float(settings.get("hold_report_s", 0.5))
    try:
        while not (host.lost_at is not None and time.perf_counter() - host.lost_at > report_s):
            n += 1
            due = start + n * period_ns / 1e9 + rng.uniform(0.0, jitter_s)
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            now = time.perf_counter()
            for payload in drain(holds):
                hold = guard.record(f"{prefix}/hold", payload, HOLD_SCHEMA)
                if hold is not None and not holding:
                    holding = hold["reason"] or "hold"
                    write_log({"hold": holding, "at": now})
            if host.seen and not host.alive and not holding:
                holding = "host liveliness lost"
                write_log({"hold": holding, "at": now})
            newest = None
            for payload in drain(setpoints):
                message = guard.record(f"{prefix}/setpoint", payload, SETPOINT_SCHEMA)
                if message is not None and message["seq"] > applied["seq"]:
                    newest = message
            if newest is not None and not holding:
                applied = {k: newest[k] for k in SETPOINT_SCHEMA}
                last_setpoint_wall = now
                write_log({"applied": applied["seq"], "at": now, **newest})
            if (
                not holding
                and now - last_setpoint_wall > float(spec.params.get("link_timeout_s", 0.1))
                and applied["seq"] > 0
            ):
                holding = "no setpoint within link_timeout_s"
                write_log({"hold": holding, "at": now})
            inputs["needle_insertion_setpoint_mm"] = np.array([applied["needle_insertion_mm"]])
            inputs["needle_roll_setpoint_rad"] = np.array([applied["needle_roll_rad"]])
            inputs["host_heartbeat"] = np.array([float(applied["seq"])])
            out.update(fmu.step((n - 1) * period_ns, inputs) or {})
            state = state_message()
            put_state(state)
            if holding:
                write_log({"state": state, "at": now})
    finally:
        fmu.terminate()
        link.close()
