"""Needle kinematics (seed chapter 4) as one CasADi SX source: Python, Jacobians and FMU C.

Four kinds, :data:`KINDS` (the FMU's ``model`` Enumeration value is the index):

``unicycle`` (eqs 4.2-4.4), ``bicycle`` (4.5-4.6)
    Constant curvature. State ``x = [p (3, mm), q (4)]``, 7 values, the tip frame. Parameters
    ``(radius_mm, length_mm)``: radius of curvature r, mm, and the bicycle's wheel distance l, mm
    (ignored by the unicycle).
``kinked``
    The unicycle with a fixed kink between the shaft and the tip: state as the unicycle (the
    shaft frame at the kink), parameters ``(radius_mm, kink_deg)``, defaults 110 mm (the seed's
    chapter 4 kinked-tip fit of the flexure prototype, see DESIGN) and 20 deg. The kink only
    changes the reported tip orientation: ``q_tip = q (x) rot(+x, kink)``.
``flexure`` (eqs 4.9-4.25, quaternion form eq 4.37)
    State ``x = [p_n (3, mm), q_n (4), q_t (4)]``, 11 values: the hinge position, the needle base
    frame N at the hinge and the flexure tip frame T (their origins coincide at the hinge).
    Parameters :data:`FLEXURE_PARAMS` (below).

Conventions. Quaternions are Hamilton, stored scalar-last ``[x, y, z, w]`` as ``scipy``, each a
frame's orientation in the frame the needle starts in ("world"). The input is
``u = [v, omega]``: insertion speed, mm/s, and rotation speed, rad/s, at the needle base (for
the flexure: at the hinge). A world angular velocity ``w`` gives ``qdot = 0.5 [w, 0] (x) q``
(eq 4.37 with A.3-A.4; tested against scipy). Rotating about ``+x`` turns ``z`` toward ``-y``:
**every kind curves toward the tip frame's -y axis** (for the flexure, the bevel torque about
``+x_t`` bends the tip toward ``-y_t``).

Flexure-tip model, term by term (``v_si = v * 1e-3`` m/s, see units)::

    v_hat   = (c_p z_n + (1 - c_p) z_t) / |c_p z_n + (1 - c_p) z_t|     heading       (4.10)
    pdot_n  = v v_hat                                                                  (4.9)
    tau_n   = v_si c_n (z_n x z_t)                 base torque                         (4.13)
    w_n     = tau_n / b + omega z_n                base angular velocity               (4.12)
    tau_s   = R_t diag(k_x, k_y, 0) R_t^T (z_t x z_n)     spring (hinge + tissue)      (4.21)
    tau_b   = v_si c_b (v_hat . z_t) x_t                  bevel                        (4.22)
    tau_t   = v_si c_t (z_n x z_t)                        trailer                      (4.23)
    tau_l   = beta / (sin^2 theta_max - |z_t x z_n|^2) (z_t x z_n)   hinge limit       (4.24)
    w_t     = (tau_s + tau_b + tau_t + tau_l) / b + omega z_t                    (4.19-4.20)

Eq 4.24 as printed has the denominator ``|z_t x z_n|^2 - sin^2 theta_max``, negative below the
limit: with the restoring direction ``z_t x z_n`` (the spring's) it would pull the hinge *into*
the stop. The text says the torque prevents further bending, so the magnitude here is positive
below the limit (the same barrier, restoring). It is singular at ``theta_max`` and changes sign
beyond it, so an RK4 step must never jump past: :meth:`NeedleModel.advance` and the FMU check
the hinge angle after every sub-step and raise :class:`HingeLimitError` (the FMU returns
``fmi2Error``). Nothing clamps the angle.

Units of the flexure parameters. The seed's Table 4.1 gives ``c_*`` in N s and ``k_*`` in
N/rad; ``v c`` is a torque (N m) only with ``v`` in m/s, so the speed enters the torques in m/s
(``v_si``) while positions stay in mm. (With ``v`` in mm/s the bevel torque would be ~1000 times
the spring's and ``k_x``, ``k_y`` could not be identified as Table 4.1 does.) ``b`` is the
tissue's rotational damping, N m s/rad; the seed does not give it. Eq 4.13 makes the base's
curvature ``(c_n / b) |z_n x z_t| = (c_n / b) sin(theta)``; section 4.2.2 reads the direction
as the unit ``x_n`` to get eq 4.17, ``c_n / b = 1 / r``. Taking the hinge at its stop and the
prototype's kinked-tip fit ``r = 110 mm`` gives ``b = c_n r sin(theta_max) = 100 * 0.110 *
0.342 = 3.76``: with the Table 4.1 values the base then curves at r = 132 mm (5 mm/s) to 119 mm
(10 mm/s), and the hinge bends within about one tip length (10 mm). (``b = c_n r = 11``, eq 4.17
taken literally, gives r = 390 mm and a hinge still bending after 60 mm.) Only the ratios
``c/b``, ``k/b`` and ``beta/b`` matter, so ``b`` stays fixed while the others are calibrated.

=================  ======================  ===========  ==========================
name               meaning                 unit         default (Table 4.1 / seed)
=================  ======================  ===========  ==========================
``c_p``            heading weight of z_n   1, in [0,1]  0.40 (40 %)
``c_n``            base torque gain        N s          100
``c_b``            bevel torque gain       N s          200
``c_t``            trailer torque gain     N s          150
``k_x``            stiffness about x_t     N/rad        1
``k_y``            stiffness about y_t     N/rad        10
``b``              tissue damping          N m s/rad    3.76 (eq 4.17, see above)
``beta``           barrier steepness       N m          0.1 (section 4.2.3)
``theta_max_rad``  hinge hard stop         rad          20 deg (Table 4.2)
=================  ======================  ===========  ==========================

Python API (stable; the calibration code uses it)
--------------------------------------------------
- :data:`KINDS`, :data:`FLEXURE_PARAMS`, :data:`PARAM_NAMES` (kind -> parameter names in
  vector order), :data:`STATE_SIZES`, :data:`DEFAULT_MAX_STEP_S`.
- :func:`step_functions(kind) <step_functions>` -> :class:`StepFunctions` of CasADi functions
  ``needle_<kind>_step(x, u, h, p) -> x_next`` (RK4, quaternions renormalised),
  ``needle_<kind>_jac_x``, ``_jac_u``, ``_jac_p`` (Jacobians of the step) and
  ``needle_<kind>_outputs(x, p) -> [tip pose 7, base pose 7, hinge angle rad]``.
- :class:`NeedleModel(kind, **params) <NeedleModel>`: ``state_size``, ``param_names``,
  ``param_vector``, ``initial_state(p0, q0)``, ``step(x, u, h_s)``,
  ``advance(x, u, h_s, max_step_s)``, ``jacobians(x, u, h_s) -> (A, B)``,
  ``param_jacobian(x, u, h_s)`` (state_size x n_params), ``tip_pose(x)``, ``base_pose(x)``,
  ``hinge_angle(x)``.
- :func:`simulate(model, inputs, h_s, max_step_s) <simulate>` -> states, what the FMU does.
- :func:`substep_count`, :class:`HingeLimitError`.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable, Sequence
from functools import cache
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from twin.core.errors import TwinError

KINDS = ("unicycle", "bicycle", "kinked", "flexure")
"""Model kinds; the FMU's ``model`` parameter is the index in this tuple."""

