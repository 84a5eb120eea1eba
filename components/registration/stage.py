"""The registration step of a procedure: one simulated fiducial registration + ICP."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from components.planning.workspace import sample_reachable_target, workspace_parameter_problems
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
    place_fiducials,
    simulate_fiducial_registration,
)
from components.registration.icp import icp
from components.registration.transforms import (
    as_transform,
    invert_transform,
    make_transform,
    transform_points,
)
from components.rotations import POINT_FIELDS, dot3, quat_from_rotvec, quat_to_matrix
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

NOISE_PRESETS = {"live": LIVE_FIDUCIAL_NOISE, "independent": INDEPENDENT_NOISE}


@dataclass(frozen=True)
class _Airways:
    """The synthetic airway tree, its skeleton and the lung's motion since the scan."""

    tree: Any
    skeleton: np.ndarray
    setup: ProbeSetup
    motion: Any

    @classmethod
    def sample(cls, rng: np.random.Generator, lung_motion: bool) -> _Airways:
        setup = (
            ProbeSetup()
            if lung_motion
            else ProbeSetup(lung_shift_mm=0.0, lung_rotation_deg=0.0, deformation_mm=0.0)
        )
        tree = porcine_airway_tree()
        skeleton, _ = tree.skeleton_points(1.0)
        return cls(tree, skeleton, setup, sample_lung_motion(rng, setup, tree.segments[0].end_mm))

    def register(
        self,
        rng: np.random.Generator,
        ct2em_true: np.ndarray,
        target_ct: np.ndarray,
        noise: str,
        use_icp: bool,
    ) -> tuple[Any, Any, np.ndarray]:
        """Live-fiducial registration, then ICP from it; returns both and the ct2em used."""
        fiducial = simulate_fiducial_registration(
            rng, ct2em_true, place_fiducials(ChestModel()), target_ct, NOISE_PRESETS[noise]
        )
        cloud, _ = probe_point_cloud(rng, self.tree, ct2em_true, self.motion, self.setup)
        result = icp(cloud, self.skeleton, fiducial.ct2em)
        return fiducial, result, result.model2scene if use_icp else fiducial.ct2em


def _registration_metrics(fre_mm: float, result: Any) -> dict[str, float]:
    return {
        "fre_mm": float(fre_mm),
        "icp_rms_before_mm": result.rms_before_mm,
        "icp_rms_after_mm": result.rms_after_mm,
        "icp_iterations": float(result.n_iterations),
    }


