"""Live-tracked fiducials and one simulated fiducial registration (seed section 2.2.8).

A :class:`Fiducial` is a 3D-printed marker with 7 spheres and one 6DOF EM sensor glued to it; the
sphere centres are known in the sensor frame from a pre-calibration (eq 2.3). Four of them sit on
the chest wall (in vivo) or lung surface (ex vivo). At registration each sphere is placed in EM by
the sensor's current reading (eq 2.4), and its centre is segmented by hand in the CT image.

Error sources (:class:`FiducialNoise`):

- ``fle_ct_mm``: independent Gaussian error of each segmented sphere centre in CT, per axis;
- ``sensor_std_mm`` and ``sensor_std_deg``: a 6DOF pose error of each fiducial's sensor, per
  component, SHARED by that fiducial's 7 spheres (they move with the sensor reading through
  eq 2.4). It lumps the EM tracker's noise (NDI 6DOF cube: 0.28 mm, 0.17 deg per component, see
  :data:`components.tracking.aurora.NOISE_PRESETS`) with the fiducial's own motion between the CT
  scan and the registration: skin and chest wall shift, lung deformation under a glued marker,
  which in the seed dominate. Position error is added in EM axes, rotation error composed in the
  sensor frame (as :class:`~components.tracking.aurora.AuroraTracker` does for 6DOF).

The pinned levels :data:`LIVE_FIDUCIAL_NOISE` (shared error) and :data:`INDEPENDENT_NOISE`
(independent sphere error only) both give an FRE of 3.0-4.0 mm, the seed's typical value
(section 2.3.4).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from components.registration.point import (
    fiducial_registration_error_mm,
    fle_sq_from_fre_sq,
    predicted_tre_sq_mm2,
    register_points,
)
from components.registration.transforms import (
    RegistrationError,
    as_transform,
    make_transform,
    transform_points,
)
from components.rotations import quat_from_rotvec, quat_to_matrix

SPHERES_IN_SENSOR_MM: np.ndarray = np.array(
    [
        [11.0, 0.0, 3.0],
        [5.5, 9.5, 9.0],
        [-5.5, 9.5, 5.0],
        [-11.0, 0.0, 11.0],
        [-5.5, -9.5, 3.0],
        [5.5, -9.5, 8.0],
        [0.0, 0.0, 14.0],
    ]
)
"""Sphere centres of the default fiducial in its sensor frame, mm, shape (7, 3).

Six spheres on a 22 mm hexagon on posts of staggered height (3-11 mm above the base plate, so
the set is not coplanar) and one on a central 14 mm post; the sensor lies at the origin under the
plate, ``z`` out of the skin. Span about 25 mm.
"""


@dataclass(frozen=True)
class Fiducial:
    """A fiducial marker: sphere centres in the frame of its glued 6DOF sensor.

    Attributes
    ----------
    spheres_in_sensor_mm : ndarray, shape (M, 3)
        Sphere centres in the sensor frame, mm (the ``p_i^S`` of eq 2.3); M = 7 by default.
    """

    spheres_in_sensor_mm: np.ndarray = field(default_factory=lambda: SPHERES_IN_SENSOR_MM.copy())

    def __post_init__(self) -> None:
        spheres = np.asarray(self.spheres_in_sensor_mm, dtype=float)
        if spheres.ndim != 2 or spheres.shape[1] != 3 or len(spheres) < 3:
            raise RegistrationError(
                f"Expected sphere centres of shape (M, 3) with M >= 3, got {spheres.shape}"
            )
        object.__setattr__(self, "spheres_in_sensor_mm", spheres)

    @property
    def n_spheres(self) -> int:
        return len(self.spheres_in_sensor_mm)


def calibrate_spheres_in_sensor(sensor2em: ArrayLike, spheres_em_mm: ArrayLike) -> np.ndarray:
    """Sphere centres in the sensor frame from probed EM positions (seed eq 2.3), ``(M, 3)``, mm.

    ``p_i^S = T_s^-1 p_i^EM`` with ``T_s = sensor2em`` read while the spheres were probed.
    """
    sensor2em = as_transform(sensor2em)
    rot = sensor2em[:3, :3]
    return (np.asarray(spheres_em_mm, dtype=float) - sensor2em[:3, 3]) @ rot


def spheres_in_em(sensor2em: ArrayLike, fiducial: Fiducial) -> np.ndarray:
    """Sphere centres in EM from the sensor's current reading (seed eq 2.4), ``(M, 3)``, mm."""
    return transform_points(sensor2em, fiducial.spheres_in_sensor_mm)


