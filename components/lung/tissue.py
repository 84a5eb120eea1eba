"""A needle embedded in breathing tissue: tissue-frame plant, bed-frame measurements.

Model
-----
The robot and the bronchoscope are fixed to the bed; the lung tissue moves with the ventilated
volume ``V`` by the displacement field ``d(X, V)`` of :mod:`components.lung.field` (CT frame,
zero at the CT's volume). Three frames matter:

- the tissue frame T: the needle FMU's start frame, fixed in the tissue (material coordinates at
  the CT's volume). Its pose in the CT frame is ``tissue2ct``; the needle enters the tissue at
  ``entry_tissue_mm`` along ``entry_axis_tissue`` (defaults: T's origin and +z, the needle FMU's
  start). The needle FMU integrates the tip in T, driven by the insertion *relative to the
  tissue*; the target ``target_tissue_mm`` is fixed in T.
- the CT frame C, the field's frame, fixed to the bed (as registered at the CT's volume).
- the EM frame, fixed to the bed: ``ct2em`` registers C to it (default identity).

Each step, for the tip at ``X`` (T's pose in C applied to the FMU's tip position):

- lateral motion carries the embedded needle: the tip is where its tissue is,
  ``x = X + d(X, V)``, and it turns with the tissue: its orientation is premultiplied by the
  rotation ``R_F`` of the polar decomposition ``F = R_F S`` of the local deformation gradient
  ``F = I + dd/dX`` (central differences of the field, step ``jacobian_step_mm``);
- axial motion slides the tissue along the shaft, which the bed-fixed scope holds at the entry:
  the insertion relative to the tissue is ``insertion - d(E, V) . a`` with ``E`` the entry point
  and ``a`` the shaft direction there (tissue moving forward along the shaft, ``d . a > 0``,
  uncovers needle); it is clamped at 0 (the tip cannot leave the tissue backwards: with the
  tissue ahead of it, the tip waits at the scope);
- the target is a material point: ``X_t + d(X_t, V)``, and so is each end of a vessel
  (``vessels_tissue``): the vessels move with the tissue as two material points each (a
  straight segment between its moved ends: the field is smooth over a vessel's length).

Approximations: the field is evaluated at the material points' CT positions, the small
displacement reading of a Lagrangian field; the shaft between the scope and the entry is
assumed to follow the entry's lateral motion without loading the tissue (no bending of the
proximal shaft, no tissue strain from the needle); the sliding is read at the nominal entry
point, not at the material point currently at the scope (they differ by the displacement, a
second-order effect on the slide). The needle FMU retraces its path when the relative insertion
decreases, exactly with the roll held (as in a pause), approximately otherwise. The orientation
rotation ``R_F`` of the seed's polynomial field is tiny (its Jacobian is nearly diagonal); it is
kept so that a stiffer or a recorded field turns the tip correctly.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from components.lung.field import FIELD_PARAMETERS, LungFieldError, field_params_from
from components.planning.vessels import NO_VESSELS, VESSEL_FIELDS
from components.rotations import (
    POINT_FIELDS,
    POSE_FIELDS,
    POSE_IDENTITY,
    dot3,
    join_pose,
    quat_from_matrix,
    quat_multiply,
    quat_normalize,
    rotate_vector,
    split_pose,
)
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

DisplacementField = Callable[[np.ndarray, float, Any], np.ndarray]
"""``field(points (N, 3) mm, volume_ml, params) -> (N, 3) mm``, as ``field.displacement_mm``."""

DEFAULT_FIELD = "components.lung.field:displacement_mm"


def load_field(path: str) -> DisplacementField:
    """Import a displacement field ``package.module:function``.

    Raises
    ------
    ValueError
        If the path is malformed or names nothing callable ("Expected ..., got ...").
    """
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ValueError(f"expected a field 'package.module:function', got {path!r}")
    try:
        function = getattr(importlib.import_module(module_name), attr, None)
    except ImportError as exc:
        raise ValueError(f"expected an importable field module, got {path!r} ({exc})") from None
    if not callable(function):
        raise ValueError(f"expected a callable field, got {path!r}")
    return function


def polar_rotation(deformation_gradient: np.ndarray) -> np.ndarray:
    """The rotation ``R`` of the polar decomposition ``F = R S`` (S symmetric positive), (3, 3).

    From the SVD ``F = U Sigma V^T``: ``R = U V^T``, with the last singular direction flipped
    when ``det(U V^T) < 0`` so that ``R`` is proper (a field folding tissue inside out has no
    rotation; the nearest proper one is returned).
    """
    u, _, vt = np.linalg.svd(deformation_gradient)
    rotation = u @ vt
    # an orthogonal matrix has determinant +-1: its sign from Python floats (faster than LAPACK)
    (a, b, c), (d, e, f), (g, h, i) = rotation.tolist()
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) < 0.0:
        u[:, -1] = -u[:, -1]
        rotation = u @ vt
    return rotation


def _transform(pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    position, quat = split_pose(pose)
    return rotate_vector(quat, point) + position


class TissueCoupling(Component):
    """Needle in moving tissue: tip and target to the bed-fixed EM frame, insertion to tissue.

    The model, its frames and its approximations are in the module doc.

    Inputs
    ------
    needle_tip2tissue : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The tip as the needle FMU integrates it, in the tissue frame (its start frame). An
        all-zero quaternion (an FMU output before its first step) reads as the identity.
    volume_ml : Scalar (volume_ml,)
        Lung volume above PEEP (the lung FMU's ``volume_ml``), mL.
    insertion_mm : Scalar (insertion_mm,)
        The robot's insertion (``transmission.needle_insertion_mm``), mm, bed-fixed.
    target_tissue : Point (x_mm, y_mm, z_mm), optional
        The target in the tissue frame, mm (a seeded ``TargetSource``); while unconnected or NaN
        the parameter ``target_tissue_mm`` holds.
    vessels_tissue : Vessels (components.planning.vessels.VESSEL_FIELDS), optional
        Vessels fixed in tissue, tissue frame, mm (``VesselAnatomy.vessels``); none when
        unconnected.

    Outputs
    -------
    tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The tip in the EM frame, carried and turned by the tissue (to the tracker, the monitor).
    effective_insertion_mm : Scalar (insertion_mm,)
        Insertion relative to the tissue, mm, >= 0 (to the needle FMU, and the torsion FMU).
    target2em : Point (x_mm, y_mm, z_mm)
        The tissue-fixed target in the EM frame, mm.
    tissue_slide_mm : Scalar (slide_mm,)
        Tissue displacement along the shaft at the entry, ``d(E, V) . a``, mm.
    tip_displacement_mm : Displacement (x_mm, y_mm, z_mm)
        Displacement of the tip's tissue, EM frame, mm.
    vessels2em : Vessels (components.planning.vessels.VESSEL_FIELDS)
        The tissue-fixed vessels in the EM frame now, mm (NaN slots without vessels).

    Every output is truth (the component is a truth model, :mod:`twin.core.truth`): the robot sees
    the tip through the tracker, the target and the vessels through the CT and the registration.

    Rate
    ----
    250 Hz (4 ms), the plant's communication step. Its outputs describe the step's instant. In
    a scenario it closes a loop with the needle FMU (effective insertion in, tip out): give the
    connection ``needle.tip2em -> tissue.needle_tip2tissue`` a ``delay:`` (1 ms).

    Parameters
    ----------
    tissue2ct : list of 7 floats
        Pose of the tissue frame (the needle's start frame) in the CT frame at the CT's volume,
        ``[x_mm, y_mm, z_mm, qx, qy, qz, qw]`` (default identity).
    ct2em : list of 7 floats
        Registration of the CT frame to the EM frame (default identity).
    entry_tissue_mm : list of 3 floats
        Where the needle enters the tissue, tissue frame, mm (default [0, 0, 0]).
    entry_axis_tissue : list of 3 floats
        Shaft direction at the entry, tissue frame (normalized; default [0, 0, 1]).
    target_tissue_mm : list of 3 floats
        The target, fixed in tissue, tissue frame, mm (default [0, 0, 50]).
    jacobian_step_mm : float
        Step of the central differences of the field for ``F``, mm (default 1; exact for the
        quadratic field of :mod:`components.lung.field`).
    field : str
        The displacement field, ``package.module:function`` with the signature of
        :func:`components.lung.field.displacement_mm` (default that function).
    tidal_volume_ml ... lr_mm : float
        The field's parameters (:class:`components.lung.field.LungFieldParams`), same names,
        units and defaults as :class:`components.lung.field.TissueMotion`'s.
    """

    ROLE = "model"
    INPUTS = (
        PortSpec("needle_tip2tissue", POSE_FIELDS, "Pose", POSE_IDENTITY, "tip, tissue frame"),
        PortSpec("volume_ml", ("volume_ml",), "Scalar", None, "lung volume above PEEP, mL"),
        PortSpec("insertion_mm", ("insertion_mm",), "Scalar", None, "robot insertion, mm"),
        PortSpec(
            "target_tissue",
            POINT_FIELDS,
            "Point",
            (math.nan, math.nan, math.nan),
            "target in tissue (NaN: the parameter), mm",
        ),
        PortSpec(
            "vessels_tissue",
            VESSEL_FIELDS,
            "Vessels",
            NO_VESSELS,
            "vessels in tissue, mm",
            nan_means_unknown=True,
        ),
    )
    OUTPUTS = (
        PortSpec("tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "tip in the EM frame"),
        PortSpec(
            "effective_insertion_mm",
            ("insertion_mm",),
            "Scalar",
            None,
            "insertion relative to the tissue, mm",
        ),
        PortSpec("target2em", POINT_FIELDS, "Point", None, "tissue-fixed target, EM frame, mm"),
        PortSpec("tissue_slide_mm", ("slide_mm",), "Scalar", None, "tissue slide along the shaft"),
        PortSpec(
            "tip_displacement_mm",
            POINT_FIELDS,
            "Displacement",
            None,
            "displacement of the tip's tissue, EM frame, mm",
        ),
        PortSpec(
            "vessels2em",
            VESSEL_FIELDS,
            "Vessels",
            NO_VESSELS,
            "vessels now, EM frame",
            nan_means_unknown=True,
        ),
    )
    PARAMETERS = (
        ParamSpec("tissue2ct", list(POSE_IDENTITY), "list", "mm", "tissue frame in CT", size=7),
        ParamSpec("ct2em", list(POSE_IDENTITY), "list", "mm", "CT frame in EM", size=7),
        ParamSpec("entry_tissue_mm", [0.0, 0.0, 0.0], "list", "mm", "entry point", size=3),
        ParamSpec("entry_axis_tissue", [0.0, 0.0, 1.0], "list", "", "shaft at the entry", size=3),
        ParamSpec("target_tissue_mm", [0.0, 0.0, 50.0], "list", "mm", "target in tissue", size=3),
        ParamSpec("jacobian_step_mm", 1.0, "float", "mm", "field differencing step", minimum=0.0),
        ParamSpec("field", DEFAULT_FIELD, "str", "", "displacement field function"),
        *FIELD_PARAMETERS,
    )

    STATIC = ("field", "field_params", "tissue2ct", "ct2em", "entry_ct", "axis_ct", "_offsets")
    # built from the parameters: not saved in checkpoints (twin.state)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        p = self.params
        self.field = load_field(p["field"])
        self.field_params = field_params_from(p)
        self.tissue2ct = join_pose(p["tissue2ct"][:3], quat_normalize(p["tissue2ct"][3:]))
        self.ct2em = join_pose(p["ct2em"][:3], quat_normalize(p["ct2em"][3:]))
        q_tissue2ct = self.tissue2ct[3:]
        self.entry_ct = _transform(self.tissue2ct, np.asarray(p["entry_tissue_mm"]))
        axis = np.asarray(p["entry_axis_tissue"], dtype=float)
        self.axis_ct = rotate_vector(q_tissue2ct, axis / np.linalg.norm(axis))
        self.target_ct = _transform(self.tissue2ct, np.asarray(p["target_tissue_mm"]))
        step = p["jacobian_step_mm"]
        self._offsets = np.concatenate([np.eye(3) * step, -np.eye(3) * step])
        self._initial_inputs: dict[str, np.ndarray] = {}
        self.largest_slide_mm = 0.0
        self.largest_tip_displacement_mm = 0.0

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = []
        for key in ("tissue2ct", "ct2em"):
            if not np.linalg.norm(params[key][3:]) > 0.0:
                problems.append(f"{key}: expected a non-zero quaternion, got {params[key]!r}")
        if not np.linalg.norm(params["entry_axis_tissue"]) > 0.0:
            problems.append(
                f"entry_axis_tissue: expected a non-zero direction, got "
                f"{params['entry_axis_tissue']!r}"
            )
        if not params["jacobian_step_mm"] > 0.0:
            problems.append(
                f"jacobian_step_mm: expected a number > 0 (mm), got {params['jacobian_step_mm']!r}"
            )
        try:
            load_field(params["field"])
        except ValueError as exc:
            problems.append(f"field: {exc}")
        try:
            field_params_from(params)
        except LungFieldError as exc:
            problems += str(exc).split("; ")
        return problems

    def set_initial_inputs(self, inputs: Mapping[str, np.ndarray]) -> None:
        self._initial_inputs = {k: np.asarray(v, dtype=float) for k, v in inputs.items()}

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.largest_slide_mm = 0.0
        self.largest_tip_displacement_mm = 0.0
        inputs = {port.name: port.initial_value() for port in self.INPUTS}
        inputs.update(self._initial_inputs)
        return self.couple(inputs)

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        outputs = self.couple(inputs)
        self.largest_slide_mm = max(self.largest_slide_mm, abs(outputs["tissue_slide_mm"][0]))
        d = outputs["tip_displacement_mm"]
        distance = math.sqrt(dot3(d, d))  # np.linalg.norm of a vector
        self.largest_tip_displacement_mm = max(self.largest_tip_displacement_mm, distance)
        return outputs

    def couple(self, inputs: Mapping[str, np.ndarray]) -> dict[str, Any]:
        """The outputs for one set of inputs (a pure function of them and the parameters)."""
        position_t, quat_t = split_pose(np.asarray(inputs["needle_tip2tissue"], dtype=float))
        if not float(quat_t @ quat_t) > 0.0:  # |q| > 0, without the norm's overhead
            # an FMU output not yet published holds zeros: read the identity orientation
            quat_t = np.asarray(POSE_IDENTITY[3:])
        volume = float(inputs["volume_ml"][0])
        insertion = float(inputs["insertion_mm"][0])
        target_tissue = np.asarray(inputs.get("target_tissue", ()), dtype=float)
        if target_tissue.shape == (3,) and all(map(math.isfinite, target_tissue.tolist())):
            self.target_ct = _transform(self.tissue2ct, target_tissue)
        tip_ct = _transform(self.tissue2ct, position_t)
        vessels = np.asarray(inputs.get("vessels_tissue", NO_VESSELS), dtype=float)
        rows = vessels.reshape(-1, 7)
        used = np.isfinite(rows[:, 6])
        ends_ct = [
            _transform(self.tissue2ct, point) for point in (*rows[used, 0:3], *rows[used, 3:6])
        ]
        points = np.vstack(
            [tip_ct, self.target_ct, self.entry_ct, tip_ct + self._offsets, *ends_ct]
        )
        displacement = np.asarray(self.field(points, volume, self.field_params), dtype=float)
        if displacement.shape != points.shape or not np.isfinite(displacement).all():
            raise LungFieldError(
                f"{self.name}: expected a finite field of shape {points.shape}, got "
                f"{displacement.shape} (finite: {bool(np.all(np.isfinite(displacement)))})"
            )
        step = self.params["jacobian_step_mm"]
        jacobian = (displacement[3:6] - displacement[6:9]).T / (2.0 * step)
        moved = rows.copy()
        if ends_ct:
            ends_em = [
                _transform(self.ct2em, end + d)
                for end, d in zip(ends_ct, displacement[9:], strict=True)
            ]
            n = int(np.sum(used))
            moved[used, 0:3] = ends_em[:n]
            moved[used, 3:6] = ends_em[n:]
        turn = quat_from_matrix(polar_rotation(np.eye(3) + jacobian))
        quat_tip2ct = quat_multiply(turn, quat_multiply(self.tissue2ct[3:], quat_t))
        quat_ct2em = self.ct2em[3:]
        tip2em = join_pose(
            _transform(self.ct2em, tip_ct + displacement[0]),
            quat_normalize(quat_multiply(quat_ct2em, quat_tip2ct)),
        )
        slide = dot3(displacement[2], self.axis_ct)
        return {
            "tip2em": tip2em,
            "effective_insertion_mm": np.array([max(insertion - slide, 0.0)]),
            "target2em": _transform(self.ct2em, self.target_ct + displacement[1]),
            "tissue_slide_mm": np.array([slide]),
            "tip_displacement_mm": rotate_vector(quat_ct2em, displacement[0]),
            "vessels2em": moved.reshape(-1),
        }

    def metrics(self) -> dict[str, float]:
        return {
            "largest_slide_mm": self.largest_slide_mm,
            "largest_tip_displacement_mm": self.largest_tip_displacement_mm,
        }
