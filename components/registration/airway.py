"""A synthetic porcine airway tree in CT and an EM-tracked probe's point cloud inside it.

The tree stands in for the segmentation skeleton of seed section 2.2.8 (the 1-voxel-thick centre
lines of the bronchial airways, in CT). The probe cloud stands in for the points a 6DOF probe
collects by "snaking" the airways through the bronchoscope, in EM (sections 2.2.8, 2.3.5): it
covers only some branches, scatters across the lumen, and sees the lung displaced and deformed
since the scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from components.registration.transforms import (
    RegistrationError,
    as_transform,
    make_transform,
    transform_points,
)
from components.rotations import quat_from_rotvec, quat_to_matrix


@dataclass(frozen=True)
class AirwaySegment:
    """One airway branch: a straight centre-line segment in CT.

    Attributes
    ----------
    start_mm, end_mm : ndarray, shape (3,)
        Ends of the centre line in CT, mm (``start`` towards the trachea).
    radius_mm : float
        Lumen radius, mm.
    generation : int
        0 the trachea, 1 the main (and the tracheal) bronchi, and so on.
    parent : int
        Index of the parent segment in :attr:`AirwayTree.segments`, -1 for the trachea.
    """

    start_mm: np.ndarray
    end_mm: np.ndarray
    radius_mm: float
    generation: int
    parent: int

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(self.end_mm - self.start_mm))

    @property
    def direction(self) -> np.ndarray:
        return (self.end_mm - self.start_mm) / self.length_mm


@dataclass(frozen=True)
class AirwayTree:
    """A branching airway tree of centre-line segments in CT."""

    segments: tuple[AirwaySegment, ...]

    def skeleton_points(self, spacing_mm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Centre-line samples at about ``spacing_mm`` (a 1-voxel skeleton), and their segment.

        Returns
        -------
        points_mm : ndarray, shape (M, 3)
            Skeleton points in CT, mm.
        segment_index : ndarray of int, shape (M,)
            The segment each point lies on.
        """
        if spacing_mm <= 0.0:
            raise RegistrationError(f"Expected spacing_mm > 0, got {spacing_mm}")
        points, labels = [], []
        for index, segment in enumerate(self.segments):
            n = max(int(np.ceil(segment.length_mm / spacing_mm)), 1)
            # The start is the parent's end: skip it except on the trachea.
            s = np.arange(0 if segment.parent < 0 else 1, n + 1) / n
            points.append(segment.start_mm + s[:, None] * (segment.end_mm - segment.start_mm))
            labels.append(np.full(len(s), index))
        return np.concatenate(points), np.concatenate(labels)

    def path_to(self, index: int) -> list[int]:
        """Segment indices from the trachea down to segment ``index``."""
        path = [index]
        while self.segments[path[-1]].parent >= 0:
            path.append(self.segments[path[-1]].parent)
        return path[::-1]

    def leaves(self) -> list[int]:
        """Indices of segments without children."""
        parents = {segment.parent for segment in self.segments}
        return [i for i in range(len(self.segments)) if i not in parents]


def _rotate(vector: np.ndarray, axis: np.ndarray, angle_rad: float) -> np.ndarray:
    return quat_to_matrix(quat_from_rotvec(axis / np.linalg.norm(axis) * angle_rad)) @ vector


