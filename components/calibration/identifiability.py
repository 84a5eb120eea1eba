"""Observability of the flexure parameters (seed section 4.5) and the ablation's effect sizes.

Augmented state ``chi = [x (11), pi (6)]`` with ``pi_dot = 0`` (eq 4.36). At every sample ``k``
of a trajectory the local matrix of eq 4.47 is ``O_k = [H; H F; ...; H F^5]``, with ``F`` the
augmented dynamics Jacobian of eq 4.39 and ``H`` the measurement Jacobian of the sensors of
section 4.4 (not eq 4.44's full tip quaternion: the tip sensor is 5DOF)::

    h = [p_n - l_n z_n (base sensor position), q_n (x) R_z(-theta_n) (its orientation),
         z_t (tip sensor axis), p_n + l_t z_t (tip sensor position)]

``O_G`` stacks the ``O_k`` of every sample of every steer (eq 4.48). Rows are whitened by the
sensor noise (sigma_p = 0.1 mm; 0.2 deg, a quaternion's components being half-angles) and
parameter columns scaled by the parameter values (``d / d log pi``), so singular values compare
across units. ``f`` is the derivative of the model's own RK4 step at ``h = 0``, so the
analysis uses exactly the calibrated model. Rank: singular values above
``sigma_max * max(rows, cols) * eps`` (numpy's numerical-rank rule).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache

import casadi as ca
import numpy as np

from components.calibration.flexure import CALIBRATED
from components.calibration.steers import (
    NOISE_STD_DEG,
    NOISE_STD_MM,
    SAMPLE_PERIOD_NS,
    TRUTH_STEP_S,
    SensorOffsets,
    SteerDesign,
)
from components.needle.model import FLEXURE_PARAMS, step_functions

LIE_ORDERS = 6
"""Blocks of eq 4.47: H F^0 .. H F^5."""

STATE_SIZE = 11


@cache
def _jacobian_functions(offsets: SensorOffsets) -> tuple[ca.Function, ca.Function]:
    functions = step_functions("flexure")
    x = ca.SX.sym("x", STATE_SIZE)
    u = ca.SX.sym("u", 2)
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", len(FLEXURE_PARAMS))
    rate = ca.substitute(ca.jacobian(functions.step(x, u, h, p), h), h, ca.SX(0))
    free = [FLEXURE_PARAMS.index(n) for n in CALIBRATED]
    f_x = ca.jacobian(rate, x)
    f_p = ca.mtimes(ca.jacobian(rate, p)[:, free], ca.diag(p[free]))
    dynamics = ca.Function("flexure_F", [x, u, p], [f_x, f_p])

    def z_axis(q: ca.SX) -> ca.SX:
        return ca.vertcat(
            2 * (q[0] * q[2] + q[1] * q[3]),
            2 * (q[1] * q[2] - q[0] * q[3]),
            1 - 2 * (q[0] ** 2 + q[1] ** 2),
        )

    half = -math.radians(offsets.base_roll_deg) / 2
    roll = ca.SX([0.0, 0.0, math.sin(half), math.cos(half)])
    q_n, q_t = x[3:7], x[7:11]
    qa, qb = q_n, roll
    base_quat = ca.vertcat(
        qa[3] * qb[0] + qa[0] * qb[3] + qa[1] * qb[2] - qa[2] * qb[1],
        qa[3] * qb[1] - qa[0] * qb[2] + qa[1] * qb[3] + qa[2] * qb[0],
        qa[3] * qb[2] + qa[0] * qb[1] - qa[1] * qb[0] + qa[2] * qb[3],
        qa[3] * qb[3] - qa[0] * qb[0] - qa[1] * qb[1] - qa[2] * qb[2],
    )
    sigma_rad = math.radians(NOISE_STD_DEG)
    measurement = ca.vertcat(
        (x[0:3] - offsets.base_mm * z_axis(q_n)) / NOISE_STD_MM,
        base_quat * (2.0 / sigma_rad),
        z_axis(q_t) / sigma_rad,
        (x[0:3] + offsets.tip_mm * z_axis(q_t)) / NOISE_STD_MM,
    )
    sensors = ca.Function("flexure_H", [x], [ca.jacobian(measurement, x)])
    return dynamics, sensors


def local_observability(
    states: np.ndarray, inputs: np.ndarray, params: np.ndarray, offsets: SensorOffsets
) -> np.ndarray:
    """The ``O_k`` of eq 4.47 at each sample, shape (K, LIE_ORDERS * 13, 17).

    Parameters
    ----------
    states : (K, 11)
    inputs : (K, 2)
        ``[v mm/s, omega rad/s]`` at the samples.
    params : (9,)
        Model parameters in :data:`FLEXURE_PARAMS` order.
    """
    dynamics, sensors = _jacobian_functions(offsets)
    k = len(states)
    f_x, f_p = dynamics.map(k)(states.T, inputs.T, np.repeat(params[:, None], k, axis=1))
    f_x = np.asarray(f_x).reshape(STATE_SIZE, k, STATE_SIZE).transpose(1, 0, 2)
    f_p = np.asarray(f_p).reshape(STATE_SIZE, k, len(CALIBRATED)).transpose(1, 0, 2)
    h_x = np.asarray(sensors.map(k)(states.T))
    rows = h_x.shape[0]
    h_x = h_x.reshape(rows, k, STATE_SIZE).transpose(1, 0, 2)
    n_aug = STATE_SIZE + len(CALIBRATED)
    f = np.zeros((k, n_aug, n_aug))
    f[:, :STATE_SIZE, :STATE_SIZE] = f_x
    f[:, :STATE_SIZE, STATE_SIZE:] = f_p
    block = np.zeros((k, rows, n_aug))
    block[:, :, :STATE_SIZE] = h_x
    blocks = [block]
    for _ in range(LIE_ORDERS - 1):
        block = np.einsum("kij,kjl->kil", block, f)
        blocks.append(block)
    return np.concatenate(blocks, axis=1)


def design_inputs_at_samples(design: SteerDesign, count: int) -> np.ndarray:
    """The design's ``[v, omega]`` over the 1 ms step that starts at each sample, (K, 2)."""
    every = round(SAMPLE_PERIOD_NS * 1e-9 / TRUTH_STEP_S)
    index = np.minimum(np.arange(count) * every, len(design.insertion_mm) - 2)
    v = (design.insertion_mm[index + 1] - design.insertion_mm[index]) / TRUTH_STEP_S
    w = (design.roll_rad[index + 1] - design.roll_rad[index]) / TRUTH_STEP_S
    return np.stack([v, w], axis=1)