@dataclass(frozen=True)
class ChestModel:
    """A synthetic porcine chest in CT: an elliptic cylinder wall and two ellipsoidal lungs.

    CT axes: ``x`` lateral (left +), ``y`` anterior (+), ``z`` cranial (+); mm. Dimensions of a
    40-50 kg pig.
    """

    wall_semi_axis_x_mm: float = 120.0
    wall_semi_axis_y_mm: float = 95.0
    lung_centres_mm: tuple[tuple[float, float, float], ...] = ((-50.0, 0.0, 0.0), (50.0, 0.0, 0.0))
    lung_semi_axes_mm: tuple[float, float, float] = (38.0, 60.0, 75.0)

    def wall_point_and_normal(self, angle_rad: float, z_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Point on the chest wall at polar angle (0: left lateral, pi/2: anterior) and height."""
        a, b = self.wall_semi_axis_x_mm, self.wall_semi_axis_y_mm
        point = np.array([a * np.cos(angle_rad), b * np.sin(angle_rad), z_mm])
        normal = np.array([np.cos(angle_rad) / a, np.sin(angle_rad) / b, 0.0])
        return point, normal / np.linalg.norm(normal)

    def sample_lung_target(self, rng: np.random.Generator) -> np.ndarray:
        """A target uniformly distributed in one of the two lungs (chosen at random), mm, (3,)."""
        centre = np.asarray(self.lung_centres_mm[int(rng.integers(len(self.lung_centres_mm)))])
        while True:
            u = rng.uniform(-1.0, 1.0, 3)
            if u @ u <= 1.0:
                return centre + u * np.asarray(self.lung_semi_axes_mm)


DEFAULT_PLACEMENT: tuple[tuple[float, float], ...] = (
    (np.deg2rad(50.0), 45.0),
    (np.deg2rad(130.0), 45.0),
    (np.deg2rad(60.0), -55.0),
    (np.deg2rad(120.0), -50.0),
)
"""``(angle rad, z mm)`` on the chest wall of the 4 fiducials: anterolateral, cranial and caudal."""


def place_fiducials(
    chest: ChestModel,
    placement: Sequence[tuple[float, float]] = DEFAULT_PLACEMENT,
    rng: np.random.Generator | None = None,
    jitter_deg: float = 0.0,
    jitter_mm: float = 0.0,
) -> list[np.ndarray]:
    """Poses ``fiducial2ct`` (sensor frames) of fiducials glued to the chest wall, each ``(4, 4)``.

    Each sensor's ``z`` is the outward wall normal and its ``x`` points cranially; with ``rng``,
    the polar angle, height and spin about the normal get uniform jitter of ``+-jitter_deg`` and
    ``+-jitter_mm``.
    """
    poses = []
    for angle, z in placement:
        spin = 0.0
        if rng is not None:
            angle = angle + np.deg2rad(rng.uniform(-jitter_deg, jitter_deg))
            z = z + rng.uniform(-jitter_mm, jitter_mm)
            spin = np.deg2rad(rng.uniform(-3.0 * jitter_deg, 3.0 * jitter_deg))
        origin, normal = chest.wall_point_and_normal(angle, z)
        x_axis = np.array([0.0, 0.0, 1.0])
        y_axis = np.cross(normal, x_axis)
        frame = np.column_stack([x_axis, y_axis, normal])
        spin_rot = quat_to_matrix(quat_from_rotvec([0.0, 0.0, spin]))
        poses.append(make_transform(frame @ spin_rot, origin))
    return poses


@dataclass(frozen=True)
class FiducialNoise:
    """Error sources of a live-fiducial registration (see the module docstring); stds per axis.

    Attributes
    ----------
    fle_ct_mm : float
        Std of each sphere centre's CT segmentation error, per axis, mm (independent per sphere).
    sensor_std_mm : float
        Std of each fiducial's sensor position error, per axis, mm (shared by its spheres).
    sensor_std_deg : float
        Std of each component of each fiducial's sensor rotation error (rotation vector), deg
        (shared by its spheres).
    """

    fle_ct_mm: float = 0.0
    sensor_std_mm: float = 0.0
    sensor_std_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("fle_ct_mm", "sensor_std_mm", "sensor_std_deg"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise RegistrationError(f"Expected {name} >= 0, got {value}")

    def expected_fle_sq_mm2(self, fiducial: Fiducial) -> float:
        """Expected squared FLE per sphere, averaged over the fiducial's spheres, mm^2.

        ``3 fle_ct^2 + 3 sensor_std^2 + 2 sigma_rot^2 mean|p^S|^2`` (a small rotation error
        ``w`` moves a sphere at ``p^S`` by ``w x p^S``, ``E|w x p|^2 = 2 sigma^2 |p|^2``). This is
        the FLE eq 2.7 would need if all errors were independent; the shared part is not.
        """
        sigma_rot = np.deg2rad(self.sensor_std_deg)
        lever_sq = float(np.mean(np.sum(fiducial.spheres_in_sensor_mm**2, axis=1)))
        return 3.0 * self.fle_ct_mm**2 + 3.0 * self.sensor_std_mm**2 + 2.0 * sigma_rot**2 * lever_sq


INDEPENDENT_NOISE = FiducialNoise(fle_ct_mm=2.1)
"""Independent sphere error only, sized to the seed's FRE: per-axis 2.1 mm, FRE about 3.5 mm."""

LIVE_FIDUCIAL_NOISE = FiducialNoise(fle_ct_mm=1.0, sensor_std_mm=2.4, sensor_std_deg=3.0)
"""The seed's live-fiducial case: 1.0 mm CT segmentation error per axis (about one voxel) and a
shared 2.4 mm / 3.0 deg per-component pose error per fiducial (tracker noise plus the marker's
motion with the deforming chest wall and lung); FRE about 3.5 mm."""


@dataclass(frozen=True)
class FiducialRegistration:
    """One simulated fiducial registration and its errors.

    Attributes
    ----------
    ct2em_true, ct2em : ndarray, shape (4, 4)
        The true and the registered pose of CT in EM.
    points_ct_mm, points_em_mm : ndarray, shape (N, 3)
        The measured sphere centres: segmented in CT, and placed in EM by the sensors (eq 2.4).
    target_ct_mm : ndarray, shape (3,)
        The target in CT.
    fre_mm : float
        FRE (eq 2.5).
    fle_estimate_mm : float
        ``sqrt(<FLE^2>)`` estimated from this FRE by eq 2.6.
    predicted_tre_mm : float
        ``sqrt(<TRE^2>)`` at the target by eq 2.7 with the FLE estimate.
    predicted_tre_nominal_mm : float
        ``sqrt(<TRE^2>)`` by eq 2.7 with the noise model's expected FLE
        (:meth:`FiducialNoise.expected_fle_sq_mm2`), as if every error were independent.
    true_tre_mm : float
        Distance in EM between the true target and the target mapped by the registration.
    """

    ct2em_true: np.ndarray
    ct2em: np.ndarray
    points_ct_mm: np.ndarray
    points_em_mm: np.ndarray
    target_ct_mm: np.ndarray
    fre_mm: float
    fle_estimate_mm: float
    predicted_tre_mm: float
    predicted_tre_nominal_mm: float
    true_tre_mm: float


def perturb_pose(
    a2b: ArrayLike, rng: np.random.Generator, std_mm: float, std_deg: float
) -> np.ndarray:
    """A 6DOF reading of ``a2b``: Gaussian position noise in ``b`` axes, rotation noise in ``a``.

    Position first, then the rotation vector (3 normals each) are drawn, as the 6DOF tracker does.
    """
    pose = as_transform(a2b)
    normals = rng.standard_normal(6)
    noise_rot = quat_to_matrix(quat_from_rotvec(np.deg2rad(std_deg) * normals[3:]))
    return make_transform(pose[:3, :3] @ noise_rot, pose[:3, 3] + std_mm * normals[:3])


def simulate_fiducial_registration(
    rng: np.random.Generator,
    ct2em_true: ArrayLike,
    fiducial2ct: Sequence[ArrayLike],
    target_ct_mm: ArrayLike,
    noise: FiducialNoise,
    fiducial: Fiducial | None = None,
) -> FiducialRegistration:
    """Simulate one live-fiducial registration of CT to EM and report its errors.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of every error draw: per fiducial its sensor error (6 normals), then its spheres'
        CT errors (3 normals each).
    ct2em_true : array_like, shape (4, 4)
        The true pose of CT in EM.
    fiducial2ct : sequence of array_like, each (4, 4)
        The fiducials' sensor poses in CT (at the time of the scan), e.g. :func:`place_fiducials`.
    target_ct_mm : array_like, shape (3,)
        The target in CT, mm.
    noise : FiducialNoise
        The error sources.
    fiducial : Fiducial, optional
        The marker geometry (default: :data:`SPHERES_IN_SENSOR_MM`).

    Returns
    -------
    FiducialRegistration
    """
    fiducial = fiducial or Fiducial()
    ct2em_true = as_transform(ct2em_true)
    target = np.asarray(target_ct_mm, dtype=float)
    if target.shape != (3,):
        raise RegistrationError(f"Expected target_ct_mm of shape (3,), got {target.shape}")
    if len(fiducial2ct) < 1:
        raise RegistrationError("Expected at least one fiducial pose, got none")
    points_ct, points_em = [], []
    for pose in fiducial2ct:
        sensor2em_true = ct2em_true @ as_transform(pose)
        sensor2em_read = perturb_pose(
            sensor2em_true, rng, noise.sensor_std_mm, noise.sensor_std_deg
        )
        points_em.append(spheres_in_em(sensor2em_read, fiducial))
        truth_ct = transform_points(pose, fiducial.spheres_in_sensor_mm)
        points_ct.append(truth_ct + noise.fle_ct_mm * rng.standard_normal(truth_ct.shape))
    ct = np.concatenate(points_ct)
    em = np.concatenate(points_em)
    ct2em = register_points(ct, em)
    fre = fiducial_registration_error_mm(ct2em, ct, em)
    fle_sq = fle_sq_from_fre_sq(fre**2, len(ct))
    predicted = predicted_tre_sq_mm2(ct, target, fle_sq)
    nominal = predicted_tre_sq_mm2(ct, target, noise.expected_fle_sq_mm2(fiducial))
    true_tre = np.linalg.norm(
        transform_points(ct2em, target) - transform_points(ct2em_true, target)
    )
    return FiducialRegistration(
        ct2em_true=ct2em_true,
        ct2em=ct2em,
        points_ct_mm=ct,
        points_em_mm=em,
        target_ct_mm=target,
        fre_mm=fre,
        fle_estimate_mm=float(np.sqrt(fle_sq)),
        predicted_tre_mm=float(np.sqrt(predicted)),
        predicted_tre_nominal_mm=float(np.sqrt(nominal)),
        true_tre_mm=float(true_tre),
    )
