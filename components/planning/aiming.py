"""The aiming device: a tendon-actuated slotted tube at the bronchoscope tip (seed section 2.2.3).

The device leaves the bronchoscope's tool channel along the scope tip's ``+z`` axis, runs
straight for ``base_length_mm``, bends with constant curvature over ``bend_length_mm`` (the
slotted region, one bending plane, Fig. 2.6), then runs straight for ``tip_length_mm`` (the
conical bushing). The needle leaves the device at its distal end: that frame is the *launch
pose*. Two inputs set it:

``plane_rad``
    The rotation of the whole device about its own axis (the scope's ``z``); the device bends
    toward its own ``+x`` axis (the tendon side), so the bending direction is
    ``(cos plane, sin plane, 0)`` in the scope tip frame.
``flexion_rad``
    The total bend angle ``theta = kappa * bend_length_mm``, in ``[0, max_flexion_rad]``; the
    seed's device gives up to 25 deg (a conservative maximum, section 2.2.3).

Forward kinematics, in the scope tip frame ``s`` (``R_z``, ``R_y``: rotations about z, y)::

    q_launch2scope = R_z(plane) R_y(theta)
    p_launch2scope = base e_z + R_z(plane) a(theta) + q_launch2scope (tip e_z)
    a(theta)       = bend * [(1 - cos theta) / theta, 0, sin theta / theta]

``a`` is the end of a constant-curvature arc of length ``bend`` in the device's x-z plane (the
limit ``[0, 0, bend]`` at ``theta = 0``). The launch frame is the device's material frame: its
``z`` is the launch axis; its roll is that of the device, the needle's own roll inside it is
independent (the needle stage chooses it).

Tendon model: the pull-wire runs at ``tendon_offset_mm`` from the bending neutral axis; along a
constant-curvature bend of angle ``theta`` it is shorter than the neutral axis by
``delta_l = tendon_offset_mm * theta`` (the standard constant-curvature model; friction,
the tube's axial compression and the slots' nonlinear stiffness are neglected).

Default dimensions: the seed gives the 1.55 mm OD Nitinol tube and the 25 deg limit, not the
lengths. Here the slotted section is 12 mm long, the bushing 2 mm, the tendon 0.7 mm off the
neutral axis (about the tube's outer radius, 0.775 mm): state others in :class:`AimingDevice`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from components.rotations import (
    join_pose,
    point_in_frame,
    quat_about_z,
    quat_conjugate,
    quat_multiply,
    rotate_vector,
    split_pose,
)

MAX_FLEXION_DEG = 25.0
"""The seed's maximum angulation of the aiming device (section 2.2.3)."""


@dataclass(frozen=True)
class AimingDevice:
    """Geometry and limits of the aiming device (module docstring for the model).

    Parameters
    ----------
    bend_length_mm : float
        Length of the slotted, constant-curvature section, mm (default 12).
    base_length_mm : float
        Straight length from the scope tip to the slotted section, mm (default 0).
    tip_length_mm : float
        Straight length after the slotted section (the conical bushing), mm (default 2).
    max_flexion_rad : float
        Largest flexion angle, rad (default 25 deg, seed section 2.2.3).
    tendon_offset_mm : float
        Distance of the tendon from the bending neutral axis, mm (default 0.7).
    """

    bend_length_mm: float = 12.0
    base_length_mm: float = 0.0
    tip_length_mm: float = 2.0
    max_flexion_rad: float = math.radians(MAX_FLEXION_DEG)
    tendon_offset_mm: float = 0.7

    def __post_init__(self) -> None:
        problems = []
        if not self.bend_length_mm > 0.0:
            problems.append(f"bend_length_mm > 0, got {self.bend_length_mm!r}")
        for name in ("base_length_mm", "tip_length_mm"):
            if not getattr(self, name) >= 0.0:
                problems.append(f"{name} >= 0, got {getattr(self, name)!r}")
        if not 0.0 < self.max_flexion_rad < math.pi:
            problems.append(f"max_flexion_rad in (0, pi), got {self.max_flexion_rad!r}")
        if not self.tendon_offset_mm > 0.0:
            problems.append(f"tendon_offset_mm > 0, got {self.tendon_offset_mm!r}")
        if problems:
            raise ValueError("Expected " + "; ".join(problems))


