"""The host-side setpoint generator: velocity commands in, cumulative position setpoints out."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.controllers.smc import COMMAND_FIELDS
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec


class SetpointGenerator(Component):
    """Integrates the held velocity command into insertion and base-roll setpoints.

    Like the seed's C++ host controller, it turns the 40 Hz velocity command into cumulative
    position setpoints on the 250 Hz host-to-robot link, so the physical components downstream
    exchange positions, not rates, and compose without drift. Each step clips the command to the
    speed limits, then ``insertion += v dt`` and ``roll += omega dt`` with ``dt`` the period. The
    insertion stays within ``[0, max_insertion_mm]``; the first step that reaches the maximum raises
    the event ``max_insertion`` (once, data ``insertion_mm``). A non-finite command aborts the run
    and holds the setpoints.

    Inputs
    ------
    command : NeedleCommand (insertion_speed_mm_per_s, rotation_speed_rad_per_s)
        Insertion speed (mm/s) and base rotation rate (rad/s), held between controller steps.
    enable : Scalar (enable,)
        Below 0.5 the setpoints hold, e.g. outside a breath hold (``BreathHoldGate``);
        1 when unconnected.

    Outputs
    -------
    insertion_mm : Scalar (insertion_mm,)
        Cumulative insertion setpoint, mm, in ``[0, max_insertion_mm]``.
    base_roll_rad : Scalar (roll_rad,)
        Cumulative base roll setpoint, rad (unwrapped).
    heartbeat : Scalar (count,)
        Setpoint messages sent so far; the transmission holds when it stops changing.

    Rate
    ----
    250 Hz (period 4 ms, set by the scenario), the seed's host-to-robot setpoint link.

    Parameters
    ----------
    max_insertion_mm : float
        Insertion limit, mm (default 120).
    max_insertion_speed_mm_per_s : float
        Commanded insertion speeds are clipped to +- this, mm/s (default 10).
    max_rotation_speed_rad_per_s : float
        Commanded rotation rates are clipped to +- this, rad/s (default 4 pi).
    active_phases : list of str
        Phases in which commands move the setpoints (empty, the default: every phase). Outside
        them the setpoints hold, e.g. while the transmission homes.
    """

    INPUTS = (
        PortSpec("command", COMMAND_FIELDS, "NeedleCommand", None, "velocity command, held"),
        PortSpec("enable", ("enable",), "Scalar", (1.0,), "below 0.5: setpoints hold (gating)"),
    )
    OUTPUTS = (
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "insertion setpoint, mm"),
        PortSpec("base_roll_rad", ("roll_rad",), "Scalar", None, "base roll setpoint, rad"),
        PortSpec("heartbeat", ("count",), "Scalar", None, "setpoint messages sent (link check)"),
    )
    PARAMETERS = (
        ParamSpec("max_insertion_mm", 120.0, "float", "mm", "insertion limit", minimum=0.0),
        ParamSpec(
            "max_insertion_speed_mm_per_s",
            10.0,
            "float",
            "mm/s",
            "insertion speed limit",
            minimum=0.0,
        ),
        ParamSpec(
            "max_rotation_speed_rad_per_s",
            4.0 * np.pi,
            "float",
            "rad/s",
            "rotation rate limit",
            minimum=0.0,
        ),
        ParamSpec("active_phases", [], "names", "", "phases in which commands move setpoints"),
    )

    STATIC = ("dt_s",)
    # built from the parameters: not saved in checkpoints (twin.state)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.dt_s = period_ns / 1e9
        self.insertion_mm = 0.0
        self.roll_rad = 0.0
        self.reached_max = False
        self.messages = 0

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.insertion_mm = 0.0
        self.roll_rad = 0.0
        self.reached_max = False
        self.messages = 0
        return {}

    def _setpoints(self) -> dict[str, list[float]]:
        self.messages += 1
        return {
            "insertion_mm": [self.insertion_mm],
            "base_roll_rad": [self.roll_rad],
            "heartbeat": [float(self.messages)],
        }

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        active = self.params["active_phases"]
        enable = inputs.get("enable")
        if (active and self.ctx.phase not in active) or (enable is not None and enable[0] < 0.5):
            return self._setpoints()
        # Python floats: the same IEEE operations as numpy's scalars, without their overhead
        speed, rate = np.asarray(inputs["command"], dtype=float).tolist()
        if not (math.isfinite(speed) and math.isfinite(rate)):
            self.ctx.abort(f"{self.name}: expected a finite command, got ({speed}, {rate})")
            return {}
        v_max = self.params["max_insertion_speed_mm_per_s"]
        omega_max = self.params["max_rotation_speed_rad_per_s"]
        max_insertion = self.params["max_insertion_mm"]
        speed = min(max(speed, -v_max), v_max)  # np.clip
        rate = min(max(rate, -omega_max), omega_max)
        self.insertion_mm = min(max(self.insertion_mm + speed * self.dt_s, 0.0), max_insertion)
        self.roll_rad += rate * self.dt_s
        if not self.reached_max and self.insertion_mm >= max_insertion:
            self.reached_max = True
            self.ctx.raise_event("max_insertion", insertion_mm=self.insertion_mm)
        return self._setpoints()

    def metrics(self) -> dict[str, float]:
        return {"insertion_mm": self.insertion_mm, "roll_rad": self.roll_rad}
