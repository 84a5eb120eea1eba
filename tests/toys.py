"""Toy components for framework tests (importable as ``toys:Name`` once tests/ is on sys.path)."""

from __future__ import annotations

import math

from twin.core.component import Component, ParamSpec, PortSpec

SCALAR = ("value",)


class Counter(Component):
    """Outputs how many steps it has taken. Outputs: count (value). Parameters: start."""

    OUTPUTS = (PortSpec("count", SCALAR, "Scalar"),)
    PARAMETERS = (ParamSpec("start", 0.0),)

    def initialize(self, start_ns):
        self.n = self.params["start"]
        return {}

    def step(self, t_ns, inputs):
        self.n += 1
        return {"count": [self.n]}


class AddOne(Component):
    """y = x + 1, with direct feedthrough. Inputs: x. Outputs: y."""

    INPUTS = (PortSpec("x", SCALAR, "Scalar"),)
    OUTPUTS = (PortSpec("y", SCALAR, "Scalar"),)

    def step(self, t_ns, inputs):
        return {"y": [inputs["x"][0] + 1.0]}


class Noise(Component):
    """A seeded Gaussian draw per step. Outputs: sample (value)."""

    OUTPUTS = (PortSpec("sample", SCALAR, "Scalar"),)

    def step(self, t_ns, inputs):
        return {"sample": [self.ctx.rng.normal()]}


class FinishAt(Component):
    """Raises 'done' when its input reaches a threshold, or aborts when asked."""

    INPUTS = (PortSpec("x", SCALAR, "Scalar"),)
    PARAMETERS = (ParamSpec("threshold", 3.0), ParamSpec("abort", False, kind="bool"))

    def step(self, t_ns, inputs):
        if inputs["x"][0] >= self.params["threshold"]:
            if self.params["abort"]:
                self.ctx.abort("threshold crossed")
            else:
                self.ctx.raise_event("done", x=float(inputs["x"][0]))
        return {}


class StartsAt(Component):
    """Outputs the input value it was told at initialization. Inputs: x. Outputs: start."""

    INPUTS = (PortSpec("x", SCALAR, "Scalar"),)
    OUTPUTS = (PortSpec("start", SCALAR, "Scalar"),)

    def set_initial_inputs(self, inputs):
        self.told = float(inputs["x"][0])

    def step(self, t_ns, inputs):
        return {"start": [self.told]}


class Preset(Component):
    """Reports an initial output at initialization, then holds it. Outputs: value."""

    OUTPUTS = (PortSpec("value", SCALAR, "Scalar"),)
    PARAMETERS = (ParamSpec("value", 7.0),)

    def initialize(self, start_ns):
        return {"value": [self.params["value"]]}

    def step(self, t_ns, inputs):
        return {}


MODE_ITEMS = (("mode", (("off", 1), ("slow", 2), ("fast", 3))),)


def typed_values(n):
    """The n-th step's values of :class:`TypedSource`: u, w, count, mode, enable, label."""
    return {
        "u": [0.5 + 0.25 * (n % 3)],
        "w": [1.0 + 0.5 * (n % 2), -0.25 * (n % 4)],
        "count": [float(3 * n - 7)],
        "mode": [float(1 + (n // 2) % 3)],
        "enable": [0.0 if n % 4 == 3 else 1.0],
        "label": [f"s{n % 5}"],
    }


class TypedSource(Component):
    """Typed outputs that change every step (:func:`typed_values` of the step's index); the
    same values at initialization as at the first step. Outputs: u (real), w (2 reals), count
    (integer), mode (enumeration off/slow/fast), enable (boolean), label (string)."""

    OUTPUTS = (
        PortSpec("u", SCALAR, "Scalar"),
        PortSpec("w", ("value[0]", "value[1]"), "Vector"),
        PortSpec("count", SCALAR, "Scalar", kinds=("integer",)),
        PortSpec("mode", ("mode",), "Scalar", (1.0,), kinds=("enumeration",), items=MODE_ITEMS),
        PortSpec("enable", SCALAR, "Scalar", (1.0,), kinds=("boolean",)),
        PortSpec("label", SCALAR, "Scalar", ("",), kinds=("string",)),
    )

    def initialize(self, start_ns):
        return typed_values(0)

    def step(self, t_ns, inputs):
        return typed_values(round(t_ns / self.period_ns))


def host_setpoints(n):
    """The n-th (4 ms) message of :class:`HostSetpoints`: a heartbeat counter (1 at n = 0) and,
    after 1 s, needle insertion (5 mm/s) and roll ramps."""
    after = max(n * 0.004 - 1.0, 0.0)
    return {
        "insertion_mm": [5.0 * after],
        "base_roll_rad": [2.0 * 3.141592653589793 * after + 0.5 * math.sin(3.0 * after)],
        "heartbeat": [float(n + 1)],
    }


class HostSetpoints(Component):
    """What a host's setpoint generator sends the transmission, step by step
    (:func:`host_setpoints`). Outputs: insertion_mm, base_roll_rad, heartbeat. Rate: 4 ms."""

    OUTPUTS = (
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar"),
        PortSpec("base_roll_rad", ("roll_rad",), "Scalar"),
        PortSpec("heartbeat", ("count",), "Scalar"),
    )

    def step(self, t_ns, inputs):
        return host_setpoints(round(t_ns / self.period_ns))


class Unsaveable(Noise):
    """:class:`Noise` holding something a checkpoint cannot save (an open handle)."""

    def __init__(self, name, period_ns, params, ctx):
        super().__init__(name, period_ns, params, ctx)
        self.handle = open(__file__, "rb")  # noqa: SIM115 - held for the run

    def terminate(self):
        self.handle.close()


class Blowup(Component):
    """Counts its steps, then outputs infinity from step ``after + 1`` on. Outputs: count."""

    OUTPUTS = (PortSpec("count", SCALAR, "Scalar"),)
    PARAMETERS = (ParamSpec("after", 3, kind="int"),)

    def initialize(self, start_ns):
        self.n = 0
        return {}

    def step(self, t_ns, inputs):
        self.n += 1
        return {"count": [self.n if self.n <= self.params["after"] else float("inf")]}


class Raises(Component):
    """A component with a bug: its first step raises ValueError. Inputs: x."""

    INPUTS = (PortSpec("x", SCALAR, "Scalar"),)
    PARAMETERS = (ParamSpec("threshold", 3.0),)

    def step(self, t_ns, inputs):
        raise ValueError(f"a bug in the component (threshold {self.params['threshold']:g})")
