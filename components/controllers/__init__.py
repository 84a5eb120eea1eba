"""Controllers: services that turn tip pose estimates and targets into needle commands."""

from components.controllers.smc import COMMAND_FIELDS, SlidingModeController, sliding_mode_command

__all__ = ["COMMAND_FIELDS", "SlidingModeController", "sliding_mode_command"]
