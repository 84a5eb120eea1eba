"""The truth world of issue 14: each source alone (the helical torsion, the needle's tissue
curvature, the tracker's static field error and metal distortion, the launch joint, the
heartbeat and the breathing scope tip, the measured targeting error)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.lung.cardiac import BeatingTissueCoupling
from components.needle.scoring import MeasuredTargetingScorer
from components.needle.tissue import TissueCurvature
from components.planning.launch import LaunchJoint
from components.rotations import join_pose, quat_about_z, quat_multiply, quat_z_axis
from components.tracking.distortion import DistortedAuroraTracker
from components.truth.setting import curvature_parameters, off_overrides
from twin.core.component import ComponentContext
from twin.core.errors import FmuError, ScenarioError
from twin.fmu.wrapper import FmuComponent

PERIOD_NS = 4_000_000
DT_S = PERIOD_NS * 1e-9


def run_fmu(path, inputs, initial=None, **params):
    """Outputs of an FMU (dict of arrays per step) for a list of input dicts."""
    fmu = FmuComponent("fmu", PERIOD_NS, {"fmu": str(path), **params}, ComponentContext("fmu", 0))
    if initial:
        fmu.set_initial_inputs({k: np.array([v]) for k, v in initial.items()})
    rows = []
    try:
        fmu.initialize(0)
        for n, values in enumerate(inputs):
            out = fmu.step(n * PERIOD_NS, {k: np.array([v]) for k, v in values.items()})
            rows.append({k: np.array(v) for k, v in out.items()})
    finally:
        fmu.terminate()
    return rows


# --- the helical torsion truth (torsion FMU, model helical) -----------------------------------


def helical_twist_deg(path, base_deg, insertion_mm, **params):
    rows = run_fmu(
        path,
        [
            {"base_roll_rad": math.radians(b), "insertion_mm": s}
            for b, s in zip(base_deg, insertion_mm, strict=True)
        ],
        initial={"base_roll_rad": 0.0, "insertion_mm": insertion_mm[0]},
        model="helical",
        **params,
    )
    return np.array([math.degrees(r["twist_rad"][0]) for r in rows])


def turning(rate_deg_per_s, seconds, insertion_mm, speed_mm_per_s=0.0):
    n = round(seconds / DT_S)
    base = rate_deg_per_s * DT_S * np.arange(1, n + 1)
    return base, insertion_mm + speed_mm_per_s * DT_S * np.arange(n)


def test_helical_breaks_away_at_the_asymmetric_edges_217_and_29_deg(built_fmus):
    path = built_fmus["torsion"].path
    right = helical_twist_deg(path, *turning(90.0, 4.0, 35.0))
    left = helical_twist_deg(path, *turning(-90.0, 4.0, 35.0))
    # the largest twist before the first slip is the break-away, C_r and -C_l at 35 mm
    assert right.max() == pytest.approx(29.0, abs=0.5)
    assert left.min() == pytest.approx(-217.0, abs=0.5)
    # while slipping the kinetic friction (0.9) holds the twist a little inside the edge
    assert -217.0 < left[-100:].mean() < -180.0


def test_helical_band_grows_with_the_inserted_length_as_fig_3_4(built_fmus):
    path = built_fmus["torsion"].path
    widths = {}
    for s in (0.0, 75.0):
        right = helical_twist_deg(path, *turning(90.0, 4.0, s))
        left = helical_twist_deg(path, *turning(-90.0, 4.0, s))
        widths[s] = right.max() - left.min()
    # Fig 3.4: the band nearly doubles from the start to the final insertion (80 -> 150)
    assert widths[75.0] / widths[0.0] == pytest.approx(150.0 / 80.0, rel=0.01)


def test_helical_windup_persists_while_inserting_and_isotropic_contact_would_release_it(
    built_fmus,
):
    path = built_fmus["torsion"].path
    held = helical_twist_deg(path, *turning(-360.0, 2.0, 35.0))
    inserting = helical_twist_deg(path, *turning(-360.0, 2.0, 35.0, speed_mm_per_s=5.0))
    isotropic = helical_twist_deg(
        path, *turning(-360.0, 2.0, 35.0, speed_mm_per_s=5.0), **{"helical.axial_coupling": 1.0}
    )
    # the steady lag turning left at lambda2 while inserting at lambda1: kept (>= 95 %) ...
    assert inserting[-50:].mean() <= 0.95 * held[-50:].mean()
    # ... where the isotropic contact (stick_slip's law) releases a third of it
    assert isotropic[-50:].mean() > 0.75 * held[-50:].mean()


def test_helical_releases_an_edge_twist_slowly_and_none_at_the_middle(built_fmus):
    path = built_fmus["torsion"].path
    n_turn, n_insert = round(300 / 90 / DT_S), round(2.0 / DT_S)
    base = np.concatenate([-90.0 * DT_S * np.arange(1, n_turn + 1), np.full(n_insert, -300.0)])
    insertion = np.concatenate([np.full(n_turn, 30.0), 30.0 + 5.0 * DT_S * np.arange(n_insert)])
    twist = helical_twist_deg(path, base, insertion)
    released = twist[-1] - twist[n_turn - 1]
    # a 10 mm segment from the left edge releases most of its way to the middle (-90 deg here)
    assert 0.7 < released / (twist[n_turn - 1] + 90.1) * -1.0 < 1.0
    # at the middle of the band (the spring's rest twist) the tip only follows the rest twist,
    # which grows with the band by 8 deg over these 10 mm (it creeps about half of that)
    middle = -0.5 * (217.0 - 29.0) * (1 + 30.0 / 85.714285) / (1 + 35.0 / 85.714285)
    turn_to_middle = np.concatenate([np.linspace(0.0, middle, 200), np.full(n_insert, middle)])
    at_middle = helical_twist_deg(
        path,
        turn_to_middle,
        np.concatenate([np.full(200, 30.0), 30.0 + 5.0 * DT_S * np.arange(n_insert)]),
    )
    assert abs(at_middle[-1] - at_middle[199]) < 5.0


def test_helical_friction_scale_input_scales_the_whole_band(built_fmus):
    path = built_fmus["torsion"].path

    def edges(scale):
        rows = []
        for sign in (1.0, -1.0):
            base, insertion = turning(sign * 90.0, 4.0, 35.0)
            out = run_fmu(
                path,
                [
                    {"base_roll_rad": math.radians(b), "insertion_mm": s, "friction_scale": scale}
                    for b, s in zip(base, insertion, strict=True)
                ],
                initial={"base_roll_rad": 0.0, "insertion_mm": 35.0, "friction_scale": scale},
                model="helical",
            )
            twist = np.degrees([r["twist_rad"][0] for r in out])
            rows.append(twist.max() if sign > 0 else twist.min())
        return np.array(rows)

    np.testing.assert_allclose(edges(1.3), 1.3 * edges(1.0), rtol=0.01)
    with pytest.raises(FmuError, match=r"friction_scale: expected a finite value > 0, got 0"):
        edges(0.0)


def test_helical_refuses_a_kinetic_friction_above_the_static(built_fmus):
    # the declared range [0, 1] refuses it in the wrapper, before the FMU's own check
    with pytest.raises(FmuError, match=r"helical.kinetic_ratio: expected a number in \[0, 1\]"):
        helical_twist_deg(
            built_fmus["torsion"].path, [1.0], [0.0], **{"helical.kinetic_ratio": 1.2}
        )


# --- the needle's curvature_scale input ----------------------------------------------------------


def needle_path(path, scale, model="unicycle", n=500, **params):
    rows = run_fmu(
        path,
        [
            {"insertion_mm": 5.0 * DT_S * (k + 1), "roll_rad": 0.0, "curvature_scale": scale}
            for k in range(n)
        ],
        model=model,
        **params,
    )
    return np.array([r["tip2em"][:3] for r in rows])


def test_curvature_scale_divides_the_radius(built_fmus):
    path = built_fmus["needle"].path
    scaled = needle_path(path, 2.0, radius_mm=100.0)
    direct = needle_path(path, 1.0, radius_mm=50.0)
    np.testing.assert_allclose(scaled, direct, rtol=0, atol=1e-9)


def test_curvature_scale_one_leaves_the_flexure_bit_for_bit(built_fmus):
    path = built_fmus["needle"].path
    fmu = FmuComponent(
        "n", PERIOD_NS, {"fmu": str(path), "model": "flexure"}, ComponentContext("n", 0)
    )
    try:
        fmu.initialize(0)
        plain = [
            fmu.step(k * PERIOD_NS, {"insertion_mm": np.array([0.02 * (k + 1)])})["tip2em"].copy()
            for k in range(200)
        ]
    finally:
        fmu.terminate()
    np.testing.assert_array_equal(
        needle_path(path, 1.0, model="flexure", n=200), np.array(plain)[:, :3]
    )


def test_curvature_scale_tightens_the_settled_flexure_curvature(built_fmus):
    path = built_fmus["needle"].path
    table_4_3 = {"k_x": 1.0361, "k_y": 121.1273, "c_n": 2848.1, "c_b": 1449.9, "c_t": 418.9384}
    table_4_3 |= {"c_p": 0.1176, "b": 107.0}

    def settled_radius(scale):
        p = needle_path(path, scale, model="flexure", n=4000, **table_4_3)[-1500:]
        a, b, c = p[0], p[len(p) // 2], p[-1]
        area = np.linalg.norm(np.cross(b - a, c - a)) / 2
        return np.linalg.norm(a - b) * np.linalg.norm(b - c) * np.linalg.norm(c - a) / (4 * area)

    r1, r2 = settled_radius(1.0), settled_radius(1.65)
    # b = c_n (110 mm) sin(20 deg): the hinge settles at about 19 deg, the base at 115 mm
    assert r1 == pytest.approx(115.4, rel=0.01)
    assert r1 / r2 == pytest.approx(1.65, rel=0.03)


def test_curvature_scale_must_be_positive(built_fmus):
    with pytest.raises(FmuError, match=r"curvature_scale: expected a finite value > 0, got 0"):
        needle_path(built_fmus["needle"].path, 0.0, n=1)


# --- TissueCurvature -----------------------------------------------------------------------------


def curvature(seed=0, **params):
    c = TissueCurvature("curvature", PERIOD_NS, params, ComponentContext("curvature", seed))
    c.initialize(0)
    return c


def profile(component, lengths):
    return np.array(
        [component.step(0, {"insertion_mm": np.array([s])})["curvature_scale"][0] for s in lengths]
    )


def test_homogeneous_tissue_is_the_mean_scale_everywhere():
    np.testing.assert_array_equal(profile(curvature(mean_scale=1.65), [0, 10, 75]), 1.65)


def test_per_insertion_draws_are_lognormal_and_seeded():
    draws = np.array([curvature(seed, per_insertion_std=0.1).scale_at(0.0) for seed in range(400)])
    assert np.std(np.log(draws)) == pytest.approx(0.1, rel=0.15)
    assert curvature(7, per_insertion_std=0.1).scale_at(0.0) == curvature(
        7, per_insertion_std=0.1
    ).scale_at(0.0)


def test_friction_spread_is_one_lognormal_draw_per_insertion_after_the_profile():
    draws = np.array([curvature(seed, friction_std=0.15).friction for seed in range(400)])
    assert np.std(np.log(draws)) == pytest.approx(0.15, rel=0.15)
    c = curvature(5, friction_std=0.15, layer_length_mm=10.0, layer_std=0.2)
    out = c.step(0, {"insertion_mm": np.array([30.0])})
    assert out["friction_scale"][0] == c.friction != 1.0
    # drawn after the curvature profile: the seed's profile does not depend on the spread
    plain = curvature(5, layer_length_mm=10.0, layer_std=0.2)
    assert plain.scale_at(30.0) == c.scale_at(30.0)


@pytest.mark.parametrize("tissue", ["exvivo", "invivo"])
def test_curvature_off_is_the_mean_scale_one_for_every_seed(tissue):
    # the lung's layer_std (0.15) drew one random factor per insertion even with no layers
    off = off_overrides("curvature", "lung5dof", 77.0)
    params = {**curvature_parameters(tissue)}
    params.update({key.partition(".")[2]: value for key, value in off.items()})
    for seed in range(20):
        np.testing.assert_array_equal(profile(curvature(seed, **params), [0, 10, 40, 75]), 1.0)


def test_layers_and_septa_vary_the_scale_along_the_path():
    lengths = np.arange(0.0, 200.0, 0.1)
    c = curvature(3, layer_length_mm=10.0, layer_std=0.2)
    values = profile(c, lengths)
    jumps = np.count_nonzero(np.diff(values))
    assert 10 <= jumps <= 35  # about 200 / 10 layer edges
    s = curvature(3, septum_spacing_mm=[10.0, 25.0], septum_width_mm=1.0, septum_factor=2.0)
    inside = profile(s, lengths) == 2.0
    assert 0.03 < inside.mean() < 0.12  # 1 mm in every 10-25 mm
    with pytest.raises(ScenarioError, match=r"septum_spacing_mm: expected \[0, 0\]"):
        curvature(septum_spacing_mm=[20.0, 10.0])


# --- the tracker's static field error and metal distortion --------------------------------------


def tracker(seed=0, **params):
    t = DistortedAuroraTracker("tracker", 25_000_000, params, ComponentContext("tracker", seed))
    t.initialize(0)
    return t


def test_volume_error_has_the_specified_rms_and_is_static():
    t = tracker(field_error_mm=0.7, field_error_deg=0.2)
    rng = np.random.default_rng(1)
    points = rng.uniform(-250.0, 250.0, (3000, 3))
    errors = np.array([t.static_error(p)[0] for p in points])
    assert np.sqrt(np.mean(np.sum(errors**2, axis=1))) == pytest.approx(0.7, rel=0.15)
    np.testing.assert_array_equal(t.static_error(points[0])[0], errors[0])
    # smooth: 1 mm apart the error differs by far less than its size
    assert np.linalg.norm(t.static_error(points[0] + 1.0)[0] - errors[0]) < 0.05


def test_metal_distortion_falls_with_the_cube_of_the_distance():
    t = tracker(metal_error_mm=1.0, metal_center_mm=[0.0, 0.0, 0.0], metal_reference_mm=10.0)
    sizes = [np.linalg.norm(t.static_error(np.array([0.0, 0.0, d]))[0]) for d in (5, 10, 20, 40)]
    np.testing.assert_allclose(sizes, [1.0, 1.0, 0.125, 0.015625], rtol=1e-12)


def test_distorted_5dof_sensor_stays_blind_to_the_true_roll():
    def reports(roll):
        t = tracker(1, sensor="5dof", field_error_mm=0.7, field_error_deg=0.2, metal_error_mm=1.0)
        rng = np.random.default_rng(5)
        out = []
        for _ in range(50):
            axis_quat = Rotation.from_rotvec(rng.normal(scale=0.5, size=3)).as_quat()
            pose = join_pose(
                rng.normal(scale=30.0, size=3), quat_multiply(axis_quat, quat_about_z(roll))
            )
            out.append(t.step(0, {"true_tip2em": pose})["measured_tip2em"].tolist())
        return out

    assert reports(0.4) == reports(-2.2)


def test_latency_delays_every_output_by_its_frames():
    # output k of a tracker with n frames of latency is output k - n of the same tracker without
    # (the same seed: the noise and dropout streams are drawn alike); nothing before frame n
    rng = np.random.default_rng(8)
    poses = [
        join_pose(
            rng.normal(scale=30.0, size=3), Rotation.from_rotvec(rng.normal(size=3)).as_quat()
        )
        for _ in range(12)
    ]
    params = {"field_error_mm": 0.7, "metal_error_mm": 1.0, "dropout_probability": 0.2}
    now = tracker(6, **params)
    late = tracker(6, latency_frames=3, **params)
    direct = [now.step(0, {"true_tip2em": p}) for p in poses]
    delayed = [late.step(0, {"true_tip2em": p}) for p in poses]
    assert delayed[:3] == [{}, {}, {}]
    for k in range(3, len(poses)):
        assert delayed[k].keys() == direct[k - 3].keys()
        for port, value in direct[k - 3].items():
            np.testing.assert_array_equal(delayed[k][port], value)
    assert any(
        not np.array_equal(delayed[k]["measured_tip2em"], direct[k]["measured_tip2em"])
        for k in range(3, len(poses))
        if "measured_tip2em" in direct[k] and "measured_tip2em" in delayed[k]
    )


def test_a_moving_metal_moves_its_distortion_with_it():
    params = {
        "noise_std_mm": 0.0,
        "noise_std_deg": 0.0,
        "metal_error_mm": 1.0,
        "metal_error_deg": 1.0,
        "metal_reference_mm": 10.0,
        "metal_center_mm": [0.0, 0.0, -10.0],
        "metal_moves": True,
    }
    tip = np.array([5.0, -3.0, 12.0])
    pose = join_pose(tip, quat_about_z(0.3))

    def error(metal2em, at=tip):
        t = tracker(2, **params)
        out = t.step(0, {"true_tip2em": join_pose(at, quat_about_z(0.3)), "metal2em": metal2em})
        return np.asarray(out["measured_tip2em"][:3]) - at

    near = error(np.array([5.0, -3.0, 12.0]))  # metal 10 mm below the tip: the full 1 mm
    assert np.linalg.norm(near) == pytest.approx(1.0, rel=1e-9)
    far = error(np.array([5.0, -3.0, 2.0]))  # 20 mm: (10 / 20)^3
    assert np.linalg.norm(far) == pytest.approx(0.125, rel=1e-9)
    np.testing.assert_allclose(far, near * 0.125, rtol=1e-9)
    # metal and tip moved together: the same error
    shifted = error(np.array([25.0, 17.0, 32.0]), at=tip + 20.0)
    np.testing.assert_allclose(shifted, near, atol=1e-12)
    fixed = tracker(2, **{**params, "metal_moves": False})  # metal at metal_center_mm: 22 mm away
    out = fixed.step(0, {"true_tip2em": pose, "metal2em": np.array([5.0, -3.0, 12.0])})
    assert np.linalg.norm(np.asarray(out["measured_tip2em"][:3]) - tip) < 0.2


def test_no_distortion_is_the_plain_tracker_bit_for_bit():
    from components.tracking.aurora import AuroraTracker

    plain = AuroraTracker("tracker", 25_000_000, {}, ComponentContext("tracker", 3))
    plain.initialize(0)
    t = tracker(3)
    pose = join_pose([1.0, 2.0, 30.0], Rotation.from_rotvec([0.1, 0.2, 0.3]).as_quat())
    for _ in range(5):
        a = plain.step(0, {"true_tip2em": pose})["measured_tip2em"]
        b = t.step(0, {"true_tip2em": pose})["measured_tip2em"]
        np.testing.assert_array_equal(a, b)


def test_trackers_of_one_coil_share_its_field_error():
    a = DistortedAuroraTracker(
        "tracker", 25_000_000, {"field_error_mm": 0.7}, ComponentContext("tracker", 4)
    )
    b = DistortedAuroraTracker(
        "tracker5",
        25_000_000,
        {"field_error_mm": 0.7, "sensor": "5dof", "field_stream": "tracker"},
        ComponentContext("tracker5", 4),
    )
    other = DistortedAuroraTracker(
        "tracker5", 25_000_000, {"field_error_mm": 0.7}, ComponentContext("tracker5", 4)
    )
    p = np.array([10.0, -20.0, 40.0])
    np.testing.assert_array_equal(a.static_error(p)[0], b.static_error(p)[0])
    assert np.linalg.norm(a.static_error(p)[0] - other.static_error(p)[0]) > 1e-3


# --- the launch joint ----------------------------------------------------------------------------


def test_launch_joint_tilts_the_launch_axis_by_the_drawn_error():
    tilts = []
    for seed in range(300):
        j = LaunchJoint(
            "launch", PERIOD_NS, {"launch_tilt_std_deg": 3.0}, ComponentContext("launch", seed)
        )
        j.initialize(0)
        out = j.step(0, {"tip2launch": np.array([0.0, 0.0, 50.0, 0.0, 0.0, 0.0, 1.0])})
        axis = quat_z_axis(out["tip2out"][3:])
        tilts.append(math.degrees(math.acos(min(axis[2], 1.0))))
        # the tip 50 mm along the launch axis lies on the tilted axis
        np.testing.assert_allclose(out["tip2out"][:3], 50.0 * axis, atol=1e-9)
    # a 2D normal tilt of 3 deg per component: RMS angle 3 sqrt(2)
    assert np.sqrt(np.mean(np.square(tilts))) == pytest.approx(3.0 * math.sqrt(2.0), rel=0.1)


# --- the heartbeat and the breathing scope tip ---------------------------------------------------


def coupling_outputs(params, times_s, volume_ml=750.0, insertion_mm=30.0):
    c = BeatingTissueCoupling("tissue", PERIOD_NS, params, ComponentContext("tissue", 2))
    c.initialize(0)
    tip = join_pose([0.0, 0.0, 30.0], [0.0, 0.0, 0.0, 1.0])
    rows = [
        c.step(
            round(t * 1e9),
            {
                "needle_tip2tissue": tip,
                "volume_ml": np.array([volume_ml]),
                "insertion_mm": np.array([insertion_mm]),
            },
        )
        for t in times_s
    ]
    return c, rows


def test_the_heartbeat_moves_tip_and_target_together_at_the_heart_rate():
    params = {
        "cardiac_amplitude_mm": 2.0,
        "heart_distance_mm": [30.0, 30.0],
        "heart_rate_bpm": 60.0,
    }
    c, rows = coupling_outputs(params, np.arange(0.0, 2.0, 0.004))
    tips = np.array([r["tip2em"][:3] for r in rows])
    targets = np.array([r["target2em"] for r in rows])
    amplitude = 2.0 * math.exp(-1.0)
    assert np.max(np.linalg.norm(tips - tips.mean(axis=0), axis=1)) == pytest.approx(
        amplitude, rel=0.01
    )
    np.testing.assert_allclose(tips - tips[0], targets - targets[0], atol=1e-12)
    # one beat a second: the motion repeats after 1 s
    np.testing.assert_allclose(tips[250], tips[0], atol=1e-9)


def test_a_following_scope_tip_cuts_the_slide_along_the_shaft():
    axial = {"ap_mm": 0.0, "lr_mm": 0.0, "cc_apex_mm": 4.0, "cc_base_mm": 4.0, "dorsal_gain": 0.0}
    _, fixed = coupling_outputs(axial, [0.0], volume_ml=0.0)
    _, half = coupling_outputs({**axial, "scope_follow": 0.5}, [0.0], volume_ml=0.0)
    assert abs(fixed[0]["tissue_slide_mm"][0]) > 1.0
    assert half[0]["tissue_slide_mm"][0] == pytest.approx(0.5 * fixed[0]["tissue_slide_mm"][0])
    assert half[0]["effective_insertion_mm"][0] == pytest.approx(
        30.0 - half[0]["tissue_slide_mm"][0]
    )


# --- the measured targeting error ----------------------------------------------------------------


def test_measured_error_uses_the_last_visible_sample_only():
    s = MeasuredTargetingScorer("scorer", 25_000_000, {}, ComponentContext("scorer", 0))
    s.initialize(0)
    assert math.isnan(s.metrics()["measured_error_mm"])
    target = np.array([0.0, 0.0, 50.0])
    pose = np.array([3.0, 4.0, 50.0, 0.0, 0.0, 0.0, 1.0])
    s.step(0, {"measured_tip2em": pose, "status": np.array([0.1, 1.0, 5.0]), "target": target})
    hidden = np.array([30.0, 40.0, 50.0, 0.0, 0.0, 0.0, 1.0])
    s.step(1, {"measured_tip2em": hidden, "status": np.array([0.1, 0.0, 5.0]), "target": target})
    assert s.metrics()["measured_error_mm"] == pytest.approx(5.0)


def test_the_measured_error_waits_for_a_target_and_a_run_that_never_began_has_none():
    s = MeasuredTargetingScorer("scorer", 25_000_000, {}, ComponentContext("scorer", 0))
    assert math.isnan(s.metrics()["measured_error_mm"])  # never initialized: no AttributeError
    s.initialize(0)
    pose = np.array([3.0, 4.0, 50.0, 0.0, 0.0, 0.0, 1.0])
    visible = np.array([0.1, 1.0, 5.0])
    unknown = np.full(3, np.nan)  # the registered target before the registration
    assert s.step(0, {"measured_tip2em": pose, "status": visible, "target": unknown}) == {}
    assert math.isnan(s.metrics()["measured_error_mm"])
    target = np.array([0.0, 0.0, 50.0])
    out = s.step(1, {"measured_tip2em": pose, "status": visible, "target": target})
    assert out["measured_error"][0] == pytest.approx(5.0)
