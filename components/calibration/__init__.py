"""Calibration of the flexure-tip needle model (seed chapter 4.3-4.5).

- :mod:`~components.calibration.steers`: steer designs, ground-truth simulation, the sensors of
  section 4.4 (6DOF base, 5DOF tip), sensor offsets (eqs 4.31-4.32), spline inputs.
- :mod:`~components.calibration.splines`: MATLAB csaps ``p`` to scipy ``lam``.
- :mod:`~components.calibration.flexure`: the weighted least-squares calibration (eqs 4.26-4.30).
- :mod:`~components.calibration.identifiability`: stacked observability ``O_G`` (eqs 4.47-4.48),
  Cohen's d (eq 4.49).
- :mod:`~components.calibration.recorded`: steers in MCAP recordings.
- :mod:`~components.calibration.experiment`: the Table 4.1 / 4.4 experiment.
"""

from components.calibration.flexure import (
    CALIBRATED,
    GROUND_TRUTH,
    PRE_CALIBRATION,
    CalibrationError,
    CalibrationOptions,
    CalibrationResult,
    calibrate,
)
from components.calibration.steers import SensorOffsets, SteerRecord, calibrate_offsets

__all__ = [
    "CALIBRATED",
    "GROUND_TRUTH",
    "PRE_CALIBRATION",
    "CalibrationError",
    "CalibrationOptions",
    "CalibrationResult",
    "SensorOffsets",
    "SteerRecord",
    "calibrate",
    "calibrate_offsets",
]
