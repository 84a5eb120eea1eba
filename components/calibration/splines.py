"""Smoothing splines with MATLAB ``csaps`` smoothing parameters (seed section 4.4.1.1).

MATLAB's ``csaps(x, y, p)`` minimises ``p sum_i (y_i - f(x_i))^2 + (1 - p) int f''(x)^2 dx``;
scipy's :func:`scipy.interpolate.make_smoothing_spline` minimises
``sum_i (y_i - f(x_i))^2 + lam int f''(x)^2 dx``. Dividing the first by ``p``: the same spline
for ``lam = (1 - p) / p``, **in the units of x**. The roughness integral scales with the abscissa:
with ``x = t / dt`` (sample index, unit spacing) ``int f_x''^2 dx = dt^3 int f_t''^2 dt``, so a
``p`` stated for unit spacing is ``lam = (1 - p) / p * dt^3`` on a time axis in seconds.

The seed's values (0.5 for the insertion speed, 0.88 for the rotation speed) are read here as
unit-spacing (sample index) values: on a time axis in seconds, p = 0.88 at 40 Hz smears a
2 pi rad/s flip by tens of degrees of roll (docs/calibration.md), which no steering record would
accept. :data:`SPACING_UNITS` names both readings.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline, make_smoothing_spline

SPACING_UNITS = ("samples", "seconds")
"""What the abscissa of a csaps ``p`` is: the sample index (unit spacing) or time in s."""


def csaps_lam(p: float, spacing_unit: str = "samples", sample_period_s: float = 1.0) -> float:
    """scipy ``lam`` (for an abscissa in seconds) of a MATLAB csaps smoothing parameter ``p``.

    Parameters
    ----------
    p : float
        csaps smoothing parameter, in (0, 1]; 1 interpolates.
    spacing_unit : {"samples", "seconds"}
        The abscissa ``p`` was chosen for: the sample index (unit spacing) or seconds.
    sample_period_s : float
        The samples' period, s (used for ``"samples"``).

    Returns
    -------
    float
        ``lam`` for :func:`scipy.interpolate.make_smoothing_spline` on a time axis in seconds.
    """
    if not 0.0 < p <= 1.0:
        raise ValueError(f"Expected a csaps p in (0, 1], got {p!r}")
    if spacing_unit not in SPACING_UNITS:
        raise ValueError(f"Expected spacing_unit in {SPACING_UNITS}, got {spacing_unit!r}")
    lam = (1.0 - p) / p
    if spacing_unit == "samples":
        lam *= sample_period_s**3
    return lam


def smoothing_spline(
    t_s: np.ndarray, y: np.ndarray, p: float, spacing_unit: str = "samples"
) -> BSpline:
    """The csaps-``p`` smoothing spline of ``y(t_s)`` (``t_s`` increasing, in s).

    For ``"samples"`` the period is the mean spacing of ``t_s``.
    """
    t_s = np.asarray(t_s, dtype=float)
    period = float(np.mean(np.diff(t_s)))
    return make_smoothing_spline(
        t_s, np.asarray(y, dtype=float), lam=csaps_lam(p, spacing_unit, period)
    )
