"""Learned tip-orientation estimators (seed sections 3.3-3.8): twin-made datasets, AxangNet
(5DOF: roll from the measured axis and the base roll) and QuatNet3D (3DOF: the full orientation
from positions), their training, their bus services and their offline evaluation beside the
model-based baselines. See ``docs/learned-estimators.md``.

Torch is imported only by the modules that need it (``models``, ``train``, ``services``).
"""

from components.estimators.learned.probe import PROBE_FIELDS, DatasetProbe, WarmupTimer

__all__ = ["PROBE_FIELDS", "DatasetProbe", "WarmupTimer"]
