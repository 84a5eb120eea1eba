"""The Aurora tracker model: 6DOF, 5DOF and 3DOF sensors, mounting, volume, dropouts, presets."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.rotations import (
    join_pose,
    quat_about_z,
    quat_canonical,
    quat_conjugate,
    quat_from_rotvec,
    quat_from_z_axis,
    quat_multiply,
    quat_normalize,
    quat_z_axis,
    rotate_vector,
    split_pose,
)
from components.tracking import AuroraTracker
from components.tracking.aurora import NOISE_PRESETS, edge_noise_factor
from twin.core.component import ComponentContext
from twin.core.errors import ScenarioError

RNG_SEED = 20240613
PERIOD_NS = 25_000_000


def make_tracker(name="tracker", seed=7, **params):
    return AuroraTracker(name, PERIOD_NS, params, ComponentContext(name, seed))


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
    assert np.array_equal(tracker.step(0, {"true_tip2em": truth})["status"], [0.1, 1.0, 6.0])


def test_noise_off_equals_truth_bit_for_bit():
    tracker = make_tracker(noise_std_mm=0.0, noise_std_deg=0.0)
    tracker.initialize(0)
    rng = np.random.default_rng(RNG_SEED)
    for k in range(200):
        truth = truth_pose(rng)
        out = tracker.step(k * 25_000_000, {"true_tip2em": truth})
        assert np.asarray(out["measured_tip2em"]).tobytes() == truth.tobytes()
        assert np.array_equal(out["status"], [0.0, 1.0, 6.0])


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
    with pytest.raises(ScenarioError, match="expected one of 6dof, 5dof, 3dof, got '2dof'"):
        make_tracker(sensor="2dof")
    with pytest.raises(ScenarioError, match="noise_std_mm: expected a number >= 0"):
        make_tracker(noise_std_mm=-1.0)
    with pytest.raises(ScenarioError, match="has no parameter 'noise'"):
        make_tracker(noise=1.0)


# --- compatibility with the earlier 6DOF tracker ---------------------------------------------


def earlier_6dof_stream(truths, name="tracker", seed=7, std_mm=0.1, std_deg=0.2):
    """The 6DOF algorithm before sensors, volumes and dropouts existed, drawing as it did."""
    rng = ComponentContext(name, seed).rng
    out = []
    for truth in truths:
        position, quat = split_pose(truth)
        normals = rng.standard_normal(6)
        position = position + std_mm * normals[:3]
        noise = quat_from_rotvec(np.deg2rad(std_deg) * normals[3:])
        quat = quat_normalize(quat_multiply(quat_normalize(quat), noise))
        out.append(join_pose(position, quat_canonical(quat)))
    return np.array(out)


def as_bytes(outputs):
    """Every output of one step, in port-name order, as bytes (for bit-for-bit comparisons)."""
    return b"".join(np.asarray(outputs[key], dtype=float).tobytes() for key in sorted(outputs))


def run(tracker, truths):
    tracker.initialize(0)
    return [tracker.step(k * PERIOD_NS, {"true_tip2em": truth}) for k, truth in enumerate(truths)]


def test_6dof_stream_is_the_earlier_one_bit_for_bit():
    rng = np.random.default_rng(RNG_SEED)
    truths = [truth_pose(rng) for _ in range(300)]
    expected = earlier_6dof_stream(truths)
    for params in ({}, {"sensor": "6dof", "noise_std_mm": 0.1, "noise_std_deg": 0.2}):
        outs = run(make_tracker(**params), truths)
        measured = np.array([o["measured_tip2em"] for o in outs])
        assert measured.tobytes() == expected.tobytes()
        assert all(np.array_equal(o["status"], [0.1, 1.0, 6.0]) for o in outs)
        axes = np.array([o["axis"] for o in outs])
        assert np.allclose(axes, Rotation.from_quat(expected[:, 3:]).as_matrix()[:, :, 2])


def test_dropouts_do_not_shift_the_noise_draws():
    rng = np.random.default_rng(RNG_SEED)
    truths = [truth_pose(rng) for _ in range(400)]
    expected = earlier_6dof_stream(truths)
    outs = run(make_tracker(dropout_probability=0.3), truths)
    visible = np.array([o["status"][1] for o in outs]) == 1.0
    assert 0 < visible.sum() < len(truths)
    measured = np.array([o["measured_tip2em"] for o in outs])
    assert measured[visible].tobytes() == expected[visible].tobytes()


# --- 5DOF ------------------------------------------------------------------------------------


def axis_truth(rng, roll_rad):
    """A pose with a random position and axis, and the given roll about its own z axis."""
    axis = rng.normal(size=3)
    base = quat_from_z_axis(axis)
    return rng.normal(scale=40.0, size=3), quat_multiply(base, quat_about_z(roll_rad))


@pytest.mark.parametrize(
    "mount",
    [{}, {"offset_mm": [0.0, 0.0, 2.6]}, {"offset_mm": [0.0, 0.0, -8.4], "offset_roll_deg": -13.1}],
)
def test_5dof_is_blind_to_the_true_roll_bit_for_bit(mount):
    def stream(roll_rad, sensor="5dof"):
        rng = np.random.default_rng(RNG_SEED)
        truths = [join_pose(*axis_truth(rng, roll_rad)) for _ in range(300)]
        outs = run(make_tracker(sensor=sensor, **mount), truths)
        return [as_bytes(o) for o in outs]

    reference = stream(0.0)
    for roll in (0.3, -1.7, np.pi / 2, 2.9, 1e-9):
        assert stream(roll) == reference
    # The check has teeth: a 6DOF sensor does see the roll.
    assert stream(0.3, "6dof") != stream(0.0, "6dof")


def test_5dof_orientation_is_the_minimal_rotation_onto_the_measured_axis():
    rng = np.random.default_rng(RNG_SEED)
    truths = [join_pose(*axis_truth(rng, rng.uniform(-np.pi, np.pi))) for _ in range(200)]
    for out in run(make_tracker(sensor="5dof"), truths):
        _, quat = split_pose(out["measured_tip2em"])
        axis = np.asarray(out["axis"])
        assert np.linalg.norm(axis) == pytest.approx(1.0, abs=1e-15)
        assert quat.tobytes() == quat_from_z_axis(axis).tobytes()
        assert quat[2] == 0.0 and quat[3] >= 0.0
        assert np.allclose(quat_z_axis(quat), axis, atol=1e-15)
        assert np.array_equal(out["status"], [0.1, 1.0, 5.0])


def test_5dof_noise_statistics():
    std_deg, n = 0.5, 6000
    tracker = make_tracker(sensor="5dof", noise_std_mm=0.2, noise_std_deg=std_deg)
    position, quat = axis_truth(np.random.default_rng(RNG_SEED), 0.8)
    truth = join_pose(position, quat)
    true_axis = quat_z_axis(quat)
    # The tilt seen in a frame whose z axis is the true axis (any roll of it will do).
    frame = quat_conjugate(quat_from_z_axis(true_axis))
    outs = run(tracker, [truth] * n)
    positions = np.array([split_pose(o["measured_tip2em"])[0] for o in outs])
    tilts = rotate_vector(frame, np.array([o["axis"] for o in outs]))
    angles = np.arctan2(np.linalg.norm(tilts[:, :2], axis=-1), tilts[:, 2])
    std_rad = np.deg2rad(std_deg)
    assert np.allclose((positions - position).std(axis=0), 0.2, rtol=0.05)
    assert np.allclose(tilts[:, :2].std(axis=0), std_rad, rtol=0.05)
    assert np.allclose(tilts[:, :2].mean(axis=0), 0.0, atol=std_rad * 4 / np.sqrt(n))
    # The tilt angle is Rayleigh: mean square 2 sigma^2, mean sigma sqrt(pi / 2).
    assert np.mean(angles**2) == pytest.approx(2 * std_rad**2, rel=0.05)
    assert np.mean(angles) == pytest.approx(std_rad * np.sqrt(np.pi / 2), rel=0.03)


def test_5dof_without_noise_reports_the_true_axis():
    rng = np.random.default_rng(RNG_SEED)
    tracker = make_tracker(sensor="5dof", noise_std_mm=0.0, noise_std_deg=0.0)
    for _ in range(100):
        position, quat = axis_truth(rng, rng.uniform(-np.pi, np.pi))
        out = tracker.step(0, {"true_tip2em": join_pose(position, quat)})
        assert np.allclose(out["axis"], quat_z_axis(quat), rtol=0, atol=1e-7)
        assert np.allclose(out["measured_tip2em"][:3], position, rtol=0, atol=1e-6)


# --- 3DOF ------------------------------------------------------------------------------------


def test_3dof_reports_position_only_with_sigma_f():
    n = 5000
    truth = truth_pose(np.random.default_rng(RNG_SEED))
    outs = run(make_tracker(sensor="3dof"), [truth] * n)
    positions = np.array([split_pose(o["measured_tip2em"])[0] for o in outs])
    errors = positions - truth[:3]
    assert np.allclose(errors.std(axis=0), 0.5, rtol=0.05)
    assert np.allclose(errors.mean(axis=0), 0.0, atol=0.5 * 4 / np.sqrt(n))
    for out in outs[:50]:
        assert np.array_equal(out["measured_tip2em"][3:], [0.0, 0.0, 0.0, 1.0])
        assert np.array_equal(out["status"], [0.5, 1.0, 3.0])
        assert "axis" not in out
    assert make_tracker(sensor="3dof").initialize(0)["status"].tolist() == [0.5, 1.0, 3.0]
    # The 3DOF sensor draws like the others: the same normals as a 6DOF one, scaled.
    six = run(make_tracker(noise_std_mm=0.5), [truth] * 50)
    assert np.allclose([o["measured_tip2em"][:3] for o in six], positions[:50], atol=1e-6)


def test_3dof_noise_can_be_set():
    truth = truth_pose(np.random.default_rng(RNG_SEED))
    out = make_tracker(sensor="3dof", noise_std_mm=0.0).step(0, {"true_tip2em": truth})
    assert np.allclose(out["measured_tip2em"][:3], truth[:3], rtol=0, atol=1e-6)
    assert np.array_equal(out["status"], [0.0, 1.0, 3.0])


# --- mounting offsets ------------------------------------------------------------------------


def test_mounting_offset_against_a_hand_computed_pose():
    # The body is turned 90 deg about the EM x axis: body y -> EM z, body z -> EM -y.
    s = math.sqrt(0.5)
    body = np.array([10.0, 20.0, 30.0, s, 0.0, 0.0, s])
    tracker = make_tracker(
        noise_std_mm=0.0, noise_std_deg=0.0, offset_mm=[1.0, 2.0, 3.0], offset_roll_deg=90.0
    )
    out = tracker.step(0, {"true_tip2em": body})
    position, quat = split_pose(out["measured_tip2em"])
    # Offset (1, 2, 3) in the body frame is (1, -3, 2) in the EM frame.
    assert np.allclose(position, [11.0, 17.0, 32.0], atol=1e-12)
    # Sensor axes: x_s = body y = EM z, y_s = -body x = EM -x, z_s = body z = EM -y.
    expected = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    assert np.allclose(Rotation.from_quat(quat).as_matrix(), expected, atol=1e-12)
    assert np.allclose(out["axis"], [0.0, -1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("sensor", ["6dof", "5dof", "3dof"])
def test_seed_sensor_offsets_recover_the_model_frames(sensor):
    """Eq 4.32 applied to the readings gives back the bodies the sensors are mounted on."""
    l_n, l_t, theta_n = 8.4, 2.6, np.deg2rad(13.1)
    rng = np.random.default_rng(RNG_SEED)
    body = truth_pose(rng)
    p_body, q_body = split_pose(body)
    z_body = quat_z_axis(q_body)
    quiet = {"sensor": sensor, "noise_std_mm": 0.0, "noise_std_deg": 0.0}
    base = make_tracker(offset_mm=[0.0, 0.0, -l_n], offset_roll_deg=-13.1, **quiet)
    tip = make_tracker(offset_mm=[0.0, 0.0, l_t], **quiet)
    p_n, q_n = split_pose(base.step(0, {"true_tip2em": body})["measured_tip2em"])
    p_t, q_t = split_pose(tip.step(0, {"true_tip2em": body})["measured_tip2em"])
    # N = [R_n^s R_z(theta_n), p_n^s + l_n z_n],  T = [R_t^s, p_t^s - l_t z_t]
    assert np.allclose(p_n + l_n * z_body, p_body, atol=1e-6)
    assert np.allclose(p_t - l_t * z_body, p_body, atol=1e-6)
    if sensor == "6dof":
        recovered = Rotation.from_quat(q_n) * Rotation.from_rotvec([0.0, 0.0, theta_n])
        assert (recovered.inv() * Rotation.from_quat(q_body)).magnitude() < 1e-12
        assert (Rotation.from_quat(q_t).inv() * Rotation.from_quat(q_body)).magnitude() < 1e-12


# --- volume, visibility, dropouts ------------------------------------------------------------


def test_outside_the_volume_holds_the_last_visible_sample():
    q = quat_from_z_axis([0.2, 0.1, 1.0])
    path = [join_pose([x, 0.0, 50.0], q) for x in (0.0, 100.0, 240.0, 260.0, 400.0, 251.0, 30.0)]
    for sensor in ("6dof", "5dof", "3dof"):
        outs = run(make_tracker(sensor=sensor), path)
        visible = [o["status"][1] for o in outs]
        assert visible == [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        last_visible = dict(outs[2])
        last_visible["status"] = np.array([outs[2]["status"][0], 0.0, outs[2]["status"][2]])
        for k in (3, 4, 5):
            assert as_bytes(outs[k]) == as_bytes(last_visible)
            assert all(np.all(np.isfinite(v)) for v in outs[k].values())
        assert abs(outs[6]["measured_tip2em"][0] - 30.0) < 2.0


def test_a_sensor_that_starts_outside_reports_the_initial_values():
    tracker = make_tracker(sensor="5dof", volume_center_mm=[0.0, 0.0, 1000.0])
    outs = run(tracker, [join_pose([0.0, 0.0, 10.0], [0.0, 0.0, 0.0, 1.0])] * 3)
    for out in outs:
        assert np.array_equal(out["measured_tip2em"], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        assert np.array_equal(out["axis"], [0.0, 0.0, 1.0])
        assert np.array_equal(out["status"], [0.1, 0.0, 5.0])
    unbounded = make_tracker(volume="unbounded").step(
        0, {"true_tip2em": join_pose([5e4, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])}
    )
    assert np.array_equal(unbounded["status"], [0.1, 1.0, 6.0])


def test_default_volume_contains_the_gelatin_workspace_without_edge_growth():
    q = quat_from_z_axis([0.1, -0.3, 1.0])
    path = [join_pose([0.4 * z, -0.2 * z, z], q) for z in np.linspace(0.0, 150.0, 61)]
    outs = run(make_tracker(), path)
    assert all(np.array_equal(o["status"], [0.1, 1.0, 6.0]) for o in outs)


def test_rms_grows_near_the_faces():
    assert edge_noise_factor(80.0, 50.0, 1.0) == 1.0
    assert edge_noise_factor(50.0, 50.0, 1.0) == 1.0
    assert edge_noise_factor(25.0, 50.0, 1.0) == 1.25
    assert edge_noise_factor(0.0, 50.0, 1.0) == 2.0
    assert edge_noise_factor(0.0, 50.0, 3.0) == 4.0
    assert edge_noise_factor(0.0, 0.0, 1.0) == 1.0
    q = np.array([0.0, 0.0, 0.0, 1.0])
    n = 4000
    # 25 mm inside the +y face of a cube centred at (0, 100, 0): 1.25 times the noise.
    tracker = make_tracker(noise_std_mm=0.2, volume_center_mm=[0.0, 100.0, 0.0])
    outs = run(tracker, [join_pose([0.0, 325.0, 0.0], q)] * n)
    errors = np.array([o["measured_tip2em"][:3] for o in outs]) - [0.0, 325.0, 0.0]
    assert outs[0]["status"].tolist() == [0.25, 1.0, 6.0]
    assert np.allclose(errors.std(axis=0), 0.25, rtol=0.05)


def test_random_dropout_rate_and_hold():
    p, n = 0.2, 5000
    truth = truth_pose(np.random.default_rng(RNG_SEED))
    outs = run(make_tracker(dropout_probability=p), [truth] * n)
    visible = np.array([o["status"][1] for o in outs])
    # Binomial: allow 4 standard deviations.
    assert abs((visible == 0.0).mean() - p) < 4 * np.sqrt(p * (1 - p) / n)
    for k in range(1, n):
        if visible[k] == 0.0:
            assert as_bytes(outs[k]) == as_bytes(
                {**outs[k - 1], "status": [*outs[k - 1]["status"][:1], 0.0, 6.0]}
            )
    always = run(make_tracker(dropout_probability=1.0), [truth] * 10)
    assert all(o["status"][1] == 0.0 for o in always)


# --- presets and determinism -----------------------------------------------------------------


def test_presets_set_the_noise():
    assert NOISE_PRESETS["seed"].noise_std_mm == 0.1
    truth = truth_pose(np.random.default_rng(RNG_SEED))
    seed = run(make_tracker(preset="seed"), [truth] * 50)
    default = run(make_tracker(), [truth] * 50)
    assert all(
        np.asarray(a["measured_tip2em"]).tobytes() == np.asarray(b["measured_tip2em"]).tobytes()
        for a, b in zip(seed, default, strict=True)
    )
    # An explicit std overrides the preset's.
    quiet = make_tracker(preset="aurora_6dof_cube", noise_std_mm=0.0, noise_std_deg=0.0)
    assert quiet.step(0, {"true_tip2em": truth})["measured_tip2em"].tobytes() == truth.tobytes()
    assert make_tracker(sensor="3dof", preset="seed").noise_std_mm == 0.1
    assert make_tracker(sensor="3dof", preset="fluoroscope").noise_std_mm == 0.5


@pytest.mark.parametrize(
    ("sensor", "preset", "rms_mm", "rms_deg"),
    [("6dof", "aurora_6dof_cube", 0.48, 0.30), ("5dof", "aurora_5dof_cube", 0.70, 0.20)],
)
def test_aurora_presets_give_the_quoted_rms(sensor, preset, rms_mm, rms_deg):
    n = 5000
    truth = truth_pose(np.random.default_rng(RNG_SEED))
    p_true, q_true = split_pose(truth)
    outs = run(make_tracker(sensor=sensor, preset=preset), [truth] * n)
    p, q = split_pose(np.array([o["measured_tip2em"] for o in outs]))
    position_rms = np.sqrt(np.mean(np.sum((p - p_true) ** 2, axis=-1)))
    if sensor == "6dof":
        angles = (Rotation.from_quat(q_true).inv() * Rotation.from_quat(q)).magnitude()
    else:
        axes = np.array([o["axis"] for o in outs])
        angles = np.arccos(np.clip(axes @ quat_z_axis(q_true), -1.0, 1.0))
    assert position_rms == pytest.approx(rms_mm, rel=0.03)
    assert np.rad2deg(np.sqrt(np.mean(angles**2))) == pytest.approx(rms_deg, rel=0.03)
    assert outs[0]["status"][0] == pytest.approx(rms_mm / np.sqrt(3.0))


@pytest.mark.parametrize("sensor", ["6dof", "5dof", "3dof"])
def test_same_seed_same_stream_for_every_sensor(sensor):
    rng = np.random.default_rng(RNG_SEED)
    truths = [truth_pose(rng) for _ in range(100)]

    def stream(seed):
        outs = run(make_tracker(seed=seed, sensor=sensor, dropout_probability=0.1), truths)
        return b"".join(as_bytes(o) for o in outs)

    assert stream(7) == stream(7)
    assert stream(7) != stream(8)


def test_new_parameters_are_checked():
    cases = [
        (
            {"sensor": "6dof", "preset": "aurora_5dof_cube"},
            "describes a 5dof sensor, got sensor 6dof",
        ),
        ({"sensor": "3dof", "preset": "aurora_6dof_cube"}, "describes a 6dof sensor"),
        ({"preset": "fancy"}, "expected one of custom, seed, aurora_5dof_cube"),
        ({"offset_mm": [1.0, 2.0]}, r"offset_mm: expected a list of 3 numbers \(mm\)"),
        ({"volume_center_mm": [0.0]}, "volume_center_mm: expected a list of 3"),
        ({"volume_side_mm": 0.0}, "volume_side_mm: expected a number > 0"),
        ({"dropout_probability": 1.5}, r"dropout_probability: expected a number in \[0, 1\]"),
        ({"edge_margin_mm": -1.0}, "edge_margin_mm: expected a number >= 0"),
        ({"volume": "sphere"}, "expected one of cube, unbounded"),
    ]
    for params, message in cases:
        with pytest.raises(ScenarioError, match=message):
            make_tracker(**params)
