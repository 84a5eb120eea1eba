"""Tracking: electromagnetic tracker models (the first hardware swap)."""

from components.tracking.aurora import AuroraTracker

__all__ = ["AuroraTracker"]
