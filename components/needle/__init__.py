"""The needle plant (seed chapter 4): unicycle, bicycle, kinked-tip and flexure-tip models from
one CasADi source, the host-side setpoint generator, the stop rule and the steer monitor.

The FMU ``fmus/needle`` runs the C generated from :mod:`components.needle.model`.
"""

from components.needle.model import (
    FLEXURE_DEFAULTS,
    FLEXURE_PARAMS,
    KINDS,
    HingeLimitError,
    NeedleModel,
    simulate,
    step_functions,
    substep_count,
)
from components.needle.monitor import SteerMonitor
from components.needle.setpoint import SetpointGenerator
from components.needle.stop import StopRule

__all__ = [
    "FLEXURE_DEFAULTS",
    "FLEXURE_PARAMS",
    "KINDS",
    "HingeLimitError",
    "NeedleModel",
    "SetpointGenerator",
    "SteerMonitor",
    "StopRule",
    "simulate",
    "step_functions",
    "substep_count",
]
