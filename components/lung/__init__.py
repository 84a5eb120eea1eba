"""Lung: breathing-driven tissue motion (the ventilator itself is the ``lung`` FMU, fmus/lung/)."""

from components.lung.field import (
    DEFAULT_PARAMS,
    LungFieldError,
    LungFieldParams,
    TissueMotion,
    displacement_jacobian,
    displacement_mm,
    inspiration_field_mm,
)

__all__ = [
    "DEFAULT_PARAMS",
    "LungFieldError",
    "LungFieldParams",
    "TissueMotion",
    "displacement_jacobian",
    "displacement_mm",
    "inspiration_field_mm",
]
