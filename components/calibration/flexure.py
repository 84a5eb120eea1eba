"""Calibration of the flexure-tip model parameters from steers (seed sections 4.3-4.4).

The model (:mod:`components.needle.model`, kind ``flexure``) is driven by smoothing splines of
the measured base motion (:func:`components.calibration.steers.model_inputs`) from the state at
rest, and its hinge position and hinge angle are compared with the sensors' at every 40 Hz
sample (eqs 4.27-4.28)::

    e_k = [(p_M - p_S) / sigma_p (3), (theta_M - theta_S) / sigma_theta]

so that ``sum e_k^T e_k`` is eq 4.29 with the weights of eq 4.30 (sigma_p = 0.1 mm,
sigma_theta = 0.2 deg). ``scipy.optimize.least_squares`` (trust-region reflective, the
Levenberg-Marquardt family with bounds) solves for ``log(pi)``, ``pi = [c_p c_n c_b c_t k_x k_y]``
(eq 4.26), starting from the seed's pre-calibration values (Table 4.1); ``b``, ``beta`` and
``theta_max`` stay at the model defaults. The Jacobian is exact: the sensitivities
``S = d x / d pi`` ride along the RK4 steps, ``S_next = jac_x S + jac_p`` (the model's CasADi
``needle_flexure_jac_x`` / ``_jac_p``), one ``mapaccum`` call per steer, JIT-compiled with the C
compiler when one is there.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from components.calibration.steers import (
    P_ROTATION,
    P_SPEED,
    ModelInputs,
    SensorOffsets,
    SteerRecord,
    initial_state,
    model_frames,
    model_inputs,
)
from components.needle.model import FLEXURE_DEFAULTS, FLEXURE_PARAMS, step_functions
from twin.core.errors import TwinError

CALIBRATED = ("c_p", "c_n", "c_b", "c_t", "k_x", "k_y")
"""pi of eq 4.26, in the seed's order."""

PRE_CALIBRATION = {"c_p": 0.50, "c_n": 10.0, "c_b": 10.0, "c_t": 110.0, "k_x": 5.0, "k_y": 3.0}
"""The seed's Table 4.1 pre-calibration values (its "poor initial estimates")."""

GROUND_TRUTH = {name: FLEXURE_DEFAULTS[name] for name in CALIBRATED}
"""Table 4.1 ground truth (the model's defaults)."""

SIGMA_POSITION_MM = 0.1
SIGMA_ANGLE_DEG = 0.2
"""Weights of eq 4.30: the EM tracker's quoted accuracy (section 4.3)."""

STATE_SIZE = 11
N_PARAMS = len(FLEXURE_PARAMS)
THETA_MAX_INDEX = FLEXURE_PARAMS.index("theta_max_rad")
INVALID_RESIDUAL = 1e4
"""Weighted error of every sample for parameters that drive the hinge past theta_max."""


class CalibrationError(TwinError):
    """A calibration cannot run: bad options, unusable steers, or a diverging model."""


@dataclass(frozen=True)
class CalibrationOptions:
    """How to calibrate.

    Attributes
    ----------
    free : tuple of str
        Parameters to fit (default pi of eq 4.26); the others keep ``params``' values.
    start : mapping
        Initial values of the free parameters (default :data:`PRE_CALIBRATION`).
    params : mapping
        Values of every model parameter not fitted (default the model's defaults; an ablation
        sets a removed term's parameter to 0 here).
    p_speed, p_rotation : float
        csaps smoothing parameters of the input splines (seed: 0.5 and 0.88; the default speed
        value is :data:`~components.calibration.steers.P_SPEED`, see docs/calibration.md).
    spacing_unit : {"samples", "seconds"}
        The abscissa the csaps parameters refer to (:mod:`components.calibration.splines`).
    max_substep_s : float
        Largest RK4 sub-step of the model between samples, s.
    max_nfev : int
        Evaluation budget of the least-squares solver.
    jit : bool
        Compile the sensitivity step with the C compiler (falls back to CasADi's VM if that fails).
    """

    free: tuple[str, ...] = CALIBRATED
    start: Mapping[str, float] = field(default_factory=lambda: dict(PRE_CALIBRATION))
    params: Mapping[str, float] = field(default_factory=lambda: dict(FLEXURE_DEFAULTS))
    p_speed: float = P_SPEED
    p_rotation: float = P_ROTATION
    spacing_unit: str = "samples"
    max_substep_s: float = 0.005
    max_nfev: int = 60
    jit: bool = True

    def __post_init__(self) -> None:
        unknown = [n for n in self.free if n not in FLEXURE_PARAMS]
        if unknown or not self.free:
            raise CalibrationError(
                f"Expected free parameters among {FLEXURE_PARAMS}, got {list(self.free)}"
            )
        missing = [n for n in self.free if n not in self.start]
        if missing:
            raise CalibrationError(f"Expected start values for {missing}")
        bad = [n for n in self.free if not self.start[n] > 0.0]
        if bad:
            raise CalibrationError(f"Expected positive start values, got {bad} <= 0")


