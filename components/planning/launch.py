"""The aiming device as a joint of the plant: where the needle really leaves it.

Seed section 2.3.4: "due to inaccuracy in piercing location and in the angulation of the device
tip in tissue, the needle does not typically align perfectly with the desired puncture pose";
the operator aims the device "as best as possible" and the needle stage is re-planned from the
needle pose actually reached. :class:`LaunchJoint` carries the needle from its FMU's start frame
(the launch frame as planned) to where it really launches: the pose ``launch_error`` (a tilt of
the launch axis and a shift of the piercing point, drawn once per run) composed with the planned
launch ``planned_launch`` (default: the identity, the frame the target was drawn in)::

    tip2out = planned_launch (x) launch_error (x) tip2launch

The error's tilt is a rotation about the launch frame's x and y axes with independent normal
components (std ``launch_tilt_std_deg`` each), its shift a normal offset in the launch frame's
x-y plane (std ``piercing_std_mm`` per axis). The robot does not know the error: it measures the
needle where it is (the tracker reads the output) and the planner plans from that; what the error
costs is the target lying off the middle of the needle's reach.

In a breathing lung the joint's output frame is the tissue frame (the needle FMU integrates in
tissue, :class:`~components.lung.tissue.TissueCoupling` carries it to EM); the scope tip's own
breathing motion is the coupling's (:class:`~components.lung.cardiac.BeatingTissueCoupling`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.planning.aiming import compose_poses
from components.rotations import (
    POSE_FIELDS,
    POSE_IDENTITY,
    join_pose,
    quat_from_rotvec,
    quat_normalize,
    split_pose,
)
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec


class LaunchJoint(Component):
    """The needle's real launch pose: the planned one with the aiming and piercing error.

    Inputs
    ------
    tip2launch : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The needle tip in its FMU's start frame (``needle.tip2em``).

    Outputs
    -------
    tip2out : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The tip in the output frame (EM, or the tissue frame in a breathing lung); truth.
    launch2out : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The real launch pose in the output frame; truth.

    Rate
    ----
    That of the needle FMU (4 ms).

    Parameters
    ----------
    launch_tilt_std_deg : float
        Std of each tilt component of the launch axis, deg (default 0).
    piercing_std_mm : float
        Std of the piercing point's shift per axis, mm (default 0).
    planned_launch : list of 7 floats
        The planned launch pose in the output frame (default identity).
    """

    ROLE = "model"

    INPUTS = (
        PortSpec("tip2launch", POSE_FIELDS, "Pose", POSE_IDENTITY, "tip in the launch frame"),
    )
    OUTPUTS = (
        PortSpec("tip2out", POSE_FIELDS, "Pose", POSE_IDENTITY, "tip where it really is"),
        PortSpec("launch2out", POSE_FIELDS, "Pose", POSE_IDENTITY, "real launch pose"),
    )
    PARAMETERS = (
        ParamSpec("launch_tilt_std_deg", 0.0, "float", "deg", "launch tilt std", minimum=0.0),
        ParamSpec("piercing_std_mm", 0.0, "float", "mm", "piercing shift std", minimum=0.0),
        ParamSpec("planned_launch", list(POSE_IDENTITY), "list", "", "planned launch", size=7),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.launch2out = np.array(POSE_IDENTITY)
        self.tilt_deg = 0.0

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        if not np.linalg.norm(params["planned_launch"][3:]) > 0.0:
            return [
                f"planned_launch: expected a non-zero quaternion, got {params['planned_launch']!r}"
            ]
        return []

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        p = self.params
        rng = self.ctx.rng
        tilt = math.radians(p["launch_tilt_std_deg"]) * rng.standard_normal(2)
        shift = p["piercing_std_mm"] * rng.standard_normal(2)
        error = join_pose(
            np.array([shift[0], shift[1], 0.0]), quat_from_rotvec(np.array([*tilt, 0.0]))
        )
        planned = np.asarray(p["planned_launch"], dtype=float)
        planned = join_pose(planned[:3], quat_normalize(planned[3:]))
        self.launch2out = compose_poses(planned, error)
        self.tilt_deg = math.degrees(float(np.linalg.norm(tilt)))
        return {"launch2out": self.launch2out, "tip2out": self.launch2out}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        position, quat = split_pose(np.asarray(inputs["tip2launch"], dtype=float))
        if not np.linalg.norm(quat) > 0.0:
            quat = np.asarray(POSE_IDENTITY[3:])
        tip = compose_poses(self.launch2out, join_pose(position, quat_normalize(quat)))
        return {"tip2out": tip, "launch2out": self.launch2out}

    def metrics(self) -> dict[str, float]:
        return {"launch_tilt_deg": self.tilt_deg}