FLEXURE_PARAMS = ("c_p", "c_n", "c_b", "c_t", "k_x", "k_y", "b", "beta", "theta_max_rad")
"""Flexure-tip parameters in vector order (units and meaning: module docstring)."""

FLEXURE_DEFAULTS = {
    "c_p": 0.40,
    "c_n": 100.0,
    "c_b": 200.0,
    "c_t": 150.0,
    "k_x": 1.0,
    "k_y": 10.0,
    "b": 3.76,
    "beta": 0.1,
    "theta_max_rad": math.radians(20.0),
}
"""Table 4.1 ground truth, ``b`` from eq 4.17 with r = 110 mm, beta and theta_max of 4.2.3."""

PARAM_NAMES = {
    "unicycle": ("radius_mm", "length_mm"),
    "bicycle": ("radius_mm", "length_mm"),
    "kinked": ("radius_mm", "kink_deg"),
    "flexure": FLEXURE_PARAMS,
}
"""Parameter names of each kind, in the order of the CasADi functions' ``p`` vector."""

STATE_SIZES = {"unicycle": 7, "bicycle": 7, "kinked": 7, "flexure": 11}
INPUT_SIZE = 2
OUTPUT_SIZE = 15
"""``needle_<kind>_outputs``: tip pose (7), base pose (7), hinge angle (rad)."""

