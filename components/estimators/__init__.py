"""Estimators of the needle tip pose, their baselines and their referee (seed chapters 2-3).

Services on the bus at 40 Hz, each a pure function of its inputs and its own state:
:class:`TipEKF` (appendix B, 6/5/3DOF), :class:`FiniteDifferenceAxis` (eq 3.4),
:class:`RigidRollEstimator` and :class:`DeadbandLookupEstimator` (baselines). In the master:
:class:`AngularErrorMonitor` (eqs 3.13-3.14). Deadband calibration from a torsion FMU:
:func:`calibrate_deadband`. See ``docs/estimation.md``.
"""

from components.estimators.baselines import (
    DeadbandLookupEstimator,
    FiniteDifferenceAxis,
    RigidRollEstimator,
    finite_difference_axis,
)
from components.estimators.deadband import DeadbandCalibration, DeadbandModel, calibrate_deadband
from components.estimators.ekf import TipEKF
from components.estimators.monitor import AngularErrorMonitor, angular_error_deg

SWAP_CLASSES = {
    "AxangNetEstimator": "components.estimators.learned.services:AxangNetEstimator",
    "QuatNet3DEstimator": "components.estimators.learned.services:QuatNet3DEstimator",
}
"""Estimators ``twin replay --swap estimator=NAME`` finds by name without importing torch here."""

__all__ = [
    "AngularErrorMonitor",
    "DeadbandCalibration",
    "DeadbandLookupEstimator",
    "DeadbandModel",
    "FiniteDifferenceAxis",
    "RigidRollEstimator",
    "SWAP_CLASSES",
    "TipEKF",
    "angular_error_deg",
    "calibrate_deadband",
    "finite_difference_axis",
]
