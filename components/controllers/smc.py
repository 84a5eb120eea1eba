"""Continuous sliding-mode control of a bevel-tip steerable needle (Rucker et al. 2013)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from components.rotations import POINT_FIELDS, POSE_FIELDS, POSE_IDENTITY, point_in_frame
from twin.core.component import Component, ParamSpec, PortSpec

COMMAND_FIELDS: tuple[str, ...] = ("insertion_speed_mm_per_s", "rotation_speed_rad_per_s")
"""Fields of a ``NeedleCommand`` port: insertion speed (mm/s) and base rotation rate (rad/s)."""


def sliding_mode_command(
    tip2em: np.ndarray,
    target_em: np.ndarray,
    insertion_speed_mm_per_s: float,
    rotation_speed_rad_per_s: float,
) -> tuple[float, float]:
    """One sliding-mode command toward a point target.

    The needle's tip frame turns with body angular velocity ``[v/r, 0, omega]``, so the tip's z
    axis tilts toward its -y axis: the needle curves toward -y_tip. The sliding surface is the
    half-plane ``e_x = 0, e_y < 0`` of the target seen from the tip, ``e = R^T (p_target - p)``.
    Rolling by ``omega`` turns ``e`` about z_tip as ``de_x/dt = omega e_y``,
    ``de_y/dt = -omega e_x``: its angle in the x-y plane changes at ``-omega``. A target at
    ``+x`` (angle 0) reaches ``-y`` (angle -pi/2) with ``omega > 0``, one at ``-x`` with
    ``omega < 0``; hence ``omega = lambda2 sign(e_x)``, which makes ``-y`` attractive and ``+y``
    repulsive. On ``e_x = 0`` with the target at ``+y`` (the repulsive point, where ``sign`` gives
    0 and the needle would curve away for ever) the controller rolls at ``+lambda2``.

    Parameters
    ----------
    tip2em : ndarray, shape (7,)
        Tip pose in the tracker frame, laid out as ``(x_mm, y_mm, z_mm, qx, qy, qz, qw)``.
    target_em : ndarray, shape (3,)
        Target in the tracker frame, mm.
    insertion_speed_mm_per_s : float
        lambda1, the constant insertion speed, mm/s.
    rotation_speed_rad_per_s : float
        lambda2, the magnitude of the base rotation rate, rad/s.

    Returns
    -------
    insertion_speed_mm_per_s : float
        ``lambda1``, always: the end of the steer is the scenario's stop rule (the target
        behind the estimated tip, see ``StopRule``), so the controller never stalls the plant
        on a noisy or offset measurement that passed the target first.
    rotation_speed_rad_per_s : float
        ``lambda2 sign(e_x)``, or 0 once the target is behind the measured tip (``e_z <= 0``):
        past the target plane the needle inserts straight.
    """
    e_x, e_y, e_z = point_in_frame(tip2em, target_em)
    if not e_z > 0.0:
        return float(insertion_speed_mm_per_s), 0.0
    if e_x > 0.0 or (e_x == 0.0 and e_y > 0.0):
        direction = 1.0
    elif e_x < 0.0:
        direction = -1.0
    else:
        direction = 0.0
    return float(insertion_speed_mm_per_s), direction * float(rotation_speed_rad_per_s)


class SlidingModeController(Component):
    """Continuous sliding-mode controller toward a point target (seed section 2.2.7, [32]).

    Inserts at the constant speed lambda1 and spins the base at +-lambda2, switching on the sign
    of the target's x coordinate in the tip frame so that the needle's bending direction (-y_tip)
    chases the target; see :func:`sliding_mode_command` for the derivation of the sign. Once the
    target is behind the measured tip it stops rotating and inserts straight until the
    scenario's stop rule ends the steer. A pure function of its
    inputs and parameters, with no state between steps, so it can run as a service in another
    process.

    Inputs
    ------
    tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Measured (or estimated) tip pose in the tracker frame.
    target : Point (x_mm, y_mm, z_mm)
        Target in the tracker frame, mm.
    enable : Scalar (enable,)
        Below 0.5 the command is zero (a breath-hold gate's ``steer_enable``); unconnected: 1.

    Outputs
    -------
    command : NeedleCommand (insertion_speed_mm_per_s, rotation_speed_rad_per_s)
        Insertion speed (mm/s) and base rotation rate (rad/s), held until the next step.

    Rate
    ----
    40 Hz (period 25 ms, set by the scenario), the seed's controller rate.

    Parameters
    ----------
    insertion_speed_mm_per_s : float
        lambda1, mm/s (default 5.0).
    rotation_speed_rad_per_s : float
        lambda2, rad/s (default 2 pi).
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
        ParamSpec(
            "insertion_speed_mm_per_s",
            5.0,
            "float",
            "mm/s",
            "lambda1, insertion speed",
            minimum=0.0,
        ),
        ParamSpec(
            "rotation_speed_rad_per_s",
            2.0 * np.pi,
            "float",
            "rad/s",
            "lambda2, rotation rate",
            minimum=0.0,
        ),
    )

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        enable = inputs.get("enable")
        if enable is not None and enable[0] < 0.5:
            return {"command": np.zeros(2)}
        command = sliding_mode_command(
            np.asarray(inputs["tip2em"], dtype=float),
            np.asarray(inputs["target"], dtype=float),
            self.params["insertion_speed_mm_per_s"],
            self.params["rotation_speed_rad_per_s"],
        )
        return {"command": np.array(command)}