@dataclass(frozen=True)
class ObservabilityReport:
    """Singular values of ``O_G`` and what spans its numerical null space.

    Attributes
    ----------
    singular_values : list of float
        Descending, 17 of them.
    rank : int
    threshold : float
        ``sigma_max * max(rows, cols) * eps``.
    columns : tuple of str
        The augmented state's names (state components, then ``log`` of each parameter).
    null_vectors : list of dict
        For each singular value under the threshold: the right singular vector's components of
        magnitude > 0.05, by column name.
    parameter_singular_values : list of float
        Singular values of the parameter columns after projecting out the state columns (how
        well the parameters are told apart once the state is known).
    """

    singular_values: list[float]
    rank: int
    threshold: float
    columns: tuple[str, ...]
    null_vectors: list[dict[str, float]]
    parameter_singular_values: list[float]


STATE_NAMES = (
    "p_x", "p_y", "p_z", "qn_x", "qn_y", "qn_z", "qn_w", "qt_x", "qt_y", "qt_z", "qt_w",
)  # fmt: skip


def stacked_observability(
    trajectories: Sequence[tuple[np.ndarray, np.ndarray]],
    params: Mapping[str, float],
    offsets: SensorOffsets,
) -> ObservabilityReport:
    """``O_G`` of eq 4.48 over ``(states (K, 11), inputs (K, 2))`` trajectories."""
    p = np.array([float(params[n]) for n in FLEXURE_PARAMS])
    stacked = np.concatenate(
        [local_observability(s, u, p, offsets).reshape(-1, STATE_SIZE + len(CALIBRATED))
         for s, u in trajectories]
    )  # fmt: skip
    _, r = np.linalg.qr(stacked)
    _, sigma, vt = np.linalg.svd(r)
    threshold = float(sigma[0] * max(stacked.shape) * np.finfo(float).eps)
    columns = (*STATE_NAMES, *(f"log {n}" for n in CALIBRATED))
    null = [
        {columns[i]: round(float(c), 4) for i, c in enumerate(v) if abs(c) > 0.05}
        for s, v in zip(sigma, vt, strict=True)
        if s <= threshold
    ]
    r_states, r_params = r[:, :STATE_SIZE], r[:, STATE_SIZE:]
    q_states, _ = np.linalg.qr(r_states)
    projected = r_params - q_states @ (q_states.T @ r_params)
    return ObservabilityReport(
        singular_values=sigma.tolist(),
        rank=int(np.sum(sigma > threshold)),
        threshold=threshold,
        columns=columns,
        null_vectors=null,
        parameter_singular_values=np.linalg.svd(projected, compute_uv=False).tolist(),
    )


def cohens_d(errors: np.ndarray, reference: np.ndarray) -> float:
    """Eq 4.49 as the seed prints it: ``|mu - mu_0| / (sqrt(sigma^2 + sigma_0^2) / 2)``.

    This is sqrt(2) times the textbook pooled-sd form ``|mu - mu_0| / sqrt((s^2 + s_0^2) / 2)``;
    the seed's Table 4.4 position column fits the printed form (with the full model's 1.24 mm
    spread the textbook form would need negative variances), so the printed form is kept.
    Standard deviations are the population ones (ddof = 0).
    """
    a, b = np.asarray(errors, dtype=float), np.asarray(reference, dtype=float)
    spread = math.sqrt(a.var() + b.var()) / 2.0
    return abs(float(a.mean() - b.mean())) / spread
