"""Seeded Monte Carlo studies of fiducial and ICP registration (the library behind
``tools/registration_study.py``).

- :func:`run_fiducial_study`: many random registrations (random ``ct2em``, jittered fiducial
  placement, a random lung target); true TRE against eq 2.7's prediction.
- :func:`run_icp_trial` / :func:`run_icp_study`: a fiducial registration, then ICP of a probe
  cloud to the airway skeleton; RMS and true TRE at a target before and after ICP.

Every trial draws from its own ``numpy.random.SeedSequence([seed, stream, trial])``, so trial ``i``
is the same whatever ``n`` is, and no global RNG is touched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from components.registration.airway import (
    AirwayTree,
    LungMotion,
    ProbeSetup,
    porcine_airway_tree,
    probe_point_cloud,
    sample_lung_motion,
)
from components.registration.fiducials import (
    LIVE_FIDUCIAL_NOISE,
    ChestModel,
    FiducialNoise,
    FiducialRegistration,
    place_fiducials,
    simulate_fiducial_registration,
)
from components.registration.icp import IcpResult, icp
from components.registration.transforms import make_transform, transform_points

_FIDUCIAL_STREAM = 1
_ICP_STREAM = 2


def trial_rng(seed: int, stream: int, trial: int) -> np.random.Generator:
    """The generator of one trial of one study."""
    return np.random.default_rng(np.random.SeedSequence([seed, stream, trial]))


def random_ct2em(rng: np.random.Generator) -> np.ndarray:
    """A random pose of CT in EM: uniform rotation, translation uniform in +-150 mm per axis."""
    rotation = Rotation.random(random_state=rng).as_matrix()
    return make_transform(rotation, rng.uniform(-150.0, 150.0, 3))


@dataclass(frozen=True)
class TreSummary:
    """Measured TRE against eq 2.7 over a study (all mm).

    Attributes
    ----------
    n : int
        Registrations.
    fre_mean_mm, fre_p05_mm, fre_p95_mm : float
        FRE mean and 5th/95th percentiles.
    tre_mean_mm, tre_rms_mm : float
        True TRE mean and RMS.
    predicted_rms_mm : float
        RMS of eq 2.7's prediction with FLE from each registration's FRE (eq 2.6).
    predicted_nominal_rms_mm : float
        RMS of eq 2.7's prediction with the noise model's expected FLE.
    ratio : float
        ``tre_rms / predicted_rms``: 1 where eq 2.7 holds.
    ratio_nominal : float
        ``tre_rms / predicted_nominal_rms``.
    correlation : float
        Pearson correlation of true TRE and predicted TRE across registrations.
    fre_tre_correlation : float
        Pearson correlation of FRE and true TRE (near 0: FRE says little about TRE).
    """

    n: int
    fre_mean_mm: float
    fre_p05_mm: float
    fre_p95_mm: float
    tre_mean_mm: float
    tre_rms_mm: float
    predicted_rms_mm: float
    predicted_nominal_rms_mm: float
    ratio: float
    ratio_nominal: float
    correlation: float
    fre_tre_correlation: float


@dataclass(frozen=True)
class FiducialStudy:
    """Per-registration arrays of a fiducial study, each shape ``(n,)``, mm, and their summary."""

    noise: FiducialNoise
    fre_mm: np.ndarray
    fle_estimate_mm: np.ndarray
    predicted_tre_mm: np.ndarray
    predicted_tre_nominal_mm: np.ndarray
    true_tre_mm: np.ndarray

    def summary(self) -> TreSummary:
        rms = float(np.sqrt(np.mean(self.true_tre_mm**2)))
        predicted = float(np.sqrt(np.mean(self.predicted_tre_mm**2)))
        nominal = float(np.sqrt(np.mean(self.predicted_tre_nominal_mm**2)))
        return TreSummary(
            n=len(self.fre_mm),
            fre_mean_mm=float(np.mean(self.fre_mm)),
            fre_p05_mm=float(np.percentile(self.fre_mm, 5)),
            fre_p95_mm=float(np.percentile(self.fre_mm, 95)),
            tre_mean_mm=float(np.mean(self.true_tre_mm)),
            tre_rms_mm=rms,
            predicted_rms_mm=predicted,
            predicted_nominal_rms_mm=nominal,
            ratio=rms / predicted,
            ratio_nominal=rms / nominal,
            correlation=float(np.corrcoef(self.true_tre_mm, self.predicted_tre_mm)[0, 1]),
            fre_tre_correlation=float(np.corrcoef(self.fre_mm, self.true_tre_mm)[0, 1]),
        )


def run_fiducial_study(
    noise: FiducialNoise,
    n: int = 200,
    seed: int = 0,
    chest: ChestModel | None = None,
    jitter_deg: float = 10.0,
    jitter_mm: float = 15.0,
) -> FiducialStudy:
    """``n`` random fiducial registrations with ``noise``.

    Each trial draws a random ``ct2em``, jitters the 4 fiducials' placement on the chest wall
    (``+-jitter_deg`` around the wall, ``+-jitter_mm`` cranio-caudally, so the configuration and
    hence eq 2.7 vary), draws a target in a lung, then the registration errors. Trial ``i`` uses
    the same draws for every ``noise``, so studies with different noise are paired.
    """
    chest = chest or ChestModel()
    records: list[FiducialRegistration] = []
    for trial in range(n):
        rng = trial_rng(seed, _FIDUCIAL_STREAM, trial)
        ct2em = random_ct2em(rng)
        poses = place_fiducials(chest, rng=rng, jitter_deg=jitter_deg, jitter_mm=jitter_mm)
        target = chest.sample_lung_target(rng)
        records.append(simulate_fiducial_registration(rng, ct2em, poses, target, noise))
    return FiducialStudy(
        noise=noise,
        fre_mm=np.array([r.fre_mm for r in records]),
        fle_estimate_mm=np.array([r.fle_estimate_mm for r in records]),
        predicted_tre_mm=np.array([r.predicted_tre_mm for r in records]),
        predicted_tre_nominal_mm=np.array([r.predicted_tre_nominal_mm for r in records]),
        true_tre_mm=np.array([r.true_tre_mm for r in records]),
    )


@dataclass(frozen=True)
class IcpTrial:
    """One fiducial-then-ICP registration and its errors.

    Attributes
    ----------
    tree : AirwayTree
        The airways at scan time (CT).
    skeleton_ct_mm : ndarray, shape (M, 3)
        The skeleton ICP registers to.
    cloud_em_mm : ndarray, shape (K, 3)
        The probe cloud.
    ct2em_true : ndarray, shape (4, 4)
        Pose of CT in EM (chest wall).
    motion : LungMotion
        The lung's motion since the scan.
    fiducial : FiducialRegistration
        The initial registration.
    result : IcpResult
        ICP's outcome (``rms_before_mm``, ``rms_after_mm``).
    target_ct_mm : ndarray, shape (3,)
        A peripheral target in CT (the end of a probed leaf).
    tre_before_mm, tre_after_mm : float
        True TRE at the target (the lung's true current position) with the fiducial and with the
        ICP registration.
    """

    tree: AirwayTree
    skeleton_ct_mm: np.ndarray
    cloud_em_mm: np.ndarray
    ct2em_true: np.ndarray
    motion: LungMotion
    fiducial: FiducialRegistration
    result: IcpResult
    target_ct_mm: np.ndarray
    tre_before_mm: float
    tre_after_mm: float


def run_icp_trial(
    seed: int = 0,
    trial: int = 0,
    setup: ProbeSetup | None = None,
    noise: FiducialNoise = LIVE_FIDUCIAL_NOISE,
    skeleton_spacing_mm: float = 1.0,
) -> IcpTrial:
    """One trial: random ``ct2em``, fiducial registration, lung motion, probe cloud, ICP."""
    setup = setup or ProbeSetup()
    rng = trial_rng(seed, _ICP_STREAM, trial)
    chest = ChestModel()
    ct2em = random_ct2em(rng)
    tree = porcine_airway_tree()
    skeleton, _ = tree.skeleton_points(skeleton_spacing_mm)
    leaves = tree.leaves()
    target = tree.segments[leaves[int(rng.integers(len(leaves)))]].end_mm
    fiducial = simulate_fiducial_registration(rng, ct2em, place_fiducials(chest), target, noise)
    motion = sample_lung_motion(rng, setup, tree.segments[0].end_mm)
    cloud, _ = probe_point_cloud(rng, tree, ct2em, motion, setup)
    result = icp(cloud, skeleton, fiducial.ct2em)
    true_target = transform_points(ct2em, motion.apply(target))
    before = float(np.linalg.norm(transform_points(fiducial.ct2em, target) - true_target))
    after = float(np.linalg.norm(transform_points(result.model2scene, target) - true_target))
    return IcpTrial(tree, skeleton, cloud, ct2em, motion, fiducial, result, target, before, after)


@dataclass(frozen=True)
class IcpSummary:
    """ICP over a study: medians and means of the cloud RMS and true TRE (mm)."""

    n: int
    rms_before_mean_mm: float
    rms_after_mean_mm: float
    rms_before_median_mm: float
    rms_after_median_mm: float
    tre_before_mean_mm: float
    tre_after_mean_mm: float
    converged_fraction: float


def run_icp_study(n: int = 20, seed: int = 0, setup: ProbeSetup | None = None) -> list[IcpTrial]:
    """``n`` ICP trials (see :func:`run_icp_trial`)."""
    return [run_icp_trial(seed, trial, setup) for trial in range(n)]


def summarize_icp(trials: list[IcpTrial]) -> IcpSummary:
    before = np.array([t.result.rms_before_mm for t in trials])
    after = np.array([t.result.rms_after_mm for t in trials])
    return IcpSummary(
        n=len(trials),
        rms_before_mean_mm=float(before.mean()),
        rms_after_mean_mm=float(after.mean()),
        rms_before_median_mm=float(np.median(before)),
        rms_after_median_mm=float(np.median(after)),
        tre_before_mean_mm=float(np.mean([t.tre_before_mm for t in trials])),
        tre_after_mean_mm=float(np.mean([t.tre_after_mm for t in trials])),
        converged_fraction=float(np.mean([t.result.converged for t in trials])),
    )
