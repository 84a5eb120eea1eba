"""The quaternion helpers (against scipy) and the Aurora tracker model."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.rotations import (
    join_pose,
    point_in_frame,
    pose_error,
    quat_angle_between,
    quat_canonical,
    quat_conjugate,
    quat_from_rotvec,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
    quat_to_rotvec,
    rotate_vector,
    split_pose,
)
from components.tracking import AuroraTracker
from twin.component import ComponentContext
from twin.errors import ScenarioError

RNG_SEED = 20240613


@pytest.fixture
def rotations():
    rng = np.random.default_rng(RNG_SEED)
    return Rotation.random(200, random_state=rng), Rotation.random(200, random_state=rng), rng


# --- components.rotations against scipy -----------------------------------------------------


def test_multiply_matches_scipy_composition(rotations):
    a, b, _ = rotations
    product = quat_multiply(a.as_quat(), b.as_quat())
    expected = (a * b).as_quat()
    assert np.allclose(quat_canonical(product), quat_canonical(expected), atol=1e-12)


def test_conjugate_is_scipy_inverse(rotations):
    a, _, _ = rotations
    assert np.allclose(quat_conjugate(a.as_quat()), a.inv().as_quat(), atol=1e-15)


def test_rotate_vector_matches_scipy_apply(rotations):
    a, _, rng = rotations
    vectors = rng.normal(size=(200, 3))
    assert np.allclose(rotate_vector(a.as_quat(), vectors), a.apply(vectors), atol=1e-12)


def test_matrix_and_rotvec_match_scipy(rotations):
    a, _, _ = rotations
    assert np.allclose(quat_to_matrix(a.as_quat()), a.as_matrix(), atol=1e-12)
    assert np.allclose(quat_to_rotvec(a.as_quat()), a.as_rotvec(), atol=1e-10)
    rotvecs = a.as_rotvec()
    assert np.allclose(
        quat_canonical(quat_from_rotvec(rotvecs)), quat_canonical(a.as_quat()), atol=1e-12
    )


def test_small_rotvec_round_trip_keeps_precision():
    rotvec = np.array([1e-9, -2e-9, 3e-10])
    quat = quat_from_rotvec(rotvec)
    assert np.allclose(quat, Rotation.from_rotvec(rotvec).as_quat(), rtol=1e-12, atol=0)
    assert np.allclose(quat_to_rotvec(quat), rotvec, rtol=1e-9, atol=0)


def test_angle_between_matches_scipy_and_ignores_sign(rotations):
    a, b, _ = rotations
    expected = (a.inv() * b).magnitude()
    qa, qb = a.as_quat(), b.as_quat()
    assert np.allclose(quat_angle_between(qa, qb), expected, atol=1e-12)
    assert np.allclose(quat_angle_between(-qa, qb), expected, atol=1e-12)
    assert np.allclose(quat_angle_between(qa, -qa), 0.0, atol=1e-12)
    assert quat_angle_between([0, 0, 0, 1], quat_from_rotvec([0, 0, 1e-8])) == pytest.approx(
        1e-8, rel=1e-9
    )


def test_pose_helpers(rotations):
    a, b, rng = rotations
    positions = rng.normal(scale=50.0, size=(200, 3))
    poses = join_pose(positions, a.as_quat())
    p, q = split_pose(poses)
    assert np.array_equal(p, positions) and np.array_equal(q, a.as_quat())
    points = rng.normal(scale=50.0, size=(200, 3))
    assert np.allclose(point_in_frame(poses, points), a.inv().apply(points - positions))
    other = join_pose(positions + [3.0, 4.0, 0.0], -b.as_quat())
    distance, angle = pose_error(other, poses)
    assert np.allclose(distance, 5.0)
    assert np.allclose(angle, (a.inv() * b).magnitude(), atol=1e-12)


def test_helpers_name_bad_shapes():
    with pytest.raises(ValueError, match=r"Expected a quaternion \[x, y, z, w\]"):
        quat_multiply([1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="Expected a pose"):
        split_pose(np.zeros(6))
    with pytest.raises(ValueError, match="non-zero norm"):
        quat_normalize(np.zeros(4))


# --- AuroraTracker ---------------------------------------------------------------------------


def make_tracker(name="tracker", seed=7, **params):
    return AuroraTracker(name, 25_000_000, params, ComponentContext(name, seed))


def truth_pose(rng):
    rotation = Rotation.random(random_state=rng)
    return join_pose(rng.normal(scale=40.0, size=3), quat_canonical(rotation.as_quat()))


def test_noise_statistics_match_the_parameters():
    tracker = make_tracker(noise_std_mm=0.1, noise_std_deg=0.2)
    tracker.initialize(0)
    truth = truth_pose(np.random.default_rng(RNG_SEED))
    p_true, q_true = split_pose(truth)
    n = 5000
    position_noise = np.empty((n, 3))
    rotation_noise = np.empty((n, 3))
    for k in range(n):
        out = tracker.step(k * 25_000_000, {"true_tip2em": truth})
        p, q = split_pose(out["measured_tip2em"])
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15) and q[3] >= 0.0
        position_noise[k] = p - p_true
        # The noise is composed in the sensor frame: R_measured = R_true exp([n]x).
        rotation_noise[k] = (Rotation.from_quat(q_true).inv() * Rotation.from_quat(q)).as_rotvec()
    # The std of a std estimate from 5000 samples is about 1 %; allow 5 %.
    assert np.allclose(position_noise.std(axis=0), 0.1, rtol=0.05)
    assert np.allclose(np.abs(position_noise.mean(axis=0)), 0.0, atol=0.1 * 4 / np.sqrt(n))
    assert np.allclose(np.rad2deg(rotation_noise.std(axis=0)), 0.2, rtol=0.05)
    assert np.allclose(rotation_noise.mean(axis=0), 0.0, atol=np.deg2rad(0.2) * 4 / np.sqrt(n))
    assert np.array_equal(tracker.step(0, {"true_tip2em": truth})["status"], [0.1, 1.0])


def test_noise_off_equals_truth_bit_for_bit():
    tracker = make_tracker(noise_std_mm=0.0, noise_std_deg=0.0)
    tracker.initialize(0)
    rng = np.random.default_rng(RNG_SEED)
    for k in range(200):
        truth = truth_pose(rng)
        out = tracker.step(k * 25_000_000, {"true_tip2em": truth})
        assert np.asarray(out["measured_tip2em"]).tobytes() == truth.tobytes()
        assert np.array_equal(out["status"], [0.0, 1.0])


def test_noise_off_gives_canonical_sign_by_exact_negation():
    tracker = make_tracker(noise_std_mm=0.0, noise_std_deg=0.0)
    truth = np.array([1.0, 2.0, 3.0, 0.1, -0.7, 0.1, -0.7])
    truth[3:] /= np.linalg.norm(truth[3:])
    out = np.asarray(tracker.step(0, {"true_tip2em": truth})["measured_tip2em"])
    assert out[:3].tobytes() == truth[:3].tobytes()
    assert out[3:].tobytes() == (-truth[3:]).tobytes()


def test_position_noise_alone_leaves_orientation_untouched():
    tracker = make_tracker(noise_std_mm=0.5, noise_std_deg=0.0)
    truth = truth_pose(np.random.default_rng(RNG_SEED))
    out = np.asarray(tracker.step(0, {"true_tip2em": truth})["measured_tip2em"])
    assert out[3:].tobytes() == truth[3:].tobytes()
    assert not np.array_equal(out[:3], truth[:3])


def test_same_seed_and_name_give_the_same_stream():
    truth = truth_pose(np.random.default_rng(RNG_SEED))

    def stream(name, seed):
        tracker = make_tracker(name=name, seed=seed)
        tracker.initialize(0)
        return np.array(
            [tracker.step(k, {"true_tip2em": truth})["measured_tip2em"] for k in range(50)]
        )

    first = stream("tracker", 7)
    assert np.array_equal(first, stream("tracker", 7))
    assert not np.array_equal(first, stream("tracker", 8))
    assert not np.array_equal(first, stream("tracker2", 7))


def test_parameters_are_checked():
    with pytest.raises(ScenarioError, match="expected one of 6dof, got '5dof'"):
        make_tracker(sensor="5dof")
    with pytest.raises(ScenarioError, match="noise_std_mm: expected a number >= 0"):
        make_tracker(noise_std_mm=-1.0)
    with pytest.raises(ScenarioError, match="has no parameter 'noise'"):
        make_tracker(noise=1.0)