@dataclass(frozen=True)
class PreparedSteer:
    """One steer ready for the model: initial state, sub-step inputs, measured outputs."""

    name: str
    x0: np.ndarray
    inputs: ModelInputs = field(repr=False)
    substep_s: np.ndarray = field(repr=False)
    substep_u: np.ndarray = field(repr=False)
    sample_index: np.ndarray = field(repr=False)
    hinge_mm: np.ndarray = field(repr=False)
    hinge_angle_rad: np.ndarray = field(repr=False)

    @property
    def sample_count(self) -> int:
        return len(self.hinge_angle_rad)


def prepare_steer(
    record: SteerRecord, offsets: SensorOffsets, options: CalibrationOptions
) -> PreparedSteer:
    """Model-frame samples (eq 4.32), spline inputs and the sub-step grid of one steer."""
    if len(record.times_ns) < 10:
        raise CalibrationError(
            f"steer {record.name}: expected at least 10 samples, got {len(record.times_ns)}"
        )
    frames = model_frames(record, offsets)
    inputs = model_inputs(frames, options.p_speed, options.p_rotation, options.spacing_unit)
    t = frames.times_s
    steps, index, times = [], [0], []
    for k in range(len(t) - 1):
        n = max(1, math.ceil((t[k + 1] - t[k]) / options.max_substep_s * (1.0 - 1e-9)))
        h = (t[k + 1] - t[k]) / n
        steps.extend([h] * n)
        times.extend(t[k] + h * (np.arange(n) + 0.5))
        index.append(index[-1] + n)
    return PreparedSteer(
        record.name,
        initial_state(frames),
        inputs,
        np.array(steps),
        inputs(np.array(times)),
        np.array(index),
        frames.hinge_mm,
        frames.hinge_angle_rad,
    )


@cache
def _sensitivity_step(free_index: tuple[int, ...], jit: bool) -> ca.Function:
    """``(x, S, u, h, p) -> (x_next, S_next)``, ``S = dx/dp[free]`` flattened column-major."""
    functions = step_functions("flexure")
    m = len(free_index)
    x = ca.SX.sym("x", STATE_SIZE)
    s = ca.SX.sym("S", STATE_SIZE * m)
    u = ca.SX.sym("u", 2)
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", N_PARAMS)
    a = functions.jac_x(x, u, h, p)
    dp = functions.jac_p(x, u, h, p)[:, list(free_index)]
    s_next = ca.mtimes(a, ca.reshape(s, STATE_SIZE, m)) + dp
    outputs = [functions.step(x, u, h, p), ca.vec(s_next)]
    name = "flexure_sensitivity_step"
    if jit:
        # The generated C and the shared object go to a private folder, not the working one.
        folder = tempfile.mkdtemp(prefix="needle-calibration-jit-")
        opts = {
            "jit": True,
            "compiler": "shell",
            "jit_name": name,
            "jit_cleanup": False,
            "jit_options": {"flags": ["-O1"], "directory": folder + os.sep, "cleanup": False},
        }
        try:
            return ca.Function(name, [x, s, u, h, p], outputs, opts)
        except RuntimeError:
            pass
        finally:
            # The object is loaded by now; removing its files leaves nothing behind even in
            # pool workers, which exit without running atexit handlers.
            shutil.rmtree(folder, ignore_errors=True)
    return ca.Function(name, [x, s, u, h, p], outputs)


