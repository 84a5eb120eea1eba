"""Controllers: services that turn tip pose estimates and targets into needle commands."""

from components.controllers.mpc import MPCController, NeedleMPC
from components.controllers.piecewise import Deadband, PiecewiseSlidingModeController
from components.controllers.smc import COMMAND_FIELDS, SlidingModeController, sliding_mode_command

__all__ = [
    "COMMAND_FIELDS",
    "Deadband",
    "MPCController",
    "NeedleMPC",
    "PiecewiseSlidingModeController",
    "SlidingModeController",
    "sliding_mode_command",
]
