"""The tissue's hold on the needle: a curvature scale per insertion and along the path.

A truth model (the robot never sees it): the needle FMU's ``curvature_scale`` input multiplies the
needle's curvature (unicycle, bicycle, kinked: radius / scale; flexure: the tissue torque gains
``c_n``, ``c_b``, ``c_t`` times scale, which scales the settled curvature with the hinge at its
stop). The scale at inserted length ``s`` is

    scale(s) = mean_scale * exp(sigma_0 z_0) * layer(s) * septum(s)

- ``exp(sigma_0 z_0)``: one draw per insertion (``per_insertion_std``): the needle meets another
  piece of gelatin or lung each time (a batch, a place, a lobe);
- ``layer(s)``: piecewise-constant layers whose lengths are exponential with mean
  ``layer_length_mm``, each with its own factor ``exp(sigma_l z_l)`` (``layer_std``): parenchyma of
  varying inflation and density along the path;
- ``septum(s)``: thin walls of tougher tissue (``septum_width_mm`` wide, factor
  ``septum_factor``), spaced uniformly in ``septum_spacing_mm``: the interlobular septa that bound
  the lung's secondary lobules (1 to 2.5 cm across in human lungs); ex vivo they fill with blood
  and lymph postmortem (seed section 2.3.4).

The tissue also grips the needle's shaft in rotation, and no two insertions grip alike (seed
section 3.1.1: "the torsional deadband range and position within that range are in fact
constantly changing as the needle is inserted"): ``friction_scale``, drawn once per insertion
with log-std ``friction_std``, goes to the torsion FMU's ``friction_scale`` input (the helical
model's whole band scales with it).

``mean_scale`` carries the tissue's own radius: the needle's parameters give its radius in gelatin
(scale 1), the inflated lung's tighter radius is ``r_gelatin / r_lung`` (seed section 2.2: 65 mm in
inflated lung). Every draw comes from ``ctx.rng`` at :meth:`TissueCurvature.initialize`, so a seed
fixes the whole profile; the profile extends to ``max_insertion_mm`` (beyond it the last layer
holds).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec


class TissueCurvature(Component):
    """The needle's curvature scale along the inserted length (a truth model; module docstring).

    Inputs
    ------
    insertion_mm : Scalar (value,)
        Inserted length in the tissue, mm (the transmission's ``needle_insertion_mm``, or the
        tissue coupling's ``effective_insertion_mm``); below 0 reads as 0.

    Outputs
    -------
    curvature_scale : Scalar (value,)
        The scale at that length (to the needle FMU's ``curvature_scale``); truth.
    friction_scale : Scalar (value,)
        This insertion's factor on the torsional friction (to the torsion FMU's
        ``friction_scale``); truth.

    Rate
    ----
    That of the needle FMU (4 ms).

    Parameters
    ----------
    mean_scale : float
        The tissue's scale relative to the needle's own parameters (default 1).
    per_insertion_std : float
        Std of the log of the per-insertion factor (default 0).
    layer_length_mm : float
        Mean layer length, mm (default 0: one homogeneous layer).
    layer_std : float
        Std of the log of each layer's factor (default 0).
    septum_spacing_mm : list of 2 floats
        Range of the spacing between septa, mm (default [0, 0]: no septa).
    septum_width_mm : float
        Width of a septum along the path, mm (default 1).
    septum_factor : float
        Factor on the scale inside a septum (default 1).
    max_insertion_mm : float
        Length of the drawn profile, mm (default 200).
    friction_std : float
        Log-std of the per-insertion torsional friction factor (default 0).
    """

    ROLE = "model"

    INPUTS = (PortSpec("insertion_mm", ("value",), "Scalar", (0.0,), "inserted length, mm"),)
    OUTPUTS = (
        PortSpec("curvature_scale", ("value",), "Scalar", (1.0,), "tissue scale of curvature"),
        PortSpec("friction_scale", ("value",), "Scalar", (1.0,), "factor on torsional friction"),
    )
    PARAMETERS = (
        ParamSpec("mean_scale", 1.0, "float", "", "tissue scale of the curvature", minimum=0.0),
        ParamSpec("per_insertion_std", 0.0, "float", "", "log-std per insertion", minimum=0.0),
        ParamSpec("layer_length_mm", 0.0, "float", "mm", "mean layer length", minimum=0.0),
        ParamSpec("layer_std", 0.0, "float", "", "log-std of a layer's factor", minimum=0.0),
        ParamSpec("septum_spacing_mm", [0.0, 0.0], "list", "mm", "septum spacing range", size=2),
        ParamSpec("septum_width_mm", 1.0, "float", "mm", "septum width", minimum=0.0),
        ParamSpec("septum_factor", 1.0, "float", "", "factor inside a septum", minimum=0.0),
        ParamSpec("max_insertion_mm", 200.0, "float", "mm", "length of the profile", minimum=0.0),
        ParamSpec("friction_std", 0.0, "float", "", "log-std of the friction factor", minimum=0.0),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self._edges = np.zeros(0)
        self._factors = np.ones(1)
        self._septa = np.zeros(0)
        self._base = float(self.params["mean_scale"])
        self.scale_min = self.scale_max = self._base
        self.friction = 1.0

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = []
        if not params["mean_scale"] > 0.0:
            problems.append(f"mean_scale: expected a number > 0, got {params['mean_scale']!r}")
        low, high = params["septum_spacing_mm"]
        if not (low == high == 0.0 or 0.0 < low <= high):
            problems.append(
                f"septum_spacing_mm: expected [0, 0] (no septa) or 0 < low <= high (mm), "
                f"got {params['septum_spacing_mm']!r}"
            )
        if not params["septum_factor"] > 0.0:
            problems.append(
                f"septum_factor: expected a number > 0, got {params['septum_factor']!r}"
            )
        return problems

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        p = self.params
        rng = self.ctx.rng
        length = p["max_insertion_mm"]
        self._base = p["mean_scale"] * float(np.exp(p["per_insertion_std"] * rng.standard_normal()))
        edges: list[float] = []
        if p["layer_length_mm"] > 0.0:
            at = float(rng.exponential(p["layer_length_mm"]))
            while at < length:
                edges.append(at)
                at += float(rng.exponential(p["layer_length_mm"]))
        self._edges = np.asarray(edges)
        self._factors = np.exp(p["layer_std"] * rng.standard_normal(len(edges) + 1))
        septa: list[float] = []
        low, high = p["septum_spacing_mm"]
        if high > 0.0:
            at = float(rng.uniform(0.0, high))
            while at < length:
                septa.append(at)
                at += float(rng.uniform(low, high))
        self._septa = np.asarray(septa)
        # drawn last: a friction spread leaves the curvature profile of a seed as it was
        self.friction = float(np.exp(p["friction_std"] * rng.standard_normal()))
        self.scale_min = self.scale_max = self.scale_at(0.0)
        return {
            "curvature_scale": np.array([self.scale_min]),
            "friction_scale": np.array([self.friction]),
        }

    def scale_at(self, insertion_mm: float) -> float:
        """The curvature scale at an inserted length (mm), after :meth:`initialize`."""
        s = max(float(insertion_mm), 0.0)
        scale = self._base * float(self._factors[int(np.searchsorted(self._edges, s, "right"))])
        if self._septa.size:
            i = int(np.searchsorted(self._septa, s, "right")) - 1
            if i >= 0 and s - self._septa[i] < self.params["septum_width_mm"]:
                scale *= self.params["septum_factor"]
        return scale

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        scale = self.scale_at(float(inputs["insertion_mm"][0]))
        self.scale_min = min(self.scale_min, scale)
        self.scale_max = max(self.scale_max, scale)
        return {"curvature_scale": np.array([scale]), "friction_scale": np.array([self.friction])}

    def metrics(self) -> dict[str, float]:
        return {
            "insertion_scale": self._base,
            "friction_scale": self.friction,
            "scale_min": self.scale_min,
            "scale_max": self.scale_max,
        }
