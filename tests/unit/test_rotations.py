"""The quaternion and pose helpers of components.rotations, against scipy."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.rotations import (
    dot3,
    join_pose,
    point_in_frame,
    pose_error,
    quat_about_z,
    quat_angle_between,
    quat_canonical,
    quat_conjugate,
    quat_from_rotvec,
    quat_from_z_axis,
    quat_mean,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
    quat_to_rotvec,
    quat_z_axis,
    rotate_vector,
    split_pose,
)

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


def test_about_z_matches_scipy():
    angles = np.linspace(-7.0, 7.0, 29)
    expected = Rotation.from_rotvec(np.outer(angles, [0.0, 0.0, 1.0])).as_quat()
    assert np.allclose(quat_about_z(angles), expected, atol=1e-15)
    assert np.array_equal(quat_about_z(0.0), [0.0, 0.0, 0.0, 1.0])


def test_z_axis_is_the_third_matrix_column(rotations):
    a, _, _ = rotations
    assert np.allclose(quat_z_axis(a.as_quat()), a.as_matrix()[:, :, 2], atol=1e-15)


def test_from_z_axis_is_the_minimal_rotation_onto_the_axis(rotations):
    _, _, rng = rotations
    axes = rng.normal(size=(500, 3))
    axes[:3] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.3, -0.2, -0.9]]
    unit = axes / np.linalg.norm(axes, axis=-1, keepdims=True)
    quat = quat_from_z_axis(axes)
    assert np.allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-15)
    assert np.allclose(quat_z_axis(quat), unit, atol=1e-15)
    # Minimal: it turns about an axis in the xy plane, by the angle between e_z and the axis.
    assert np.all(quat[:, 2] == 0.0) and np.all(quat[:, 3] >= 0.0)
    angles = Rotation.from_quat(quat).magnitude()
    assert np.allclose(angles, np.arccos(np.clip(unit[:, 2], -1.0, 1.0)), atol=1e-7)
    # A pure function of the direction, not the length.
    assert np.allclose(quat_from_z_axis(3.5 * axes), quat, atol=1e-15)
    assert np.array_equal(quat_from_z_axis([0.0, 0.0, 2.0]), [0.0, 0.0, 0.0, 1.0])


def test_from_z_axis_handles_the_antipode():
    assert np.array_equal(quat_from_z_axis([0.0, 0.0, -1.0]), [1.0, 0.0, 0.0, 0.0])
    # Near the antipode the result stays accurate (1 + a_z is not formed by cancellation).
    for tiny in (1e-6, 1e-9, 1e-12):
        axis = np.array([tiny, -0.5 * tiny, -1.0])
        axis /= np.linalg.norm(axis)
        assert np.allclose(quat_z_axis(quat_from_z_axis(axis)), axis, rtol=0, atol=1e-15)
        expected = Rotation.align_vectors([axis], [[0.0, 0.0, 1.0]])[0].as_quat()
        assert quat_angle_between(quat_from_z_axis(axis), expected) < 1e-6
    with pytest.raises(ValueError, match="non-zero length"):
        quat_from_z_axis(np.zeros(3))


# --- single vectors: the fast paths give the stack path's bits ------------------------------


def _awkward_values(rng, n, width):
    """Random vectors of every magnitude, with zeros of both signs, huge and tiny entries."""
    values = rng.normal(size=(n, width)) * np.exp(rng.uniform(-30, 30, size=(n, 1)))
    values[rng.random((n, width)) < 0.05] = 0.0
    values[rng.random((n, width)) < 0.05] = -0.0
    values[rng.random((n, width)) < 0.01] = 1e300
    values[rng.random((n, width)) < 0.01] = 5e-324
    return values


def _same_bits(single, stacked):
    single, stacked = np.asarray(single), np.asarray(stacked)
    assert single.shape == stacked.shape and single.dtype == stacked.dtype
    assert single.tobytes() == stacked.tobytes(), (single, stacked)


def test_single_vectors_give_the_bits_of_the_stack_path():
    rng = np.random.default_rng(RNG_SEED)
    quats = _awkward_values(rng, 3000, 4)
    quats[:1000] = Rotation.random(1000, random_state=rng).as_quat()
    others = _awkward_values(rng, 3000, 4)
    vectors = _awkward_values(rng, 3000, 3)
    with np.errstate(all="ignore"):
        for a, b, v in zip(quats, others, vectors, strict=True):
            _same_bits(quat_multiply(a, b), quat_multiply(a[None], b[None])[0])
            _same_bits(rotate_vector(a, v), rotate_vector(a[None], v[None])[0])
            _same_bits(quat_conjugate(a), quat_conjugate(a[None])[0])
            _same_bits(join_pose(v, a), join_pose(v[None], a[None])[0])
            _same_bits(quat_canonical(a), quat_canonical(a[None])[0])
            _same_bits(quat_to_matrix(a), quat_to_matrix(a[None])[0])
            _same_bits(quat_z_axis(a), quat_z_axis(a[None])[0])
            _same_bits(quat_from_rotvec(v), quat_from_rotvec(v[None])[0])
            _same_bits(quat_from_rotvec(v * 1e-7), quat_from_rotvec(v[None] * 1e-7)[0])
            _same_bits(quat_about_z(v[0]), quat_about_z(v[None, 0])[0])
            _same_bits(quat_angle_between(a, b), quat_angle_between(a[None], b[None])[0])
            pose_a, pose_b = join_pose(v, a), join_pose(b[:3], b)
            for got, want in zip(
                pose_error(pose_a, pose_b), pose_error(pose_a[None], pose_b[None]), strict=True
            ):
                _same_bits(got, np.asarray(want)[0])
            for function, arg in ((quat_normalize, a), (quat_from_z_axis, v)):
                try:
                    expected = function(arg[None])[0]
                except ValueError:
                    with pytest.raises(ValueError, match="finite non-zero"):
                        function(arg)
                else:
                    _same_bits(function(arg), expected)
    for axis in ([0.0, 0.0, -1.0], [0.0, -0.0, -2.0], [1e-300, 0.0, -1.0], [0.0, 0.0, 3.0]):
        _same_bits(quat_from_z_axis(axis), quat_from_z_axis(np.array([axis]))[0])
    # lists and tuples take the same path as arrays
    _same_bits(quat_multiply(list(quats[0]), tuple(others[0])), quat_multiply(quats[0], others[0]))


def test_dot3_sums_in_order_from_zero_and_is_numpys_dot_to_an_ulp():
    rng = np.random.default_rng(RNG_SEED)
    a_all, b_all = _awkward_values(rng, 2000, 3), _awkward_values(rng, 2000, 3)
    with np.errstate(all="ignore"):
        for a, b in zip(a_all, b_all, strict=True):
            a0, a1, a2 = a.tolist()
            b0, b1, b2 = b.tolist()
            assert _bits(dot3(a, b)) == _bits(((0.0 + a0 * b0) + a1 * b1) + a2 * b2)
            reference, scale = float(a @ b), float(np.abs(a) @ np.abs(b))
            if np.isfinite(scale):  # any order of the sum is within its rounding bound
                assert abs(dot3(a, b) - reference) <= 4 * np.finfo(float).eps * scale
    assert _bits(dot3(np.array([-0.0, -0.0, -0.0]), np.array([1.0, 1.0, 1.0]))) == _bits(0.0)


def _bits(x):
    return np.float64(x).tobytes()


def test_quat_mean_matches_scipy_mean_and_ignores_signs(rotations):
    _, _, rng = rotations
    centre = Rotation.from_rotvec([0.3, -0.2, 1.1])
    spread = Rotation.from_rotvec(rng.normal(0.0, 0.05, (100, 3)))
    quats = (centre * spread).as_quat()
    flipped = np.where(rng.random(100)[:, None] < 0.5, -quats, quats)
    expected = (centre * spread).mean().as_quat()
    mean = quat_mean(flipped)
    assert mean @ flipped[0] >= 0.0  # the sign of the first
    assert quat_angle_between(mean, expected) < 1e-9