@dataclass(frozen=True)
class AimCommand:
    """A setting of the aiming device and how well it achieves what was asked.

    Attributes
    ----------
    plane_rad : float
        Bending plane angle (rotation of the device about the scope axis), rad, in ``(-pi, pi]``.
    flexion_rad : float
        Flexion angle, rad, in ``[0, max_flexion_rad]``.
    saturated : bool
        True when the flexion limit cut the request short.
    angle_error_rad : float
        Angle between the achieved launch axis and the requested direction, rad (0 unless
        saturated, up to round-off).
    """

    plane_rad: float
    flexion_rad: float
    saturated: bool
    angle_error_rad: float


def launch_pose(
    scope2world: ArrayLike,
    plane_rad: float,
    flexion_rad: float,
    device: AimingDevice | None = None,
) -> np.ndarray:
    """Pose of the needle's launch frame (``launch2world``) for a setting of the aiming device.

    Parameters
    ----------
    scope2world : array_like, shape (7,)
        Pose of the bronchoscope tip frame (``z`` along the tool channel), mm and quaternion.
    plane_rad : float
        Bending plane angle, rad.
    flexion_rad : float
        Flexion angle, rad, in ``[0, device.max_flexion_rad]``.
    device : AimingDevice, optional
        The device geometry (defaults: :class:`AimingDevice`).

    Returns
    -------
    ndarray, shape (7,)
        The launch pose in the world frame: its ``z`` axis is the needle's launch axis.

    Raises
    ------
    ValueError
        If the flexion is outside ``[0, max_flexion_rad]``.
    """
    device = device or AimingDevice()
    theta = float(flexion_rad)
    if not 0.0 <= theta <= device.max_flexion_rad + 1e-12:
        raise ValueError(
            f"Expected a flexion in [0, {math.degrees(device.max_flexion_rad):.3g} deg], "
            f"got {math.degrees(theta):.6g} deg"
        )
    launch2scope = launch2scope_pose(plane_rad, theta, device)
    return compose_poses(scope2world, launch2scope)


def launch2scope_pose(plane_rad: float, flexion_rad: float, device: AimingDevice) -> np.ndarray:
    """The launch pose in the scope tip frame (module docstring), shape (7,); no limit check."""
    theta = float(flexion_rad)
    bend = device.bend_length_mm
    # (1 - cos t)/t and sin t/t with their series near 0, where the quotients lose precision.
    if abs(theta) < 1e-6:
        lateral, axial = 0.5 * theta, 1.0 - theta**2 / 6.0
    else:
        lateral, axial = (1.0 - math.cos(theta)) / theta, math.sin(theta) / theta
    q_plane = quat_about_z(float(plane_rad))
    q_flex = np.array([0.0, math.sin(0.5 * theta), 0.0, math.cos(0.5 * theta)])
    quat = quat_multiply(q_plane, q_flex)
    arc_end = rotate_vector(q_plane, np.array([bend * lateral, 0.0, bend * axial]))
    position = (
        np.array([0.0, 0.0, device.base_length_mm])
        + arc_end
        + rotate_vector(quat, np.array([0.0, 0.0, device.tip_length_mm]))
    )
    return join_pose(position, quat)


def compose_poses(b2c: ArrayLike, a2b: ArrayLike) -> np.ndarray:
    """``a2c`` from ``b2c`` and ``a2b`` (shapes (..., 7)): ``p = p_b2c + R_b2c p_a2b``."""
    p_bc, q_bc = split_pose(b2c)
    p_ab, q_ab = split_pose(a2b)
    return join_pose(p_bc + rotate_vector(q_bc, p_ab), quat_multiply(q_bc, q_ab))


