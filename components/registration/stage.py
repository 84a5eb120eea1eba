"""The registration step of a procedure, split as the real one is: what is measured, what is fit.

- :class:`RegistrationMeasurements` is a SENSOR (:mod:`twin.core.truth`): the CT scan, once, before
  the procedure (the target and the vessels in CT, the fiducials' sphere centres with their
  segmentation error), and the EM tracker in the registration hold (the live fiducials' sensor
  readings, a probe cloud in the airways), each through its error model. It is the only part
  that reads the truth: where the anatomy lies in EM at those instants.
- :class:`RegistrationFit` is a DECISION: rigid point-based registration of the fiducials (eq
  2.1), refined by trimmed ICP of the probe cloud to the CT's airway skeleton (eq 2.2); it maps
  the CT's target and vessels into EM once and holds them there: the registered target is fixed
  in the EM frame by the registration made in the first breath hold. Whatever the tissue does
  afterwards that the breath holds do not undo (breath-to-breath volume, the leak, the release)
  becomes targeting error, as in the real procedure.

The registration's anatomy (a synthetic chest with 4 live fiducials of 7 spheres,
:class:`~components.registration.fiducials.ChestModel`, and the porcine airway tree) has its own
CT coordinates; the CT target is the end of a random airway leaf (``target_mode: leaf``) or
``target_ct_mm`` (``point``). The patient is placed so that the CT target lies where the truth
put the target (``target_placement``: the tissue frame, which is EM at the CT's volume): the
true ``ct2em`` has rotation ``ct2em_rotvec_deg`` and the translation that does it. With
``lung_motion`` (the static ex vivo lung) the lung also moved since the scan
(:class:`~components.registration.airway.ProbeSetup`): the true target is then the moved CT
target, the chest-wall fiducials do not see the motion, the probe cloud does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.planning.vessels import NO_VESSELS, VESSEL_FIELDS, map_vessels
from components.registration.airway import (
    ProbeSetup,
    porcine_airway_tree,
    probe_point_cloud,
    sample_lung_motion,
)
from components.registration.fiducials import (
    INDEPENDENT_NOISE,
    LIVE_FIDUCIAL_NOISE,
    ChestModel,
    Fiducial,
    perturb_pose,
    place_fiducials,
    spheres_in_em,
)
from components.registration.icp import icp
from components.registration.point import fiducial_registration_error_mm, register_points
from components.registration.transforms import (
    invert_transform,
    make_transform,
    transform_points,
)
from components.rotations import POINT_FIELDS, quat_from_rotvec, quat_to_matrix
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

NOISE_PRESETS = {"live": LIVE_FIDUCIAL_NOISE, "independent": INDEPENDENT_NOISE}
N_FIDUCIAL_POINTS = len(place_fiducials(ChestModel())) * Fiducial().n_spheres
"""Sphere centres of the 4 chest-wall fiducials (28)."""
N_CLOUD_POINTS = ProbeSetup().n_points
"""Samples of the probe cloud (1500)."""


def point_fields(n: int, prefix: str = "p") -> tuple[str, ...]:
    """Field names of a port carrying ``n`` points: ``p0_x_mm, p0_y_mm, p0_z_mm, p1_x_mm, ...``."""
    return tuple(f"{prefix}{i}_{axis}_mm" for i in range(n) for axis in "xyz")


FIDUCIAL_FIELDS = point_fields(N_FIDUCIAL_POINTS)
CLOUD_FIELDS = point_fields(N_CLOUD_POINTS)
NAN3 = (math.nan, math.nan, math.nan)


def _airway_skeleton() -> np.ndarray:
    """The CT's airway segmentation reduced to its 1-voxel skeleton, CT frame, mm (N, 3).

    A named idealisation (docs/truth.md, the sensor table): the segmentation is exact, the true
    tree itself; :class:`RegistrationFit` reads it from code, not through a sensor's output."""
    skeleton, _ = porcine_airway_tree().skeleton_points(1.0)
    return skeleton


# What the sensor side of the registration publishes and the fit reads: one declaration.
MEASUREMENT_PORTS = (
    PortSpec(
        "target_ct", POINT_FIELDS, "Point", NAN3, "target in the CT, mm", nan_means_unknown=True
    ),
    PortSpec(
        "vessels_ct",
        VESSEL_FIELDS,
        "Vessels",
        NO_VESSELS,
        "vessels in the CT, mm",
        nan_means_unknown=True,
    ),
    PortSpec(
        "fiducials_ct",
        FIDUCIAL_FIELDS,
        "Points",
        None,
        "sphere centres in the CT",
        nan_means_unknown=True,
    ),
    PortSpec(
        "fiducials_em",
        FIDUCIAL_FIELDS,
        "Points",
        None,
        "sphere centres, EM reading",
        nan_means_unknown=True,
    ),
    PortSpec("cloud_em", CLOUD_FIELDS, "Points", None, "probe cloud, EM", nan_means_unknown=True),
    PortSpec("measured", ("flag",), "Scalar", None, "1 once measured in EM"),
)


