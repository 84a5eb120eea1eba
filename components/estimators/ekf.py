"""Tip-pose EKF of seed appendix B, made correct for 6DOF, 5DOF and 3DOF sensing.

State ``x = [p (3, mm), q (4, xyzw), r (rad)]``: the unicycle tip pose and the deadband's
hysteresis state ``r = tip roll - base roll`` (:mod:`components.estimators.deadband`). The
quaternion is estimated multiplicatively (an error-state EKF): the covariance lives on the
7-vector ``dx = [dp, dtheta, dr]`` with the true orientation ``q = q_hat (x) exp(dtheta)``
(``dtheta`` a rotation vector in the TIP frame, so ``dtheta_z`` is the roll error). The appendix's
additive update of a 4-vector quaternion (B.8-B.10) leaves the unit sphere and has a singular
4x4 covariance; the error state has neither problem.

Prediction over one filter period ``h``: the commanded increments ``ds`` (insertion, mm) and
``db`` (base roll, rad) since the last step, the base increment mapped through the deadband
(``r <- clamp(r - db)``, tip increment ``dt = r_new - r + db``), then one RK4 step of the
unicycle (``components.needle.model``, CasADi) with ``u = [ds/h, dt/h]``. Its Jacobians
``A = dx_next/dx``, ``B = dx_next/du`` come from CasADi; the error-state Jacobian is
``F_pp = A_pp``, ``F_pt = A_pq Xi(q)``, ``F_tp = G(q') A_qp``, ``F_tt = G(q') A_qq Xi(q)``, and the
hysteresis column ``dx_next/dr = B[:, 1] (dr_new/dr - 1) / h``, ``F_rr = dr_new/dr``, with
``Xi(q) = 0.5 M(q)`` and ``G(q') = 2 M(q')^T`` the maps between the tangent space and the
quaternion (``M(q) v = q (x) [v, 0]``).

Measurements (residuals in the tangent space, never a difference of quaternions):

``6dof``  ``[p_m - p, log(q_hat^-1 (x) q_m)]``: 6 residuals; the log is taken of the canonical
          (``w >= 0``) relative quaternion, so ``q_m`` and ``-q_m`` give the same update.
``5dof``  ``p_m - p`` and the 2 components, in the predicted tip frame's x and y, of the
          rotation vector taking the predicted axis ``z_hat`` onto the measured axis
          ``m = z(q_m)``: 5 residuals, ``H`` picks ``dtheta_x, dtheta_y``. Only the axis of
          ``q_m`` is used (rounded to a 2^-26 grid, as the tracker does), so the arbitrary roll a
          5DOF sensor reports never enters. Appendix B's ``[p z y]`` would use the y axis, which a
          5DOF sensor does not have.
``3dof``  ``p_m - p``: 3 residuals (seed Fig 3.6).

Noise (appendix B, stated per filter step, diagonal): process 0.001 mm per position component and
0.001 deg per rotation component; measurement 0.1 mm and 0.2 deg per component. The hysteresis
state has its own process noise (``hysteresis_process_std_deg``), the appendix has none.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.estimators.deadband import ROLL_OFFSET, DeadbandModel, deadband_parameters
from components.needle.model import NeedleModel
from components.rotations import (
    POSE_FIELDS,
    POSE_IDENTITY,
    join_pose,
    quat_about_z,
    quat_conjugate,
    quat_from_rotvec,
    quat_from_z_axis,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
    quat_to_rotvec,
    quat_z_axis,
    split_pose,
)
from components.tracking.aurora import SENSOR_DOF, STATUS_FIELDS
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

UNCERTAINTY_FIELDS: tuple[str, ...] = (
    "position_std_mm",
    "tilt_std_deg",
    "roll_std_deg",
    "hysteresis_deg",
    "hysteresis_std_deg",
)
"""Fields of an ``EstimateUncertainty`` port: 1-sigma values of the estimate (position: the RMS
over the three axes; tilt: the RMS of the two axis-tilt components) and the hysteresis state."""

AXIS_GRID = 2.0**-26
"""Grid the measured 5DOF axis is rounded to (as the tracker's), so a roll of the measured
quaternion about its own axis changes nothing bit for bit."""

SCALAR = ("insertion_mm",)


def tangent_map(q: np.ndarray) -> np.ndarray:
    """``M(q)`` (4, 3): ``q (x) [v, 0] = M(q) v``; ``M^T M = I`` for a unit ``q``."""
    x, y, z, w = np.asarray(q, dtype=float).tolist()  # Python floats: numpy scalars are slow
    return np.array(
        [
            [w, -z, y],
            [z, w, -x],
            [-y, x, w],
            [-x, -y, -z],
        ]
    )


def error_state_jacobian(a: np.ndarray, q: np.ndarray, q_next: np.ndarray) -> np.ndarray:
    """The (6, 6) error-state Jacobian of ``[p, q] -> [p', q']`` from the full one ``a`` (7, 7)."""
    xi = 0.5 * tangent_map(q)
    g = 2.0 * tangent_map(q_next).T
    f = np.empty((6, 6))
    f[0:3, 0:3] = a[0:3, 0:3]
    f[0:3, 3:6] = a[0:3, 3:7] @ xi
    f[3:6, 0:3] = g @ a[3:7, 0:3]
    f[3:6, 3:6] = g @ a[3:7, 3:7] @ xi
    return f


def axis_residual(q_hat: np.ndarray, measured_axis: np.ndarray) -> np.ndarray:
    """The 5DOF residual (2,): the rotation taking the predicted axis onto the measured one, as
    its x and y components in the predicted tip frame (rad)."""
    z_hat = quat_z_axis(q_hat)
    cross = np.cross(z_hat, measured_axis)
    sin_angle = float(np.linalg.norm(cross))
    angle = math.atan2(sin_angle, float(z_hat @ measured_axis))
    world = cross * (angle / sin_angle) if sin_angle > 0.0 else np.zeros(3)
    body = quat_to_matrix(q_hat).T @ world
    return body[0:2]


def measured_axis(q_measured: np.ndarray) -> np.ndarray:
    """The z axis of a measured quaternion, rounded to :data:`AXIS_GRID` and normalized."""
    axis = np.round(quat_z_axis(quat_normalize(q_measured)) / AXIS_GRID) * AXIS_GRID
    return axis / np.linalg.norm(axis)


class TipEKF(Component):
    """Error-state EKF of the tip pose and the deadband's hysteresis state (appendix B).

    See the module docstring for the model, the Jacobians and the measurement forms. A pure
    function of its inputs and its own state (no truth). The filter initializes at the first
    visible measurement: position measured; orientation the measured one (6dof), or the minimal
    rotation onto the measured axis (5dof; ``initial_axis`` for 3dof) turned about its axis by
    the prior tip roll ``base roll + r0 + roll_offset``, ``r0`` from ``initial_hysteresis``. The
    roll prior's covariance is correlated with the hysteresis state's (a wrong ``r0`` is a wrong
    roll). Before
    that it outputs the prior at the origin. A sample with ``status.visible == 0`` is skipped
    (prediction only).

    Inputs
    ------
    measured_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Tracker measurement, EM frame (5dof: only its axis is used; 3dof: only its position).
    status : TrackerStatus (rms_mm, visible, dof)
        Visibility flag (0: skip the update) and the sensor's DOF (must be >= the mode's).
    insertion_mm : Scalar (insertion_mm,)
        Commanded cumulative insertion (setpoint generator), mm.
    base_roll_rad : Scalar (roll_rad,)
        Commanded cumulative base roll (setpoint generator), rad.
    steer_enable : Scalar (enable,)
        Optional (1 when unconnected): below 0.5 the needle is not steered and moves with what
        the process model does not describe (breathing tissue between breath holds,
        ``BreathHoldGate.steer_enable``); the prediction then uses the ``free_*`` noise.

    Outputs
    -------
    estimated_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The estimate after this step's update, EM frame, ``qw >= 0``.
    uncertainty : EstimateUncertainty (position_std_mm, tilt_std_deg, roll_std_deg,
        hysteresis_deg, hysteresis_std_deg)
        1-sigma of the estimate and the hysteresis state (see :data:`UNCERTAINTY_FIELDS`).

    Rate
    ----
    40 Hz (25 ms, set by the scenario), the tracker's rate; the prediction uses the period.

    Parameters
    ----------
    sensor : str
        ``6dof``, ``5dof`` (default) or ``3dof``: which measurement form to use.
    radius_mm : float
        The unicycle's radius of curvature, mm (default 100).
    deadband, deadband_deg, left_deg, right_deg, initial_hysteresis, initial_hysteresis_deg
        The deadband model (:func:`components.estimators.deadband.deadband_parameters`):
        ``none`` / ``static`` (2C, deg, default 30) / ``asymmetric`` (C_l, C_r, deg, defaults
        217, 29); start ``right_edge`` (default), ``centre``, ``left_edge``, or ``measured``:
        the state ``initial_hysteresis_deg`` (the bench's torsion calibration).
    roll_offset_deg : float
        Registration of the roll for the prior: tip roll (EM frame) = base roll + r + offset,
        deg (default 0; the twin's scenarios read it from the bench's torsion calibration,
        ``calibration/torsion-stick-slip.json``: 57.35, against the truth's 57.30; see
        ``deadband.ROLL_OFFSET`` and docs/calibration-bench.md).
    process_std_mm, process_std_deg : float
        Process noise per step and component, mm and deg (defaults 0.001, 0.001: appendix B).
    hysteresis_process_std_deg : float
        Process noise of the hysteresis state per step, deg (default 0.5).
    free_process_std_mm, free_process_std_deg, free_hysteresis_process_std_deg : float
        Process noise per step while ``steer_enable < 0.5``, mm and deg (defaults 0: the same
        as while steering; each term is the larger of the two).
    free_consider_roll : bool
        While ``steer_enable < 0.5``, update as a Schmidt (consider) filter with the roll and the
        hysteresis state as consider states: their gain rows are zero, so a measurement moves
        only position and tilt, and the covariance is updated for that gain (Joseph form, exact
        for any gain). Breathing tissue moves and turns the tip in ways the process model does
        not describe; through the position-roll and tilt-roll correlations built while
        inserting, the full update would read that motion as roll (in the in vivo scenario up to
        60 deg of roll error after two breaths). Default false.
    measurement_std_mm, measurement_std_deg : float
        Measurement noise per component, mm and deg (defaults 0.1, 0.2: appendix B).
    use_reported_rms : bool
        Take the position noise from ``status.rms_mm`` instead (default false).
    initial_axis : list of 3 floats
        The tip axis before any axis measurement (3dof), EM frame (default [0, 0, 1]).
    initial_tilt_std_deg : float
        Prior std of the axis tilt for 3dof, deg (default 2).
    initial_hysteresis_std_deg : float
        Prior std of the hysteresis state (and with it of the roll), deg (default 5).
    initial_roll_std_deg : float
        Prior std of the roll beyond the hysteresis state's, deg (default 1).
    """

    INPUTS = (
        PortSpec("measured_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "tracker pose, EM frame"),
        PortSpec("status", STATUS_FIELDS, "TrackerStatus", (0.0, 1.0, 6.0), "tracker status"),
        PortSpec("insertion_mm", SCALAR, "Scalar", None, "commanded insertion, mm"),
        PortSpec("base_roll_rad", ("roll_rad",), "Scalar", None, "commanded base roll, rad"),
        PortSpec("steer_enable", ("enable",), "Scalar", (1.0,), "below 0.5: free motion (gating)"),
    )
    OUTPUTS = (
        PortSpec(
            "estimated_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "estimated tip pose, EM frame"
        ),
        PortSpec(
            "uncertainty",
            UNCERTAINTY_FIELDS,
            "EstimateUncertainty",
            None,
            "1-sigma of the estimate, hysteresis state",
        ),
    )
    PARAMETERS = (
        ParamSpec("sensor", "5dof", "str", "", "measurement form", choices=tuple(SENSOR_DOF)),
        ParamSpec("radius_mm", 100.0, "float", "mm", "unicycle radius of curvature", minimum=0.0),
        *deadband_parameters(),
        ROLL_OFFSET,
        ParamSpec("process_std_mm", 0.001, "float", "mm", "process noise per step", minimum=0.0),
        ParamSpec("process_std_deg", 0.001, "float", "deg", "process noise per step", minimum=0.0),
        ParamSpec(
            "hysteresis_process_std_deg",
            0.5,
            "float",
            "deg",
            "process noise of the hysteresis state per step",
            minimum=0.0,
        ),
        ParamSpec(
            "free_process_std_mm",
            0.0,
            "float",
            "mm",
            "process noise per step while steer_enable < 0.5 (0: as steering)",
            minimum=0.0,
        ),
        ParamSpec(
            "free_process_std_deg",
            0.0,
            "float",
            "deg",
            "rotation process noise per step while steer_enable < 0.5 (0: as steering)",
            minimum=0.0,
        ),
        ParamSpec(
            "free_hysteresis_process_std_deg",
            0.0,
            "float",
            "deg",
            "hysteresis process noise per step while steer_enable < 0.5 (0: as steering)",
            minimum=0.0,
        ),
        ParamSpec(
            "free_consider_roll",
            False,
            "bool",
            "",
            "while steer_enable < 0.5 measurements do not move roll and hysteresis",
        ),
        ParamSpec("measurement_std_mm", 0.1, "float", "mm", "position noise", minimum=0.0),
        ParamSpec("measurement_std_deg", 0.2, "float", "deg", "angle noise", minimum=0.0),
        ParamSpec("use_reported_rms", False, "bool", "", "position noise from status.rms_mm"),
        ParamSpec("initial_axis", [0.0, 0.0, 1.0], "list", "", "prior tip axis (3dof)", size=3),
        ParamSpec("initial_tilt_std_deg", 2.0, "float", "deg", "prior tilt std (3dof)", minimum=0),
        ParamSpec(
            "initial_hysteresis_std_deg", 5.0, "float", "deg", "prior hysteresis std", minimum=0
        ),
        ParamSpec("initial_roll_std_deg", 1.0, "float", "deg", "extra prior roll std", minimum=0),
    )

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = []
        if not params["radius_mm"] > 0.0:
            problems.append(f"radius_mm: expected a number > 0, got {params['radius_mm']!r}")
        if not np.linalg.norm(params["initial_axis"]) > 0.0:
            axis = params["initial_axis"]
            problems.append(f"initial_axis: expected a non-zero vector, got {axis}")
        if params["measurement_std_mm"] == 0.0 and not params["use_reported_rms"]:
            problems.append("measurement_std_mm: expected a number > 0, got 0.0")
        if params["sensor"] != "3dof" and params["measurement_std_deg"] == 0.0:
            problems.append("measurement_std_deg: expected a number > 0, got 0.0")
        return problems

    STATIC = ("sensor", "h_s", "model", "deadband", "q_process", "q_free")
    # built from the parameters: not saved in checkpoints (twin.state)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        p = self.params
        self.sensor: str = p["sensor"]
        self.h_s = period_ns / 1e9
        self.model = NeedleModel("unicycle", radius_mm=p["radius_mm"])
        self.deadband = DeadbandModel.from_params(p)
        self.q_process = np.diag(
            [p["process_std_mm"] ** 2] * 3
            + [math.radians(p["process_std_deg"]) ** 2] * 3
            + [math.radians(p["hysteresis_process_std_deg"]) ** 2]
        )
        # Outside the steer windows (gating): the tip moves with the tissue, which the process
        # model does not describe; each diagonal term is the larger of the two.
        self.q_free = np.maximum(
            self.q_process,
            np.diag(
                [p["free_process_std_mm"] ** 2] * 3
                + [math.radians(p["free_process_std_deg"]) ** 2] * 3
                + [math.radians(p["free_hysteresis_process_std_deg"]) ** 2]
            ),
        )
        self._reset()

    def _reset(self) -> None:
        self.initialized = False
        self.position = np.zeros(3)
        self.quat = np.array([0.0, 0.0, 0.0, 1.0])
        self.hysteresis_rad = self.deadband.initial_state(
            self.params["initial_hysteresis"], self.params["initial_hysteresis_deg"]
        )
        self.cov = np.eye(7)
        self.last_insertion_mm: float | None = None
        self.last_base_roll_rad = 0.0

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset()
        return {}

    def state(self) -> np.ndarray:
        """``[p (3), q (4), r]``, the filter's mean."""
        return np.concatenate([self.position, self.quat, [self.hysteresis_rad]])

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        insertion = float(np.asarray(inputs["insertion_mm"]).reshape(-1)[0])
        base_roll = float(np.asarray(inputs["base_roll_rad"]).reshape(-1)[0])
        status = np.asarray(inputs["status"], dtype=float)
        enable = inputs.get("steer_enable")
        free = enable is not None and float(np.asarray(enable).reshape(-1)[0]) < 0.5
        if self.last_insertion_mm is None:
            self.last_insertion_mm, self.last_base_roll_rad = insertion, base_roll
        if self.initialized:
            self.predict(
                insertion - self.last_insertion_mm, base_roll - self.last_base_roll_rad, free
            )
        self.last_insertion_mm, self.last_base_roll_rad = insertion, base_roll
        if status[1] != 0.0:
            if status[2] < SENSOR_DOF[self.sensor]:
                self.ctx.abort(
                    f"{self.name}: sensor {self.sensor} expects a tracker of at least "
                    f"{SENSOR_DOF[self.sensor]} DOF, got status.dof {status[2]:g}"
                )
                return {}
            position, quat = split_pose(np.asarray(inputs["measured_tip2em"], dtype=float))
            std_mm = status[0] if self.params["use_reported_rms"] else None
            if self.initialized:
                self.update(
                    position, quat, std_mm, consider=free and self.params["free_consider_roll"]
                )
            else:
                self._start(position, quat, base_roll, std_mm)
        return self._outputs()

    def _position_std(self, reported_mm: float | None) -> float:
        if reported_mm is not None and reported_mm > 0.0:
            return float(reported_mm)
        return self.params["measurement_std_mm"]

    def _start(
        self, position: np.ndarray, quat: np.ndarray, base_roll: float, std_mm: float | None
    ) -> None:
        p = self.params
        angle_var = math.radians(p["measurement_std_deg"]) ** 2
        hyst_var = math.radians(p["initial_hysteresis_std_deg"]) ** 2
        if self.deadband.lower_rad == self.deadband.upper_rad:
            hyst_var = 0.0
        if self.sensor == "6dof":
            q0 = quat_normalize(quat)
            tilt_var = roll_var = angle_var
            roll_hyst_cov = 0.0
        else:
            if self.sensor == "5dof":
                axis, tilt_var = measured_axis(quat), angle_var
            else:
                axis = np.asarray(p["initial_axis"], dtype=float)
                tilt_var = math.radians(p["initial_tilt_std_deg"]) ** 2
            tip_roll = base_roll + self.hysteresis_rad + math.radians(p["roll_offset_deg"])
            q0 = quat_multiply(quat_from_z_axis(axis), quat_about_z(tip_roll))
            # The prior roll is base + r0: an error in r0 is the same error in the roll.
            roll_var = hyst_var + math.radians(p["initial_roll_std_deg"]) ** 2
            roll_hyst_cov = hyst_var
        cov = np.diag(
            [self._position_std(std_mm) ** 2] * 3 + [tilt_var, tilt_var, roll_var, hyst_var]
        )
        cov[5, 6] = cov[6, 5] = roll_hyst_cov
        self.position = np.asarray(position, dtype=float).copy()
        self.quat = q0
        self.cov = cov
        self.initialized = True

    def transition(
        self, state: np.ndarray, insertion_increment_mm: float, base_increment_rad: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The model over one period: next mean ``[p, q, r]`` (8,) and error-state ``F`` (7, 7).

        ``F`` maps ``[dp, dtheta, dr]`` before to after, with the CasADi Jacobians of the
        unicycle step (module docstring); ``r`` enters through the tip increment.
        """
        h = self.h_s
        x, r = state[0:7], float(state[7])
        r_new, tip_increment, slope = self.deadband.step(r, base_increment_rad)
        u = np.array([insertion_increment_mm / h, tip_increment / h])
        x_next, a, b = self.model.step_and_jacobians(x, u, h)
        q_next = quat_normalize(x_next[3:7])
        f = np.zeros((7, 7))
        f[0:6, 0:6] = error_state_jacobian(a, x[3:7], q_next)
        d_next_dr = b[:, 1] * (slope - 1.0) / h
        f[0:3, 6] = d_next_dr[0:3]
        f[3:6, 6] = 2.0 * tangent_map(q_next).T @ d_next_dr[3:7]
        f[6, 6] = slope
        return np.concatenate([x_next[0:3], q_next, [r_new]]), f

    def predict(
        self, insertion_increment_mm: float, base_increment_rad: float, free: bool = False
    ) -> None:
        """Propagate mean and covariance over one period by the commanded increments (``free``:
        outside a steer window, with the ``free_*`` process noise)."""
        mean, f = self.transition(self.state(), insertion_increment_mm, base_increment_rad)
        q = (self.q_free if free else self.q_process).copy()
        if self.deadband.lower_rad == self.deadband.upper_rad:
            q[6, 6] = 0.0
        self.cov = f @ self.cov @ f.T + q
        self.position, self.quat, self.hysteresis_rad = mean[0:3], mean[3:7], float(mean[7])

    def residual(
        self, position: np.ndarray, quat: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residual ``y``, Jacobian ``H`` (m, 7) and the angle rows' mask for this sensor."""
        dp = np.asarray(position, dtype=float) - self.position
        if self.sensor == "6dof":
            relative = quat_multiply(quat_conjugate(self.quat), quat_normalize(quat))
            y = np.concatenate([dp, quat_to_rotvec(relative)])
            h = np.zeros((6, 7))
            h[0:6, 0:6] = np.eye(6)
        elif self.sensor == "5dof":
            y = np.concatenate([dp, axis_residual(self.quat, measured_axis(quat))])
            h = np.zeros((5, 7))
            h[0:3, 0:3] = np.eye(3)
            h[3, 3] = h[4, 4] = 1.0
        else:
            y = dp
            h = np.zeros((3, 7))
            h[0:3, 0:3] = np.eye(3)
        angle_rows = np.arange(len(y)) >= 3
        return y, h, angle_rows

    def update(
        self,
        position: np.ndarray,
        quat: np.ndarray,
        std_mm: float | None = None,
        consider: bool = False,
    ) -> None:
        """Fuse one measurement (Joseph form), then move the error into the mean (``consider``:
        roll and hysteresis are consider states, their gain rows zero)."""
        y, h, angle_rows = self.residual(position, quat)
        std = np.where(
            angle_rows, math.radians(self.params["measurement_std_deg"]), self._position_std(std_mm)
        )
        r = np.diag(std**2)
        s = h @ self.cov @ h.T + r
        gain = np.linalg.solve(s, h @ self.cov).T
        if consider:
            gain[5:7, :] = 0.0
        dx = gain @ y
        i_kh = np.eye(7) - gain @ h
        self.cov = i_kh @ self.cov @ i_kh.T + gain @ r @ gain.T
        self.position = self.position + dx[0:3]
        self.quat = quat_normalize(quat_multiply(self.quat, quat_from_rotvec(dx[3:6])))
        self.hysteresis_rad = self.deadband.clamp(self.hysteresis_rad + dx[6])

    def _outputs(self) -> dict[str, Any]:
        quat = self.quat if self.quat[3] >= 0.0 else -self.quat
        cov = self.cov
        uncertainty = [
            math.sqrt(max(np.trace(cov[0:3, 0:3]) / 3.0, 0.0)),
            math.degrees(math.sqrt(max((cov[3, 3] + cov[4, 4]) / 2.0, 0.0))),
            math.degrees(math.sqrt(max(cov[5, 5], 0.0))),
            math.degrees(self.hysteresis_rad),
            math.degrees(math.sqrt(max(cov[6, 6], 0.0))),
        ]
        return {"estimated_tip2em": join_pose(self.position, quat), "uncertainty": uncertainty}