def porcine_airway_tree(
    generations: int = 5,
    rng: np.random.Generator | None = None,
    carina_mm: ArrayLike = (0.0, 10.0, 40.0),
) -> AirwayTree:
    """A symmetric-ish porcine airway tree in CT (axes of :class:`~.fiducials.ChestModel`).

    Trachea 80 mm long, 8 mm lumen radius, ending at the carina; the porcine tracheal bronchus to
    the right cranial lobe leaves it 25 mm above the carina. Below the carina each generation
    bifurcates with half-angles of 28-40 deg, its bifurcation plane turned 90 deg from the
    parent's; lengths shrink by 0.8 and radii by 0.78 per generation (main bronchi 35 mm, 6 mm).

    Parameters
    ----------
    generations : int
        Generations below the carina (main bronchi are generation 1).
    rng : numpy.random.Generator, optional
        Jitter of branch angles (+-6 deg) and lengths (+-15 %); without it the tree is fixed.
    carina_mm : array_like, shape (3,)
        Carina position in CT, mm.
    """
    if generations < 1:
        raise RegistrationError(f"Expected generations >= 1, got {generations}")

    def jitter(scale: float) -> float:
        return 0.0 if rng is None else float(rng.uniform(-scale, scale))

    carina = np.asarray(carina_mm, dtype=float)
    down = np.array([0.0, -0.15, -1.0]) / np.linalg.norm([0.0, -0.15, -1.0])
    segments: list[AirwaySegment] = [AirwaySegment(carina - 80.0 * down, carina, 8.0, 0, -1)]
    tracheal_root = carina - 25.0 * down
    tracheal_dir = _rotate(down, np.array([0.0, 1.0, 0.0]), np.deg2rad(75.0))
    # The tracheal bronchus hangs off the trachea's side: model it as a child of the trachea
    # starting mid-segment, and let a short sub-branch pair follow it.
    segments.append(AirwaySegment(tracheal_root, tracheal_root + 30.0 * tracheal_dir, 4.5, 1, 0))
    frontier = [(0, down, np.array([0.0, 1.0, 0.0]), 35.0, 6.0)]
    for generation in range(1, generations + 1):
        next_frontier = []
        for parent, direction, plane_normal, length, radius in frontier:
            start = segments[parent].end_mm
            for side in (-1.0, 1.0):
                half_angle = np.deg2rad(34.0 + jitter(6.0) + (6.0 if generation == 1 else 0.0))
                child_dir = _rotate(direction, plane_normal, side * half_angle)
                child_len = length * (1.0 + jitter(0.15))
                segments.append(
                    AirwaySegment(start, start + child_len * child_dir, radius, generation, parent)
                )
                child_plane = np.cross(child_dir, plane_normal)
                next_frontier.append(
                    (len(segments) - 1, child_dir, child_plane, 0.8 * length, 0.78 * radius)
                )
        frontier = next_frontier
    tracheal = 1
    for side in (-1.0, 1.0):
        start = segments[tracheal].end_mm
        child_dir = _rotate(tracheal_dir, np.array([0.0, 1.0, 0.0]), side * np.deg2rad(30.0))
        segments.append(AirwaySegment(start, start + 20.0 * child_dir, 3.5, 2, tracheal))
    return AirwayTree(tuple(segments))


def smooth_deformation_mm(
    points_mm: ArrayLike, amplitude_mm: float, phases: ArrayLike
) -> np.ndarray:
    """A smooth non-rigid displacement field (150 mm wavelength sines), ``(N, 3)``, mm.

    Component ``i`` is ``amplitude * sin(2 pi p_(i+1) / 150 + phase_i)``: each axis is pushed
    along by a neighbouring coordinate, a stand-in for breathing/atelectasis deformation.
    """
    points = np.asarray(points_mm, dtype=float)
    phase = np.asarray(phases, dtype=float)
    if phase.shape != (3,):
        raise RegistrationError(f"Expected 3 phases, got shape {phase.shape}")
    k = 2.0 * np.pi / 150.0
    return amplitude_mm * np.sin(k * np.roll(points, -1, axis=-1) + phase)


@dataclass(frozen=True)
class ProbeSetup:
    """How the probe cloud is collected and how the lung has moved since the scan.

    The defaults are pinned so that, started from a live-fiducial registration
    (:data:`~components.registration.fiducials.LIVE_FIDUCIAL_NOISE`), ICP takes the cloud's RMS
    from about 7.3 mm to about 3.3 mm (seed Fig 2.12, section 2.3.5). The residual is the lumen
    scatter (RMS ``0.9 r / sqrt 2`` from the centre line) and the non-rigid deformation; the
    pre-ICP excess is the fiducial error plus the lung's rigid motion relative to the chest wall,
    which the chest-wall fiducials do not see (section 2.3.5).

    Attributes
    ----------
    n_points : int
        Probe samples in the cloud.
    n_paths : int
        Leaves whose paths from the trachea the probe snakes (the rest of the tree is not probed).
    lumen_scatter_fraction : float
        Samples lie uniformly in a disc of this fraction of the lumen radius around the centre line.
    probe_noise_mm : float
        EM probe position noise per axis, mm (default: NDI 6DOF cube, 0.48 mm RMS / sqrt 3).
    lung_shift_mm : float
        Magnitude of the lung's rigid translation relative to the chest wall since the scan, mm.
    lung_rotation_deg : float
        Magnitude of its rigid rotation about the carina, deg.
    deformation_mm : float
        Amplitude of the smooth non-rigid deformation, per component, mm.
    """

    n_points: int = 1500
    n_paths: int = 6
    lumen_scatter_fraction: float = 0.9
    probe_noise_mm: float = 0.48 / np.sqrt(3.0)
    lung_shift_mm: float = 6.5
    lung_rotation_deg: float = 4.5
    deformation_mm: float = 1.5