class RegistrationMeasurements(Component):
    """The registration's sensors: the CT scan before the procedure, the EM tracker in the hold.

    A sensor (:mod:`twin.core.truth`); the module doc says what it models. It samples what the real
    devices sample, when they do:

    - at initialize (the CT, before the procedure): the true target placement and the true
      vessels in tissue (the CT's volume) become ``target_ct`` and ``vessels_ct`` (the CT target
      is exact: the seed's targets were virtual points defined in the CT), and the fiducials'
      sphere centres ``fiducials_ct`` get their segmentation error (``noise`` preset's
      ``fle_ct_mm``);
    - at the first instant ``register`` is above 0.5 (``BreathHoldGate.plan_window``; unconnected:
      at initialize), the anatomy is where the truth has it then: displaced from its CT state by
      the true target's displacement since the CT (``target_now - target_placement``, a rigid
      translation of the registration's anatomy). The tracker reads each fiducial's 6DOF sensor
      (``noise``'s sensor error, shared by its spheres): ``fiducials_em``; the probe snakes the
      airways: ``cloud_em`` (:func:`~components.registration.airway.probe_point_cloud`); then
      ``measured`` rises and the event ``measured`` is raised.

    Everything random comes from ``ctx.rng``.

    Inputs
    ------
    target_placement : Point (x_mm, y_mm, z_mm), optional
        The true target in tissue at the CT's volume, read at initialize from the producer's
        initial value (a seeded ``TargetSource``); unconnected or NaN: ``target_em_mm``.
    vessels_tissue : Vessels (VESSEL_FIELDS), optional
        The true vessels in tissue (``VesselAnatomy.vessels``), read at initialize.
    target_now : Point (x_mm, y_mm, z_mm), optional
        The true target in EM now (``tissue.target2em``), read at the registration instant;
        unconnected (NaN): the anatomy is where the CT saw it.
    register : Scalar (enable,), optional
        Above 0.5: measure now (once); unconnected (1): at initialize.

    Outputs
    -------
    target_ct : Point (x_mm, y_mm, z_mm)
        The target in the CT image, mm.
    vessels_ct : Vessels (VESSEL_FIELDS)
        The vessels in the CT image, mm.
    fiducials_ct : Points (28 points)
        The fiducials' sphere centres segmented in the CT image, mm.
    fiducials_em : Points (28 points)
        The same spheres from the fiducials' EM sensor readings, EM frame, mm (NaN until
        measured).
    cloud_em : Points (1500 points)
        The probe cloud, EM frame, mm (NaN until measured).
    measured : Scalar (flag,)
        1 once the EM measurements exist.

    Rate
    ----
    Any (the outputs change once); the scenario sets 4 ms, the gate's.

    Parameters
    ----------
    target_mode : str
        ``leaf`` (default: a random airway leaf end) or ``point`` (``target_ct_mm``).
    target_ct_mm : list of 3 floats
        CT target in point mode, mm.
    target_em_mm : list of 3 floats
        The target placement when the input is unconnected, mm (default [5, -4, 60]).
    ct2em_rotvec_deg : list of 3 floats
        Rotation of the true ``ct2em`` as a rotation vector, deg (default 0).
    noise : str
        Fiducial error preset: ``live`` (default, FRE about 3.4 mm) or ``independent``.
    lung_motion : bool
        The lung moved since the scan (default false; the ex vivo scenario: true).
    """

    ROLE = "sensor"
    INPUTS = (
        PortSpec(
            "target_placement",
            POINT_FIELDS,
            "Point",
            NAN3,
            "true target at the CT, mm",
            nan_means_unknown=True,
        ),
        PortSpec(
            "vessels_tissue",
            VESSEL_FIELDS,
            "Vessels",
            NO_VESSELS,
            "true vessels, tissue",
            nan_means_unknown=True,
        ),
        PortSpec(
            "target_now",
            POINT_FIELDS,
            "Point",
            NAN3,
            "true target in EM now, mm",
            nan_means_unknown=True,
        ),
        PortSpec("register", ("enable",), "Scalar", (1.0,), "above 0.5: measure (once)"),
    )
    OUTPUTS = MEASUREMENT_PORTS
    PARAMETERS = (
        ParamSpec("target_mode", "leaf", "str", "", "CT target choice", choices=("leaf", "point")),
        ParamSpec("target_ct_mm", [-40.0, 10.0, -60.0], "list", "mm", "CT target", size=3),
        ParamSpec("target_em_mm", [5.0, -4.0, 60.0], "list", "mm", "target placement", size=3),
        ParamSpec(
            "ct2em_rotvec_deg", [0.0, 0.0, 0.0], "list", "deg", "true ct2em rotation", size=3
        ),
        ParamSpec(
            "noise", "live", "str", "", "fiducial error preset", choices=tuple(NOISE_PRESETS)
        ),
        ParamSpec("lung_motion", False, "bool", "", "lung moved since the scan"),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self._initial: dict[str, np.ndarray] = {}
        self.measured = False
        self.ct2em_at_ct = np.eye(4)
        self.target_placement = np.zeros(3)

    def set_initial_inputs(self, inputs: Mapping[str, np.ndarray]) -> None:
        self._initial = {k: np.asarray(v, dtype=float) for k, v in inputs.items()}

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        rng = self.ctx.rng
        p = self.params
        self.measured = False
        self.noise = NOISE_PRESETS[p["noise"]]
        self.setup = (
            ProbeSetup()
            if p["lung_motion"]
            else ProbeSetup(lung_shift_mm=0.0, lung_rotation_deg=0.0, deformation_mm=0.0)
        )
        self.tree = porcine_airway_tree()
        self.motion = sample_lung_motion(rng, self.setup, self.tree.segments[0].end_mm)
        if p["target_mode"] == "leaf":
            leaves = self.tree.leaves()
            target_ct = np.asarray(
                self.tree.segments[leaves[int(rng.integers(len(leaves)))]].end_mm
            )
        else:
            target_ct = np.asarray(p["target_ct_mm"], dtype=float)
        placement = self._initial.get("target_placement", np.full(3, np.nan))
        if not (placement.shape == (3,) and np.all(np.isfinite(placement))):
            placement = np.asarray(p["target_em_mm"], dtype=float)
        self.target_placement = placement.copy()
        rotation = quat_to_matrix(quat_from_rotvec(np.deg2rad(p["ct2em_rotvec_deg"])))
        moved = self.motion.apply(target_ct)
        self.ct2em_at_ct = make_transform(rotation, placement - rotation @ moved)
        self.fiducial_poses = place_fiducials(ChestModel())
        spheres = Fiducial().spheres_in_sensor_mm
        fiducials_ct = [
            transform_points(pose, spheres)
            + self.noise.fle_ct_mm * rng.standard_normal((len(spheres), 3))
            for pose in self.fiducial_poses
        ]
        vessels = self._initial.get("vessels_tissue", np.asarray(NO_VESSELS))
        ct_of_em = invert_transform(self.ct2em_at_ct)
        outputs: dict[str, np.ndarray] = {
            "target_ct": target_ct.copy(),
            "vessels_ct": map_vessels(vessels, lambda pts: transform_points(ct_of_em, pts)),
            "fiducials_ct": np.concatenate(fiducials_ct).reshape(-1),
            "fiducials_em": np.full(len(FIDUCIAL_FIELDS), np.nan),
            "cloud_em": np.full(len(CLOUD_FIELDS), np.nan),
            "measured": np.array([0.0]),
        }
        register = self._initial.get("register", np.array([1.0]))
        if float(register.reshape(-1)[0]) >= 0.5:
            outputs.update(self._measure(self._initial.get("target_now", np.full(3, np.nan))))
        return outputs

    def _measure(self, target_now: np.ndarray) -> dict[str, np.ndarray]:
        """The EM side: fiducial sensor readings and the probe cloud, the anatomy as it is now."""
        rng = self.ctx.rng
        shift = np.zeros(3)
        target_now = np.asarray(target_now, dtype=float)
        if target_now.shape == (3,) and np.all(np.isfinite(target_now)):
            shift = target_now - self.target_placement
        ct2em_now = make_transform(np.eye(3), shift) @ self.ct2em_at_ct
        fiducial = Fiducial()
        em = [
            spheres_in_em(
                perturb_pose(
                    ct2em_now @ pose, rng, self.noise.sensor_std_mm, self.noise.sensor_std_deg
                ),
                fiducial,
            )
            for pose in self.fiducial_poses
        ]
        cloud, _ = probe_point_cloud(rng, self.tree, ct2em_now, self.motion, self.setup)
        self.measured = True
        self.ctx.raise_event("measured", anatomy_shift_mm=float(np.linalg.norm(shift)))
        return {
            "fiducials_em": np.concatenate(em).reshape(-1),
            "cloud_em": np.asarray(cloud, dtype=float).reshape(-1),
            "measured": np.array([1.0]),
        }

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        if not self.measured and float(inputs["register"][0]) >= 0.5:
            return self._measure(inputs["target_now"])
        return {}


class RegistrationFit(Component):
    """The registration fit: CT to EM from the measured fiducials and probe cloud (a decision).

    At the first step where ``measured`` is 1 (or at initialize, when it starts at 1): rigid
    point-based registration of ``fiducials_ct`` to ``fiducials_em`` (eq 2.1, FRE eq 2.5), then,
    with ``use_icp``, trimmed ICP of ``cloud_em`` to the CT's airway skeleton from it (eq 2.2).
    The CT's target and vessels are mapped into EM by the result and held there for the rest of
    the run; the event ``registered`` carries the FRE and the cloud's RMS before and after ICP.
    Before the fit the outputs are NaN (nothing downstream runs before the plan hold ends).

    Inputs
    ------
    target_ct : Point (x_mm, y_mm, z_mm)
        The target in the CT image, mm.
    vessels_ct : Vessels (VESSEL_FIELDS), optional
        The vessels in the CT image, mm.
    fiducials_ct, fiducials_em : Points (28 points)
        The sphere centres in the CT and their EM readings, mm.
    cloud_em : Points (1500 points)
        The probe cloud, EM, mm.
    measured : Scalar (flag,)
        1 once the EM measurements exist.

    Outputs
    -------
    target_registered : Point (x_mm, y_mm, z_mm)
        The CT target mapped into EM by the registration: what the system aims at, mm.
    vessels_registered : Vessels (VESSEL_FIELDS)
        The CT's vessels mapped into EM: what the planner avoids, mm.
    registered : Scalar (flag,)
        1 once registered.

    Rate
    ----
    Any; the scenario sets 4 ms.

    Parameters
    ----------
    use_icp : bool
        Refine the fiducial registration by ICP (default true).
    """

    INPUTS = MEASUREMENT_PORTS
    OUTPUTS = (
        PortSpec(
            "target_registered",
            POINT_FIELDS,
            "Point",
            NAN3,
            "target in EM, registered",
            nan_means_unknown=True,
        ),
        PortSpec(
            "vessels_registered",
            VESSEL_FIELDS,
            "Vessels",
            NO_VESSELS,
            "vessels in EM, registered",
            nan_means_unknown=True,
        ),
        PortSpec("registered", ("flag",), "Scalar", None, "1 once registered"),
    )
    PARAMETERS = (ParamSpec("use_icp", True, "bool", "", "refine by ICP"),)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.registered = False
        self.ct2em = np.eye(4)
        self._initial: dict[str, np.ndarray] = {}
        self._metrics: dict[str, float] = {}

    def set_initial_inputs(self, inputs: Mapping[str, np.ndarray]) -> None:
        self._initial = {k: np.asarray(v, dtype=float) for k, v in inputs.items()}

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.registered = False
        measured = self._initial.get("measured", np.array([0.0]))
        if float(measured.reshape(-1)[0]) >= 0.5:
            return self._fit(self._initial)
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        if not self.registered and float(inputs["measured"][0]) >= 0.5:
            return self._fit(inputs)
        return {}

    def _fit(self, inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        ct = np.asarray(inputs["fiducials_ct"], dtype=float).reshape(-1, 3)
        em = np.asarray(inputs["fiducials_em"], dtype=float).reshape(-1, 3)
        fiducial = register_points(ct, em)
        self._metrics = {"fre_mm": float(fiducial_registration_error_mm(fiducial, ct, em))}
        self.ct2em = fiducial
        if self.params["use_icp"]:
            cloud = np.asarray(inputs["cloud_em"], dtype=float).reshape(-1, 3)
            result = icp(cloud, _airway_skeleton(), fiducial)
            self.ct2em = result.model2scene
            self._metrics.update(
                icp_rms_before_mm=result.rms_before_mm,
                icp_rms_after_mm=result.rms_after_mm,
                icp_iterations=float(result.n_iterations),
            )
        self.registered = True
        self.ctx.raise_event("registered", **self._metrics)
        target = transform_points(self.ct2em, np.asarray(inputs["target_ct"], dtype=float))
        vessels = map_vessels(
            inputs.get("vessels_ct", NO_VESSELS), lambda pts: transform_points(self.ct2em, pts)
        )
        return {
            "target_registered": np.asarray(target, dtype=float),
            "vessels_registered": vessels,
            "registered": np.array([1.0]),
        }

    def metrics(self) -> dict[str, float]:
        """FRE, the probe cloud's RMS before and after ICP, ICP iterations (once registered)."""
        return dict(self._metrics)