class RegistrationStage(Component):
    """CT-to-EM registration of a statically inflated lung, done once before the steer.

    At :meth:`initialize`, with ``ctx.rng`` only, it does what
    :func:`~components.registration.study.run_icp_trial` does: a live-fiducial registration
    (4 chest-wall fiducials, ``noise`` preset), a lung motion since the scan
    (:class:`~components.registration.airway.ProbeSetup`: rigid shift/rotation about the carina
    plus a smooth deformation, which the chest-wall fiducials do not see), a probe cloud in the
    airways and trimmed ICP from the fiducial registration. The lung is then static: nothing
    changes during the steer.

    The target is a point of the anatomy in CT. Its TRUE position in EM is
    ``ct2em_true @ motion(target_ct)``; the position the system believes (what the controller
    aims at) is ``ct2em_icp @ target_ct``. Their distance is the true TRE after ICP.

    Target and true registration
    ----------------------------
    ``target_mode: reachable`` (default): the CT target is the end of a random airway leaf
    (a peripheral target, as in the ICP study); the true target in EM is drawn uniformly in the
    needle's reachable workspace (launch at the EM origin along +z, ``insertion_mm``,
    ``bounding_radius_mm``: as :class:`~components.planning.TargetSource`), and the true
    ``ct2em`` has rotation ``ct2em_rotvec_deg`` and the translation that puts the (moved) CT
    target there: the patient is placed so that the target lies in front of the needle.
    ``target_mode: point``: the CT target is ``target_ct_mm`` and the true ``ct2em`` is
    ``ct2em_rotvec_deg`` / ``ct2em_translation_mm`` as given (the target may be unreachable).

    Outputs
    -------
    target_registered : Point (x_mm, y_mm, z_mm)
        The target mapped into EM by the ESTIMATED registration (fiducials + ICP), mm.
    target_true : Point (x_mm, y_mm, z_mm)
        The target's true position in EM (true registration, lung motion included), mm.

    Rate
    ----
    Any (outputs are constant); the scenario sets 25 ms.

    Parameters
    ----------
    target_mode : str
        ``reachable`` or ``point`` (see above).
    target_ct_mm : list of 3 floats
        CT target in point mode, mm.
    ct2em_rotvec_deg : list of 3 floats
        Rotation of the true ``ct2em`` as a rotation vector, deg (default 0: identity).
    ct2em_translation_mm : list of 3 floats
        Translation of the true ``ct2em`` in point mode, mm.
    insertion_mm, bounding_radius_mm :
        Reachable workspace in reachable mode (defaults [45, 55] mm and 200 mm).
    noise : str
        Fiducial error preset: ``live`` (default, FRE about 3.4 mm) or ``independent``.
    use_icp : bool
        Refine the fiducial registration by ICP (default true); false aims with the fiducial one.
    lung_motion : bool
        Whether the lung moved since the scan (default true, the ProbeSetup magnitudes).
    """

    OUTPUTS = (
        PortSpec("target_registered", POINT_FIELDS, "Point", None, "target in EM, estimated reg."),
        PortSpec("target_true", POINT_FIELDS, "Point", None, "target in EM, true registration"),
    )
    PARAMETERS = (
        ParamSpec(
            "target_mode", "reachable", "str", "", "target choice", choices=("reachable", "point")
        ),
        ParamSpec("target_ct_mm", [-40.0, 10.0, -60.0], "list", "mm", "CT target", size=3),
        ParamSpec(
            "ct2em_rotvec_deg", [0.0, 0.0, 0.0], "list", "deg", "true ct2em rotation", size=3
        ),
        ParamSpec(
            "ct2em_translation_mm", [0.0, 0.0, 0.0], "list", "mm", "true ct2em translation", size=3
        ),
        ParamSpec("insertion_mm", [45.0, 55.0], "list", "mm", "workspace depth interval", size=2),
        ParamSpec("bounding_radius_mm", 200.0, "float", "mm", "workspace bounding radius"),
        ParamSpec(
            "noise", "live", "str", "", "fiducial error preset", choices=tuple(NOISE_PRESETS)
        ),
        ParamSpec("use_icp", True, "bool", "", "refine by ICP"),
        ParamSpec("lung_motion", True, "bool", "", "lung moved since the scan"),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.ct2em_true = np.eye(4)
        self.ct2em_fiducial = np.eye(4)
        self.ct2em_estimated = np.eye(4)
        self.target_ct_mm = np.zeros(3)
        self.target_registered_mm = np.zeros(3)
        self.target_true_mm = np.zeros(3)
        self._metrics: dict[str, float] = {}

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        return workspace_parameter_problems(params)

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        rng = self.ctx.rng
        p = self.params
        airways = _Airways.sample(rng, p["lung_motion"])
        tree, motion = airways.tree, airways.motion
        rotation = quat_to_matrix(quat_from_rotvec(np.deg2rad(p["ct2em_rotvec_deg"])))
        if p["target_mode"] == "reachable":
            leaves = tree.leaves()
            target_ct = np.asarray(tree.segments[leaves[int(rng.integers(len(leaves)))]].end_mm)
            target_em = sample_reachable_target(rng, p["insertion_mm"], p["bounding_radius_mm"])
            moved = motion.apply(target_ct)
            ct2em_true = make_transform(rotation, target_em - rotation @ moved)
        else:
            target_ct = np.asarray(p["target_ct_mm"], dtype=float)
            ct2em_true = make_transform(rotation, p["ct2em_translation_mm"])
        fiducial, result, estimated = airways.register(
            rng, ct2em_true, target_ct, p["noise"], p["use_icp"]
        )
        self.ct2em_true = ct2em_true
        self.ct2em_fiducial = fiducial.ct2em
        self.ct2em_estimated = estimated
        self.target_ct_mm = target_ct
        self.target_true_mm = transform_points(ct2em_true, motion.apply(target_ct))
        self.target_registered_mm = transform_points(estimated, target_ct)
        tre_fiducial = np.linalg.norm(
            transform_points(fiducial.ct2em, target_ct) - self.target_true_mm
        )
        self._metrics = {
            **_registration_metrics(fiducial.fre_mm, result),
            "tre_fiducial_mm": float(tre_fiducial),
            "tre_true_mm": float(np.linalg.norm(self.target_registered_mm - self.target_true_mm)),
        }
        return self._outputs()

    def _outputs(self) -> dict[str, np.ndarray]:
        return {
            "target_registered": self.target_registered_mm.copy(),
            "target_true": self.target_true_mm.copy(),
        }

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        return self._outputs()

    def metrics(self) -> dict[str, float]:
        """FRE, ICP cloud RMS before/after, TRE (fiducial only, and used), targets, mm."""
        out = dict(self._metrics)
        for prefix, point in (
            ("target_registered", self.target_registered_mm),
            ("target_true", self.target_true_mm),
        ):
            for axis, value in zip("xyz", point.tolist(), strict=True):
                out[f"{prefix}_{axis}_mm"] = value
        return out


class RegisteredTarget(Component):
    """A moving target as the system believes it: the true one seen through a registration error.

    For a target that moves during the procedure (a tissue-fixed target in a breathing lung,
    :class:`~components.lung.tissue.TissueCoupling`'s ``target2em``), the registration's error
    is a fixed rigid transform of the EM frame, ``E = ct2em_est @ inv(ct2em_true)``: whatever
    the system maps from CT lands at ``E`` applied to its true EM position. Each step the
    registered target is ``E @ target_true``: it follows the breathing and carries the
    registration error; ``target_true`` is passed through.

    ``E`` comes from one simulated registration at :meth:`initialize`, with ``ctx.rng`` only, as
    :class:`RegistrationStage` does it: a live-fiducial registration (4 chest-wall fiducials of
    :class:`~components.registration.fiducials.ChestModel`, ``noise`` preset), a probe cloud in
    the porcine airway tree and trimmed ICP from the fiducial registration. The registration's
    anatomy (chest, airways) has its own CT coordinates; the CT target is the end of a random
    airway leaf (``target_mode: leaf``, default) or ``target_ct_mm`` (``point``). The true
    ``ct2em`` has rotation ``ct2em_rotvec_deg`` and the translation that puts the CT target at
    ``target_em_mm``, the target's EM position at the registration (for the in vivo scenario,
    ``tissue.target_tissue_mm`` at the CT volume, where tissue, CT and EM frames coincide): the
    patient is placed so that the target lies in front of the needle. The registration error at
    the target, ``|E p - p|``, is then the TRE of the anatomy's target.

    ``lung_motion`` (default false) adds :class:`~components.registration.airway.ProbeSetup`'s
    lung motion since the scan to the probe cloud (ICP registers to the moved airways, the
    chest-wall fiducials do not see it). The true target stays ``target_true`` (the tissue
    component's model of the lung during the procedure), so with it ``E`` also carries the
    part of that motion that ICP follows; off, the error is the registration's alone.

    Inputs
    ------
    target_true : Point (x_mm, y_mm, z_mm)
        The target's true position in EM (``tissue.target2em``), mm.
    target_placement : Point (x_mm, y_mm, z_mm), optional
        Where the true registration places the CT target in EM, read once, at initialize, from
        the producer's initial value (a seeded ``TargetSource``, the same point the tissue
        coupling fixes in tissue); unconnected or NaN, ``target_em_mm`` holds.
    register : Scalar (enable,), optional
        The registration is made at the first instant this is above 0.5 (``BreathHoldGate
        .plan_window``: in the plan hold, seed section 2.3.5), raising the event ``registered``
        (FRE, TREs); unconnected (1), at initialize. Before it the registered target is the
        true one (no controller runs before the plan hold ends).

    Outputs
    -------
    target_registered : Point (x_mm, y_mm, z_mm)
        ``E @ target_true``: the target the controller aims at, EM, mm.
    target_true : Point (x_mm, y_mm, z_mm)
        The input, passed through (for the monitor), EM, mm.

    Rate
    ----
    That of its input (the scenario sets 4 ms, as the tissue coupling).

    Parameters
    ----------
    target_mode : str
        ``leaf`` (a random airway leaf end) or ``point`` (``target_ct_mm``).
    target_ct_mm : list of 3 floats
        CT target in point mode, registration anatomy's CT frame, mm.
    target_em_mm : list of 3 floats
        Where the true registration places the CT target in EM, mm (default [5, -4, 60], the
        in vivo scenario's tissue target).
    ct2em_rotvec_deg : list of 3 floats
        Rotation of the true ``ct2em`` as a rotation vector, deg (default 0).
    noise : str
        Fiducial error preset: ``live`` (default, FRE about 3.4 mm) or ``independent``.
    use_icp : bool
        Refine the fiducial registration by ICP (default true).
    lung_motion : bool
        Lung motion since the scan in the probe cloud (default false, see above).
    """

    INPUTS = (
        PortSpec("target_true", POINT_FIELDS, "Point", None, "true target, EM, mm"),
        PortSpec(
            "target_placement",
            POINT_FIELDS,
            "Point",
            (math.nan, math.nan, math.nan),
            "target in EM at the registration (NaN: target_em_mm), mm",
        ),
        PortSpec("register", ("enable",), "Scalar", (1.0,), "above 0.5: register (once)"),
    )
    OUTPUTS = (
        PortSpec("target_registered", POINT_FIELDS, "Point", None, "target in EM, estimated reg."),
        PortSpec("target_true", POINT_FIELDS, "Point", None, "true target in EM (passthrough)"),
    )
    PARAMETERS = (
        ParamSpec("target_mode", "leaf", "str", "", "CT target choice", choices=("leaf", "point")),
        ParamSpec("target_ct_mm", [-40.0, 10.0, -60.0], "list", "mm", "CT target", size=3),
        ParamSpec("target_em_mm", [5.0, -4.0, 60.0], "list", "mm", "target in EM at reg.", size=3),
        ParamSpec(
            "ct2em_rotvec_deg", [0.0, 0.0, 0.0], "list", "deg", "true ct2em rotation", size=3
        ),
        ParamSpec(
            "noise", "live", "str", "", "fiducial error preset", choices=tuple(NOISE_PRESETS)
        ),
        ParamSpec("use_icp", True, "bool", "", "refine by ICP"),
        ParamSpec("lung_motion", False, "bool", "", "lung moved since the scan"),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.ct2em_true = np.eye(4)
        self.ct2em_estimated = np.eye(4)
        self.error_em = np.eye(4)
        self.target_true_mm = np.zeros(3)
        self.target_registered_mm = np.zeros(3)
        self._metrics: dict[str, float] = {}
        self._offset_sum_mm = 0.0
        self._offset_max_mm = 0.0
        self._n_steps = 0
        self._initial_placement: np.ndarray = np.full(3, np.nan)
        self._register_at_start = True
        self.registered = False
        self._error_checked: np.ndarray | None = None
        self._error_rot_t = self._error_shift = np.zeros(0)

    def set_initial_inputs(self, inputs: Mapping[str, np.ndarray]) -> None:
        if "target_placement" in inputs:
            self._initial_placement = np.asarray(inputs["target_placement"], dtype=float)
        if "register" in inputs:
            self._register_at_start = float(np.asarray(inputs["register"]).reshape(-1)[0]) >= 0.5

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.registered = False
        placement = np.asarray(self._initial_placement, dtype=float)
        if placement.shape == (3,) and np.all(np.isfinite(placement)):
            self.target_true_mm = placement.copy()
        else:
            self.target_true_mm = np.asarray(self.params["target_em_mm"], dtype=float).copy()
        self.target_registered_mm = self.target_true_mm.copy()
        if self._register_at_start:
            self._register()
        return self._outputs()

    def _register(self) -> None:
        """One simulated registration (``ctx.rng`` only); fixes the error ``E``."""
        self.registered = True
        rng = self.ctx.rng
        p = self.params
        airways = _Airways.sample(rng, p["lung_motion"])
        tree = airways.tree
        rotation = quat_to_matrix(quat_from_rotvec(np.deg2rad(p["ct2em_rotvec_deg"])))
        if p["target_mode"] == "leaf":
            leaves = tree.leaves()
            target_ct = np.asarray(tree.segments[leaves[int(rng.integers(len(leaves)))]].end_mm)
        else:
            target_ct = np.asarray(p["target_ct_mm"], dtype=float)
        target_em = np.asarray(p["target_em_mm"], dtype=float)
        placement = np.asarray(self._initial_placement, dtype=float)
        if placement.shape == (3,) and np.all(np.isfinite(placement)):
            target_em = placement
        ct2em_true = make_transform(rotation, target_em - rotation @ target_ct)
        fiducial, result, estimated = airways.register(
            rng, ct2em_true, target_ct, p["noise"], p["use_icp"]
        )
        self.ct2em_true = ct2em_true
        self.ct2em_estimated = estimated
        self.error_em = estimated @ invert_transform(ct2em_true)
        fiducial_error = fiducial.ct2em @ invert_transform(ct2em_true)
        self.target_true_mm = target_em.copy()
        self.target_registered_mm = transform_points(self.error_em, target_em)
        self._metrics = {
            **_registration_metrics(fiducial.fre_mm, result),
            "tre_fiducial_mm": float(
                np.linalg.norm(transform_points(fiducial_error, target_em) - target_em)
            ),
            "tre_true_mm": float(np.linalg.norm(self.target_registered_mm - target_em)),
            "error_rotation_deg": float(
                np.rad2deg(
                    np.arccos(np.clip((np.trace(self.error_em[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
                )
            ),
        }
        self.ctx.raise_event("registered", **self._metrics)

    def _outputs(self) -> dict[str, np.ndarray]:
        return {
            "target_registered": self.target_registered_mm.copy(),
            "target_true": self.target_true_mm.copy(),
        }

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        if not self.registered and float(inputs["register"][0]) >= 0.5:
            self._register()
        self.target_true_mm = np.asarray(inputs["target_true"], dtype=float).copy()
        self.target_registered_mm = self._apply_error(self.target_true_mm)
        if not self.registered:
            return self._outputs()
        offset_mm = self.target_registered_mm - self.target_true_mm
        offset = math.sqrt(dot3(offset_mm, offset_mm))  # np.linalg.norm of a vector
        self._offset_sum_mm += offset
        self._offset_max_mm = max(self._offset_max_mm, offset)
        self._n_steps += 1
        return self._outputs()

    def _apply_error(self, point_mm: np.ndarray) -> np.ndarray:
        """``transform_points(self.error_em, point_mm)``, the same bits, with the transform
        checked once per registration instead of at every 4 ms step."""
        if self._error_checked is not self.error_em:
            matrix = as_transform(self.error_em)
            self._error_checked = self.error_em
            self._error_rot_t = matrix[:3, :3].T
            self._error_shift = matrix[:3, 3]
        return point_mm @ self._error_rot_t + self._error_shift

    def metrics(self) -> dict[str, float]:
        """FRE, ICP RMS, TRE at the placed target, and the registered-true offset over the run."""
        out = dict(self._metrics)
        if self._n_steps:
            out["offset_mean_mm"] = self._offset_sum_mm / self._n_steps
            out["offset_max_mm"] = self._offset_max_mm
        return out
