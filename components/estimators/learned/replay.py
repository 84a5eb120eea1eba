"""Offline replay: step a real estimator component over a dataset steer, row by row, with
exactly the inputs its service would get in closed loop (the probe's row at that instant).

Used to build AxangNet's axis inputs (the axis machinery of the baselines, measured or eq 3.4)
and to score the baselines on the same steers as the learned estimators.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from components.estimators.learned.dataset import column, columns
from components.rotations import POSE_FIELDS
from components.tracking.aurora import STATUS_FIELDS
from twin.core.component import Component, ComponentContext

SENSORS = {"5dof": ("m5_", "s5_"), "3dof": ("m3_", "s3_")}
PHASE_NAMES = {1.0: "warmup", 2.0: "steer"}


def estimator_inputs(rows: np.ndarray, sensor: str) -> dict[str, np.ndarray]:
    """The estimator input ports of every row (arrays of shape (T, size)) from one sensor."""
    pose_prefix, status_prefix = SENSORS[sensor]
    return {
        "measured_tip2em": rows[:, columns(pose_prefix, POSE_FIELDS)],
        "status": rows[:, columns(status_prefix, STATUS_FIELDS)],
        "insertion_mm": rows[:, [column("insertion_mm")]],
        "base_roll_rad": rows[:, [column("base_roll_rad")]],
    }


def true_poses(rows: np.ndarray) -> np.ndarray:
    return rows[:, columns("true_", POSE_FIELDS)]


def steer_mask(rows: np.ndarray) -> np.ndarray:
    """Rows of the steer phase (the ones the closed loop's AngularErrorMonitor scores)."""
    return rows[:, column("phase")] == 2.0


def replay(
    cls: type[Component], params: Mapping[str, Any], rows: np.ndarray, sensor: str, name: str
) -> dict[str, np.ndarray]:
    """Build ``cls`` as the scenarios do (period 25 ms, seed 0), step it over ``rows``; return
    each output stacked over the rows, shape (T, size)."""
    ctx = ComponentContext(name, 0)
    component = cls(name, 25_000_000, dict(params), ctx)
    inputs = estimator_inputs(rows, sensor)
    component.initialize(0)
    outputs: dict[str, list[np.ndarray]] = {}
    held = {p.name: p.initial_value() for p in component.OUTPUTS}
    for k in range(rows.shape[0]):
        ctx.phase = PHASE_NAMES.get(float(rows[k, column("phase")]), "")
        step = component.step(k * 25_000_000, {n: v[k] for n, v in inputs.items()}) or {}
        for port, value in step.items():
            held[port] = np.asarray(value, dtype=float).reshape(-1)
        for port, value in held.items():
            outputs.setdefault(port, []).append(value)
    component.terminate()
    return {port: np.stack(values) for port, values in outputs.items()}
