"""Registration (seed section 2.2.8): eq 2.1 solver, FRE/FLE/TRE eqs 2.5-2.7, live fiducials
(eqs 2.3-2.4), ICP (eq 2.2) and the pinned seed figures (FRE 3-4 mm, ICP 7.3 -> 3.3 mm)."""

from __future__ import annotations

import json
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.registration import (
    INDEPENDENT_NOISE,
    LIVE_FIDUCIAL_NOISE,
    ChestModel,
    Fiducial,
    FiducialNoise,
    RegistrationError,
    calibrate_spheres_in_sensor,
    fiducial_registration_error_mm,
    fle_sq_from_fre_sq,
    icp,
    invert_transform,
    make_transform,
    place_fiducials,
    porcine_airway_tree,
    pose_from_transform,
    predicted_tre_sq_mm2,
    principal_axes,
    register_points,
    simulate_fiducial_registration,
    spheres_in_em,
    transform_from_pose,
    transform_points,
)
from components.registration.study import run_fiducial_study, run_icp_study, summarize_icp

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))


def _random_transform(rng: np.random.Generator, scale_mm: float = 100.0) -> np.ndarray:
    return make_transform(
        Rotation.random(random_state=rng).as_matrix(), rng.uniform(-scale_mm, scale_mm, 3)
    )


# --- eq 2.1 -----------------------------------------------------------------------------------


def test_register_points_is_exact_without_noise():
    rng = np.random.default_rng(1)
    model = rng.uniform(-50.0, 50.0, (12, 3))
    ct2em = _random_transform(rng)
    estimate = register_points(model, transform_points(ct2em, model))
    np.testing.assert_allclose(estimate, ct2em, atol=1e-10)


def test_register_points_matches_scipy_align_vectors_with_weights():
    rng = np.random.default_rng(2)
    model = rng.uniform(-30.0, 30.0, (9, 3))
    scene = transform_points(_random_transform(rng), model) + rng.normal(0.0, 2.0, (9, 3))
    weights = rng.uniform(0.2, 2.0, 9)
    estimate = register_points(model, scene, weights)
    w2 = weights**2
    centroid_model = w2 @ model / w2.sum()
    centroid_scene = w2 @ scene / w2.sum()
    # align_vectors(a, b) minimises sum w |a - R b|^2: our objective uses w_i^2 (eq 2.5).
    reference, _ = Rotation.align_vectors(scene - centroid_scene, model - centroid_model, w2)
    np.testing.assert_allclose(estimate[:3, :3], reference.as_matrix(), atol=1e-10)
    np.testing.assert_allclose(
        estimate[:3, 3], centroid_scene - reference.as_matrix() @ centroid_model, atol=1e-9
    )


def test_reflection_guard_on_coplanar_points_and_mirrored_scene():
    rng = np.random.default_rng(3)
    planar = np.column_stack([rng.uniform(-20.0, 20.0, (6, 2)), np.zeros(6)])
    ct2em = _random_transform(rng)
    estimate = register_points(planar, transform_points(ct2em, planar))
    np.testing.assert_allclose(estimate, ct2em, atol=1e-10)
    # A mirrored scene has an exact improper fit; the guard must still return a rotation.
    model = rng.uniform(-20.0, 20.0, (8, 3))
    mirrored = model * np.array([1.0, 1.0, -1.0])
    rotation = register_points(model, mirrored)[:3, :3]
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)


def test_register_points_rejects_bad_input_with_messages():
    with pytest.raises(RegistrationError, match=r"Expected non-collinear model points"):
        line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
        register_points(line, line)
    with pytest.raises(RegistrationError, match=r"Expected points_scene of the shape"):
        register_points(np.zeros((4, 3)), np.zeros((5, 3)))
    with pytest.raises(RegistrationError, match=r"Expected points_model of shape \(N, 3\)"):
        register_points(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(RegistrationError, match=r"Expected at least 3 points with non-zero"):
        register_points(np.eye(3) * 5, np.eye(3) * 5, weights=[1.0, 0.0, 1.0])
    assert issubclass(RegistrationError, ValueError)


def test_pose_transform_round_trip_is_scalar_last():
    rng = np.random.default_rng(4)
    a2b = _random_transform(rng)
    pose = pose_from_transform(a2b)
    assert pose[6] >= 0.0
    quat = Rotation.from_matrix(a2b[:3, :3]).as_quat()
    np.testing.assert_allclose(np.abs(pose[3:]), np.abs(quat), atol=1e-12)
    np.testing.assert_allclose(transform_from_pose(pose), a2b, atol=1e-12)
    np.testing.assert_allclose(invert_transform(a2b) @ a2b, np.eye(4), atol=1e-12)


# --- eqs 2.5-2.7 by hand --------------------------------------------------------------------


def test_fre_on_a_hand_example():
    model = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    scene = model + np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]])
    assert fiducial_registration_error_mm(np.eye(4), model, scene) == pytest.approx(np.sqrt(3.0))
    # eq 2.5 weights the squares by w_i^2: (1 * 1 + 0.25 * 4 + 1 * 4) / 3 = 2.
    weighted = fiducial_registration_error_mm(np.eye(4), model, scene, [1.0, 0.5, 1.0])
    assert weighted == pytest.approx(np.sqrt(2.0))


