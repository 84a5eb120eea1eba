"""The Aurora's static field error and the distortion near the bronchoscope's metal.

An EM tracker's specified accuracy is mostly a static, repeatable error that varies smoothly over
the measurement volume (the field model never fits the generator's real field exactly), not a
fresh random draw per sample: the same place reads wrong by the same amount every time. Its
sample-to-sample jitter is far smaller. :class:`DistortedAuroraTracker` is the
:class:`~components.tracking.aurora.AuroraTracker` (its white noise stays the jitter) with two
static error fields added to the sensor's true pose before it is measured:

- **volume error** ``e_v(x)``: a smooth random field, a sum of ``N_MODES`` plane waves of
  wavelength ``field_wavelength_mm`` with random directions, phases and amplitudes, scaled so
  that its RMS over the volume is ``field_error_mm`` (position, 3D RMS) and ``field_error_deg``
  (orientation, RMS angle of a rotation applied in the EM frame): NDI's accuracy figures for the
  sensor and volume in use (Aurora planar field generator, cube volume: 5DOF 0.70 mm / 0.20 deg,
  6DOF 0.48 mm / 0.30 deg RMS);
- **metal distortion** ``e_m(x)``: eddy currents and ferromagnetic parts of the bronchoscope tip
  (and the Nitinol aiming device) bend the field nearby. A dipole's disturbance decays with the
  cube of the distance, so ``e_m = metal_error_mm * (d_ref / max(d, d_ref))^3 * u`` with ``d`` the
  distance from the metal (``metal_center_mm``, or the ``metal2em`` input when connected: the
  scope tip moves with the breathing), ``d_ref`` = ``metal_reference_mm`` and ``u`` a unit
  direction drawn once per run (orientation alike with ``metal_error_deg``).

The fields are drawn once per run from their own stream, ``SeedSequence([run seed,
sha256(field_stream + "/field")])`` (``field_stream`` defaults to the component's name; trackers
that read the same physical coil, e.g. a 6DOF coil also read as 5DOF, name the same stream and
share the field), so the jitter and dropout streams of :class:`AuroraTracker` are unchanged. The
fields are functions of the sensor's position only: a 5DOF
sensor's report stays roll-blind (the orientation error is a rotation in the EM frame, which
moves the coil axis as a function of the axis, then the base class rounds and measures it).

**Latency** (the Aurora's acquisition, processing and serial transfer): with
``latency_frames: n`` every output is the one measured ``n`` frames earlier (before that, the
initial values), so whatever reads the tracker sees the tip where it was ``n`` periods ago.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.rotations import POINT_FIELDS, quat_from_rotvec, quat_multiply, quat_normalize
from components.tracking.aurora import AuroraTracker
from twin.core.component import ComponentContext, ParamSpec, PortSpec, stream_seed
from twin.core.errors import Problem, ScenarioError

N_MODES = 12
"""Plane waves in the volume error field."""


class SmoothField:
    """A smooth random vector field ``R^3 -> R^3`` with a given RMS (a sum of plane waves).

    ``f(x) = sum_m a_m cos(k_m . x + phi_m)``, ``|k_m| = 2 pi / wavelength``, directions uniform on
    the sphere, phases uniform, ``a_m`` Gaussian vectors scaled so that the field's mean square
    over random positions (``sum |a_m|^2 / 2``) is exactly ``rms^2``.
    """

    def __init__(self, rng: np.random.Generator, rms: float, wavelength_mm: float):
        directions = rng.standard_normal((N_MODES, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        self.k = directions * (2.0 * math.pi / wavelength_mm)
        self.phases = rng.uniform(0.0, 2.0 * math.pi, N_MODES)
        amplitudes = rng.standard_normal((N_MODES, 3))
        mean_square = 0.5 * float(np.sum(amplitudes**2))
        self.amplitudes = amplitudes * (rms / math.sqrt(mean_square) if rms > 0.0 else 0.0)

    def __call__(self, position_mm: np.ndarray) -> np.ndarray:
        return np.cos(self.k @ position_mm + self.phases) @ self.amplitudes


def _unit(rng: np.random.Generator) -> np.ndarray:
    vector = rng.standard_normal(3)
    return vector / np.linalg.norm(vector)


class DistortedAuroraTracker(AuroraTracker):
    """:class:`AuroraTracker` with the static volume error and the metal distortion (module doc).

    Inputs
    ------
    true_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        True pose of the body the sensor is mounted on, EM frame.
    metal2em : Point (x_mm, y_mm, z_mm)
        Where the distorting metal (the bronchoscope tip) is now, EM frame; read only with
        ``metal_moves: true`` (else the metal sits at ``metal_center_mm``).

    Outputs
    -------
    As :class:`AuroraTracker`.

    Rate
    ----
    40 Hz (25 ms).

    Parameters
    ----------
    Those of :class:`AuroraTracker`, and:

    field_error_mm, field_error_deg : float
        RMS of the static volume error: position (3D, mm) and orientation (deg) (default 0).
    field_wavelength_mm : float
        Wavelength of the field's plane waves, mm (default 300).
    metal_error_mm, metal_error_deg : float
        Distortion at ``metal_reference_mm`` from the metal or closer, mm and deg (default 0).
    metal_reference_mm : float
        The distance within which the metal's distortion is at its full size, mm (default 10).
    metal_center_mm : list of 3 floats
        The metal's position, EM frame (default [0, 0, -5]: just behind the needle's launch point
        at the EM origin); with ``metal_moves``, its offset from ``metal2em``.
    metal_moves : bool
        The metal sits at ``metal2em + metal_center_mm`` (default false).
    field_stream : str
        Name of the field's random stream (default: empty, the component's name).
    latency_frames : int
        Frames between the measurement and its output (default 0).
    """

    INPUTS = (
        *AuroraTracker.INPUTS,
        PortSpec("metal2em", POINT_FIELDS, "Point", None, "position of the distorting metal, EM"),
    )
    PARAMETERS = (
        *AuroraTracker.PARAMETERS,
        ParamSpec("field_error_mm", 0.0, "float", "mm", "volume error RMS (3D)", minimum=0.0),
        ParamSpec("field_error_deg", 0.0, "float", "deg", "volume error RMS angle", minimum=0.0),
        ParamSpec("field_wavelength_mm", 300.0, "float", "mm", "field wavelength", minimum=0.0),
        ParamSpec("metal_error_mm", 0.0, "float", "mm", "metal distortion near it", minimum=0.0),
        ParamSpec("metal_error_deg", 0.0, "float", "deg", "metal distortion angle", minimum=0.0),
        ParamSpec("metal_reference_mm", 10.0, "float", "mm", "full-size distance", minimum=0.0),
        ParamSpec("metal_center_mm", [0.0, 0.0, -5.0], "list", "mm", "metal position", size=3),
        ParamSpec("metal_moves", False, "bool", "", "read the metal's position from metal2em"),
        ParamSpec("field_stream", "", "str", "", "random stream of the fields (default: name)"),
        ParamSpec("latency_frames", 0, "int", "", "frames of latency", minimum=0),
    )

    # built from the parameters and the seed, never changed (a checkpoint leaves them out)
    STATIC = (
        *AuroraTracker.STATIC,
        "_position_field",
        "_rotation_field",
        "_metal_direction",
        "_metal_axis",
        "_metal_offset",
        "_metal_rad",
        "_distorted",
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        p = self.params
        for key in ("field_wavelength_mm", "metal_reference_mm"):
            if not p[key] > 0.0:
                raise ScenarioError(
                    f"component {name}",
                    [Problem(f"{name}.{key}: expected a number > 0 (mm), got {p[key]!r}")],
                )
        rng = np.random.default_rng(stream_seed(ctx.seed, f"{p['field_stream'] or name}/field"))
        wavelength = p["field_wavelength_mm"]
        self._position_field = SmoothField(rng, p["field_error_mm"], wavelength)
        self._rotation_field = SmoothField(rng, math.radians(p["field_error_deg"]), wavelength)
        self._metal_direction = _unit(rng)
        self._metal_axis = _unit(rng)
        self._metal_offset = np.asarray(p["metal_center_mm"], dtype=float)
        self._metal_mm = self._metal_offset.copy()
        self._metal_rad = math.radians(p["metal_error_deg"])
        self._distorted = any(
            p[k] > 0.0
            for k in ("field_error_mm", "field_error_deg", "metal_error_mm", "metal_error_deg")
        )
        self.largest_error_mm = 0.0
        self._pending: deque[Mapping[str, Any]] = deque()

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._pending.clear()
        return super().initialize(start_ns)

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        if self.params["metal_moves"]:
            self._metal_mm = np.asarray(inputs["metal2em"], dtype=float) + self._metal_offset
        outputs = super().step(t_ns, inputs)
        frames = self.params["latency_frames"]
        if frames == 0:
            return outputs
        self._pending.append({k: np.array(v, dtype=float) for k, v in outputs.items()})
        if len(self._pending) <= frames:
            return {}
        return self._pending.popleft()

    def static_error(self, position_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The static error at a sensor position: (position error mm, rotation vector rad), EM."""
        p = self.params
        distance = float(np.linalg.norm(position_mm - self._metal_mm))
        decay = (p["metal_reference_mm"] / max(distance, p["metal_reference_mm"])) ** 3
        offset = self._position_field(position_mm) + p["metal_error_mm"] * decay * (
            self._metal_direction
        )
        rotvec = self._rotation_field(position_mm) + self._metal_rad * decay * self._metal_axis
        return offset, rotvec

    def _sensor_pose(self, position: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        position, quat = super()._sensor_pose(position, quat)
        if not self._distorted:
            return position, quat
        offset, rotvec = self.static_error(position)
        self.largest_error_mm = max(self.largest_error_mm, float(np.linalg.norm(offset)))
        return position + offset, quat_normalize(quat_multiply(quat_from_rotvec(rotvec), quat))

    def metrics(self) -> dict[str, float]:
        return {"largest_static_error_mm": self.largest_error_mm}
