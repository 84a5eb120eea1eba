"""A synthetic lung for planning: capsule obstacles, a target nodule and a bronchoscope pose.

Obstacles (airways and vessels) are chains of capsules: a capsule is the set of points within
``radius`` of a segment ``[start, end]``, so its signed distance is
``|p - closest point of the segment| - radius`` and the obstacle field is the minimum over the
capsules: exact outside every capsule (the distance to the union), negative inside. It is
1-Lipschitz, which the planner's dense collision check relies on.

:func:`make_synthetic_lung` builds a seeded scene in the world (CT) frame, mm: an access airway
whose end holds the bronchoscope tip, side branches of the airway tree, a target nodule at the
end of a feasible witness path (aiming device plus one needle arc), and vessels, some of which
cross the straight line from the scope to the target so that a needle aimed straight at the
target would hit them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from components.planning.aiming import AimingDevice, launch_pose
from components.rotations import join_pose, quat_from_z_axis, rotate_vector, split_pose

AIRWAY = "airway"
VESSEL = "vessel"


@dataclass(frozen=True)
class Capsules:
    """A set of capsule obstacles.

    Attributes
    ----------
    starts, ends : ndarray, shape (M, 3)
        Segment end points, mm.
    radii : ndarray, shape (M,)
        Radii, mm.
    kinds : tuple of str, length M
        ``"airway"`` or ``"vessel"``.
    """

    starts: np.ndarray
    ends: np.ndarray
    radii: np.ndarray
    kinds: tuple[str, ...]

    def __post_init__(self) -> None:
        m = len(self.radii)
        if self.starts.shape != (m, 3) or self.ends.shape != (m, 3) or len(self.kinds) != m:
            raise ValueError(
                f"Expected starts and ends of shape ({m}, 3) and {m} kinds, got "
                f"{self.starts.shape}, {self.ends.shape} and {len(self.kinds)}"
            )

    def __len__(self) -> int:
        return len(self.radii)

    def signed_distance(self, points_mm: ArrayLike) -> np.ndarray:
        """Signed distance (mm) from point(s) (shape ``(..., 3)``) to the nearest capsule surface.

        Negative inside a capsule; ``+inf`` when there are no capsules. Shape ``(...)``.
        """
        points = np.asarray(points_mm, dtype=float)
        if points.shape[-1:] != (3,):
            raise ValueError(f"Expected points of shape (..., 3), got {points.shape}")
        if len(self) == 0:
            return np.full(points.shape[:-1], np.inf)
        flat = points.reshape(-1, 3)
        axis = self.ends - self.starts
        length2 = np.maximum(np.einsum("ij,ij->i", axis, axis), 1e-300)
        rel = flat[:, None, :] - self.starts[None, :, :]
        u = np.clip(np.einsum("nmj,mj->nm", rel, axis) / length2, 0.0, 1.0)
        nearest = rel - u[..., None] * axis[None, :, :]
        distance = np.sqrt(np.einsum("nmj,nmj->nm", nearest, nearest)) - self.radii[None, :]
        return distance.min(axis=1).reshape(points.shape[:-1])

    def subset(self, kind: str) -> Capsules:
        """The capsules of one kind."""
        keep = np.array([k == kind for k in self.kinds], dtype=bool)
        return Capsules(
            self.starts[keep],
            self.ends[keep],
            self.radii[keep],
            tuple(k for k in self.kinds if k == kind),
        )


@dataclass(frozen=True)
class SyntheticLung:
    """A planning scene in the world (CT) frame.

    Attributes
    ----------
    obstacles : Capsules
        Airways and vessels the needle must avoid.
    target_mm : ndarray, shape (3,)
        Centre of the target nodule, mm.
    nodule_radius_mm : float
        Radius of the nodule, mm (the nodule itself is not an obstacle).
    scope2world : ndarray, shape (7,)
        Pose of the bronchoscope tip in its airway (``z`` along the airway), mm and quaternion.
    seed : int
        The seed that made it.
    witness_mm : ndarray, shape (K, 3)
        Points of a feasible needle path from a launch pose of the aiming device to the target
        (one arc), every point clear of the obstacles by the construction's margin.
    """

    obstacles: Capsules
    target_mm: np.ndarray
    nodule_radius_mm: float
    scope2world: np.ndarray
    seed: int
    witness_mm: np.ndarray

    def clearance_mm(self, points_mm: ArrayLike) -> np.ndarray:
        """Signed distance (mm) from point(s) (shape ``(..., 3)``) to the nearest obstacle."""
        return self.obstacles.signed_distance(points_mm)


def capsule_chain(points_mm: ArrayLike, radius_mm: float | ArrayLike, kind: str) -> Capsules:
    """Capsules joining consecutive points of a polyline (shape ``(K, 3)``): K - 1 capsules."""
    points = np.asarray(points_mm, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
        raise ValueError(f"Expected a polyline of shape (K >= 2, 3), got {points.shape}")
    radii = np.broadcast_to(np.asarray(radius_mm, dtype=float), (len(points) - 1,)).copy()
    return Capsules(points[:-1].copy(), points[1:].copy(), radii, (kind,) * (len(points) - 1))


def merge(*sets: Capsules) -> Capsules:
    """One :class:`Capsules` holding all the given ones."""
    if not sets:
        return Capsules(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), ())
    return Capsules(
        np.concatenate([s.starts for s in sets]).reshape(-1, 3),
        np.concatenate([s.ends for s in sets]).reshape(-1, 3),
        np.concatenate([s.radii for s in sets]),
        tuple(k for s in sets for k in s.kinds),
    )


def _wandering_polyline(
    rng: np.random.Generator,
    start: np.ndarray,
    direction: np.ndarray,
    length_mm: float,
    step_mm: float,
    wander_rad: float,
) -> np.ndarray:
    """A polyline from ``start`` whose direction turns by a random small angle at each point."""
    points = [start]
    heading = direction / np.linalg.norm(direction)
    for _ in range(max(1, int(math.ceil(length_mm / step_mm)))):
        heading = heading + wander_rad * rng.normal(size=3)
        heading /= np.linalg.norm(heading)
        points.append(points[-1] + step_mm * heading)
    return np.array(points)


def _perpendicular(rng: np.random.Generator, axis: np.ndarray) -> np.ndarray:
    v = rng.normal(size=3)
    v -= (v @ axis) * axis
    return v / np.linalg.norm(v)


def make_synthetic_lung(
    seed: int,
    n_crossing_vessels: int = 3,
    n_background_vessels: int = 6,
    n_branches: int = 3,
    insertion_mm: tuple[float, float] = (40.0, 70.0),
    nodule_radius_mm: float = 5.0,
    keep_clear_mm: float = 5.0,
    crossing_gap_mm: float = 1.5,
    witness_clearance_mm: float = 2.6,
    min_radius_mm: float = 110.0,
    device: AimingDevice | None = None,
) -> SyntheticLung:
    """A seeded synthetic lung with a known feasible needle path (module docstring).

    The bronchoscope tip sits at the world origin looking along its access airway (radius
    2.5 mm, from 60 mm behind; ``+z`` with a small random tilt). A *witness* path is drawn
    first: a random setting of the aiming device (flexion up to its limit), then one arc of
    random roll, curvature up to ``0.8 / min_radius_mm`` and length in ``insertion_mm``; the
    target is its end. Obstacles are then placed and kept only if they leave the witness path
    ``witness_clearance_mm`` of clearance (default: needle radius 0.6 + margin 1 + 1 mm), so
    every scene has a plan. Crossing vessels (radius 1-2 mm) run across the straight segment
    from the scope tip to the target, their surface ``0 - crossing_gap_mm`` from it (a straight
    needle aimed at the target would touch them); background vessels (1-3 mm) and airway
    branches (1.5-2.5 mm) fill the region around it. No obstacle but the access airway comes
    within ``keep_clear_mm`` of the nodule's surface.

    Parameters
    ----------
    seed : int
        Seed of the only random generator used.
    device : AimingDevice, optional
        The aiming device of the witness path (defaults: :class:`AimingDevice`).

    Returns
    -------
    SyntheticLung
    """
    device = device or AimingDevice()
    rng = np.random.default_rng(seed)
    scope_axis = np.array([0.0, 0.0, 1.0]) + 0.1 * np.append(rng.normal(size=2), 0.0)
    scope_axis /= np.linalg.norm(scope_axis)
    scope_tip = np.zeros(3)
    scope2world = join_pose(scope_tip, quat_from_z_axis(scope_axis))

    access = np.array([scope_tip - scope_axis * s for s in (60.0, 40.0, 20.0, 0.0)])
    access[:-1, :2] += rng.normal(scale=1.0, size=(3, 2))
    pieces = [capsule_chain(access, 2.5, AIRWAY)]

    launch2world = launch_pose(
        scope2world,
        rng.uniform(-math.pi, math.pi),
        device.max_flexion_rad * math.sqrt(rng.uniform()),
        device,
    )
    p_launch, q_launch = split_pose(launch2world)
    tangent = rotate_vector(q_launch, np.array([0.0, 0.0, 1.0]))
    normal = _perpendicular(rng, tangent)
    curvature = rng.uniform(0.0, 0.8 / min_radius_mm)
    length = rng.uniform(*insertion_mm)
    s = np.linspace(0.0, length, int(math.ceil(length / 0.5)) + 1)[:, None]
    if curvature > 0.0:
        witness = (
            p_launch
            + (np.sin(curvature * s) * tangent + (1.0 - np.cos(curvature * s)) * normal) / curvature
        )
    else:
        witness = p_launch + s * tangent
    target = witness[-1]
    guarded = np.concatenate(
        [scope_tip + np.linspace(0.0, 1.0, 8)[:, None] * (p_launch - scope_tip), witness]
    )

    def keeps_clear(chain: Capsules) -> bool:
        near_target = chain.signed_distance(target) > nodule_radius_mm + keep_clear_mm
        near_path = np.all(chain.signed_distance(guarded) > witness_clearance_mm)
        return bool(near_target and near_path)

    def add(make, count: int) -> None:
        added, tries = 0, 0
        while added < count and tries < 200 * max(count, 1):
            tries += 1
            chain = make()
            if keeps_clear(chain):
                pieces.append(chain)
                added += 1

    segment = target - scope_tip
    axis = segment / np.linalg.norm(segment)

    def crossing() -> Capsules:
        radius = rng.uniform(1.0, 2.0)
        offset = _perpendicular(rng, axis)
        centre = (
            scope_tip
            + rng.uniform(0.35, 0.75) * segment
            + (radius + rng.uniform(0.0, crossing_gap_mm)) * offset
        )
        heading = np.cross(axis, offset)
        half = _wandering_polyline(rng, centre, heading, 40.0, 8.0, 0.05)
        other_half = _wandering_polyline(rng, centre, -heading, 40.0, 8.0, 0.05)
        return capsule_chain(np.concatenate([other_half[::-1], half[1:]]), radius, VESSEL)

    def background() -> Capsules:
        centre = (
            scope_tip
            + rng.uniform(0.2, 1.1) * segment
            + rng.uniform(4.0, 20.0) * _perpendicular(rng, axis)
        )
        heading = rng.normal(size=3)
        start = centre - 40.0 * heading / np.linalg.norm(heading)
        return capsule_chain(
            _wandering_polyline(rng, start, heading, 80.0, 8.0, 0.1),
            rng.uniform(1.0, 3.0),
            VESSEL,
        )

    def branch() -> Capsules:
        start = access[rng.integers(1, 3)]
        heading = scope_axis + 0.8 * _perpendicular(rng, scope_axis)
        return capsule_chain(
            _wandering_polyline(rng, start, heading, 70.0, 10.0, 0.15),
            rng.uniform(1.5, 2.5),
            AIRWAY,
        )

    add(crossing, n_crossing_vessels)
    add(background, n_background_vessels)
    add(branch, n_branches)
    return SyntheticLung(
        merge(*pieces), target, float(nodule_radius_mm), scope2world, int(seed), witness
    )
