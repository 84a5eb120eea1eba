"""When to plan in a static lung: at once, when the steer begins."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from twin.core.component import Component, ParamSpec, PortSpec


class PlanNow(Component):
    """Opens the planning window for good once an active phase begins (a decision).

    The ex vivo lung is static (seed sections 2.3.1, 2.3.4): the needle stage is planned from
    the needle's pose as the robot senses it once the needle sits in the aiming device, then
    executed; no breath hold is needed. This raises :class:`~components.planning.stage
    .PlanningStage`'s ``plan_window`` at the first step of an active phase (the steer), which
    plans once.

    Outputs
    -------
    plan_window : Scalar (enable,)
        0 before, 1 from the first step of an active phase.

    Rate
    ----
    The planner's (25 ms).

    Parameters
    ----------
    active_phases : list of str
        Phases that open the window (default: every phase).
    """

    OUTPUTS = (PortSpec("plan_window", ("enable",), "Scalar", (0.0,), "1: plan now"),)
    PARAMETERS = (ParamSpec("active_phases", [], "names", "", "phases that open the window"),)

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.open = False
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        active = self.params["active_phases"]
        self.open = self.open or not active or self.ctx.phase in active
        return {"plan_window": np.array([1.0 if self.open else 0.0])}
