"""Speed controllers, services on the bus: they see the measured speed and the reference only."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from twin.core.component import Component, ParamSpec, PortSpec

SPEED = ("speed_rad_per_s",)
INPUTS = (PortSpec("setpoint", SPEED, "Speed"), PortSpec("speed", SPEED, "Speed"))
OUTPUTS = (PortSpec("command", ("voltage_v",), "Voltage"),)
VOLTAGE = ParamSpec("voltage_limit_v", 24.0, unit="V", minimum=0.0, description="supply limit")


class PidController(Component):
    """PID on the speed error, derivative on the measurement through a first-order filter,
    integrator clamped while the output saturates (anti-windup).

    Inputs
    ------
    setpoint : Speed (speed_rad_per_s)
    speed : Speed (speed_rad_per_s)
        The encoder's measurement.

    Outputs
    -------
    command : Voltage (voltage_v)
        Within +-voltage_limit_v.

    Rate
    ----
    The scenario's period (1 ms).

    Parameters
    ----------
    kp : float
        V per rad/s.
    ki : float
        V per rad.
    kd : float
        V s per rad/s.
    derivative_filter_s : float
        Time constant of the derivative's filter (s).
    voltage_limit_v : float
        The supply (V).
    """

    INPUTS = INPUTS
    OUTPUTS = OUTPUTS
    PARAMETERS = (
        ParamSpec("kp", 0.08, unit="V s/rad", description="proportional gain"),
        ParamSpec("ki", 3.0, unit="V/rad", description="integral gain"),
        ParamSpec("kd", 0.0004, unit="V s^2/rad", description="derivative gain"),
        ParamSpec("derivative_filter_s", 0.002, unit="s", minimum=0.0, description="filter"),
        VOLTAGE,
    )

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.kd = self.params.get("kd", 0.0)
        self.integral = 0.0
        self.last_speed: float | None = None
        self.rate = 0.0  # filtered d(speed)/dt, rad/s^2
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        dt = self.period_ns * 1e-9
        speed = float(inputs["speed"][0])
        error = float(inputs["setpoint"][0]) - speed
        p = self.params
        if self.kd and self.last_speed is not None:
            tau = p["derivative_filter_s"]
            self.rate += ((speed - self.last_speed) / dt - self.rate) * dt / (tau + dt)
        self.last_speed = speed
        limit = p["voltage_limit_v"]
        trial = p["kp"] * error + p["ki"] * (self.integral + error * dt) - self.kd * self.rate
        if abs(trial) < limit or trial * error < 0:  # anti-windup: no integration into the rail
            self.integral += error * dt
        voltage = p["kp"] * error + p["ki"] * self.integral - self.kd * self.rate
        return {"command": [min(max(voltage, -limit), limit)]}


class PiController(PidController):
    """The same loop without the derivative term: a PI with anti-windup.

    Inputs, outputs and rate as :class:`PidController`; parameters ``kp``, ``ki`` and
    ``voltage_limit_v``.
    """

    PARAMETERS = (
        ParamSpec("kp", 0.08, unit="V s/rad", description="proportional gain"),
        ParamSpec("ki", 3.0, unit="V/rad", description="integral gain"),
        VOLTAGE,
    )
