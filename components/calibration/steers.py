"""Steering datasets for calibrating the flexure-tip model: design, simulation, sensing, offsets.

Sensors (seed section 4.4): a 6DOF EM sensor proximal to the hinge, on the needle base frame N,
and a 5DOF sensor distal to it, on the flexure tip frame T; both sampled at 40 Hz with the seed's
noise (0.1 mm per axis, 0.2 deg per rotation component, as
:class:`components.tracking.AuroraTracker`). The EM frame is the model's world frame. Mounting
(eq 4.32 inverted): the base sensor sits ``l_n`` behind the hinge on ``-z_n`` and is rolled by
``-theta_n`` about ``z_n``; the tip sensor sits ``l_t`` beyond the hinge on ``+z_t`` and reports
only its axis (its quaternion is :func:`components.rotations.quat_from_z_axis` of the measured
axis, so it carries no roll).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from components.calibration.splines import smoothing_spline
from components.needle.model import NeedleModel, simulate
from components.rotations import (
    join_pose,
    quat_about_z,
    quat_conjugate,
    quat_from_rotvec,
    quat_from_z_axis,
    quat_mean,
    quat_multiply,
    quat_normalize,
    quat_to_rotvec,
    quat_z_axis,
    rotate_vector,
    split_pose,
)

SAMPLE_PERIOD_NS = 25_000_000
"""The EM tracker's period (40 Hz)."""

TRUTH_STEP_S = 0.001
"""Step of the ground-truth simulation, s (the inputs change every step)."""

NOISE_STD_MM = 0.1
NOISE_STD_DEG = 0.2
"""The seed's sensor noise (sigma_p, sigma_epsilon of section 4.3)."""

NOMINAL_SPEED_MM_PER_S = 5.0
SPEED_RANGE_MM_PER_S = (3.5, 6.5)
"""Insertion speeds between speed changes (around the nominal 5 mm/s)."""
FLIP_RATE_RAD_PER_S = 2.0 * math.pi
"""Peak rotation speed of a 180 deg flip (section 4.4.1.1: "a rotational velocity of 2 pi")."""

REST_S = 1.0
"""Every steer starts at rest with the hinge straight for this long (the initial state is the
mean of the first :data:`INITIAL_WINDOW_S` of base samples)."""

INITIAL_WINDOW_S = 0.75

TANGENT_P = 0.5
"""csaps p (time in s) of the position spline whose derivative gives the direction of travel."""

P_SPEED = 0.03
"""csaps p (sample index, unit spacing) of the insertion-speed spline: lam = 32 samples^3 =
5e-4 s^3 at 40 Hz, an equivalent kernel of about 2.4 samples (60 ms). The seed's 0.5 on the
sample index (lam = 1 sample^3) barely smooths: the position noise then shakes the model's
insertion back and forth every sample, and that jitter biases the trailer and spring gains
(c_t, k_x) by 2-5 %; 0.5 in seconds (lam = 1 s^3) smears the pauses and speed changes that tell
them apart (c_t 24 % off without noise). Chosen on noise seeds 100-105 (docs/calibration.md)."""

P_ROTATION = 0.88
"""csaps p (sample index) of the rotation-speed spline: the seed's value."""


@dataclass(frozen=True)
class SensorOffsets:
    """Sensor-to-model-frame offsets of eq 4.32 (prototype values of section 4.4.1 by default).

    Attributes
    ----------
    base_mm : float
        ``l_n``: the base sensor lies this far behind the hinge along ``z_n``, mm.
    tip_mm : float
        ``l_t``: the tip sensor lies this far beyond the hinge along ``z_t``, mm.
    base_roll_deg : float
        ``theta_n``: N = base sensor rotated by ``R_z(theta_n)``, deg.
    """

    base_mm: float = 8.4
    tip_mm: float = 2.6
    base_roll_deg: float = 13.1


@dataclass(frozen=True)
class SteerDesign:
    """The commanded motion of one steer at the hinge, cumulative, on a 1 ms grid.

    Attributes
    ----------
    name : str
    flips : int
        Number of 180 deg base rotations.
    insertion_mm, roll_rad : ndarray, shape (N + 1,)
        Cumulative insertion (mm) and roll (rad) at ``k * TRUTH_STEP_S``.
    """

    name: str
    flips: int
    insertion_mm: np.ndarray = field(repr=False)
    roll_rad: np.ndarray = field(repr=False)

    @property
    def duration_s(self) -> float:
        return (len(self.insertion_mm) - 1) * TRUTH_STEP_S


