"""Toy components for the bus tests (test code only; imported as ``helpers_bus``).

The tests put this folder on ``sys.path``; ``twin.bus.service_host.spawn_service_process`` hands
the same path to a child process, so ``helpers_bus:Doubler`` imports there too.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from twin.core.component import Component, ParamSpec, PortSpec


class Doubler(Component):
    """y = gain * x, plus a draw from its RNG (to check seeded streams across hosts).

    Inputs: x (``x``). Outputs: y (``y``), noise (``n``). Rate: any. Parameters: gain (1).
    Raises ZeroDivisionError in a step whose input is exactly 13 (to test error reporting).
    """

    INPUTS = (PortSpec("x", ("x",), initial=(0.5,)),)
    OUTPUTS = (PortSpec("y", ("y",)), PortSpec("noise", ("n",)))
    PARAMETERS = (ParamSpec("gain", 2.0),)

    def __init__(self, name, period_ns, params, ctx):
        super().__init__(name, period_ns, params, ctx)
        self.steps = 0

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> dict[str, list[float]]:
        x = float(inputs["x"][0])
        if x == 13.0:
            raise ZeroDivisionError("unlucky input 13")
        self.steps += 1
        if x < 0:
            self.ctx.raise_event("negative", x=x)
        return {"y": [self.params.get("gain", 2.0) * x], "noise": [self.ctx.rng.normal()]}

    def metrics(self) -> dict[str, float]:
        return {"steps": float(self.steps)}


class AddOne(Component):
    """z = y + 1. Inputs: y (``y``). Outputs: z (``z``). Rate: any. No parameters."""

    INPUTS = (PortSpec("y", ("y",)),)
    OUTPUTS = (PortSpec("z", ("z",)),)

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> dict[str, list[float]]:
        return {"z": [float(inputs["y"][0]) + 1.0]}