@cache
def _rollout(free_index: tuple[int, ...], jit: bool, n_steps: int) -> ca.Function:
    return _sensitivity_step(free_index, jit).mapaccum("flexure_sensitivity_rollout", n_steps, 2)


@cache
def _angle_and_gradient() -> ca.Function:
    """Hinge angle ``atan2(|z_n x z_t|, z_n . z_t)`` of a state and its gradient."""
    functions = step_functions("flexure")
    x = ca.SX.sym("x", STATE_SIZE)
    angle = functions.outputs(x, ca.SX.zeros(N_PARAMS))[14]
    return ca.Function("flexure_hinge_angle", [x], [angle, ca.jacobian(angle, x)])


def rollout(
    steer: PreparedSteer,
    params: np.ndarray,
    free: Sequence[str],
    jit: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """States at the samples (K, 11) and their sensitivities to the free parameters (K, 11, m).

    Raises
    ------
    CalibrationError
        The hinge angle passed theta_max between samples (the barrier of eq 4.24 would change
        sign): the parameters drive the model out of its valid range.
    """
    free_index = tuple(FLEXURE_PARAMS.index(n) for n in free)
    m = len(free_index)
    n = len(steer.substep_s)
    fn = _rollout(free_index, jit, n)
    p_rep = np.repeat(np.asarray(params, dtype=float)[:, None], n, axis=1)
    xs, ss = fn(
        steer.x0, np.zeros(STATE_SIZE * m), steer.substep_u, steer.substep_s[None, :], p_rep
    )
    xs = np.concatenate([steer.x0[:, None], np.asarray(xs)], axis=1).T
    ss = np.concatenate([np.zeros((STATE_SIZE * m, 1)), np.asarray(ss)], axis=1).T
    z_n = _z_axis(xs[:, 3:7])
    z_t = _z_axis(xs[:, 7:11])
    cos_limit = math.cos(params[THETA_MAX_INDEX])
    if not np.all(np.sum(z_n * z_t, axis=1) > cos_limit) or not np.all(np.isfinite(xs)):
        raise CalibrationError(
            f"steer {steer.name}: the hinge angle reached theta_max "
            f"({math.degrees(params[THETA_MAX_INDEX]):.3g} deg) with parameters "
            f"{dict(zip(FLEXURE_PARAMS, np.round(params, 6).tolist(), strict=True))}"
        )
    index = steer.sample_index
    return xs[index], ss[index].reshape(len(index), m, STATE_SIZE).transpose(0, 2, 1)


def _z_axis(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)], axis=1)