DEFAULT_MAX_STEP_S = 0.001
"""Default largest RK4 sub-step, s (the FMU's ``max_step_s`` default). With the Table 4.1
parameters it keeps the flexure hinge below ``theta_max`` up to at least 100 mm/s insertion
(150 mm/s needs smaller sub-steps: :class:`HingeLimitError` says so)."""

KINKED_DEFAULTS = {"radius_mm": 110.0, "kink_deg": 20.0}
M_PER_MM = 1e-3

_E_X = ca.DM([1.0, 0.0, 0.0])
_E_Y = ca.DM([0.0, 1.0, 0.0])
_E_Z = ca.DM([0.0, 0.0, 1.0])


class HingeLimitError(TwinError):
    """An integration step jumped past the hinge limit of eq 4.24 (the barrier changed sign)."""


def _quat_mul(a: ca.SX, b: ca.SX) -> ca.SX:
    """Hamilton product of two scalar-last quaternions."""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return ca.vertcat(
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _rotate(q: ca.SX, v: ca.SX) -> ca.SX:
    """Rotate the vector ``v`` from the body frame to the world frame by unit quaternion ``q``."""
    qv = q[0:3]
    t = 2 * ca.cross(qv, v)
    return v + q[3] * t + ca.cross(qv, t)


def _qdot_world(q: ca.SX, w_world: ca.SX) -> ca.SX:
    """Eq 4.37: ``qdot = 0.5 Omega(w) (x) q`` for a world-frame angular velocity ``w``."""
    return 0.5 * _quat_mul(ca.vertcat(w_world, 0), q)


def _constant_curvature_derivative(kind: str, x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
    v, omega = u[0], u[1]
    r = p[0]
    q = x[3:7]
    w_body = ca.vertcat(v / r, 0, omega)
    qdot = 0.5 * _quat_mul(q, ca.vertcat(w_body, 0))
    z_n = _rotate(q, _E_Z)
    pdot = v * z_n
    if kind == "bicycle":
        omega_n = _rotate(q, w_body)
        pdot = pdot + p[1] * ca.cross(omega_n, z_n)
    return ca.vertcat(pdot, qdot)


def _flexure_derivative(x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
    v, omega = u[0], u[1]
    c_p, c_n, c_b, c_t, k_x, k_y, b, beta, theta_max = (p[i] for i in range(9))
    q_n, q_t = x[3:7], x[7:11]
    z_n = _rotate(q_n, _E_Z)
    x_t, y_t, z_t = (_rotate(q_t, e) for e in (_E_X, _E_Y, _E_Z))
    v_si = v * M_PER_MM
    heading = c_p * z_n + (1 - c_p) * z_t
    v_hat = heading / ca.norm_2(heading)
    bend = ca.cross(z_t, z_n)
    tau_n = v_si * c_n * ca.cross(z_n, z_t)
    omega_n = tau_n / b + omega * z_n
    tau_spring = k_x * ca.dot(x_t, bend) * x_t + k_y * ca.dot(y_t, bend) * y_t
    tau_bevel = v_si * c_b * ca.dot(v_hat, z_t) * x_t
    tau_trailer = v_si * c_t * ca.cross(z_n, z_t)
    tau_limit = beta / (ca.sin(theta_max) ** 2 - ca.dot(bend, bend)) * bend
    omega_t = (tau_spring + tau_bevel + tau_trailer + tau_limit) / b + omega * z_t
    return ca.vertcat(v * v_hat, _qdot_world(q_n, omega_n), _qdot_world(q_t, omega_t))


def _derivative(kind: str, x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
    if kind == "flexure":
        return _flexure_derivative(x, u, p)
    return _constant_curvature_derivative(kind, x, u, p)


def _hinge_angle(q_n: ca.SX, q_t: ca.SX) -> ca.SX:
    """Angle between ``z_n`` and ``z_t``, rad, in [0, pi] (atan2: accurate near 0 and pi)."""
    z_n, z_t = _rotate(q_n, _E_Z), _rotate(q_t, _E_Z)
    return ca.atan2(ca.norm_2(ca.cross(z_n, z_t)), ca.dot(z_n, z_t))


def _outputs(kind: str, x: ca.SX, p: ca.SX) -> ca.SX:
    pos, q_n = x[0:3], x[3:7]
    if kind == "flexure":
        q_t = x[7:11]
        return ca.vertcat(pos, q_t, pos, q_n, _hinge_angle(q_n, q_t))
    if kind == "kinked":
        half = p[1] * (math.pi / 360.0)
        q_tip = _quat_mul(q_n, ca.vertcat(ca.sin(half), 0, 0, ca.cos(half)))
        return ca.vertcat(pos, q_tip, pos, q_n, _hinge_angle(q_n, q_tip))
    return ca.vertcat(pos, q_n, pos, q_n, ca.SX(0))


class StepFunctions(NamedTuple):
    """The CasADi functions of one kind (n = state size, m = number of parameters)."""

    step: ca.Function
    """``needle_<kind>_step(x[n], u[2], h, p[m]) -> x_next[n]``; ``h`` in s."""
    jac_x: ca.Function
    """``needle_<kind>_jac_x(x, u, h, p) -> A`` (n, n)."""
    jac_u: ca.Function
    """``needle_<kind>_jac_u(x, u, h, p) -> B`` (n, 2)."""
    jac_p: ca.Function
    """``needle_<kind>_jac_p(x, u, h, p) -> P`` (n, m)."""
    outputs: ca.Function
    """``needle_<kind>_outputs(x[n], p[m]) -> y[15]``: tip pose, base pose, hinge angle."""


@cache
def step_functions(kind: str) -> StepFunctions:
    """The RK4 step of one kind, its Jacobians and its outputs, as CasADi functions.

    Parameters
    ----------
    kind : one of :data:`KINDS`

    Returns
    -------
    StepFunctions
        All built from one SX expression; see :class:`StepFunctions` for the signatures.
    """
    if kind not in KINDS:
        raise ValueError(f"Expected a needle model kind in {KINDS}, got {kind!r}")
    n, m = STATE_SIZES[kind], len(PARAM_NAMES[kind])
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", INPUT_SIZE)
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", m)
    k1 = _derivative(kind, x, u, p)
    k2 = _derivative(kind, x + h / 2 * k1, u, p)
    k3 = _derivative(kind, x + h / 2 * k2, u, p)
    k4 = _derivative(kind, x + h * k3, u, p)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    parts = [x_next[0:3]]
    for start in range(3, n, 4):
        q = x_next[start : start + 4]
        parts.append(q / ca.norm_2(q))
    x_next = ca.vertcat(*parts)
    args, arg_names = [x, u, h, p], ["x", "u", "h", "p"]
    name = f"needle_{kind}"
    return StepFunctions(
        ca.Function(f"{name}_step", args, [x_next], arg_names, ["x_next"]),
        ca.Function(f"{name}_jac_x", args, [ca.jacobian(x_next, x)], arg_names, ["A"]),
        ca.Function(f"{name}_jac_u", args, [ca.jacobian(x_next, u)], arg_names, ["B"]),
        ca.Function(f"{name}_jac_p", args, [ca.jacobian(x_next, p)], arg_names, ["P"]),
        ca.Function(f"{name}_outputs", [x, p], [_outputs(kind, x, p)], ["x", "p"], ["y"]),
    )


@cache
def step_jacobians_function(kind: str) -> ca.Function:
    """``needle_<kind>_step_jac(z) -> [x_next; vec(A); vec(B)]`` with ``z = [x; u; h; p]``
    and ``vec`` column-major: the step, jac_x and jac_u of :func:`step_functions` in one call,
    built from their expressions (the same values). One vector in and one out: converting
    each argument between numpy and CasADi costs more than the evaluation."""
    f = step_functions(kind)
    x = ca.SX.sym("x", STATE_SIZES[kind])
    u = ca.SX.sym("u", INPUT_SIZE)
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", len(PARAM_NAMES[kind]))
    y = ca.vertcat(f.step(x, u, h, p), ca.vec(f.jac_x(x, u, h, p)), ca.vec(f.jac_u(x, u, h, p)))
    return ca.Function(f"needle_{kind}_step_jac", [ca.vertcat(x, u, h, p)], [y], ["z"], ["y"])


@cache
def flat_functions(kind: str) -> dict[str, ca.Function]:
    """``step`` (``z = [x; u; h; p]`` -> ``x_next``), ``outputs`` (``[x; p]`` -> ``y``) and
    ``step_jac`` (:func:`step_jacobians_function`): the functions of :func:`step_functions` with
    one vector in and one out (the same expressions, the same values), the shape that
    :class:`components.needle.native.NativeFunction` calls."""
    f = step_functions(kind)
    x = ca.SX.sym("x", STATE_SIZES[kind])
    u = ca.SX.sym("u", INPUT_SIZE)
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", len(PARAM_NAMES[kind]))
    name = f"needle_{kind}"
    return {
        "step": ca.Function(f"{name}_step_flat", [ca.vertcat(x, u, h, p)], [f.step(x, u, h, p)]),
        "outputs": ca.Function(f"{name}_outputs_flat", [ca.vertcat(x, p)], [f.outputs(x, p)]),
        "step_jac": step_jacobians_function(kind),
    }


@cache
def _compiled(kind: str, which: str) -> ctypes.CDLL | None:
    from components.needle.native import compiled_library

    return compiled_library(flat_functions(kind)[which])


def substep_count(h_s: float, max_step_s: float) -> int:
    """Number of equal RK4 sub-steps of at most ``max_step_s`` that cover ``h_s``.

    The FMU uses the same rule (``fmus/needle/sources/fmu_needle.c``); the relative slack of
    1e-9 keeps ``h = 4 ms, max = 1 ms`` at 4 sub-steps despite rounding.
    """
    return max(1, math.ceil(h_s / max_step_s * (1.0 - 1e-9)))


class NeedleModel:
    """One needle kinematic model with quaternion state (see the module docstring).

    Parameters
    ----------
    kind : one of :data:`KINDS`
    radius_mm : float
        Radius of curvature r, mm (> 0): required for ``unicycle`` and ``bicycle``, default
        110 for ``kinked``, not a flexure parameter.
    length_mm : float
        Bicycle wheel distance l, mm (default 0); ``unicycle`` and ``bicycle`` only.
    **params : float
        ``kinked``: ``kink_deg`` (default 20). ``flexure``: any of :data:`FLEXURE_PARAMS`
        (defaults :data:`FLEXURE_DEFAULTS`).

    Notes
    -----
    State shape ``(state_size,)``; input ``u = [v mm/s, omega rad/s]``; time steps in s.
    """

    def __init__(
        self,
        kind: str,
        radius_mm: float | None = None,
        length_mm: float | None = None,
        **params: float,
    ):
        if kind not in KINDS:
            raise ValueError(f"Expected a needle model kind in {KINDS}, got {kind!r}")
        given = dict(params)
        if radius_mm is not None:
            given["radius_mm"] = radius_mm
        if length_mm is not None:
            given["length_mm"] = length_mm
        names = PARAM_NAMES[kind]
        unknown = sorted(set(given) - set(names))
        if unknown:
            raise ValueError(
                f"Expected parameters of the {kind} model among {names}, got {unknown}"
            )
        if kind == "flexure":
            defaults = FLEXURE_DEFAULTS
        elif kind == "kinked":
            defaults = KINKED_DEFAULTS
        else:
            defaults = {"length_mm": 0.0}
        values = {**defaults, **{k: float(v) for k, v in given.items()}}
        missing = [n for n in names if n not in values]
        if missing:
            raise ValueError(f"Expected {', '.join(missing)} for the {kind} model")
        _check_values(kind, values)
        self.kind = kind
        self.params = {n: float(values[n]) for n in names}
        self.param_names = names
        self.param_vector = np.array([self.params[n] for n in names])
        self.state_size = STATE_SIZES[kind]
        self._f = step_functions(kind)
        self._flat_calls: dict[str, Callable[[np.ndarray], Any]] = {}  # made on first use

    @property
    def radius_mm(self) -> float:
        """Radius of curvature r, mm (constant-curvature kinds only)."""
        return self.params["radius_mm"]

    @property
    def length_mm(self) -> float:
        """Bicycle wheel distance l, mm (unicycle and bicycle only)."""
        return self.params["length_mm"]

    def initial_state(
        self, p0: Sequence[float] = (0.0, 0.0, 0.0), q0: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
    ) -> np.ndarray:
        """The state at position ``p0`` (mm) with every frame at orientation ``q0`` (xyzw).

        For the flexure, the hinge starts straight: ``q_n = q_t = q0`` (normalised).
        """
        q = np.asarray(q0, dtype=float)
        norm = np.linalg.norm(q)
        if not norm > 0.0 or q.shape != (4,):
            raise ValueError(f"Expected a non-zero quaternion [x, y, z, w], got {q0!r}")
        q = q / norm
        quats = [q] * ((self.state_size - 3) // 4)
        return np.concatenate([np.asarray(p0, dtype=float).reshape(3), *quats])

    def _flat(self, which: str) -> Callable[[np.ndarray], Any]:
        """A function of :func:`flat_functions`, through its compiled C when gcc is there
        (:mod:`components.needle.native`: the same values, many times faster than a CasADi
        call), made once per model (each has its own buffers)."""
        found = self._flat_calls.get(which)
        if found is None:
            from components.needle.native import NativeFunction

            function = flat_functions(self.kind)[which]
            library = _compiled(self.kind, which)
            found = function if library is None else NativeFunction(function, library)
            self._flat_calls[which] = found
        return found

    def step(self, x: np.ndarray, u: np.ndarray, h_s: float) -> np.ndarray:
        """One RK4 step of ``h_s`` seconds; returns the next state, shape (state_size,)."""
        z = np.concatenate([np.asarray(x, dtype=float), np.asarray(u, dtype=float), [h_s]])
        y = self._flat("step")(np.concatenate([z, self.param_vector]))
        return np.asarray(y, dtype=float).reshape(self.state_size)

    def jacobians(self, x: np.ndarray, u: np.ndarray, h_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of :meth:`step`: ``A = dx_next/dx`` (n, n) and ``B = dx_next/du`` (n, 2)."""
        a = np.asarray(self._f.jac_x(x, u, h_s, self.param_vector))
        b = np.asarray(self._f.jac_u(x, u, h_s, self.param_vector))
        return a, b

    def step_and_jacobians(
        self, x: np.ndarray, u: np.ndarray, h_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`step` and :meth:`jacobians` (``x_next``, ``A``, ``B``) in one call of
        :func:`step_jacobians_function`, through its compiled C when gcc is there
        (:mod:`components.needle.native`): the same values, many times faster."""
        n = self.state_size
        z = np.concatenate([np.asarray(x, dtype=float), np.asarray(u, dtype=float), [h_s]])
        y = np.asarray(self._flat("step_jac")(np.concatenate([z, self.param_vector]))).reshape(-1)
        a = np.ascontiguousarray(y[n : n + n * n].reshape((n, n), order="F"))
        b = np.ascontiguousarray(y[n + n * n :].reshape((n, INPUT_SIZE), order="F"))
        return y[:n].copy(), a, b

    def param_jacobian(self, x: np.ndarray, u: np.ndarray, h_s: float) -> np.ndarray:
        """``dx_next/dp`` of :meth:`step`, shape (n, n_params), columns in ``param_names``."""
        return np.asarray(self._f.jac_p(x, u, h_s, self.param_vector))

    def outputs(self, x: np.ndarray) -> np.ndarray:
        """``[tip pose (7), base pose (7), hinge angle (rad)]``, as the FMU's outputs."""
        z = np.concatenate([np.asarray(x, dtype=float).reshape(-1), self.param_vector])
        return np.asarray(self._flat("outputs")(z), dtype=float).reshape(OUTPUT_SIZE)

    def tip_pose(self, x: np.ndarray) -> np.ndarray:
        """Tip pose ``[p (mm), q_tip (xyzw)]``: the flexure's ``q_t`` at ``p_n``, the kinked
        tip's ``q (x) rot(+x, kink)``, the state itself for unicycle and bicycle."""
        return self.outputs(x)[0:7]

    def base_pose(self, x: np.ndarray) -> np.ndarray:
        """Needle base pose ``[p (mm), q_n (xyzw)]`` (the shaft frame; unicycle/bicycle: tip)."""
        return self.outputs(x)[7:14]

    def hinge_angle(self, x: np.ndarray) -> float:
        """Angle between ``z_n`` and the tip's ``z``, rad (flexure hinge; kinked: the kink)."""
        return float(self.outputs(x)[14])

    def advance(
        self, x: np.ndarray, u: np.ndarray, h_s: float, max_step_s: float = DEFAULT_MAX_STEP_S
    ) -> np.ndarray:
        """Cover ``h_s`` with equal RK4 sub-steps of at most ``max_step_s``, as the FMU does.

        Raises
        ------
        HingeLimitError
            (flexure) a sub-step ended with the hinge angle past ``theta_max_rad``: the step was
            too long for the barrier of eq 4.24; use a smaller ``max_step_s``.
        """
        n = substep_count(h_s, max_step_s)
        for _ in range(n):
            x = self.step(x, u, h_s / n)
            if self.kind == "flexure":
                self._check_hinge(x, h_s / n)
        return x

    def _check_hinge(self, x: np.ndarray, h_sub: float) -> None:
        angle = self.hinge_angle(x)
        limit = self.params["theta_max_rad"]
        if not angle <= limit:
            raise HingeLimitError(
                f"flexure hinge angle {math.degrees(angle):.6g} deg passed theta_max "
                f"{math.degrees(limit):.6g} deg in an RK4 sub-step of {h_sub:.3g} s "
                "(the eq 4.24 barrier changes sign there): use a smaller max_step_s"
            )


def _check_values(kind: str, values: dict[str, float]) -> None:
    if kind != "flexure":
        if not values["radius_mm"] > 0:
            raise ValueError(f"Expected radius_mm > 0, got {values['radius_mm']!r}")
        return
    if not 0.0 <= values["c_p"] <= 1.0:
        raise ValueError(f"Expected c_p in [0, 1], got {values['c_p']!r}")
    if not values["b"] > 0.0:
        raise ValueError(f"Expected b > 0, got {values['b']!r}")
    if not 0.0 < values["theta_max_rad"] < math.pi / 2:
        raise ValueError(f"Expected theta_max_rad in (0, pi/2), got {values['theta_max_rad']!r}")


def simulate(
    model: NeedleModel,
    inputs: Callable[[float], Sequence[float]] | tuple[np.ndarray, np.ndarray] | np.ndarray,
    h_s: float,
    max_step_s: float = DEFAULT_MAX_STEP_S,
    x0: np.ndarray | None = None,
    n_steps: int | None = None,
) -> np.ndarray:
    """Run ``model`` over communication steps of ``h_s``, as the needle FMU does.

    Parameters
    ----------
    model : NeedleModel
    inputs : callable or (insertion_mm, roll_rad) or array (N + 1, 2)
        Either cumulative insertion (mm) and roll (rad) sampled at ``t_k = k h_s``,
        ``k = 0..N`` (each step's rates are the changes over the step divided by ``h_s``, as
        the FMU derives them), or a function ``u_of_t(t_s) -> (v mm/s, omega rad/s)`` evaluated
        at each step's start and held over it (then ``n_steps`` is required).
    h_s : float
        Communication step, s.
    max_step_s : float
        Largest RK4 sub-step, s (see :meth:`NeedleModel.advance`).
    x0 : array, optional
        Initial state (default :meth:`NeedleModel.initial_state`).
    n_steps : int, optional
        Number of steps for a callable ``inputs``.

    Returns
    -------
    numpy.ndarray, shape (N + 1, state_size)
        The state at every ``t_k``, starting with ``x0``.
    """
    x = model.initial_state() if x0 is None else np.asarray(x0, dtype=float)
    if callable(inputs):
        if n_steps is None:
            raise ValueError("Expected n_steps with a callable u_of_t")
        rates = np.array([np.asarray(inputs(k * h_s), dtype=float) for k in range(n_steps)])
    else:
        if isinstance(inputs, tuple):
            cumulative = np.column_stack([np.asarray(a, dtype=float) for a in inputs])
        else:
            cumulative = np.asarray(inputs, dtype=float)
        if cumulative.ndim != 2 or cumulative.shape[1] != 2 or cumulative.shape[0] < 1:
            raise ValueError(
                "Expected cumulative (insertion_mm, roll_rad) as a tuple of two arrays or an "
                f"array of shape (N + 1, 2), got shape {np.shape(inputs)}"
            )
        rates = np.diff(cumulative, axis=0) / h_s
    states = np.empty((len(rates) + 1, model.state_size))
    states[0] = x
    for k, u in enumerate(rates):
        x = model.advance(x, u, h_s, max_step_s)
        states[k + 1] = x
    return states
