"""Receding-horizon (model-predictive) control of a bevel-tip needle toward a point target.

The seed's future work (section 5.1) asks for a model-predictive controller that trades the
needle's deflection against local error online, and section 5.3 for one that reduces tissue
damage. :class:`NeedleMPC` is that controller in its simplest useful form: a small nonlinear
program over the needle model's own CasADi RK4 step (:func:`components.needle.model.
step_functions`, called on SX symbols, so the prediction is the twin's model and not a second
copy), solved by IPOPT at every control step and warm-started from the previous solution.

The program, with ``N`` equal intervals of ``h = horizon_s / N`` and controls
``u_k = (v_k, omega_k)``::

    min_{u, kappa}  w_T m(x_N, kappa) + (w_run / N) sum_k m(x_k, kappa)
                    + sum_k [ w_rot omega_k^2 h + w_dw (omega_k - omega_{k-1})^2
                              + w_v (v_k - v_max)^2 h ]
    s.t.            x_{k+1} = step(x_k, u_k, h),  0 <= v_k <= v_max,  |omega_k| <= omega_max,
                    0 <= kappa <= 1 / r_arc

``m(x, kappa)`` is the squared distance from the target to the path the needle would follow
after the horizon: an arc of curvature ``kappa`` in the tip's y-z plane bending toward ``-y_tip``
(every model kind curves that way). With the target at ``e = R_tip^T (target - p_tip)``::

    s = sqrt((kappa e_y + 1)^2 + (kappa e_z)^2)
    m = e_x^2 + ((kappa (e_y^2 + e_z^2) + 2 e_y) / (1 + s))^2

which is exact (the in-plane distance to the circle ``|s - 1| / kappa`` rewritten without the
division, so ``kappa = 0``, the straight line, is regular). ``kappa`` below the needle's own
curvature stands for the lower effective curvature that later rotation buys (duty cycling); the
optimizer picks it. A plain distance of the predicted tip to the target would say little here:
over a 1.5 s horizon at 5 mm/s the tip moves 7.5 mm of a 40-75 mm steer, and the lateral part of
that distance, the only part rotation changes, moves by a fraction of a millimetre. Near the
target the arc is short and ``m`` is the distance of the tip to the target.

Tissue-damage proxies: ``omega^2`` (rotation effort: the shaft turning in tissue) and
``(Delta omega)^2`` (rotation-direction changes, which also wind and unwind the torsional
deadband), with ``omega_{-1}`` the rate applied at the previous control step. The insertion term
keeps the needle moving at ``v_max`` unless stopping pays.

Determinism: IPOPT with MUMPS is deterministic; the warm start is the previous solution shifted
by one interval, so the same sequence of inputs gives the same commands. The solve time (wall
clock) is measured for the metrics only and never feeds back into a command.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from components.controllers.smc import COMMAND_FIELDS, sliding_mode_command
from components.needle.model import (
    KINDS,
    PARAM_NAMES,
    STATE_SIZES,
    NeedleModel,
    step_functions,
)
from components.rotations import (
    POINT_FIELDS,
    POSE_FIELDS,
    POSE_IDENTITY,
    point_in_frame,
    quat_from_rotvec,
    quat_multiply,
)
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

FLEXURE_ARC_RADIUS_MM = 120.0
"""Default terminal-arc radius for the flexure model: with the Table 4.1 parameters its base
curves at r = 119-132 mm (see :mod:`components.needle.model`)."""


@dataclass(frozen=True)
class MPCWeights:
    """Cost weights of :class:`NeedleMPC` (module docstring for the terms).

    Attributes
    ----------
    terminal_miss : float
        ``w_T``, 1/mm^2. With the defaults a 0.3 mm miss costs as much as turning 90 deg in
        0.5 s; ``w_T = 1`` leaves about 0.35 mm, 10 about 0.13 mm (5 reachable targets, r 100).
    running_miss : float
        ``w_run``, 1/mm^2 (averaged over the horizon).
    rotation : float
        ``w_rot``, per (rad/s)^2 s: rotation effort.
    rotation_change : float
        ``w_dw``, per (rad/s)^2: change of the rotation rate between intervals.
    insertion : float
        ``w_v``, per (mm/s)^2 s: insertion below ``v_max``.
    """

    terminal_miss: float = 10.0
    running_miss: float = 1.0
    rotation: float = 0.05
    rotation_change: float = 0.05
    insertion: float = 1.0


@dataclass(frozen=True)
class MPCStep:
    """One solve: the command to apply now and what the solve cost."""

    insertion_speed_mm_per_s: float
    rotation_speed_rad_per_s: float
    solve_ms: float
    iterations: int
    success: bool
    cost: float


def _rotate_inverse(q: ca.SX, v: ca.SX) -> ca.SX:
    """``R(q)^T v`` for a unit scalar-last quaternion ``q``."""
    qv = -q[0:3]
    t = 2 * ca.cross(qv, v)
    return v + q[3] * t + ca.cross(qv, t)


def arc_miss_squared(e: Any, kappa: Any) -> Any:
    """Squared distance from a point ``e`` (tip frame, mm) to the arc of curvature ``kappa``.

    The arc starts at the tip along ``+z_tip`` and bends toward ``-y_tip`` (a circle of radius
    ``1/kappa`` centred at ``-y_tip / kappa``); ``kappa = 0`` is the tip's z axis. Works on
    numbers and on CasADi symbols.

    Parameters
    ----------
    e : array-like, shape (3,)
        The point in the tip frame, mm.
    kappa : float
        Curvature, 1/mm, >= 0.
    """
    s = ((kappa * e[1] + 1) ** 2 + (kappa * e[2]) ** 2) ** 0.5
    in_plane = (kappa * (e[1] ** 2 + e[2] ** 2) + 2 * e[1]) / (1 + s)
    return e[0] ** 2 + in_plane**2


def model_state_from_tip_pose(kind: str, tip2em: np.ndarray, params: Mapping[str, float]):
    """The model state that puts the tip at ``tip2em`` (the frame the model starts in: EM).

    ``unicycle``/``bicycle``: the tip pose itself. ``kinked``: the shaft frame,
    ``q = q_tip (x) rot(+x, -kink)``. ``flexure``: the hinge straight (``q_n = q_t``), since a
    tip sensor cannot see the hinge angle.
    """
    p, q = np.asarray(tip2em[:3], dtype=float), np.asarray(tip2em[3:7], dtype=float)
    q = q / np.linalg.norm(q)
    if kind == "flexure":
        return np.concatenate([p, q, q])
    if kind == "kinked":
        unkink = quat_from_rotvec([-math.radians(params["kink_deg"]), 0.0, 0.0])
        return np.concatenate([p, quat_multiply(q, unkink)])
    return np.concatenate([p, q])


class NeedleMPC:
    """Receding-horizon optimal control over a needle model (module docstring: the program).

    Parameters
    ----------
    model : NeedleModel
        The prediction model; its kind's :func:`step_functions` build the program.
    horizon_s : float
        Prediction horizon, s.
    steps : int
        Number of control intervals over the horizon.
    max_insertion_speed_mm_per_s : float
        ``v_max``, mm/s: insertion speeds lie in ``[0, v_max]``.
    max_rotation_speed_rad_per_s : float
        ``omega_max``, rad/s: rotation rates lie in ``[-omega_max, omega_max]``.
    arc_radius_mm : float
        Radius of the tightest terminal arc, mm (the needle's radius of curvature).
    weights : MPCWeights
    substeps : int
        RK4 steps of the model per control interval.
    max_iterations : int
        IPOPT iteration limit per solve; the last iterate is used if it is reached.
    min_horizon_s : float
        Shortest horizon, s: near the target the horizon shrinks so that the predicted tip ends
        at the target's plane (:meth:`horizon_for`), where the terminal miss is the final error.

    Notes
    -----
    :meth:`solve` keeps the warm start and the last applied rotation rate between calls;
    :meth:`reset` forgets both.
    """

    def __init__(
        self,
        model: NeedleModel,
        horizon_s: float = 1.5,
        steps: int = 10,
        max_insertion_speed_mm_per_s: float = 5.0,
        max_rotation_speed_rad_per_s: float = 2.0 * math.pi,
        arc_radius_mm: float = 100.0,
        weights: MPCWeights | None = None,
        substeps: int = 1,
        max_iterations: int = 50,
        min_horizon_s: float = 0.2,
    ):
        if not (horizon_s > 0 and steps >= 1 and substeps >= 1 and arc_radius_mm > 0):
            raise ValueError(
                "Expected horizon_s > 0, steps >= 1, substeps >= 1 and arc_radius_mm > 0, got "
                f"{horizon_s}, {steps}, {substeps}, {arc_radius_mm}"
            )
        self.model = model
        self.steps = int(steps)
        self.v_max = float(max_insertion_speed_mm_per_s)
        self.w_max = float(max_rotation_speed_rad_per_s)
        self.kappa_max = 1.0 / float(arc_radius_mm)
        self.weights = weights or MPCWeights()
        self.horizon_s = float(horizon_s)
        self.min_horizon_s = min(float(min_horizon_s), self.horizon_s)
        self._solver = self._build(int(substeps), int(max_iterations))
        n_vars = 2 * self.steps + 1
        self._lbx = np.concatenate([np.tile([0.0, -self.w_max], self.steps), [0.0]])
        self._ubx = np.concatenate(
            [np.tile([self.v_max, self.w_max], self.steps), [self.kappa_max]]
        )
        self._n_vars = n_vars
        self.reset()

    def reset(self) -> None:
        """Forget the warm start and the last applied rotation rate."""
        self._guess = np.concatenate([np.tile([self.v_max, 0.0], self.steps), [self.kappa_max]])
        self._lam_x = np.zeros(self._n_vars)
        self.last_rotation_rad_per_s = 0.0

    def _build(self, substeps: int, max_iterations: int) -> ca.Function:
        kind = self.model.kind
        functions = step_functions(kind)
        n, m = STATE_SIZES[kind], len(PARAM_NAMES[kind])
        controls = ca.SX.sym("u", 2, self.steps)
        kappa = ca.SX.sym("kappa")
        x0 = ca.SX.sym("x0", n)
        target = ca.SX.sym("target", 3)
        previous_rate = ca.SX.sym("omega_prev")
        model_params = ca.SX.sym("p", m)
        horizon = ca.SX.sym("horizon_s")
        h = horizon / self.steps
        w = self.weights

        def miss(x: ca.SX) -> ca.SX:
            tip = functions.outputs(x, model_params)
            e = _rotate_inverse(tip[3:7], target - tip[0:3])
            return arc_miss_squared(e, kappa)

        x, rate_before, cost = x0, previous_rate, ca.SX(0)
        for k in range(self.steps):
            u = controls[:, k]
            for _ in range(substeps):
                x = functions.step(x, u, h / substeps, model_params)
            cost += w.running_miss / self.steps * miss(x)
            cost += w.rotation * u[1] ** 2 * h + w.rotation_change * (u[1] - rate_before) ** 2
            cost += w.insertion * (u[0] - self.v_max) ** 2 * h
            rate_before = u[1]
        cost += w.terminal_miss * miss(x)
        nlp = {
            "x": ca.veccat(controls, kappa),
            "p": ca.vertcat(x0, target, previous_rate, model_params, horizon),
            "f": cost,
        }
        options = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.warm_start_init_point": "yes",
            "ipopt.max_iter": max_iterations,
            "ipopt.tol": 1e-4,
            # a warm start is only worth its name if IPOPT does not push it back into the
            # interior: about 6 instead of 14 iterations per solve
            "ipopt.mu_init": 1e-3,
            "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.warm_start_slack_bound_push": 1e-6,
        }
        return ca.nlpsol(f"mpc_{kind}", "ipopt", nlp, options)

    def horizon_for(self, tip2em: np.ndarray, target_em: np.ndarray) -> float:
        """The horizon of one solve, s: ``horizon_s``, shrunk to the time the tip needs at
        ``v_max`` to reach the target's plane (``e_z / v_max``), but not below ``min_horizon_s``."""
        e_z = float(point_in_frame(tip2em, target_em)[2])
        if self.v_max <= 0.0:
            return self.horizon_s
        return float(np.clip(e_z / self.v_max, self.min_horizon_s, self.horizon_s))

    def solve(self, tip2em: np.ndarray, target_em: np.ndarray) -> MPCStep:
        """Solve once from the measured tip pose; return the first interval's command.

        The returned rate becomes ``omega_{-1}`` of the next solve, and the solution, shifted by
        one interval, its warm start. A failed solve (non-finite iterate) falls back to the
        sliding-mode command within the bounds and resets the warm start.

        Parameters
        ----------
        tip2em : ndarray, shape (7,)
            Tip pose in the tracker frame (mm, xyzw).
        target_em : ndarray, shape (3,)
            Target in the tracker frame, mm.
        """
        tip2em = np.asarray(tip2em, dtype=float)
        target_em = np.asarray(target_em, dtype=float)
        x0 = model_state_from_tip_pose(self.model.kind, tip2em, self.model.params)
        horizon = self.horizon_for(tip2em, target_em)
        p = np.concatenate(
            [x0, target_em, [self.last_rotation_rad_per_s], self.model.param_vector, [horizon]]
        )
        start = time.perf_counter()
        solution = self._solver(
            x0=self._guess, p=p, lbx=self._lbx, ubx=self._ubx, lam_x0=self._lam_x
        )
        solve_ms = (time.perf_counter() - start) * 1e3
        stats = self._solver.stats()
        values = np.asarray(solution["x"], dtype=float).reshape(-1)
        iterations = int(stats.get("iter_count", 0))
        if not np.all(np.isfinite(values)):
            v, omega = sliding_mode_command(tip2em, target_em, self.v_max, self.w_max)
            self.reset()
            self.last_rotation_rad_per_s = omega
            return MPCStep(v, omega, solve_ms, iterations, False, math.inf)
        values = np.clip(values, self._lbx, self._ubx)
        self._lam_x = np.asarray(solution["lam_x"], dtype=float).reshape(-1)
        u = values[: 2 * self.steps]
        self._guess = np.concatenate([u[2:], u[-2:], values[-1:]])
        v, omega = float(u[0]), float(u[1])
        self.last_rotation_rad_per_s = omega
        return MPCStep(v, omega, solve_ms, iterations, bool(stats["success"]), float(solution["f"]))


def default_arc_radius_mm(kind: str, params: Mapping[str, float]) -> float:
    """The needle's own radius of curvature: ``radius_mm``, or the flexure's steady radius."""
    if kind == "flexure":
        return FLEXURE_ARC_RADIUS_MM
    return float(params["radius_mm"])


class MPCController(Component):
    """Model-predictive controller toward a point target (seed sections 5.1 and 5.3).

    Each step solves the receding-horizon program of :class:`NeedleMPC` from the measured tip
    pose and applies the first interval's command (insertion speed in ``[0, v_max]``, rotation
    rate in ``[-omega_max, omega_max]``). It stops (zero insertion and rotation) once the target
    is behind the tip (``e_z <= 0`` in the tip frame), as the steer monitor ends a steer. Outside
    ``active_phases`` it commands zero and does not solve (the setpoint generator ignores
    commands there anyway, and the warm start would learn from a needle that does not move).

    Inputs
    ------
    tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Measured (or estimated) tip pose in the tracker frame.
    target : Point (x_mm, y_mm, z_mm)
        Target in the tracker frame, mm.
    enable : Scalar (enable,)
        Below 0.5 the command is zero and nothing is solved (a breath-hold gate's
        ``steer_enable``); unconnected: 1.

    Outputs
    -------
    command : NeedleCommand (insertion_speed_mm_per_s, rotation_speed_rad_per_s)
        Insertion speed (mm/s) and base rotation rate (rad/s), held until the next step.

    Rate
    ----
    40 Hz (period 25 ms, set by the scenario). One solve takes about 5-15 ms on this machine's
    CPU (metrics ``solve_ms_mean``, ``solve_ms_max``).

    Parameters
    ----------
    model : str
        Prediction model kind, one of ``unicycle``, ``bicycle``, ``kinked``, ``flexure``
        (default ``unicycle``).
    model_parameters : dict
        Parameters of that kind (:class:`components.needle.model.NeedleModel`), default
        ``{radius_mm: 100}``; use ``{}`` for the flexure's Table 4.1 defaults.
    arc_radius_mm : float
        Radius of the tightest terminal arc, mm; 0 (default) takes the model's ``radius_mm``
        (flexure: 120 mm).
    horizon_s : float
        Prediction horizon, s (default 1.5).
    steps : int
        Control intervals over the horizon (default 10, so 0.15 s each).
    substeps : int
        RK4 steps per interval (default 1; the flexure's hinge wants more).
    max_insertion_speed_mm_per_s : float
        ``v_max``, mm/s (default 5, the seed's steer speed).
    max_rotation_speed_rad_per_s : float
        ``omega_max``, rad/s (default 2 pi, the SMC's lambda2).
    terminal_miss_weight, running_miss_weight : float
        ``w_T`` (default 10) and ``w_run`` (default 1), 1/mm^2.
    rotation_weight : float
        ``w_rot``, per (rad/s)^2 s (default 0.05).
    rotation_change_weight : float
        ``w_dw``, per (rad/s)^2 (default 0.05).
    insertion_weight : float
        ``w_v``, per (mm/s)^2 s (default 1).
    max_iterations : int
        IPOPT iterations per solve (default 50).
    min_horizon_s : float
        Shortest horizon, s (default 0.2): within ``horizon_s * v_max`` of the target's plane
        the horizon shrinks to end there.
    active_phases : list of str
        Phases in which it controls (empty, the default: every phase).
    """

    INPUTS = (
        PortSpec("tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "measured tip pose, EM frame"),
        PortSpec("target", POINT_FIELDS, "Point", None, "target point, EM frame"),
        PortSpec("enable", ("enable",), "Scalar", (1.0,), "< 0.5: zero command (gated)"),
    )
    OUTPUTS = (
        PortSpec(
            "command", COMMAND_FIELDS, "NeedleCommand", None, "insertion speed and rotation rate"
        ),
    )
    PARAMETERS = (
        ParamSpec("model", "unicycle", "str", "", "prediction model kind", choices=KINDS),
        ParamSpec("model_parameters", {"radius_mm": 100.0}, "dict", "", "model parameters"),
        ParamSpec(
            "arc_radius_mm", 0.0, "float", "mm", "terminal arc radius (0: model's)", minimum=0
        ),
        ParamSpec("horizon_s", 1.5, "float", "s", "prediction horizon", minimum=0.0),
        ParamSpec("steps", 10, "int", "", "control intervals over the horizon", minimum=1),
        ParamSpec("substeps", 1, "int", "", "RK4 steps per interval", minimum=1),
        ParamSpec("max_insertion_speed_mm_per_s", 5.0, "float", "mm/s", "v_max", minimum=0.0),
        ParamSpec(
            "max_rotation_speed_rad_per_s", 2.0 * math.pi, "float", "rad/s", "omega_max", minimum=0
        ),
        ParamSpec("terminal_miss_weight", 10.0, "float", "1/mm^2", "w_T", minimum=0.0),
        ParamSpec("running_miss_weight", 1.0, "float", "1/mm^2", "w_run", minimum=0.0),
        ParamSpec("rotation_weight", 0.05, "float", "s/rad^2", "w_rot", minimum=0.0),
        ParamSpec("rotation_change_weight", 0.05, "float", "s^2/rad^2", "w_dw", minimum=0.0),
        ParamSpec("insertion_weight", 1.0, "float", "s/mm^2", "w_v", minimum=0.0),
        ParamSpec("max_iterations", 50, "int", "", "IPOPT iterations per solve", minimum=1),
        ParamSpec("min_horizon_s", 0.2, "float", "s", "shortest (shrunk) horizon", minimum=0.0),
        ParamSpec("active_phases", [], "names", "", "phases in which it controls"),
    )

    STATIC = ("mpc",)  # the solver, built from the parameters; its warm start is saved apart

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        p = self.params
        model = NeedleModel(p["model"], **_model_kwargs(p["model_parameters"]))
        arc = p["arc_radius_mm"] or default_arc_radius_mm(model.kind, model.params)
        self.mpc = NeedleMPC(
            model,
            horizon_s=p["horizon_s"],
            steps=p["steps"],
            max_insertion_speed_mm_per_s=p["max_insertion_speed_mm_per_s"],
            max_rotation_speed_rad_per_s=p["max_rotation_speed_rad_per_s"],
            arc_radius_mm=arc,
            weights=MPCWeights(
                terminal_miss=p["terminal_miss_weight"],
                running_miss=p["running_miss_weight"],
                rotation=p["rotation_weight"],
                rotation_change=p["rotation_change_weight"],
                insertion=p["insertion_weight"],
            ),
            substeps=p["substeps"],
            max_iterations=p["max_iterations"],
            min_horizon_s=p["min_horizon_s"],
        )
        self._solve_ms: list[float] = []
        self._failures = 0

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = []
        try:
            NeedleModel(params["model"], **_model_kwargs(params["model_parameters"]))
        except (TypeError, ValueError) as exc:
            problems.append(f"model_parameters: {exc}")
        if not params["horizon_s"] > 0.0:
            problems.append(f"horizon_s: expected a number > 0 (s), got {params['horizon_s']!r}")
        return problems

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.mpc.reset()
        self._solve_ms = []
        self._failures = 0
        return {}

    def save_state(self) -> dict[str, Any]:
        """The attributes and the solver's warm start (initial guess, multipliers, last rate)."""
        from twin.core.state import encode

        warm = (self.mpc._guess, self.mpc._lam_x, self.mpc.last_rotation_rad_per_s)
        return {"attributes": super().save_state(), "warm_start": encode(warm, "mpc warm start")}

    def restore_state(self, state: Mapping[str, Any]) -> None:
        from twin.core.state import decode, parts

        attributes, warm = parts(state, ("attributes", "warm_start"), self.name)
        super().restore_state(attributes)
        guess, lam_x, rate = decode(warm, f"{self.name}: mpc warm start")
        guess, lam_x = np.asarray(guess, float), np.asarray(lam_x, float)
        self.mpc.reset()
        if guess.shape == self.mpc._guess.shape and lam_x.shape == self.mpc._lam_x.shape:
            self.mpc._guess, self.mpc._lam_x = guess, lam_x
        # else a warm start for another horizon (a fork with --set controller.steps=...): the
        # solver starts cold, as at the start of a run; the last applied rate still holds
        self.mpc.last_rotation_rad_per_s = float(rate)

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        active = self.params["active_phases"]
        if active and self.ctx.phase not in active:
            return {"command": np.zeros(2)}
        enable = inputs.get("enable")
        if enable is not None and enable[0] < 0.5:
            # gated (the lung is not held): zero command, the warm start kept as it is
            return {"command": np.zeros(2)}
        tip2em = np.asarray(inputs["tip2em"], dtype=float)
        target = np.asarray(inputs["target"], dtype=float)
        if not point_in_frame(tip2em, target)[2] > 0.0:
            self.mpc.last_rotation_rad_per_s = 0.0
            return {"command": np.zeros(2)}
        result = self.mpc.solve(tip2em, target)
        self._solve_ms.append(result.solve_ms)
        self._failures += not result.success
        command = (result.insertion_speed_mm_per_s, result.rotation_speed_rad_per_s)
        return {"command": np.array(command)}

    def metrics(self) -> dict[str, float]:
        if not self._solve_ms:
            return {"solves": 0.0}
        times = np.asarray(self._solve_ms)
        return {
            "solves": float(times.size),
            "solve_ms_mean": float(times.mean()),
            "solve_ms_max": float(times.max()),
            "solve_ms_p95": float(np.percentile(times, 95)),
            "solves_unconverged": float(self._failures),
        }


def _model_kwargs(given: Mapping[str, Any]) -> dict[str, float]:
    out = {}
    for key, value in given.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"expected a number for {key}, got {value!r}")
        out[str(key)] = float(value)
    return out
