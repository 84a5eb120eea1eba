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


class Unsaveable(Noise):
    """:class:`Noise` holding something a checkpoint cannot save (an open handle)."""

    def __init__(self, name, period_ns, params, ctx):
        super().__init__(name, period_ns, params, ctx)
        self.handle = open(__file__, "rb")  # noqa: SIM115 - held for the run

    def terminate(self):
        self.handle.close()


class World(Component):
    """A truth model: its state grows each step. Outputs: state (truth), reading (measured)."""

    ROLE = "model"
    OUTPUTS = (
        PortSpec("state", SCALAR, "Scalar"),
        PortSpec("reading", SCALAR, "Scalar", truth=False),
    )

    def step(self, t_ns, inputs):
        return {"state": [t_ns / 1e9], "reading": [round(t_ns / 1e9, 1)]}


class Gauge(Component):
    """A sensor: reads the truth, outputs a measurement. Inputs: x. Outputs: measured."""

    ROLE = "sensor"
    INPUTS = (PortSpec("x", SCALAR, "Scalar"),)
    OUTPUTS = (PortSpec("measured", SCALAR, "Scalar"),)

    def step(self, t_ns, inputs):
        return {"measured": [inputs["x"][0] + 0.01]}


class Referee(Component):
    """A scorer: reads anything, raises 'over' past a threshold. Inputs: x. Outputs: score."""

    ROLE = "scorer"
    INPUTS = (PortSpec("x", SCALAR, "Scalar"),)
    OUTPUTS = (PortSpec("score", SCALAR, "Scalar"),)

    def step(self, t_ns, inputs):
        if inputs["x"][0] >= 0.05:
            self.ctx.raise_event("over")
        return {"score": [inputs["x"][0]]}


class Shift(Component):
    """A truth model that moves a point by ``offset_mm`` from ``at_s`` on. Inputs: point.
    Outputs: point (truth). Parameters: offset_mm (3), at_s."""

    ROLE = "model"
    INPUTS = (PortSpec("point", ("x_mm", "y_mm", "z_mm"), "Point"),)
    OUTPUTS = (PortSpec("point", ("x_mm", "y_mm", "z_mm"), "Point"),)
    PARAMETERS = (
        ParamSpec("offset_mm", [0.0, 0.0, 0.0], "list", size=3),
        ParamSpec("at_s", 0.0),
    )

    def set_initial_inputs(self, inputs):
        self.first = inputs["point"]

    def initialize(self, start_ns):
        return {"point": self._moved(start_ns, self.first)}

    def _moved(self, t_ns, point):
        shift = self.params["offset_mm"] if t_ns >= self.params["at_s"] * 1e9 else [0.0] * 3
        return [p + s for p, s in zip(point, shift, strict=True)]

    def step(self, t_ns, inputs):
        return {"point": self._moved(t_ns, inputs["point"])}


class Appears(Component):
    """A point not known before ``at_s`` (``before``: NaN, the port's "not known", or inf),
    then fixed. Outputs: point."""

    OUTPUTS = (PortSpec("point", ("x_mm", "y_mm", "z_mm"), "Point", nan_means_unknown=True),)
    PARAMETERS = (
        ParamSpec("at_s", 0.01),
        ParamSpec("before", "nan", "str", choices=("nan", "inf")),
    )

    def step(self, t_ns, inputs):
        if t_ns < self.params["at_s"] * 1e9:
            return {"point": [float(self.params["before"])] * 3}
        return {"point": [1.0, 2.0, 3.0]}


class AppearsOnAPlainPort(Appears):
    """:class:`Appears` on a port that does not say NaN means "not known". Outputs: point."""

    OUTPUTS = (PortSpec("point", ("x_mm", "y_mm", "z_mm"), "Point"),)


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


class RefusesToStart(Component):
    """Its initialize raises a TwinError, as a component whose hardware is missing does."""

    def initialize(self, start_ns):
        from twin.core.errors import TwinError

        raise TwinError("refuses: its device is not connected")


class CountsOnlyOnceStarted(Component):
    """Its metrics assume initialize ran (they fail with AttributeError if it never did)."""

    OUTPUTS = (PortSpec("count", SCALAR, "Scalar"),)

    def initialize(self, start_ns):
        self.n = 0
        return {}

    def step(self, t_ns, inputs):
        self.n += 1
        return {"count": [self.n]}

    def metrics(self):
        return {"steps": float(self.n)}
