"""Registration of CT to EM (seed section 2.2.8).

- :mod:`~components.registration.transforms`: 4x4 rigid transforms named by direction
  (``ct2em``), pose 7-vector conversion, :class:`RegistrationError`.
- :mod:`~components.registration.point`: rigid point-based registration (eq 2.1), FRE (eq 2.5),
  FLE from FRE (eq 2.6), predicted TRE from the principal axes (eq 2.7).
- :mod:`~components.registration.fiducials`: 7-sphere live-tracked fiducials (eqs 2.3-2.4) on a
  synthetic chest, the error model and one simulated registration.
- :mod:`~components.registration.airway`: a synthetic porcine airway tree and a probe cloud.
- :mod:`~components.registration.icp`: trimmed ICP (eq 2.2).
- :mod:`~components.registration.study`: the seeded Monte Carlo studies.
"""

from components.registration.airway import (
    AirwaySegment,
    AirwayTree,
    LungMotion,
    ProbeSetup,
    porcine_airway_tree,
    probe_point_cloud,
    sample_lung_motion,
)
from components.registration.fiducials import (
    INDEPENDENT_NOISE,
    LIVE_FIDUCIAL_NOISE,
    SPHERES_IN_SENSOR_MM,
    ChestModel,
    Fiducial,
    FiducialNoise,
    FiducialRegistration,
    calibrate_spheres_in_sensor,
    perturb_pose,
    place_fiducials,
    simulate_fiducial_registration,
    spheres_in_em,
)
from components.registration.icp import IcpResult, cloud_rms_mm, icp
from components.registration.point import (
    PrincipalAxes,
    fiducial_registration_error_mm,
    fle_sq_from_fre_sq,
    fre_per_point_mm,
    predicted_tre_sq_mm2,
    principal_axes,
    register_points,
)
from components.registration.stage import RegistrationFit, RegistrationMeasurements
from components.registration.transforms import (
    RegistrationError,
    as_transform,
    invert_transform,
    make_transform,
    pose_from_transform,
    transform_from_pose,
    transform_points,
)

__all__ = [
    "INDEPENDENT_NOISE",
    "LIVE_FIDUCIAL_NOISE",
    "SPHERES_IN_SENSOR_MM",
    "AirwaySegment",
    "AirwayTree",
    "ChestModel",
    "Fiducial",
    "FiducialNoise",
    "FiducialRegistration",
    "IcpResult",
    "LungMotion",
    "PrincipalAxes",
    "ProbeSetup",
    "RegistrationFit",
    "RegistrationError",
    "RegistrationMeasurements",
    "as_transform",
    "calibrate_spheres_in_sensor",
    "cloud_rms_mm",
    "fiducial_registration_error_mm",
    "fle_sq_from_fre_sq",
    "fre_per_point_mm",
    "icp",
    "invert_transform",
    "make_transform",
    "perturb_pose",
    "place_fiducials",
    "porcine_airway_tree",
    "pose_from_transform",
    "predicted_tre_sq_mm2",
    "principal_axes",
    "probe_point_cloud",
    "register_points",
    "sample_lung_motion",
    "simulate_fiducial_registration",
    "spheres_in_em",
    "transform_from_pose",
    "transform_points",
]
