"""Tracking: electromagnetic tracker models (the first hardware swap)."""

from components.tracking.aurora import NOISE_PRESETS, SENSOR_DOF, AuroraTracker, NoisePreset

__all__ = ["NOISE_PRESETS", "SENSOR_DOF", "AuroraTracker", "NoisePreset"]
