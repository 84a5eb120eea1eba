"""An NDI Aurora-like electromagnetic tracker (6DOF or 5DOF coil) or a 3DOF position sensor."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from components.rotations import (
    POSE_FIELDS,
    POSE_IDENTITY,
    join_pose,
    quat_about_z,
    quat_canonical,
    quat_from_rotvec,
    quat_from_z_axis,
    quat_multiply,
    quat_normalize,
    quat_z_axis,
    rotate_vector,
    split_pose,
)
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec, resolve_parameters
from twin.core.errors import Problem, ScenarioError

SENSOR_DOF: dict[str, int] = {"6dof": 6, "5dof": 5, "3dof": 3}
"""Degrees of freedom each sensor kind reports (the ``dof`` field of ``status``)."""

AXIS_FIELDS: tuple[str, ...] = ("x", "y", "z")
"""Fields of an ``Axis`` port: a unit vector in the EM frame."""

STATUS_FIELDS: tuple[str, ...] = ("rms_mm", "visible", "dof")
"""Fields of a ``TrackerStatus`` port."""

FLUOROSCOPE_STD_MM = 0.5
"""sigma_f of seed section 3.7.1, the 3DOF (fluoroscope-like) position noise per axis, mm.

The seed prints "0.5 mm^2" next to N(mu, sigma_f^2); we read 0.5 mm as the standard deviation.
"""

AURORA_VOLUME_SIDE_MM = 500.0
"""Edge of the Aurora planar field generator's cube measurement volume, mm."""

# The 5DOF and 3DOF sensors see the true sensor position and coil axis only after rounding to
# these grids. Composing a pose with a roll about its own z axis changes the last bits of its
# z axis (and of any point on it); without the rounding those bits would reach the output and a
# changed true roll would change it. The grids are far below any noise level (about 1 nm and
# 1.5e-8 rad); powers of two keep the rounding exact.
_POSITION_GRID_MM = 2.0**-20
_AXIS_GRID = 2.0**-26

_E_Z = np.array([0.0, 0.0, 1.0])
_IDENTITY_QUAT = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class NoisePreset:
    """A named noise level: standard deviations per component and the sensors it describes."""

    noise_std_mm: float
    noise_std_deg: float
    sensors: tuple[str, ...]
    source: str


NOISE_PRESETS: dict[str, NoisePreset] = {
    "seed": NoisePreset(0.1, 0.2, ("6dof", "5dof", "3dof"), "seed filter design, sec 4.3, app B"),
    # NDI quotes RMS error magnitudes: the 3D position error and the angle. With independent
    # Gaussian components, a per-component std is the RMS over sqrt(number of components):
    # 3 for the position and the 6DOF rotation vector, 2 for the 5DOF axis tilt.
    "aurora_5dof_cube": NoisePreset(
        0.70 / math.sqrt(3.0), 0.20 / math.sqrt(2.0), ("5dof",), "NDI 5DOF, cube: 0.70 mm/0.20 deg"
    ),
    "aurora_6dof_cube": NoisePreset(
        0.48 / math.sqrt(3.0), 0.30 / math.sqrt(3.0), ("6dof",), "NDI 6DOF, cube: 0.48 mm/0.30 deg"
    ),
    "fluoroscope": NoisePreset(FLUOROSCOPE_STD_MM, 0.0, ("3dof",), "seed sec 3.7.1, sigma_f"),
}
"""The named presets of the ``preset`` parameter (``custom`` is not one: it uses the stds)."""


def _round_to_grid(value: np.ndarray, grid: float) -> np.ndarray:
    return np.round(value / grid) * grid


def volume_depth_mm(position_mm: np.ndarray, center_mm: np.ndarray, side_mm: float) -> float:
    """Distance from a point to the nearest face of an axis-aligned cube, mm (< 0: outside)."""
    return float(0.5 * side_mm - np.max(np.abs(position_mm - center_mm)))


def edge_noise_factor(depth_mm: float, edge_margin_mm: float, edge_noise_gain: float) -> float:
    """Factor on the noise stds at a depth inside the volume: the simple edge model.

    ``1`` deeper than ``edge_margin_mm``; closer to a face it grows quadratically to
    ``1 + edge_noise_gain`` at the face: ``1 + gain * (1 - depth / margin)^2``.
    """
    if depth_mm >= edge_margin_mm:
        return 1.0
    return 1.0 + edge_noise_gain * (1.0 - max(depth_mm, 0.0) / edge_margin_mm) ** 2