def predict(
    steer: PreparedSteer, params: np.ndarray, free: Sequence[str], jit: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Model hinge position (K, 3), hinge angle (K,) and their sensitivities (K, 3, m), (K, m)."""
    states, sens = rollout(steer, params, free, jit)
    fn = _angle_and_gradient().map(len(states))
    angle, grad = fn(states.T)
    grad = np.nan_to_num(np.asarray(grad).reshape(len(states), STATE_SIZE))
    angle_sens = np.einsum("ki,kim->km", grad, sens)
    return states[:, 0:3], np.asarray(angle).reshape(-1), sens[:, 0:3, :], angle_sens


def weighted_residuals(
    steers: Sequence[PreparedSteer], params: np.ndarray, free: Sequence[str], jit: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs 4.27-4.30: the stacked weighted errors and their Jacobian in the free parameters."""
    sigma_angle = math.radians(SIGMA_ANGLE_DEG)
    blocks, jacobians = [], []
    for steer in steers:
        position, angle, d_position, d_angle = predict(steer, params, free, jit)
        e = np.concatenate(
            [
                (position - steer.hinge_mm) / SIGMA_POSITION_MM,
                ((angle - steer.hinge_angle_rad) / sigma_angle)[:, None],
            ],
            axis=1,
        )
        j = np.concatenate(
            [d_position / SIGMA_POSITION_MM, (d_angle / sigma_angle)[:, None, :]], axis=1
        )
        blocks.append(e.reshape(-1))
        jacobians.append(j.reshape(-1, len(free)))
    return np.concatenate(blocks), np.concatenate(jacobians)


@dataclass(frozen=True)
class CalibrationResult:
    """Calibrated parameters and how the solver got there.

    Attributes
    ----------
    params : dict
        Every model parameter (fitted and fixed).
    free : tuple of str
    start : dict
    cost : float
        ``0.5 sum e^T e`` at the solution (eq 4.29 halved).
    optimality : float
        First-order optimality, ``max |J^T e|`` in ``log(pi)``.
    jacobian_singular_values : list of float
        Of the weighted Jacobian in ``log(pi)`` at the solution (state identification Jacobian).
    rms_position_mm, rms_angle_deg : float
        Root mean square of the unweighted errors at the solution.
    nfev : int
    message : str
    """

    params: dict[str, float]
    free: tuple[str, ...]
    start: dict[str, float]
    cost: float
    optimality: float
    jacobian_singular_values: list[float]
    rms_position_mm: float
    rms_angle_deg: float
    nfev: int
    message: str

    def relative_errors(self, truth: Mapping[str, float]) -> dict[str, float]:
        """``|recovered - truth| / truth`` of each fitted parameter."""
        return {n: abs(self.params[n] - truth[n]) / abs(truth[n]) for n in self.free}


def calibrate(
    records: Sequence[SteerRecord],
    offsets: SensorOffsets,
    options: CalibrationOptions | None = None,
    progress: object = None,
) -> CalibrationResult:
    """Fit the free flexure parameters to steers (the calibration of sections 4.3 and 4.4.1.1).

    Parameters
    ----------
    records : sequence of SteerRecord
        Steers that start at rest with the hinge straight.
    offsets : SensorOffsets
        Sensor offsets (eq 4.32), treated as fixed nuisance parameters.
    options : CalibrationOptions
    progress : callable(str), optional
        Told one line per solver evaluation.
    """
    options = options or CalibrationOptions()
    if not records:
        raise CalibrationError("Expected at least one steer, got none")
    steers = [prepare_steer(r, offsets, options) for r in records]
    free = tuple(options.free)
    base = np.array([float(options.params[n]) for n in FLEXURE_PARAMS])
    free_index = [FLEXURE_PARAMS.index(n) for n in free]
    log_start = np.log([options.start[n] for n in free])
    upper = np.array([0.0 if n == "c_p" else np.inf for n in free])
    cache_: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    last: list[tuple[np.ndarray, np.ndarray]] = []

    def evaluate(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = z.tobytes()
        if key not in cache_:
            params = base.copy()
            params[free_index] = np.exp(z)
            try:
                r, j = weighted_residuals(steers, params, free, options.jit)
                j = j * np.exp(z)[None, :]
                last[:] = [(r, j)]
            except CalibrationError:
                if not last:
                    raise
                # A trial step that drives the hinge into its stop: an error far above any
                # reached makes the solver reject the step and shrink its trust region.
                r = np.full_like(last[0][0], INVALID_RESIDUAL)
                j = last[0][1]
            cache_.clear()
            cache_[key] = (r, j)
            if progress is not None:
                values = ", ".join(f"{n} {v:.5g}" for n, v in zip(free, np.exp(z), strict=True))
                progress(f"cost {0.5 * r @ r:.6g}: {values}")
        return cache_[key]

    solution = least_squares(
        lambda z: evaluate(z)[0],
        log_start,
        jac=lambda z: evaluate(z)[1],
        bounds=(np.full(len(free), -np.inf), upper),
        method="trf",
        x_scale=1.0,
        max_nfev=options.max_nfev,
        xtol=1e-10,
        ftol=1e-12,
        gtol=1e-10,
    )
    params = base.copy()
    params[free_index] = np.exp(solution.x)
    r, j = evaluate(solution.x)
    e = r.reshape(-1, 4)
    return CalibrationResult(
        params=dict(zip(FLEXURE_PARAMS, params.tolist(), strict=True)),
        free=free,
        start={n: float(options.start[n]) for n in free},
        cost=float(0.5 * r @ r),
        optimality=float(np.max(np.abs(j.T @ r))),
        jacobian_singular_values=np.linalg.svd(j, compute_uv=False).tolist(),
        rms_position_mm=float(SIGMA_POSITION_MM * np.sqrt(np.mean(np.sum(e[:, 0:3] ** 2, axis=1)))),
        rms_angle_deg=float(SIGMA_ANGLE_DEG * np.sqrt(np.mean(e[:, 3] ** 2))),
        nfev=int(solution.nfev),
        message=str(solution.message),
    )
