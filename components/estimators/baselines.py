"""Unfiltered estimators: the finite-difference axis (eq 3.4) and the two roll baselines.

All three build the orientation the same way, from an axis and a tip roll:
``q = quat_from_z_axis(axis) (x) rot_z(tip_roll)``, the minimal rotation taking ``e_z`` onto the
axis, then turned about the axis by the cumulative tip roll. For a needle that starts along
``e_z`` at roll 0 and moves on one planar arc this is the exact unicycle orientation; on a
general path it differs by the geometric (holonomy) angle between the minimal-rotation frame and
the transported tip frame, which is part of what these baselines get wrong.

Each is a pure function of its inputs and its own state (recent positions, the deadband state).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.estimators.deadband import ROLL_OFFSET, DeadbandModel, deadband_parameters
from components.estimators.ekf import measured_axis
from components.rotations import (
    POSE_FIELDS,
    POSE_IDENTITY,
    join_pose,
    quat_about_z,
    quat_canonical,
    quat_from_z_axis,
    quat_multiply,
    split_pose,
)
from components.tracking.aurora import AXIS_FIELDS, STATUS_FIELDS
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

AXIS_SOURCES: tuple[str, ...] = ("measured", "finite_difference")

_E_Z = np.array([0.0, 0.0, 1.0])


def finite_difference_axis(positions_mm: np.ndarray, window: int) -> np.ndarray | None:
    """Eq 3.4: ``eta_k = (p_k - p_{k-n}) / |p_k - p_{k-n}|`` over the last ``n + 1`` positions.

    Parameters
    ----------
    positions_mm : ndarray, shape (N, 3)
        Positions, oldest first, mm.
    window : int
        n, in samples.

    Returns
    -------
    ndarray, shape (3,), or None
        The unit heading, or None with fewer than ``n + 1`` positions or a zero chord.
    """
    if len(positions_mm) <= window:
        return None
    chord = np.asarray(positions_mm[-1], dtype=float) - np.asarray(positions_mm[-1 - window])
    length = float(np.linalg.norm(chord))
    return chord / length if length > 0.0 else None


def pose_from_axis_and_roll(position: np.ndarray, axis: np.ndarray, tip_roll: float) -> np.ndarray:
    """The pose ``[p, quat_from_z_axis(axis) (x) rot_z(tip_roll)]`` (``qw >= 0``)."""
    quat = quat_canonical(quat_multiply(quat_from_z_axis(axis), quat_about_z(tip_roll)))
    return join_pose(position, quat)


INPUTS = (
    PortSpec("measured_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "tracker pose, EM frame"),
    PortSpec("status", STATUS_FIELDS, "TrackerStatus", (0.0, 1.0, 6.0), "tracker status"),
    PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "commanded insertion, mm"),
    PortSpec("base_roll_rad", ("roll_rad",), "Scalar", None, "commanded base roll, rad"),
)
OUTPUTS = (
    PortSpec("estimated_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "estimated tip pose"),
    PortSpec("axis", AXIS_FIELDS, "Axis", (0.0, 0.0, 1.0), "axis used, EM frame"),
)
AXIS_PARAMETERS = (
    ParamSpec("axis_source", "measured", "str", "", "axis: measured or FD", choices=AXIS_SOURCES),
    ParamSpec("window", 10, "int", "samples", "n of eq 3.4", minimum=1),
    ParamSpec(
        "min_window_insertion_mm",
        0.5,
        "float",
        "mm",
        "hold the FD axis while the window's commanded insertion is below this",
        minimum=0.0,
    ),
    ParamSpec("initial_axis", [0.0, 0.0, 1.0], "list", "", "axis before the first one", size=3),
    ROLL_OFFSET,
)


class _AxisRollEstimator(Component):
    """Shared machinery: the axis (measured or eq 3.4), the latest position, a tip roll."""

    INPUTS = INPUTS
    OUTPUTS = OUTPUTS

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self._reset()

    def _reset(self) -> None:
        window = self.params["window"]
        self.positions: deque[np.ndarray] = deque(maxlen=window + 1)
        self.insertions: deque[float] = deque(maxlen=window + 1)
        self.position = np.zeros(3)
        axis = np.asarray(self.params["initial_axis"], dtype=float)
        self.axis = axis / np.linalg.norm(axis)

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset()
        return {}

    def tip_roll(self, base_roll_rad: float) -> float:
        raise NotImplementedError

    def _update_axis(self, position: np.ndarray, quat: np.ndarray, insertion: float) -> None:
        if self.params["axis_source"] == "measured":
            self.axis = measured_axis(quat)
            return
        self.positions.append(position)
        self.insertions.append(insertion)
        window = self.params["window"]
        if len(self.insertions) <= window:
            return
        if self.insertions[-1] - self.insertions[0] < self.params["min_window_insertion_mm"]:
            return
        axis = finite_difference_axis(np.array(self.positions), window)
        if axis is not None:
            self.axis = axis

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        base_roll = float(np.asarray(inputs["base_roll_rad"]).reshape(-1)[0])
        insertion = float(np.asarray(inputs["insertion_mm"]).reshape(-1)[0])
        tip_roll = self.tip_roll(base_roll) + np.radians(self.params["roll_offset_deg"])
        if np.asarray(inputs["status"])[1] != 0.0:
            position, quat = split_pose(np.asarray(inputs["measured_tip2em"], dtype=float))
            self.position = position.copy()
            self._update_axis(position, quat, insertion)
        pose = pose_from_axis_and_roll(self.position, self.axis, tip_roll)
        return {"estimated_tip2em": pose, "axis": self.axis}


_AXIS_DOC = """
    Inputs
    ------
    measured_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Tracker measurement (the axis of its quaternion for ``axis_source: measured``, its
        positions for ``finite_difference``).
    status : TrackerStatus (rms_mm, visible, dof)
        Samples with ``visible == 0`` are skipped (position and axis held).
    insertion_mm : Scalar (insertion_mm,)
        Commanded cumulative insertion, mm (gates the FD axis).
    base_roll_rad : Scalar (roll_rad,)
        Commanded cumulative base roll, rad.

    Outputs
    -------
    estimated_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Latest measured position, orientation ``quat_from_z_axis(axis) (x) rot_z(tip roll)``.
    axis : Axis (x, y, z)
        The axis used, EM frame.

    Rate
    ----
    40 Hz (25 ms, set by the scenario).

    Parameters
    ----------
    axis_source : str
        ``measured`` (the measured quaternion's z axis; 5DOF/6DOF) or ``finite_difference``
        (eq 3.4 on the measured positions; 3DOF).
    window : int
        n of eq 3.4, samples (default 10; the seed compares 10 and 20).
    min_window_insertion_mm : float
        The FD axis is held while the commanded insertion over the window is below this, mm
        (default 0.5): a chord of pure noise has no heading.
    roll_offset_deg : float
        Registration of the roll: tip roll (EM frame) = estimated roll + offset, deg (default 0;
        the twin's scenarios read it from ``calibration/torsion-stick-slip.json``: 57.35, see
        ``components.estimators.deadband.ROLL_OFFSET``).
    initial_axis : list of 3 floats
        The axis before the first one, EM frame (default [0, 0, 1]: the needle's start).
"""


class FiniteDifferenceAxis(_AxisRollEstimator):
    """Eq 3.4 (seed section 3.6.1): the tip axis from finite differences of 3DOF positions.

    The heading is the chord from ``n`` samples ago to now (default window n = 10; the seed
    compares 10 and 20), the roll is the commanded base roll (torsionally rigid, documented in the
    module docstring), the position the latest measurement.
    """

    PARAMETERS = tuple(
        ParamSpec(p.name, "finite_difference", p.kind, p.unit, p.description, choices=p.choices)
        if p.name == "axis_source"
        else p
        for p in AXIS_PARAMETERS
    )

    def tip_roll(self, base_roll_rad: float) -> float:
        return base_roll_rad


class RigidRollEstimator(_AxisRollEstimator):
    """Baseline: the torsionally rigid needle, tip roll = commanded base roll.

    Orientation from the measured axis (5DOF) or the FD axis (3DOF) plus the base roll.
    """

    PARAMETERS = AXIS_PARAMETERS

    def tip_roll(self, base_roll_rad: float) -> float:
        return base_roll_rad


class DeadbandLookupEstimator(_AxisRollEstimator):
    """Baseline: the deadband model's lookup of the base roll, without filtering.

    Tip roll = base roll + ``r``, with ``r`` the deadband's hysteresis state carried from step to
    step (:class:`components.estimators.deadband.DeadbandModel`), started at
    ``initial_hysteresis``; no measurement corrects it. Extra parameters: ``deadband``,
    ``deadband_deg``, ``left_deg``, ``right_deg``, ``initial_hysteresis``, as the EKF's.
    """

    PARAMETERS = (*AXIS_PARAMETERS, *deadband_parameters())

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        self.deadband: DeadbandModel | None = None
        super().__init__(name, period_ns, params, ctx)

    def _reset(self) -> None:
        super()._reset()
        self.deadband = DeadbandModel.from_params(self.params)
        self.hysteresis_rad = self.deadband.initial_state(
            self.params["initial_hysteresis"], self.params["initial_hysteresis_deg"]
        )
        self.last_base_roll_rad: float | None = None

    def tip_roll(self, base_roll_rad: float) -> float:
        assert self.deadband is not None
        if self.last_base_roll_rad is not None:
            increment = base_roll_rad - self.last_base_roll_rad
            self.hysteresis_rad = self.deadband.step(self.hysteresis_rad, increment)[0]
        self.last_base_roll_rad = base_roll_rad
        return base_roll_rad + self.hysteresis_rad


for _cls in (FiniteDifferenceAxis, RigidRollEstimator, DeadbandLookupEstimator):
    _cls.__doc__ = (_cls.__doc__ or "") + _AXIS_DOC
