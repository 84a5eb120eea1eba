"""Constant-curvature needle kinematics (seed eqs 4.2-4.6) as one CasADi source.

The state is the tip pose ``x = [px, py, pz, qx, qy, qz, qw]``: position in mm and the tip
frame's orientation as a Hamilton quaternion stored scalar-last (as ``scipy``), both in the frame
the needle starts in. The input is ``u = [v, omega]``: insertion speed in mm/s and shaft rotation
speed in rad/s at the needle base; the parameters are ``p = [r, l]``: radius of curvature in mm
and the bicycle model's wheel distance in mm (ignored by the unicycle).

Eq 4.4 gives the world angular velocity ``omega_n = (v / r) x_n + omega z_n``, i.e. the body
angular velocity ``w_b = [v / r, 0, omega]``, so ``qdot = 0.5 q (x) [w_b, 0]``. Rotating about
``+x_n`` turns ``z_n`` toward ``x_n x z_n = -y_n``: **the needle curves toward the tip frame's
-y axis**. The unicycle moves along ``pdot = v z_n`` (eq 4.2), the bicycle along
``pdot = v z_n + l (omega_n x z_n) = v z_n - l (v / r) y_n`` (eq 4.5).

One fixed-step RK4 step, written in SX so it can be code-generated (``ca.integrator`` cannot),
with the quaternion renormalized at the end of the step. The FMU in ``fmus/needle`` runs the C
that ``tools/gen_needle_c.py`` generates from :func:`step_functions`; :class:`NeedleModel`
evaluates the same functions in Python.
"""

from __future__ import annotations

import math
from functools import cache

import casadi as ca
import numpy as np

KINDS = ("unicycle", "bicycle")
"""Model kinds; the FMU's ``model`` parameter is the index in this tuple."""

STATE_SIZE = 7
INPUT_SIZE = 2
PARAM_SIZE = 2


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


def _derivative(kind: str, x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
    v, omega = u[0], u[1]
    r, length = p[0], p[1]
    q = x[3:7]
    w_body = ca.vertcat(v / r, 0, omega)
    qdot = 0.5 * _quat_mul(q, ca.vertcat(w_body, 0))
    z_n = _rotate(q, ca.SX([0, 0, 1]))
    pdot = v * z_n
    if kind == "bicycle":
        omega_n = _rotate(q, w_body)
        pdot = pdot + length * ca.cross(omega_n, z_n)
    return ca.vertcat(pdot, qdot)


@cache
def step_functions(kind: str) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The RK4 step of one model and its Jacobians, as CasADi functions.

    Parameters
    ----------
    kind : {"unicycle", "bicycle"}

    Returns
    -------
    step : casadi.Function
        ``needle_<kind>_step(x[7], u[2], h, p[2]) -> x_next[7]``; ``h`` in s, see module doc.
    jac_x : casadi.Function
        ``needle_<kind>_jac_x(x, u, h, p) -> d x_next / d x``, shape (7, 7).
    jac_u : casadi.Function
        ``needle_<kind>_jac_u(x, u, h, p) -> d x_next / d u``, shape (7, 2).
    """
    if kind not in KINDS:
        raise ValueError(f"Expected a needle model kind in {KINDS}, got {kind!r}")
    x = ca.SX.sym("x", STATE_SIZE)
    u = ca.SX.sym("u", INPUT_SIZE)
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", PARAM_SIZE)
    k1 = _derivative(kind, x, u, p)
    k2 = _derivative(kind, x + h / 2 * k1, u, p)
    k3 = _derivative(kind, x + h / 2 * k2, u, p)
    k4 = _derivative(kind, x + h * k3, u, p)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    q_next = x_next[3:7] / ca.norm_2(x_next[3:7])
    x_next = ca.vertcat(x_next[0:3], q_next)
    names = (["x", "u", "h", "p"], ["x_next"])
    step = ca.Function(f"needle_{kind}_step", [x, u, h, p], [x_next], *names)
    jac_x = ca.Function(
        f"needle_{kind}_jac_x", [x, u, h, p], [ca.jacobian(x_next, x)], names[0], ["A"]
    )
    jac_u = ca.Function(
        f"needle_{kind}_jac_u", [x, u, h, p], [ca.jacobian(x_next, u)], names[0], ["B"]
    )
    return step, jac_x, jac_u


def substep_count(h_s: float, max_step_s: float) -> int:
    """Number of equal RK4 sub-steps of at most ``max_step_s`` that cover ``h_s``.

    The FMU uses the same rule (``fmus/needle/sources/fmu_needle.c``); the relative slack of
    1e-9 keeps ``h = 4 ms, max = 1 ms`` at 4 sub-steps despite rounding.
    """
    return max(1, math.ceil(h_s / max_step_s * (1.0 - 1e-9)))


class NeedleModel:
    """Unicycle or bicycle needle kinematics with quaternion state.

    Parameters
    ----------
    kind : {"unicycle", "bicycle"}
    radius_mm : float
        Radius of curvature r, mm (> 0).
    length_mm : float
        Bicycle wheel distance l, mm; unused by the unicycle.

    Notes
    -----
    State ``x`` shape (7,): ``[px, py, pz]`` mm and ``[qx, qy, qz, qw]`` (tip2world, Hamilton,
    scalar-last). Input ``u`` shape (2,): ``[v mm/s, omega rad/s]``. The needle curves toward the
    tip frame's -y axis.
    """

    def __init__(self, kind: str, radius_mm: float, length_mm: float = 0.0):
        if radius_mm <= 0:
            raise ValueError(f"Expected radius_mm > 0, got {radius_mm!r}")
        self.kind = kind
        self.radius_mm = float(radius_mm)
        self.length_mm = float(length_mm)
        self._step, self._jac_x, self._jac_u = step_functions(kind)
        self._p = np.array([self.radius_mm, self.length_mm])

    def step(self, x: np.ndarray, u: np.ndarray, h_s: float) -> np.ndarray:
        """One RK4 step of ``h_s`` seconds; returns the next state, shape (7,)."""
        return np.asarray(self._step(x, u, h_s, self._p)).reshape(STATE_SIZE)

    def jacobians(self, x: np.ndarray, u: np.ndarray, h_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of :meth:`step`: ``A = dx_next/dx`` (7, 7) and ``B = dx_next/du`` (7, 2)."""
        a = np.asarray(self._jac_x(x, u, h_s, self._p))
        b = np.asarray(self._jac_u(x, u, h_s, self._p))
        return a, b

    def advance(self, x: np.ndarray, u: np.ndarray, h_s: float, max_step_s: float) -> np.ndarray:
        """Cover ``h_s`` with equal RK4 sub-steps of at most ``max_step_s``, as the FMU does."""
        n = substep_count(h_s, max_step_s)
        for _ in range(n):
            x = self.step(x, u, h_s / n)
        return x
