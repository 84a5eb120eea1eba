"""What surrounds the motor: the speed reference, the load, and the encoder that measures it."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from twin.core.component import Component, ParamSpec, PortSpec

SHAFT = PortSpec("shaft", ("speed_rad_per_s", "angle_rad", "current_a"), "Shaft")
SPEED = ("speed_rad_per_s",)


class SpeedReference(Component):
    """The speed the controller must hold: a step at ``start_s``.

    Outputs
    -------
    setpoint : Speed (speed_rad_per_s)

    Rate
    ----
    The scenario's period (1 ms).

    Parameters
    ----------
    speed_rad_per_s : float
        The reference after the step (rad/s).
    start_s : float
        When the step happens (s of sim time).
    """

    OUTPUTS = (PortSpec("setpoint", SPEED, "Speed"),)
    PARAMETERS = (
        ParamSpec("speed_rad_per_s", 200.0, unit="rad/s", description="reference speed"),
        ParamSpec("start_s", 0.0, unit="s", minimum=0.0, description="time of the step"),
    )

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        on = t_ns >= round(self.params["start_s"] * 1e9)
        return {"setpoint": [self.params["speed_rad_per_s"] if on else 0.0]}


class LoadTorque(Component):
    """A load torque on the shaft, applied while the run is in one of ``active_phases``.

    Outputs
    -------
    load : Torque (torque_nm)
        Opposes positive speed.

    Rate
    ----
    The scenario's period (1 ms).

    Parameters
    ----------
    torque_nm : float
        The load while active (N m).
    active_phases : list of str
        The phases in which the load acts.
    """

    ROLE = "model"  # the world's load on the shaft
    OUTPUTS = (PortSpec("load", ("torque_nm",), "Torque"),)
    PARAMETERS = (
        ParamSpec("torque_nm", 0.02, unit="N m", description="load torque while active"),
        ParamSpec("active_phases", ["loaded"], kind="names", description="phases with the load"),
    )

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        active = self.ctx.phase in self.params["active_phases"]
        return {"load": [self.params["torque_nm"] if active else 0.0]}


class Encoder(Component):
    """An incremental encoder on the shaft: counts the true angle, reports the speed as counts
    per period (with a seeded count of jitter now and then), as a drive's speed loop sees it.

    Inputs
    ------
    shaft : Shaft (speed_rad_per_s, angle_rad, current_a)
        The true shaft (only its angle is sensed).

    Outputs
    -------
    speed : Speed (speed_rad_per_s)
        Measured speed: counts since the last step times the count angle over the period.

    Rate
    ----
    The scenario's period (1 ms).

    Parameters
    ----------
    counts_per_rev : int
        Counts per revolution (4x decoding of the lines).
    jitter_probability : float
        Chance that a step's count is off by one (edge timing at the sampling instant).
    """

    ROLE = "sensor"  # the only way from the true shaft to the controller (twin.core.truth)
    INPUTS = (SHAFT,)
    OUTPUTS = (PortSpec("speed", SPEED, "Speed"),)
    PARAMETERS = (
        ParamSpec("counts_per_rev", 4096, kind="int", minimum=1, description="counts per turn"),
        ParamSpec("jitter_probability", 0.1, minimum=0.0, description="chance of +-1 count"),
    )

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.rad_per_count = 2.0 * math.pi / self.params["counts_per_rev"]
        self.last_count: int | None = None
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        count = math.floor(float(inputs["shaft"][1]) / self.rad_per_count)
        if self.ctx.rng.random() < self.params["jitter_probability"]:
            count += 1 if self.ctx.rng.random() < 0.5 else -1
        last, self.last_count = self.last_count, count
        if last is None:
            return {"speed": [0.0]}
        return {"speed": [(count - last) * self.rad_per_count / (self.period_ns * 1e-9)]}
