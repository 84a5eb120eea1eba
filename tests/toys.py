"""Toy components for framework tests (importable as ``toys:Name`` once tests/ is on sys.path)."""

from __future__ import annotations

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