class AuroraTracker(Component):
    """One tracked sensor (NDI Aurora 6DOF or 5DOF coil, or a 3DOF position sensor) on a body.

    Each instance is one sensor, mounted at a fixed offset on the body whose true pose it reads
    (the needle tip, the needle base, any frame): put as many in a scenario as there are sensors.
    The sensor's true pose is ``sensor2em = body2em * sensor2body`` with ``sensor2body`` the
    translation ``offset_mm`` (body frame) and the roll ``offset_roll_deg`` about the body's z
    axis. The outputs describe the sensor, not the body: an estimator applies the calibration.

    The seed's sensor offsets (section 4.4.1, eq 4.32) define the model frames from the sensor
    readings, ``N = s_n * (l_n e_z, R_z(theta_n))`` and ``T = s_t * (-l_t e_z, I)``. Mounting is
    the inverse transform: a base sensor on body N has ``offset_mm = [0, 0, -l_n]``,
    ``offset_roll_deg = -theta_n`` (prototype: -8.4 mm, -13.1 deg), a tip sensor on body T has
    ``offset_mm = [0, 0, l_t]`` (2.6 mm), ``offset_roll_deg = 0``.

    Sensors and noise
    -----------------
    ``6dof``: the position gets independent Gaussian noise per axis; the orientation is composed
    in the sensor's own frame with a small rotation whose rotation vector has independent Gaussian
    components, ``R_measured = R_true @ exp([n]x)``; the quaternion has the canonical sign
    ``qw >= 0`` (an exact negation of the truth's when noise is off and its ``qw < 0``).

    ``5dof``: the coil measures its position and its axis (the sensor z axis), not its roll. The
    true axis ``a`` is tilted by ``R_a @ exp([n1, n2, 0]x) @ e_z`` with ``R_a`` the minimal
    rotation taking ``e_z`` to ``a``, so the tilt angle is Rayleigh distributed (each component
    std ``noise_std_deg``) and its direction does not depend on the roll. The reported orientation
    is a pure function of the measured axis ``m``: the minimal rotation taking ``e_z`` onto ``m``
    (:func:`components.rotations.quat_from_z_axis`: ``qz = 0``, ``qw >= 0``; for ``m = -e_z`` the
    half turn about x). Nothing of the true roll reaches any output, bit for bit: the true
    position and axis are first rounded to grids of about 1 nm and 1.5e-8 rad (composing a pose
    with a roll changes their last bits). A 5DOF sensor mounted off the body's z axis does move
    with the body's roll: that is geometry, not a leak.

    ``3dof``: a fluoroscope-like position (seed section 3.7.1, default std sigma_f = 0.5 mm per
    axis); the pose output carries the identity quaternion ``[0, 0, 0, 1]``, which is no
    measurement (``status.dof`` is 3), and ``axis`` is not published (it keeps (0, 0, 1)).

    Random numbers: every step draws six standard normals from ``ctx.rng`` whatever the sensor,
    noise level or visibility (position noise first, then rotation noise; the 5DOF tilt uses the
    first two rotation normals), and one uniform from a child generator spawned from ``ctx.rng``
    for the random dropout. So runs that differ only in noise level, sensor kind, volume or
    dropout probability see the same scaled noise (common random numbers), and the 6DOF stream is
    that of the earlier tracker. A standard deviation of 0 turns that noise off exactly.

    Volume, visibility and RMS
    --------------------------
    With ``volume: cube`` the sensor is visible while its true position lies in the Aurora planar
    field generator's 500 mm cube (``volume_side_mm``), here centred at ``volume_center_mm`` in
    the EM frame (the twin's EM origin is the needle's start, not the generator). Outside it, and
    on a random dropout (probability ``dropout_probability`` per sample), ``status.visible`` is 0
    and ``measured_tip2em``, ``axis`` and ``status.rms_mm`` hold their last visible values (never
    NaN; before the first visible sample: the identity pose, (0, 0, 1) and the interior rms). The
    error grows near the faces: within ``edge_margin_mm`` of the nearest face both noise stds are
    multiplied by ``1 + edge_noise_gain * (1 - depth / edge_margin_mm)^2`` (doubling at the face
    by default; a simple model, not NDI data). ``status.rms_mm`` is the position noise std per
    axis in effect for the sample (the 3D RMS error is sqrt(3) times it).

    Latency
    -------
    The tracker itself reports at its step instant. The Aurora's latency is modelled by the
    scenario connection's ``delay:`` (``tracker.measured_tip2em -> estimator.tip2em: {delay:
    30 ms}``): a step at ``t`` reads the latest value published at or before ``t - delay``.

    Inputs
    ------
    true_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        True pose of the body the sensor is mounted on (the needle tip by default), EM frame.

    Outputs
    -------
    measured_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Measured sensor pose in the EM frame, unit quaternion with ``qw >= 0`` (5DOF: the
        minimal rotation onto the measured axis; 3DOF: identity).
    axis : Axis (x, y, z)
        Measured sensor z axis (coil axis), unit vector in the EM frame (6DOF: the measured
        orientation's z axis; 3DOF: not published).
    status : TrackerStatus (rms_mm, visible, dof)
        The per-sample RMS error indicator (position noise std per axis in effect, mm), the
        visibility flag (1: visible, 0: out of volume or dropped out) and the sensor's DOF.

    Rate
    ----
    40 Hz (period 25 ms, set by the scenario), the Aurora's update rate.

    Parameters
    ----------
    sensor : str
        ``"6dof"`` (default), ``"5dof"`` or ``"3dof"``.
    preset : str
        Noise level. ``"custom"`` (default) takes ``noise_std_mm`` and ``noise_std_deg``; a named
        preset of :data:`NOISE_PRESETS` sets both: ``"seed"`` (0.1 mm, 0.2 deg per component),
        ``"aurora_5dof_cube"`` (0.70 mm / 0.20 deg RMS, 5dof only), ``"aurora_6dof_cube"``
        (0.48 mm / 0.30 deg RMS, 6dof only), ``"fluoroscope"`` (0.5 mm, 3dof only). An explicitly
        given ``noise_std_mm`` or ``noise_std_deg`` overrides the preset's value.
    noise_std_mm : float
        Position noise std per axis, mm (default 0.1, the seed's filter design; for ``3dof``
        with preset ``custom`` the default is sigma_f = 0.5).
    noise_std_deg : float
        Std of each rotation-noise component, deg (default 0.2); no effect for ``3dof``.
    offset_mm : list of 3 floats
        Sensor origin in the body frame, mm (default [0, 0, 0]).
    offset_roll_deg : float
        Sensor roll about the body's z axis, deg (default 0).
    volume : str
        ``"cube"`` (default) or ``"unbounded"`` (always visible, no edge growth).
    volume_center_mm : list of 3 floats
        Centre of the cube in the EM frame, mm (default [0, 0, 0]).
    volume_side_mm : float
        Edge length of the cube, mm (default 500, the Aurora planar field generator's cube).
    edge_margin_mm : float
        Depth below a face over which the noise grows, mm (default 50; 0: no growth).
    edge_noise_gain : float
        Relative noise growth at a face (default 1: the stds double).
    dropout_probability : float
        Probability that a sample drops out at random, in [0, 1] (default 0).
    """

    ROLE = "sensor"
    HARDWARE_ADAPTER = "components.hardware.aurora:AuroraAdapter"
    """What ``source: hardware`` swaps in: the NDI Aurora through sksurgerynditracker."""
    INPUTS = (
        PortSpec(
            "true_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true pose of the body, EM frame"
        ),
    )
    OUTPUTS = (
        PortSpec(
            "measured_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "measured sensor pose, EM frame"
        ),
        PortSpec("axis", AXIS_FIELDS, "Axis", (0.0, 0.0, 1.0), "measured coil axis, EM frame"),
        PortSpec(
            "status",
            STATUS_FIELDS,
            "TrackerStatus",
            (0.0, 1.0, 6.0),
            "per-sample RMS error indicator (mm), visibility flag and sensor DOF",
        ),
    )
    PARAMETERS = (
        ParamSpec("sensor", "6dof", "str", "", "sensor kind", choices=tuple(SENSOR_DOF)),
        ParamSpec(
            "preset",
            "custom",
            "str",
            "",
            "noise preset (custom: use noise_std_mm and noise_std_deg)",
            choices=("custom", *NOISE_PRESETS),
        ),
        ParamSpec("noise_std_mm", 0.1, "float", "mm", "position noise std per axis (3dof: 0.5)"),
        ParamSpec("noise_std_deg", 0.2, "float", "deg", "rotation noise std per component"),
        ParamSpec("offset_mm", [0.0, 0.0, 0.0], "list", "mm", "sensor origin in the body frame"),
        ParamSpec("offset_roll_deg", 0.0, "float", "deg", "sensor roll about the body z axis"),
        ParamSpec("volume", "cube", "str", "", "measurement volume", choices=("cube", "unbounded")),
        ParamSpec("volume_center_mm", [0.0, 0.0, 0.0], "list", "mm", "cube centre, EM frame"),
        ParamSpec("volume_side_mm", AURORA_VOLUME_SIDE_MM, "float", "mm", "cube edge length"),
        ParamSpec("edge_margin_mm", 50.0, "float", "mm", "depth over which the noise grows"),
        ParamSpec("edge_noise_gain", 1.0, "float", "", "relative noise growth at a face"),
        ParamSpec("dropout_probability", 0.0, "float", "", "random dropout probability"),
    )

    STATIC = (
        "sensor",
        "dof",
        "noise_std_mm",
        "noise_std_rad",
        "offset_mm",
        "offset_quat",
        "_mounted_at_origin",
        "bounded",
        "volume_center_mm",
        "volume_side_mm",
        "edge_margin_mm",
        "edge_noise_gain",
        "dropout_probability",
    )
    # built from the parameters: not saved in checkpoints (twin.state)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        resolved, problems = resolve_parameters(self.describe(), params, name)
        problems += _check_parameters(name, resolved, params)
        if problems:
            raise ScenarioError(f"component {name}", [Problem(p) for p in problems])
        super().__init__(name, period_ns, resolved, ctx)
        self.sensor: str = resolved["sensor"]
        self.dof = SENSOR_DOF[self.sensor]
        std_mm, std_deg = _noise_stds(resolved, params)
        self.noise_std_mm = std_mm
        self.noise_std_rad = float(np.deg2rad(std_deg))
        self.offset_mm = np.asarray(resolved["offset_mm"], dtype=float)
        roll_rad = float(np.deg2rad(resolved["offset_roll_deg"]))
        self.offset_quat = quat_about_z(roll_rad)
        self._mounted_at_origin = not np.any(self.offset_mm) and roll_rad == 0.0
        self.bounded = resolved["volume"] == "cube"
        self.volume_center_mm = np.asarray(resolved["volume_center_mm"], dtype=float)
        self.volume_side_mm = float(resolved["volume_side_mm"])
        self.edge_margin_mm = float(resolved["edge_margin_mm"])
        self.edge_noise_gain = float(resolved["edge_noise_gain"])
        self.dropout_probability = float(resolved["dropout_probability"])
        # A child stream, so that the dropout draws never shift the noise draws of ctx.rng.
        self._dropout_rng = ctx.rng.spawn(1)[0]
        self._reset_held()

    def _reset_held(self) -> None:
        self._held_pose = np.array(POSE_IDENTITY)
        self._held_axis = _E_Z.copy()
        self._held_rms_mm = self.noise_std_mm

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset_held()
        return {"status": np.array([self._held_rms_mm, 1.0, float(self.dof)])}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        position, quat = self._sensor_pose(*split_pose(inputs["true_tip2em"]))
        normals = self.ctx.rng.standard_normal(6)
        dropped = self._dropout_rng.random() < self.dropout_probability
        factor = 1.0
        if self.bounded:
            depth = volume_depth_mm(position, self.volume_center_mm, self.volume_side_mm)
            dropped = dropped or depth < 0.0
            factor = edge_noise_factor(depth, self.edge_margin_mm, self.edge_noise_gain)
        if dropped:
            return self._outputs(visible=False)
        std_mm = self.noise_std_mm * factor
        std_rad = self.noise_std_rad * factor
        if self.sensor == "6dof":
            pose, axis = _measure_6dof(position, quat, normals, std_mm, std_rad)
        elif self.sensor == "5dof":
            pose, axis = _measure_5dof(position, quat, normals, std_mm, std_rad)
        else:
            pose, axis = _measure_3dof(position, normals, std_mm), None
        self._held_pose = pose
        self._held_rms_mm = std_mm
        if axis is not None:
            self._held_axis = axis
        return self._outputs(visible=True)

    def _sensor_pose(self, position: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._mounted_at_origin:
            return position, quat
        body = quat_normalize(quat)
        return position + rotate_vector(body, self.offset_mm), quat_multiply(body, self.offset_quat)

    def _outputs(self, visible: bool) -> dict[str, Any]:
        outputs: dict[str, Any] = {
            "measured_tip2em": self._held_pose,
            "status": np.array([self._held_rms_mm, float(visible), float(self.dof)]),
        }
        if self.sensor != "3dof":
            outputs["axis"] = self._held_axis
        return outputs


def _measure_6dof(
    position: np.ndarray, quat: np.ndarray, normals: np.ndarray, std_mm: float, std_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    if std_mm > 0.0:
        position = position + std_mm * normals[:3]
    if std_rad > 0.0:
        noise = quat_from_rotvec(std_rad * normals[3:])
        quat = quat_normalize(quat_multiply(quat_normalize(quat), noise))
    quat = quat_canonical(quat)
    return join_pose(position, quat), quat_z_axis(quat_normalize(quat))


def _measure_5dof(
    position: np.ndarray, quat: np.ndarray, normals: np.ndarray, std_mm: float, std_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    position = _round_to_grid(position, _POSITION_GRID_MM)
    axis = _unit(_round_to_grid(quat_z_axis(quat_normalize(quat)), _AXIS_GRID))
    if std_mm > 0.0:
        position = position + std_mm * normals[:3]
    if std_rad > 0.0:
        tilt = quat_from_rotvec(std_rad * np.array([normals[3], normals[4], 0.0]))
        axis = _unit(quat_z_axis(quat_multiply(quat_from_z_axis(axis), tilt)))
    return join_pose(position, quat_from_z_axis(axis)), axis


def _measure_3dof(position: np.ndarray, normals: np.ndarray, std_mm: float) -> np.ndarray:
    position = _round_to_grid(position, _POSITION_GRID_MM)
    if std_mm > 0.0:
        position = position + std_mm * normals[:3]
    return join_pose(position, _IDENTITY_QUAT)


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / np.linalg.norm(vector)


def _noise_stds(resolved: Mapping[str, Any], given: Mapping[str, Any]) -> tuple[float, float]:
    """Position (mm) and rotation (deg) stds: the preset's, each overridden when given."""
    preset = NOISE_PRESETS.get(resolved["preset"])
    if preset is not None:
        std_mm, std_deg = preset.noise_std_mm, preset.noise_std_deg
    else:
        std_mm = FLUOROSCOPE_STD_MM if resolved["sensor"] == "3dof" else resolved["noise_std_mm"]
        std_deg = resolved["noise_std_deg"]
    if "noise_std_mm" in given:
        std_mm = resolved["noise_std_mm"]
    if "noise_std_deg" in given:
        std_deg = resolved["noise_std_deg"]
    return float(std_mm), float(std_deg)


def _check_parameters(
    name: str, resolved: Mapping[str, Any], given: Mapping[str, Any]
) -> list[str]:
    problems: list[str] = []
    for key in ("noise_std_mm", "noise_std_deg", "edge_margin_mm", "edge_noise_gain"):
        if key in resolved and not resolved[key] >= 0.0:
            problems.append(f"{name}.{key}: expected a number >= 0, got {resolved[key]!r}")
    for key in ("offset_mm", "volume_center_mm"):
        if key in resolved and len(resolved[key]) != 3:
            problems.append(f"{name}.{key}: expected a list of 3 numbers (mm), got {given[key]!r}")
    side = resolved.get("volume_side_mm")
    if side is not None and not side > 0.0:
        problems.append(f"{name}.volume_side_mm: expected a number > 0, got {side!r}")
    probability = resolved.get("dropout_probability")
    if probability is not None and not 0.0 <= probability <= 1.0:
        problems.append(
            f"{name}.dropout_probability: expected a number in [0, 1], got {probability!r}"
        )
    preset = NOISE_PRESETS.get(resolved.get("preset", ""))
    sensor = resolved.get("sensor")
    if preset is not None and sensor in SENSOR_DOF and sensor not in preset.sensors:
        problems.append(
            f"{name}.preset: {resolved['preset']} describes a {' or '.join(preset.sensors)} "
            f"sensor, got sensor {sensor}"
        )
    return problems
