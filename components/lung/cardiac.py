"""A live lung beyond the ventilator: the heartbeat, and a bronchoscope tip that breathes.

:class:`BeatingTissueCoupling` is :class:`~components.lung.tissue.TissueCoupling` with two more
truth sources of seed section 2.3.5 ("significant movement due to the animal's breathing and
heart motion"):

- **cardiac motion.** The heart pushes the neighbouring lung at its beat, through breath holds
  too. Over the few centimetres of a needle path the twin takes it as a uniform displacement
  ``A exp(-D / decay_mm) sin(2 pi f t + phi) u`` added to the breathing field everywhere (tip,
  target, entry): ``A`` = ``cardiac_amplitude_mm`` at the heart's surface, ``D`` the path's
  distance from it, drawn per run uniformly in ``heart_distance_mm`` (the seed's targets lay in
  both lungs, two left, one right), ``f`` = ``heart_rate_bpm`` / 60, and ``phi`` and the unit
  direction ``u`` drawn per run. Lung tumours near the heart move by a few millimetres with the
  heartbeat in radiotherapy tracking (e.g. Seppenwoolde et al., IJROBP 2002).
- **the scope tip breathes.** The bronchoscope's tip sits in an airway that moves with the lung;
  its proximal end is locked to the bed (seed 2.3.4: the holder arm). A fraction
  ``scope_follow`` of the tissue's displacement at the entry carries the scope tip, so the tissue
  slides along the shaft by only ``(1 - scope_follow)`` of it; ``scope2em`` is where the tip is
  (the distorting metal for :class:`~components.tracking.distortion.DistortedAuroraTracker`).

Approximations: the cardiac displacement is uniform over the path (no gradient, no rotation);
the scope tip's share of the motion is one number.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.lung.tissue import TissueCoupling, _transform
from components.rotations import POINT_FIELDS
from twin.core.component import ComponentContext, ParamSpec, PortSpec


class BeatingTissueCoupling(TissueCoupling):
    """:class:`TissueCoupling` with the heartbeat and the breathing scope tip (module docstring).

    Inputs
    ------
    As :class:`~components.lung.tissue.TissueCoupling`.

    Outputs
    -------
    As :class:`~components.lung.tissue.TissueCoupling`, and

    scope2em : Point (x_mm, y_mm, z_mm)
        The bronchoscope tip (at the entry), EM frame; truth.

    Rate
    ----
    4 ms (the needle's).

    Parameters
    ----------
    Those of :class:`TissueCoupling`, and:

    cardiac_amplitude_mm : float
        Peak cardiac displacement at the heart's surface, mm (default 0: none).
    heart_rate_bpm : float
        Beats per minute (default 90).
    heart_distance_mm : list of 2 floats
        Range of the path's distance from the heart, drawn per run, mm (default [20, 60]).
    cardiac_decay_mm : float
        Length over which the cardiac motion falls by e, mm (default 30).
    scope_follow : float
        Share of the tissue's displacement at the entry that the scope tip follows, in [0, 1]
        (default 0: the scope is bed-fixed, as TissueCoupling).
    """

    OUTPUTS = (
        *TissueCoupling.OUTPUTS,
        PortSpec("scope2em", POINT_FIELDS, "Point", None, "bronchoscope tip, EM frame"),
    )
    PARAMETERS = (
        *TissueCoupling.PARAMETERS,
        ParamSpec("cardiac_amplitude_mm", 0.0, "float", "mm", "cardiac peak, heart", minimum=0.0),
        ParamSpec("heart_rate_bpm", 90.0, "float", "1/min", "heart rate", minimum=0.0),
        ParamSpec("heart_distance_mm", [20.0, 60.0], "list", "mm", "path-heart distance", size=2),
        ParamSpec("cardiac_decay_mm", 30.0, "float", "mm", "cardiac decay length", minimum=0.0),
        ParamSpec("scope_follow", 0.0, "float", "", "scope share of motion", minimum=0.0),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        p = self.params
        rng = ctx.rng
        low, high = p["heart_distance_mm"]
        self.heart_distance_mm = float(rng.uniform(low, high)) if high > low else float(low)
        direction = rng.standard_normal(3)
        self._cardiac_direction = direction / np.linalg.norm(direction)
        self._cardiac_phase = float(rng.uniform(0.0, 2.0 * math.pi))
        self.cardiac_amplitude_mm = p["cardiac_amplitude_mm"] * math.exp(
            -self.heart_distance_mm / p["cardiac_decay_mm"]
        )
        self._time_s = 0.0
        breathing = self.field
        self.field = lambda points, volume, fp: breathing(points, volume, fp) + self._cardiac_mm()

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = TissueCoupling.check_parameters(params)
        low, high = params["heart_distance_mm"]
        if not 0.0 <= low <= high:
            problems.append(
                f"heart_distance_mm: expected 0 <= low <= high (mm), "
                f"got {params['heart_distance_mm']!r}"
            )
        if not params["cardiac_decay_mm"] > 0.0:
            problems.append(
                f"cardiac_decay_mm: expected a number > 0 (mm), got {params['cardiac_decay_mm']!r}"
            )
        if not params["scope_follow"] <= 1.0:
            problems.append(
                f"scope_follow: expected a share in [0, 1], got {params['scope_follow']!r}"
            )
        return problems

    def _cardiac_mm(self) -> np.ndarray:
        if self.cardiac_amplitude_mm == 0.0:
            return np.zeros(3)
        omega = 2.0 * math.pi * self.params["heart_rate_bpm"] / 60.0
        return (
            self.cardiac_amplitude_mm
            * math.sin(omega * self._time_s + self._cardiac_phase)
            * self._cardiac_direction
        )

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        self._time_s = t_ns * 1e-9
        return super().step(t_ns, inputs)

    def couple(self, inputs: Mapping[str, np.ndarray]) -> dict[str, Any]:
        outputs = super().couple(inputs)
        follow = self.params["scope_follow"]
        entry_motion = np.asarray(
            self.field(self.entry_ct[None, :], float(inputs["volume_ml"][0]), self.field_params),
            dtype=float,
        )[0]
        outputs["scope2em"] = _transform(self.ct2em, self.entry_ct + follow * entry_motion)
        if follow > 0.0:
            slide = (1.0 - follow) * float(outputs["tissue_slide_mm"][0])
            insertion = float(inputs["insertion_mm"][0])
            outputs["tissue_slide_mm"] = np.array([slide])
            outputs["effective_insertion_mm"] = np.array([max(insertion - slide, 0.0)])
        return outputs

    def metrics(self) -> dict[str, float]:
        return {
            **super().metrics(),
            "cardiac_amplitude_mm": self.cardiac_amplitude_mm,
            "heart_distance_mm": self.heart_distance_mm,
        }