@dataclass(frozen=True)
class LungMotion:
    """The anatomy's change since the scan: ``p_now_ct = rigid_ct @ (p + deformation(p))``.

    Attributes
    ----------
    rigid_ct : ndarray, shape (4, 4)
        Rigid displacement of the lung in CT coordinates (rotation about the carina, shift).
    deformation_mm : float
        Amplitude of :func:`smooth_deformation_mm`.
    phases : ndarray, shape (3,)
        Its phases, rad.
    """

    rigid_ct: np.ndarray
    deformation_mm: float
    phases: np.ndarray

    def apply(self, points_ct_mm: ArrayLike) -> np.ndarray:
        """Where anatomy points of the scan (CT, mm, ``(..., 3)``) are now, in CT coordinates."""
        points = np.asarray(points_ct_mm, dtype=float)
        moved = points + smooth_deformation_mm(points, self.deformation_mm, self.phases)
        return transform_points(self.rigid_ct, moved)


def sample_lung_motion(
    rng: np.random.Generator, setup: ProbeSetup, carina_mm: ArrayLike
) -> LungMotion:
    """A random lung motion with the magnitudes of ``setup`` (random directions and phases)."""
    carina = np.asarray(carina_mm, dtype=float)
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    shift = rng.standard_normal(3)
    shift *= setup.lung_shift_mm / np.linalg.norm(shift)
    rot = quat_to_matrix(quat_from_rotvec(np.deg2rad(setup.lung_rotation_deg) * axis))
    rigid = make_transform(rot, carina - rot @ carina + shift)
    return LungMotion(rigid, setup.deformation_mm, rng.uniform(0.0, 2.0 * np.pi, 3))


def probe_point_cloud(
    rng: np.random.Generator,
    tree: AirwayTree,
    ct2em_true: ArrayLike,
    motion: LungMotion,
    setup: ProbeSetup,
) -> tuple[np.ndarray, np.ndarray]:
    """A probe point cloud in EM, collected inside the lumen of some branches.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the probed leaves, then per sample its segment, arclength, lumen offset and noise.
    tree : AirwayTree
        The airways at scan time (CT).
    ct2em_true : array_like, shape (4, 4)
        The true pose of CT in EM (of the chest wall; the lung moved by ``motion`` since).
    motion : LungMotion
        The lung's displacement and deformation since the scan.
    setup : ProbeSetup
        Sampling and noise.

    Returns
    -------
    points_em_mm : ndarray, shape (n_points, 3)
        The probe cloud in EM, mm.
    segment_index : ndarray of int, shape (n_points,)
        The segment each sample was taken in.
    """
    leaves = tree.leaves()
    chosen = rng.choice(leaves, size=min(setup.n_paths, len(leaves)), replace=False)
    probed = sorted({i for leaf in chosen for i in tree.path_to(int(leaf))})
    lengths = np.array([tree.segments[i].length_mm for i in probed])
    picks = rng.choice(len(probed), size=setup.n_points, p=lengths / lengths.sum())
    arclength = rng.uniform(0.0, 1.0, setup.n_points)
    radial = np.sqrt(rng.uniform(0.0, 1.0, setup.n_points))
    angle = rng.uniform(0.0, 2.0 * np.pi, setup.n_points)
    noise = setup.probe_noise_mm * rng.standard_normal((setup.n_points, 3))
    points = np.empty((setup.n_points, 3))
    labels = np.asarray(probed)[picks]
    for k, index in enumerate(labels):
        segment = tree.segments[index]
        direction = segment.direction
        helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0, 1.0, 0])
        u = np.cross(direction, helper)
        u /= np.linalg.norm(u)
        v = np.cross(direction, u)
        offset = setup.lumen_scatter_fraction * segment.radius_mm * radial[k]
        points[k] = (
            segment.start_mm
            + arclength[k] * (segment.end_mm - segment.start_mm)
            + offset * (np.cos(angle[k]) * u + np.sin(angle[k]) * v)
        )
    points_em = transform_points(as_transform(ct2em_true), motion.apply(points)) + noise
    return points_em, labels
