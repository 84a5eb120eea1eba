"""Lung: breathing-driven tissue motion, the needle in moving tissue, and breath-hold gating
(the ventilator itself is the ``lung`` FMU, fmus/lung/)."""

from components.lung.field import (
    DEFAULT_PARAMS,
    LungFieldError,
    LungFieldParams,
    TissueMotion,
    displacement_jacobian,
    displacement_mm,
    inspiration_field_mm,
)
from components.lung.gating import BreathHoldGate
from components.lung.tissue import TissueCoupling

__all__ = [
    "BreathHoldGate",
    "TissueCoupling",
    "DEFAULT_PARAMS",
    "LungFieldError",
    "LungFieldParams",
    "TissueMotion",
    "displacement_jacobian",
    "displacement_mm",
    "inspiration_field_mm",
]
