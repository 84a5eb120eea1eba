"""The needle plant: constant-curvature kinematics (seed chapter 4.1.1).

The FMU ``fmus/needle`` runs the C generated from :mod:`components.needle.model`.
"""

from components.needle.model import KINDS, NeedleModel, step_functions, substep_count

__all__ = ["KINDS", "NeedleModel", "step_functions", "substep_count"]