def test_fle_from_fre_eq_2_6():
    assert fle_sq_from_fre_sq(3.0, 6) == pytest.approx(4.5)
    assert fle_sq_from_fre_sq(0.0, 28) == 0.0
    with pytest.raises(RegistrationError, match=r"Expected more than 2 fiducials"):
        fle_sq_from_fre_sq(1.0, 2)


def test_predicted_tre_eq_2_7_on_an_octahedron():
    a = 20.0
    octahedron = np.vstack([np.eye(3) * a, -np.eye(3) * a]) + np.array([5.0, -3.0, 7.0])
    axes = principal_axes(octahedron)
    np.testing.assert_allclose(axes.rms_distance_mm, np.sqrt(2.0 / 3.0) * a)
    centroid = axes.centroid_mm
    # At the centroid <TRE^2> = <FLE^2>/N; along a principal axis at distance d,
    # d_k = (0, d, d) and f_k^2 = 2a^2/3, so <TRE^2> = <FLE^2>/6 (1 + d^2/a^2).
    assert predicted_tre_sq_mm2(octahedron, centroid, 6.0) == pytest.approx(1.0)
    d = 50.0
    along_x = centroid + np.array([d, 0.0, 0.0])
    assert predicted_tre_sq_mm2(octahedron, along_x, 6.0) == pytest.approx(1.0 + d**2 / a**2)
    batch = predicted_tre_sq_mm2(octahedron, np.stack([centroid, along_x]), 6.0)
    np.testing.assert_allclose(batch, [1.0, 1.0 + d**2 / a**2])


def test_eq_2_7_agrees_with_monte_carlo_for_iid_fle():
    rng = np.random.default_rng(5)
    chest = ChestModel()
    fiducial = Fiducial()
    model = np.concatenate(
        [transform_points(pose, fiducial.spheres_in_sensor_mm) for pose in place_fiducials(chest)]
    )
    target = np.array([40.0, -20.0, -30.0])
    sigma = 1.5
    ct2em = _random_transform(rng)
    scene_true = transform_points(ct2em, model)
    tre_sq, fre_sq = [], []
    for _ in range(3000):
        noisy = model + sigma * rng.standard_normal(model.shape)
        estimate = register_points(noisy, scene_true)
        fre_sq.append(fiducial_registration_error_mm(estimate, noisy, scene_true) ** 2)
        error = transform_points(estimate, target) - transform_points(ct2em, target)
        tre_sq.append(error @ error)
    fle_sq = 3.0 * sigma**2
    assert np.mean(tre_sq) == pytest.approx(predicted_tre_sq_mm2(model, target, fle_sq), rel=0.08)
    assert np.mean(fre_sq) == pytest.approx((1.0 - 2.0 / len(model)) * fle_sq, rel=0.03)


# --- live fiducials (eqs 2.3-2.4) ---------------------------------------------------------------


def test_fiducial_calibration_round_trip_eqs_2_3_2_4():
    rng = np.random.default_rng(6)
    fiducial = Fiducial()
    sensor2em = _random_transform(rng)
    probed = spheres_in_em(sensor2em, fiducial)
    np.testing.assert_allclose(
        calibrate_spheres_in_sensor(sensor2em, probed), fiducial.spheres_in_sensor_mm, atol=1e-12
    )
    spheres = fiducial.spheres_in_sensor_mm
    assert fiducial.n_spheres == 7
    assert 20.0 <= np.ptp(spheres[:, :2], axis=0).max() <= 30.0
    assert np.linalg.svd(spheres - spheres.mean(0), compute_uv=False)[2] > 1.0  # not coplanar