def aim_direction(
    scope2world: ArrayLike, direction_world: ArrayLike, device: AimingDevice | None = None
) -> AimCommand:
    """The setting whose launch axis is closest in angle to a desired direction.

    In the scope frame the launch axis is ``(sin t cos a, sin t sin a, cos t)`` for plane ``a``
    and flexion ``t``: the axis pointing along ``d`` has ``a = atan2(d_y, d_x)`` and
    ``t = atan2(|d_xy|, d_z)``. Beyond the limit the flexion is clipped to ``max_flexion_rad``
    in the same plane, which is the closest reachable axis (the great circle through the scope
    axis and ``d``). Along the scope axis the plane is arbitrary: 0.

    Parameters
    ----------
    scope2world : array_like, shape (7,)
        Pose of the bronchoscope tip frame.
    direction_world : array_like, shape (3,)
        Desired launch direction in the world frame (any non-zero length).
    device : AimingDevice, optional

    Returns
    -------
    AimCommand
    """
    device = device or AimingDevice()
    _, q_scope = split_pose(scope2world)
    direction = np.asarray(direction_world, dtype=float)
    norm = float(np.linalg.norm(direction))
    if direction.shape != (3,) or not math.isfinite(norm) or norm == 0.0:
        raise ValueError(f"Expected a non-zero direction of shape (3,), got {direction!r}")
    d = rotate_vector(quat_conjugate(q_scope), direction / norm)
    lateral = math.hypot(d[0], d[1])
    wanted = math.atan2(lateral, d[2])
    plane = math.atan2(d[1], d[0]) if lateral > 1e-15 else 0.0
    flexion = min(wanted, device.max_flexion_rad)
    return AimCommand(plane, flexion, wanted > device.max_flexion_rad, wanted - flexion)


def aim_at_point(
    scope2world: ArrayLike,
    target_world: ArrayLike,
    device: AimingDevice | None = None,
    iterations: int = 30,
    tolerance_rad: float = 1e-10,
) -> AimCommand:
    """The setting whose launch axis points from the launch point at a target (or closest).

    The launch point moves with the setting, so :func:`aim_direction` is applied to the
    direction from the current launch point to the target until the setting stops changing
    (a contraction: the launch point moves by about ``bend_length_mm`` over the whole range,
    far less than the distance to a target). ``angle_error_rad`` is the angle between the final
    launch axis and the direction from the final launch point to the target.
    """
    device = device or AimingDevice()
    target = np.asarray(target_world, dtype=float)
    p_scope, _ = split_pose(scope2world)
    command = aim_direction(scope2world, target - p_scope, device)
    for _ in range(iterations):
        p_launch, _ = split_pose(
            launch_pose(scope2world, command.plane_rad, command.flexion_rad, device)
        )
        new = aim_direction(scope2world, target - p_launch, device)
        change = abs(new.flexion_rad - command.flexion_rad) + abs(
            math.remainder(new.plane_rad - command.plane_rad, 2 * math.pi)
        ) * math.sin(new.flexion_rad)
        command = new
        if change < tolerance_rad:
            break
    final = launch_pose(scope2world, command.plane_rad, command.flexion_rad, device)
    seen = point_in_frame(final, target)
    error = math.atan2(math.hypot(seen[0], seen[1]), seen[2])
    return AimCommand(command.plane_rad, command.flexion_rad, command.saturated, error)


def tendon_displacement_mm(
    flexion_rad: ArrayLike, device: AimingDevice | None = None
) -> np.ndarray:
    """Tendon pull (mm) that produces a flexion: ``delta_l = tendon_offset_mm * theta``."""
    device = device or AimingDevice()
    return device.tendon_offset_mm * np.asarray(flexion_rad, dtype=float)


def flexion_from_tendon(
    displacement_mm: ArrayLike, device: AimingDevice | None = None
) -> np.ndarray:
    """Flexion (rad) of a tendon pull (mm), the inverse of :func:`tendon_displacement_mm`.

    Not clipped: a pull beyond ``tendon_offset_mm * max_flexion_rad`` gives a flexion beyond the
    limit, which :func:`launch_pose` rejects.
    """
    device = device or AimingDevice()
    return np.asarray(displacement_mm, dtype=float) / device.tendon_offset_mm
