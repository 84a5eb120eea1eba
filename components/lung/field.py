"""Tissue displacement driven by the ventilated lung volume: a smooth field in the CT frame.

Frame and reference
-------------------
Points are in the CT frame, mm, with the DICOM patient axes (LPS): +x toward the animal's left,
+y posterior (dorsal), +z superior (cranial). The field is zero at the volume of the CT scan,
``reference_volume_ml``: the seed's planning CT is taken on a breath hold at an inspiratory volume
of 750 mL (section 2.3.5), so by default the CT shows the end-inspiratory plateau and the tissue
is displaced from its CT position everywhere else in the cycle.

The lung is described by a box: apex and base heights ``apex_z_mm > base_z_mm`` (the base being
the diaphragm's dome), anterior and posterior limits ``anterior_y_mm < posterior_y_mm`` and the
lateral half width ``half_width_mm`` about ``center_x_mm``. The defaults are placeholders of about
the size of a 100 kg pig's lungs centred at the origin; set them from the scan's segmentation.

Equations
---------
With the normalized coordinates (0 to 1, or -1 to 1, inside the box)

    xi   = (x - x_c) / w                          lateral, -1 right wall, +1 left wall
    eta  = (y - y_ant) / (y_post - y_ant)         0 anterior (ventral), 1 posterior (dorsal)
    zeta = (z_apex - z) / (z_apex - z_base)       0 apex, 1 base

the displacement per tidal volume of inspiration is the low-order polynomial field

    u_x = a_lr xi
    u_y = -a_ap (1 - eta)
    u_z = -(a_apex + (a_base - a_apex) zeta^2) (1 + beta (eta - 1/2))

(mostly caudal, growing quadratically toward the diaphragm and a little larger dorsally; the
ventral lung moves anteriorly with the chest wall over a fixed dorsal side; a small lateral
expansion), and the displacement at volume V is

    d(x, V) = s(V) u(x),     s(V) = (V - V_ref) / V_tidal.

So at the end of a normal expiration (V = 0 above the PEEP level, s = -1) the lung base sits
``a_base`` (10 mm) cranial of its CT position, the apex ``a_apex`` (2.5 mm), the ventral surface
``a_ap`` (3 mm) posterior. The field is linear in V and a polynomial in x (infinitely smooth);
outside the box it extrapolates the same polynomial.

Jacobians: ``d d / d V = u(x) / V_tidal`` and the spatial Jacobian ``s(V) du/dx`` with

    du_x/dx = a_lr / w
    du_y/dy = a_ap / (y_post - y_ant)
    du_z/dy = -(a_apex + (a_base - a_apex) zeta^2) beta / (y_post - y_ant)
    du_z/dz = 2 (a_base - a_apex) zeta (1 + beta (eta - 1/2)) / (z_apex - z_base)

and every other entry zero (:func:`displacement_jacobian`).

Amplitudes (assumptions, not from the seed, which reports no tissue motion amplitudes): over a
tidal breath, cranio-caudal 10 mm at the base (9 to 11 mm ventral to dorsal) and 2.25 to 3.7 mm
in the upper third of the lung, anterior-posterior up to 3 mm, lateral up to 1 mm: the pattern
reported for human lung tumours in radiotherapy (lower-lobe tumours moving about 12 mm
cranio-caudally, upper-lobe ones about 2 mm; e.g. Seppenwoolde et al., IJROBP 2002). The seed's
chest-wall fiducials (Fig. 2.23) show that the motion is several millimetres, without a map.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from components.rotations import POINT_FIELDS
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec
from twin.core.errors import TwinError


class LungFieldError(TwinError, ValueError):
    """Field parameters or points are malformed. Also a :class:`ValueError`."""


@dataclass(frozen=True)
class LungFieldParams:
    """Parameters of the displacement field (see the module doc for the equations).

    Parameters
    ----------
    tidal_volume_ml : float
        V_tidal, the volume that scales the field, mL (750, seed section 2.3.5).
    reference_volume_ml : float
        V_ref, the volume above the PEEP level at which the CT was taken (zero displacement), mL
        (750: the seed's CT on an end-inspiratory hold of 750 mL).
    apex_z_mm, base_z_mm : float
        Heights of the lung apex and of the base (diaphragm dome) in the CT frame, mm
        (100, -100; apex above base).
    anterior_y_mm, posterior_y_mm : float
        Ventral and dorsal limits of the lung in the CT frame, mm (-80, 80; anterior < posterior).
    center_x_mm, half_width_mm : float
        Lateral centre and half width of the lungs, mm (0, 120; half width > 0).
    cc_apex_mm, cc_base_mm : float
        a_apex, a_base: cranio-caudal motion per tidal volume at the apex and at the base at
        mid depth, mm (2.5, 10).
    dorsal_gain : float
        beta: relative increase of the cranio-caudal motion from ventral to dorsal (0.2: dorsal
        +10 %, ventral -10 %); |beta| < 2 keeps the sign.
    ap_mm : float
        a_ap: anterior motion of the ventral lung per tidal volume, mm (3).
    lr_mm : float
        a_lr: lateral motion of the lateral walls per tidal volume, mm (1).
    """

    tidal_volume_ml: float = 750.0
    reference_volume_ml: float = 750.0
    apex_z_mm: float = 100.0
    base_z_mm: float = -100.0
    anterior_y_mm: float = -80.0
    posterior_y_mm: float = 80.0
    center_x_mm: float = 0.0
    half_width_mm: float = 120.0
    cc_apex_mm: float = 2.5
    cc_base_mm: float = 10.0
    dorsal_gain: float = 0.2
    ap_mm: float = 3.0
    lr_mm: float = 1.0

    def __post_init__(self) -> None:
        problems = []
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                problems.append(f"{f.name}: expected a number, got {value!r}")
            elif not np.isfinite(value):
                problems.append(f"{f.name}: expected a finite number, got {value!r}")
        if problems:
            raise LungFieldError("; ".join(problems))
        if not self.tidal_volume_ml > 0:
            problems.append(f"tidal_volume_ml: expected > 0, got {self.tidal_volume_ml!r}")
        if not self.apex_z_mm > self.base_z_mm:
            problems.append(
                f"apex_z_mm: expected above base_z_mm ({self.base_z_mm!r}), got {self.apex_z_mm!r}"
            )
        if not self.posterior_y_mm > self.anterior_y_mm:
            problems.append(
                f"posterior_y_mm: expected above anterior_y_mm ({self.anterior_y_mm!r}), "
                f"got {self.posterior_y_mm!r}"
            )
        if not self.half_width_mm > 0:
            problems.append(f"half_width_mm: expected > 0, got {self.half_width_mm!r}")
        if not abs(self.dorsal_gain) < 2:
            problems.append(f"dorsal_gain: expected |beta| < 2, got {self.dorsal_gain!r}")
        if problems:
            raise LungFieldError("; ".join(problems))


DEFAULT_PARAMS = LungFieldParams()


def _points(points_ct: ArrayLike) -> np.ndarray:
    points = np.asarray(points_ct, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise LungFieldError(f"Expected points of shape (N, 3), got {points.shape}")
    return points


def _scale(volume_ml: ArrayLike, n: int, params: LungFieldParams) -> np.ndarray:
    """s(V), shape (N,)."""
    volume = np.asarray(volume_ml, dtype=float)
    if volume.ndim > 1 or (volume.ndim == 1 and volume.shape[0] != n):
        raise LungFieldError(f"Expected a volume of shape () or ({n},), got {volume.shape}")
    return np.broadcast_to((volume - params.reference_volume_ml) / params.tidal_volume_ml, (n,))


def _normalized(
    points: np.ndarray, p: LungFieldParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xi = (points[:, 0] - p.center_x_mm) / p.half_width_mm
    eta = (points[:, 1] - p.anterior_y_mm) / (p.posterior_y_mm - p.anterior_y_mm)
    zeta = (p.apex_z_mm - points[:, 2]) / (p.apex_z_mm - p.base_z_mm)
    return xi, eta, zeta


def inspiration_field_mm(
    points_ct: ArrayLike, params: LungFieldParams = DEFAULT_PARAMS
) -> np.ndarray:
    """u(x): the displacement of each point per tidal volume of inspiration, mm.

    Parameters
    ----------
    points_ct : array_like, shape (N, 3)
        Points in the CT frame, mm.
    params : LungFieldParams

    Returns
    -------
    ndarray, shape (N, 3)
        ``u``; the derivative of :func:`displacement_mm` with respect to the volume is
        ``u / tidal_volume_ml`` (mm per mL).
    """
    points = _points(points_ct)
    xi, eta, zeta = _normalized(points, params)
    cc = params.cc_apex_mm + (params.cc_base_mm - params.cc_apex_mm) * zeta**2
    return np.stack(
        [
            params.lr_mm * xi,
            -params.ap_mm * (1.0 - eta),
            -cc * (1.0 + params.dorsal_gain * (eta - 0.5)),
        ],
        axis=1,
    )


def displacement_mm(
    points_ct: ArrayLike, volume_ml: ArrayLike, params: LungFieldParams = DEFAULT_PARAMS
) -> np.ndarray:
    """d(x, V): displacement of tissue points from their CT positions at a lung volume, mm.

    Parameters
    ----------
    points_ct : array_like, shape (N, 3)
        Points in the CT frame (their positions in the CT, at ``reference_volume_ml``), mm.
    volume_ml : float or array_like, shape (N,)
        Lung volume above the PEEP level (the lung FMU's ``volume_ml``), mL.
    params : LungFieldParams

    Returns
    -------
    ndarray, shape (N, 3)
        Displacement in the CT frame, mm; the displaced points are ``points_ct + d``.
    """
    points = _points(points_ct)
    scale = _scale(volume_ml, points.shape[0], params)
    return scale[:, None] * inspiration_field_mm(points, params)


def displacement_jacobian(
    points_ct: ArrayLike, volume_ml: ArrayLike, params: LungFieldParams = DEFAULT_PARAMS
) -> np.ndarray:
    """Spatial Jacobian of :func:`displacement_mm`: ``J[n, i, j] = d d_i / d x_j`` (unitless).

    Parameters
    ----------
    points_ct : array_like, shape (N, 3)
        Points in the CT frame, mm.
    volume_ml : float or array_like, shape (N,)
        Lung volume above the PEEP level, mL.
    params : LungFieldParams

    Returns
    -------
    ndarray, shape (N, 3, 3)
    """
    p = params
    points = _points(points_ct)
    scale = _scale(volume_ml, points.shape[0], p)
    _, eta, zeta = _normalized(points, p)
    depth_y = p.posterior_y_mm - p.anterior_y_mm
    height_z = p.apex_z_mm - p.base_z_mm
    cc = p.cc_apex_mm + (p.cc_base_mm - p.cc_apex_mm) * zeta**2
    jac = np.zeros((points.shape[0], 3, 3))
    jac[:, 0, 0] = p.lr_mm / p.half_width_mm
    jac[:, 1, 1] = p.ap_mm / depth_y
    jac[:, 2, 1] = -cc * p.dorsal_gain / depth_y
    jac[:, 2, 2] = (
        2.0 * (p.cc_base_mm - p.cc_apex_mm) * zeta * (1.0 + p.dorsal_gain * (eta - 0.5)) / height_z
    )
    return scale[:, None, None] * jac


FIELD_PARAMETERS = (
    ParamSpec("tidal_volume_ml", 750.0, "float", "mL", "volume that scales the field"),
    ParamSpec(
        "reference_volume_ml", 750.0, "float", "mL", "volume above PEEP of the CT (no motion)"
    ),
    ParamSpec("apex_z_mm", 100.0, "float", "mm", "lung apex height, CT frame"),
    ParamSpec("base_z_mm", -100.0, "float", "mm", "lung base (diaphragm dome) height, CT frame"),
    ParamSpec("anterior_y_mm", -80.0, "float", "mm", "ventral lung limit, CT frame"),
    ParamSpec("posterior_y_mm", 80.0, "float", "mm", "dorsal lung limit, CT frame"),
    ParamSpec("center_x_mm", 0.0, "float", "mm", "lateral centre, CT frame"),
    ParamSpec("half_width_mm", 120.0, "float", "mm", "lateral half width"),
    ParamSpec("cc_apex_mm", 2.5, "float", "mm", "cranio-caudal motion per tidal volume, apex"),
    ParamSpec("cc_base_mm", 10.0, "float", "mm", "cranio-caudal motion per tidal volume, base"),
    ParamSpec("dorsal_gain", 0.2, "float", "", "relative CC increase from ventral to dorsal"),
    ParamSpec("ap_mm", 3.0, "float", "mm", "anterior motion of the ventral lung per tidal volume"),
    ParamSpec("lr_mm", 1.0, "float", "mm", "lateral motion of the lateral walls per tidal volume"),
)


def field_params_from(params: Mapping[str, Any]) -> LungFieldParams:
    """The field's parameters out of a component's resolved parameters (FIELD_PARAMETERS)."""
    return LungFieldParams(**{spec.name: params[spec.name] for spec in FIELD_PARAMETERS})


class TissueMotion(Component):
    """Breathing motion of one tissue point (the target) from the lung volume.

    Evaluates :func:`displacement_mm` at ``target_ct_mm`` for the volume read at each step; the
    field, its equations and its defaults are in the module doc of :mod:`components.lung.field`.
    Other points (fiducials, airways) use the pure functions directly.

    Inputs
    ------
    volume_ml : Scalar (volume_ml,)
        Lung volume above the PEEP level, mL: the lung FMU's ``volume_ml`` (before the first
        value arrives the port holds 0, the end-expiratory volume).

    Outputs
    -------
    target_displacement : Displacement (x_mm, y_mm, z_mm)
        Displacement of the target from its CT position, CT frame, mm.
    target : Point (x_mm, y_mm, z_mm)
        Displaced target, ``target_ct_mm + target_displacement``, CT frame, mm.

    Rate
    ----
    Any (the scenario's; the lung FMU's 4 ms or the tracker's 25 ms). Outputs describe the step's
    instant.

    Parameters
    ----------
    target_ct_mm : list of 3 floats
        The target in the CT (at ``reference_volume_ml``), CT frame, mm (default [0, 0, 0]).
    tidal_volume_ml ... lr_mm : float
        The fields of :class:`LungFieldParams`, same names, units and defaults.
    """

    ROLE = "model"
    INPUTS = (PortSpec("volume_ml", ("volume_ml",), "Scalar", None, "lung volume above PEEP, mL"),)
    OUTPUTS = (
        PortSpec(
            "target_displacement",
            POINT_FIELDS,
            "Displacement",
            None,
            "target displacement from its CT position, CT frame, mm",
        ),
        PortSpec("target", POINT_FIELDS, "Point", None, "displaced target, CT frame, mm"),
    )
    PARAMETERS = (
        ParamSpec("target_ct_mm", [0.0, 0.0, 0.0], "list", "mm", "target in the CT", size=3),
        *FIELD_PARAMETERS,
    )

    STATIC = ("field", "target_ct_mm")  # from the parameters: not in checkpoints

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.field = field_params_from(self.params)
        self.target_ct_mm = np.asarray(self.params["target_ct_mm"], dtype=float)

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        try:
            field_params_from(params)
        except LungFieldError as exc:
            return str(exc).split("; ")
        return []

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        volume = float(inputs["volume_ml"][0])
        displacement = displacement_mm(self.target_ct_mm[None, :], volume, self.field)[0]
        return {
            "target_displacement": displacement,
            "target": self.target_ct_mm + displacement,
        }
