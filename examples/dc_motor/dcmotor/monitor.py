"""Scoring the speed loop on the true shaft (a scorer: nothing it outputs feeds a decision)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from dcmotor.plant import SHAFT, SPEED
from twin.core.component import Component, ParamSpec, PortSpec


class SpeedMonitor(Component):
    """Step response and load rejection of the true shaft speed.

    Raises ``settled`` once the speed has stayed within ``band_pct`` of a non-zero reference for
    ``hold_s``; the scenario's next phase (the load) starts there.

    Inputs
    ------
    setpoint : Speed (speed_rad_per_s)
    shaft : Shaft (speed_rad_per_s, angle_rad, current_a)
        The true shaft.

    Rate
    ----
    The scenario's period (1 ms).

    Parameters
    ----------
    band_pct : float
        Settling band, % of the reference.
    hold_s : float
        How long the speed must stay in the band (s).

    Metrics
    -------
    rise_time_s (10 % to 90 % of the reference), overshoot_pct, settling_time_s (from the step to
    the start of the ``hold_s`` in the band), steady_error_rad_per_s (mean absolute error over
    that hold), load_dip_rad_per_s (the largest drop below the reference once loaded),
    load_rms_error_rad_per_s, recovery_s (from the load until back in the band), peak_current_a.
    """

    ROLE = "scorer"  # it reads the true shaft (twin.core.truth)
    INPUTS = (PortSpec("setpoint", SPEED, "Speed"), SHAFT)
    PARAMETERS = (
        ParamSpec("band_pct", 2.0, unit="%", minimum=0.0, description="settling band"),
        ParamSpec("hold_s", 0.05, unit="s", minimum=0.0, description="time in the band"),
    )

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.step_ns: int | None = None
        self.t10 = self.t90 = None
        self.peak = -math.inf
        self.in_band_since: int | None = None
        self.hold_errors: list[float] = []
        self.settled_ns: int | None = None
        self.settle_start_ns: int | None = None
        self.load_ns: int | None = None
        self.back_ns: int | None = None
        self.load_errors: list[float] = []
        self.peak_current = 0.0
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        reference = float(inputs["setpoint"][0])
        speed, _, current = (float(v) for v in inputs["shaft"])
        self.peak_current = max(self.peak_current, abs(current))
        if reference == 0.0:
            return {}
        if self.step_ns is None:
            self.step_ns, self.reference = t_ns, reference
        band = abs(reference) * self.params["band_pct"] / 100.0
        error = reference - speed
        if self.settled_ns is None:
            self._step_response(t_ns, reference, speed, error, band)
        elif self.ctx.phase != self.settled_phase:
            self._loaded(t_ns, error, band)
        return {}

    def _step_response(self, t_ns: int, reference: float, speed: float, error: float, band: float):
        if self.t10 is None and speed >= 0.1 * reference:
            self.t10 = t_ns
        if self.t90 is None and speed >= 0.9 * reference:
            self.t90 = t_ns
        self.peak = max(self.peak, speed)
        if abs(error) <= band:
            if self.in_band_since is None:
                self.in_band_since, self.hold_errors = t_ns, []
            self.hold_errors.append(abs(error))
            if t_ns - self.in_band_since >= round(self.params["hold_s"] * 1e9):
                self.settled_ns, self.settle_start_ns = t_ns, self.in_band_since
                self.settled_phase = self.ctx.phase
                self.ctx.raise_event("settled", speed_rad_per_s=speed)
        else:
            self.in_band_since = None

    def _loaded(self, t_ns: int, error: float, band: float) -> None:
        if self.load_ns is None:
            self.load_ns = t_ns
        self.load_errors.append(error)
        if self.back_ns is None and len(self.load_errors) > 1 and abs(error) <= band:
            self.back_ns = t_ns
        elif self.back_ns is not None and abs(error) > band:
            self.back_ns = None

    def metrics(self) -> dict[str, float]:
        nan = math.nan
        out = {
            "rise_time_s": (self.t90 - self.t10) * 1e-9 if self.t10 and self.t90 else nan,
            "peak_current_a": self.peak_current,
        }
        if self.settled_ns is not None:
            out["settling_time_s"] = (self.settle_start_ns - self.step_ns) * 1e-9
            out["steady_error_rad_per_s"] = float(np.mean(self.hold_errors))
        if self.step_ns is not None:
            out["overshoot_pct"] = max(0.0, (self.peak - self.reference) / self.reference * 100)
        if self.load_errors:
            errors = np.asarray(self.load_errors)
            out["load_dip_rad_per_s"] = float(np.max(errors))
            out["load_rms_error_rad_per_s"] = float(np.sqrt(np.mean(errors**2)))
            out["recovery_s"] = (self.back_ns - self.load_ns) * 1e-9 if self.back_ns else nan
        return out