@dataclass(frozen=True)
class SteerRecord:
    """Sensor samples of one steer (what a recording holds).

    Attributes
    ----------
    name : str
    times_ns : ndarray of int, shape (K,)
    base2em, tip2em : ndarray, shape (K, 7)
        Base (6DOF) and tip (5DOF) sensor poses, ``[x_mm, y_mm, z_mm, qx, qy, qz, qw]``.
    """

    name: str
    times_ns: np.ndarray = field(repr=False)
    base2em: np.ndarray = field(repr=False)
    tip2em: np.ndarray = field(repr=False)

    @property
    def times_s(self) -> np.ndarray:
        return (self.times_ns - self.times_ns[0]) * 1e-9


def design_steers(
    count: int = 15,
    seed: int = 0,
    constant_speed: bool = False,
    max_depth_mm: float = 60.0,
    min_depth_mm: float = 40.0,
) -> list[SteerDesign]:
    """The calibration dataset's steers (section 4.4.1.1), or the negative control.

    Steer ``i`` has ``i % 3`` flips at uniform insertion intervals and a depth stepping from
    ``min_depth_mm`` to ``max_depth_mm``. Unless ``constant_speed``: the speed changes at three
    random depths to values in :data:`SPEED_RANGE_MM_PER_S`, with 0-2 pauses of 0.5-1.5 s, every
    change limited to 25 mm/s^2 (as the robot's carriage); a flip is a raised-cosine rotation
    of 1 s with peak 2 pi rad/s.
    ``constant_speed`` gives the negative control: no flips, exactly 5 mm/s from the end of the
    rest (hinge straight, so it shows nothing) to the last sample.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, 4, 4]))
    depths = np.linspace(min_depth_mm, max_depth_mm, max(1, math.ceil(count / 3)))
    designs = []
    for i in range(count):
        depth = float(depths[(i // 3) % len(depths)])
        flips = 0 if constant_speed else i % 3
        designs.append(_design(f"steer{i:02d}", depth, flips, constant_speed, rng))
    return designs


def _design(
    name: str, depth_mm: float, flips: int, constant: bool, rng: np.random.Generator
) -> SteerDesign:
    dt = TRUTH_STEP_S
    accel = 25.0
    flip_depths = [depth_mm * (j + 1) / (flips + 1) for j in range(flips)]
    change_depths = [] if constant else sorted(rng.uniform(0.1, 0.9, 3) * depth_mm)
    pauses = [] if constant else sorted(rng.uniform(0.15, 0.85, rng.integers(0, 3)) * depth_mm)
    pause_left = 0.0
    target = NOMINAL_SPEED_MM_PER_S if constant else rng.uniform(*SPEED_RANGE_MM_PER_S)
    s, phi, v, t = 0.0, 0.0, 0.0, 0.0
    flip_start: float | None = None
    flip_sign = 1.0
    insertion, roll = [0.0], [0.0]
    rest_after = 0.5
    while True:
        t += dt
        moving = t > REST_S and s < depth_mm
        if change_depths and s >= change_depths[0]:
            change_depths.pop(0)
            target = rng.uniform(*SPEED_RANGE_MM_PER_S)
        if pauses and s >= pauses[0]:
            pauses.pop(0)
            pause_left = rng.uniform(0.5, 1.5)
        if pause_left > 0.0:
            pause_left -= dt
        goal = target if moving and pause_left <= 0.0 else 0.0
        if constant:
            v = goal
        else:
            v += float(np.clip(goal - v, -accel * dt, accel * dt))
        s = min(s + v * dt, depth_mm) if moving else s
        if flip_depths and s >= flip_depths[0]:
            flip_depths.pop(0)
            flip_start = t
        omega = 0.0
        if flip_start is not None:
            tau = t - flip_start
            if tau < 1.0:
                omega = flip_sign * FLIP_RATE_RAD_PER_S * 0.5 * (1.0 - math.cos(2 * math.pi * tau))
            else:
                flip_start, flip_sign = None, -flip_sign
        phi += omega * dt
        insertion.append(s)
        roll.append(phi)
        if constant and s >= depth_mm:
            break
        if s >= depth_mm and v == 0.0 and flip_start is None:
            rest_after -= dt
            if rest_after <= 0.0:
                break
        if s >= depth_mm:
            v = 0.0
    return SteerDesign(name, flips, np.array(insertion), np.array(roll))


def simulate_steer(design: SteerDesign, model: NeedleModel) -> np.ndarray:
    """Ground-truth flexure states at the 40 Hz sample instants, shape (K, 11).

    The model runs from rest at the origin, straight along the world z axis, on the design's
    1 ms grid (rates over each step, as the needle FMU).
    """
    states = simulate(
        model,
        (design.insertion_mm, design.roll_rad),
        TRUTH_STEP_S,
        TRUTH_STEP_S,
        model.initial_state(),
    )
    every = round(SAMPLE_PERIOD_NS * 1e-9 / TRUTH_STEP_S)
    return states[::every]


def sense(
    states: np.ndarray,
    offsets: SensorOffsets,
    rng: np.random.Generator | None,
    name: str = "steer",
    noise_std_mm: float = NOISE_STD_MM,
    noise_std_deg: float = NOISE_STD_DEG,
) -> SteerRecord:
    """Sensor samples of flexure states (K, 11): base 6DOF, tip 5DOF; ``rng=None``: no noise."""
    p_n, q_n, q_t = states[:, 0:3], states[:, 3:7], states[:, 7:11]
    z_n, z_t = quat_z_axis(q_n), quat_z_axis(q_t)
    base_position = p_n - offsets.base_mm * z_n
    base_quat = quat_multiply(q_n, quat_about_z(-math.radians(offsets.base_roll_deg)))
    tip_position = p_n + offsets.tip_mm * z_t
    std_rad = math.radians(noise_std_deg)
    if rng is not None:
        normals = rng.standard_normal((len(states), 11))
        base_position = base_position + noise_std_mm * normals[:, 0:3]
        base_quat = quat_multiply(base_quat, quat_from_rotvec(std_rad * normals[:, 3:6]))
        tip_position = tip_position + noise_std_mm * normals[:, 6:9]
        tilt = np.concatenate([std_rad * normals[:, 9:11], np.zeros((len(states), 1))], axis=1)
        z_t = quat_z_axis(quat_multiply(quat_from_z_axis(z_t), quat_from_rotvec(tilt)))
    times_ns = np.arange(len(states), dtype=np.int64) * SAMPLE_PERIOD_NS
    return SteerRecord(
        name,
        times_ns,
        join_pose(base_position, quat_normalize(base_quat)),
        join_pose(tip_position, quat_from_z_axis(z_t)),
    )


def simulate_deflection_test(
    offsets: SensorOffsets,
    rng: np.random.Generator | None,
    theta_max_rad: float = math.radians(20.0),
    duration_s: float = 12.0,
) -> SteerRecord:
    """The offset-calibration test of section 4.4.1: out of tissue, the base held still, the hinge
    deflected by hand to its hard stop and back, again and again (toward ``-y_n``, the side the
    bevel steers to)."""
    t = np.arange(0.0, duration_s, SAMPLE_PERIOD_NS * 1e-9)
    base_quat = quat_from_rotvec(np.array([0.3, -0.2, 0.5]))
    angle = 0.97 * theta_max_rad * 0.5 * (1.0 - np.cos(2 * math.pi * t / 2.0))
    bend = quat_from_rotvec(np.stack([angle, np.zeros_like(t), np.zeros_like(t)], axis=1))
    q_n = np.broadcast_to(base_quat, (len(t), 4))
    states = np.concatenate(
        [np.broadcast_to([10.0, -20.0, 30.0], (len(t), 3)), q_n, quat_multiply(q_n, bend)], axis=1
    )
    return sense(states, offsets, rng, name="deflection")


def calibrate_offsets(record: SteerRecord) -> SensorOffsets:
    """Sensor offsets from a deflection test, eqs 4.31-4.32.

    The two terms of eq 4.31 share no unknown, so each is solved alone: the hinge point seen from
    both sensors, ``p_n^s + l_n z_n = p_t^s - l_t z_t``, is linear least squares in
    ``(l_n, l_t)``; the hinge plane's normal is the least principal axis of the base and tip
    sensor positions and of the tip positions projected 10-40 mm along ``z_t`` (Fig 4.7), and
    ``theta_n`` turns the base sensor's x axis onto it. The normal's sign is the one that puts
    the deflection on the model's bending side (``-y_n``).
    """
    p_b, q_b = split_pose(record.base2em)
    p_t, q_t = split_pose(record.tip2em)
    z_b, z_t = quat_z_axis(q_b), quat_z_axis(q_t)
    design = np.stack([z_b, z_t], axis=2).reshape(-1, 2)
    lengths, *_ = np.linalg.lstsq(design, (p_t - p_b).reshape(-1), rcond=None)
    reach = np.linspace(10.0, 40.0, 7)
    projected = (p_t[:, None, :] + reach[None, :, None] * z_t[:, None, :]).reshape(-1, 3)
    cloud = np.concatenate([p_b, p_t, projected])
    _, _, vt = np.linalg.svd(cloud - cloud.mean(axis=0), full_matrices=False)
    normal_b = rotate_vector(quat_conjugate(quat_mean(q_b)), vt[-1])
    theta_n = math.atan2(normal_b[1], normal_b[0])
    deflection_b = rotate_vector(quat_conjugate(q_b), z_t).mean(axis=0)
    side = rotate_vector(quat_about_z(-theta_n), deflection_b)
    if side[1] > 0.0:
        theta_n += math.pi
    theta_n = math.remainder(theta_n, 2 * math.pi)
    return SensorOffsets(float(lengths[0]), float(lengths[1]), math.degrees(theta_n))


@dataclass(frozen=True)
class ModelFrameSamples:
    """Sensor samples turned into the model's frames with the offsets of eq 4.32.

    Attributes
    ----------
    times_s : ndarray (K,)
    hinge_mm : ndarray (K, 3)
        ``p_n``, the hinge position from the base sensor.
    base_quat : ndarray (K, 4)
        ``q_n``.
    tip_axis : ndarray (K, 3)
        ``z_t`` (the 5DOF sensor's axis).
    hinge_angle_rad : ndarray (K,)
        ``theta_S``, angle between ``z_n`` and ``z_t``.
    """

    times_s: np.ndarray
    hinge_mm: np.ndarray
    base_quat: np.ndarray
    tip_axis: np.ndarray
    hinge_angle_rad: np.ndarray


def model_frames(record: SteerRecord, offsets: SensorOffsets) -> ModelFrameSamples:
    """The model frames N (position and orientation) and the tip axis from a steer's samples."""
    p_b, q_b = split_pose(record.base2em)
    _, q_t = split_pose(record.tip2em)
    q_n = quat_multiply(q_b, quat_about_z(math.radians(offsets.base_roll_deg)))
    z_n, z_t = quat_z_axis(q_n), quat_z_axis(q_t)
    hinge = p_b + offsets.base_mm * z_n
    angle = np.arctan2(np.linalg.norm(np.cross(z_n, z_t), axis=1), np.sum(z_n * z_t, axis=1))
    return ModelFrameSamples(record.times_s, hinge, q_n, z_t, angle)


def initial_state(frames: ModelFrameSamples) -> np.ndarray:
    """Flexure state at the first sample: the mean pose over the rest, the hinge straight."""
    window = frames.times_s <= frames.times_s[0] + INITIAL_WINDOW_S
    q0 = quat_mean(frames.base_quat[window])
    return np.concatenate([frames.hinge_mm[window].mean(axis=0), q0, q0])


@dataclass(frozen=True)
class ModelInputs:
    """Smoothing-spline inputs ``u(t) = [v mm/s, omega rad/s]`` of the model (section 4.4.1.1).

    ``v`` fits the finite-differenced hinge displacement projected on the path's tangent (a
    signed, unbiased speed; the norm of noisy differences is biased up by the noise), ``omega``
    the finite-differenced roll of N about its own z axis (exactly the input, eq 4.12).
    """

    speed: object
    rotation: object

    def __call__(self, t_s: np.ndarray) -> np.ndarray:
        """Inputs at ``t_s`` (shape (M,)), shape (2, M)."""
        return np.vstack([self.speed(t_s), self.rotation(t_s)])


def model_inputs(
    frames: ModelFrameSamples,
    p_speed: float = P_SPEED,
    p_rotation: float = P_ROTATION,
    spacing_unit: str = "samples",
    anchor_start: bool = True,
) -> ModelInputs:
    """Smoothing splines of the base motion (csaps ``p`` :data:`P_SPEED`, :data:`P_ROTATION`).

    The finite differences start from the rest means of :func:`initial_state` (where the model
    starts) rather than from the first sample (``anchor_start``): else that one sample's noise
    (0.1 mm) offsets the model's insertion and roll for the whole steer.
    """
    t = frames.times_s
    mid = 0.5 * (t[1:] + t[:-1])
    dt = np.diff(t)
    # The tangent only gives the direction of travel, which turns slowly: a stiff spline
    # (lam = 1 s^3) keeps the noise out of it.
    tangent = np.stack(
        [
            smoothing_spline(t, frames.hinge_mm[:, i], TANGENT_P, "seconds").derivative()(mid)
            for i in range(3)
        ],
        axis=1,
    )
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where(norm > 0.0, tangent / np.where(norm > 0.0, norm, 1.0), 0.0)
    hinge = frames.hinge_mm.copy()
    q = frames.base_quat.copy()
    if anchor_start:
        # The model starts from the rest means (initial_state); differencing from them instead of
        # from the first sample keeps that sample's noise out of the whole integrated input.
        x0 = initial_state(frames)
        hinge[0], q[0] = x0[0:3], x0[3:7]
    speed_fd = np.sum(np.diff(hinge, axis=0) * tangent, axis=1) / dt
    increment = quat_multiply(quat_conjugate(q[:-1]), q[1:])
    rotation_fd = quat_to_rotvec(increment)[:, 2] / dt
    return ModelInputs(
        smoothing_spline(mid, speed_fd, p_speed, spacing_unit),
        smoothing_spline(mid, rotation_fd, p_rotation, spacing_unit),
    )