def test_noise_free_fiducial_registration_is_exact():
    rng = np.random.default_rng(7)
    ct2em = _random_transform(rng)
    result = simulate_fiducial_registration(
        rng, ct2em, place_fiducials(ChestModel()), np.array([30.0, 0.0, 0.0]), FiducialNoise()
    )
    assert len(result.points_ct_mm) == 28
    np.testing.assert_allclose(result.ct2em, ct2em, atol=1e-9)
    assert result.fre_mm < 1e-9
    assert result.true_tre_mm < 1e-9


def test_fiducial_noise_validation():
    with pytest.raises(RegistrationError, match=r"Expected sensor_std_mm >= 0, got -1"):
        FiducialNoise(sensor_std_mm=-1.0)


@cache
def _studies() -> tuple:
    return run_fiducial_study(INDEPENDENT_NOISE, 200, 0), run_fiducial_study(
        LIVE_FIDUCIAL_NOISE, 200, 0
    )


def test_pinned_fre_is_the_seeds_3_to_4_mm():
    for study in _studies():
        assert 3.0 <= study.summary().fre_mean_mm <= 4.0


def test_eq_2_7_holds_for_independent_and_fails_for_shared_errors():
    independent, live = (study.summary() for study in _studies())
    assert independent.ratio == pytest.approx(1.0, abs=0.12)
    assert independent.ratio_nominal == pytest.approx(1.0, abs=0.12)
    assert independent.correlation > 0.2
    # Shared per-fiducial errors average over 4 fiducials, not 28 spheres: eq 2.7 underestimates.
    assert live.ratio > 2.0
    assert live.ratio_nominal > 1.8


def test_studies_are_seeded_and_paired():
    first = run_fiducial_study(LIVE_FIDUCIAL_NOISE, 5, 3)
    again = run_fiducial_study(LIVE_FIDUCIAL_NOISE, 5, 3)
    np.testing.assert_array_equal(first.true_tre_mm, again.true_tre_mm)
    prefix = run_fiducial_study(LIVE_FIDUCIAL_NOISE, 3, 3)
    np.testing.assert_array_equal(prefix.fre_mm, first.fre_mm[:3])


# --- ICP (eq 2.2) --------------------------------------------------------------------------------


def test_icp_recovers_a_known_offset_on_clean_data():
    tree = porcine_airway_tree()
    skeleton, _ = tree.skeleton_points(1.0)
    rng = np.random.default_rng(8)
    ct2em = _random_transform(rng)
    scene = transform_points(ct2em, skeleton[rng.choice(len(skeleton), 400, replace=False)])
    offset = make_transform(
        Rotation.from_rotvec(np.deg2rad([2.0, -1.5, 1.0])).as_matrix(), [3.0, -2.0, 2.5]
    )
    result = icp(scene, skeleton, ct2em @ offset, trim_fraction=1.0, tolerance_mm=1e-9)
    assert result.rms_before_mm > 1.0
    assert result.rms_after_mm < 1e-6
    np.testing.assert_allclose(result.model2scene, ct2em, atol=1e-6)
    assert result.converged


def test_icp_rejects_bad_options():
    points = np.random.default_rng(9).uniform(size=(10, 3))
    with pytest.raises(RegistrationError, match=r"Expected trim_fraction in \(0, 1\]"):
        icp(points, points, np.eye(4), trim_fraction=0.0)
    with pytest.raises(RegistrationError, match=r"Expected at least 3 pairs within"):
        icp(points + 100.0, points, np.eye(4), max_distance_mm=1.0)


def test_pinned_icp_rms_matches_fig_2_12():
    trials = run_icp_study(8, 0)
    summary = summarize_icp(trials)
    assert summary.rms_before_mean_mm == pytest.approx(7.33, abs=0.8)
    assert summary.rms_after_mean_mm == pytest.approx(3.39, abs=0.25)
    assert summary.tre_after_mean_mm < summary.tre_before_mean_mm / 2.0
    assert summary.converged_fraction == 1.0


def test_study_tool_writes_json_and_figures(tmp_path, capsys):
    from registration_study import main

    assert main(["--n", "20", "--n-icp", "2", "--json", "--out", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["tre"]) == {"independent", "live_fiducial"}
    for name in ("fre_distribution.png", "tre_vs_predicted.png", "icp_before_after.png"):
        assert (tmp_path / name).stat().st_size > 10_000
