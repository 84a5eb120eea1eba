"""The CasADi needle models (seed chapter 4: eqs 4.2-4.6, the kinked tip, the flexure tip of
eqs 4.9-4.25) and their generated C."""

import importlib.util
import math
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.needle import KINDS, NeedleModel, step_functions, substep_count
from components.needle.model import (
    FLEXURE_DEFAULTS,
    FLEXURE_PARAMS,
    PARAM_NAMES,
    HingeLimitError,
    simulate,
)
from components.needle.native import NativeFunction
from twin.core.errors import TwinError

ROOT = Path(__file__).resolve().parents[2]


def load_tool(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / f"tools/{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_generator():
    return load_tool("gen_needle_c")


IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def run(model, x, u, h_s, n):
    for _ in range(n):
        x = model.step(x, u, h_s)
    return x


def test_unicycle_without_rotation_follows_a_circle_of_radius_r_toward_minus_y():
    r, v, h, n = 100.0, 5.0, 0.001, 10_000
    x = run(NeedleModel("unicycle", r), IDENTITY, [v, 0.0], h, n)
    angle = v * h * n / r
    expected_p = [0.0, -r * (1 - np.cos(angle)), r * np.sin(angle)]
    expected_q = Rotation.from_rotvec([angle, 0.0, 0.0]).as_quat()
    np.testing.assert_allclose(x[:3], expected_p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x[3:], expected_q, rtol=0, atol=1e-12)


def test_the_circle_is_in_the_start_frame_of_an_arbitrary_start_pose():
    r, v, h, n = 60.0, 4.0, 0.002, 3000
    start = Rotation.from_euler("zyx", [0.4, -1.1, 2.3])
    p0 = np.array([1.0, -2.0, 3.0])
    x0 = np.concatenate([p0, start.as_quat()])
    x = run(NeedleModel("unicycle", r), x0, [v, 0.0], h, n)
    angle = v * h * n / r
    local = np.array([0.0, -r * (1 - np.cos(angle)), r * np.sin(angle)])
    np.testing.assert_allclose(x[:3], p0 + start.apply(local), rtol=0, atol=1e-9)
    expected = start * Rotation.from_rotvec([angle, 0.0, 0.0])
    assert (Rotation.from_quat(x[3:]) * expected.inv()).magnitude() < 1e-11


def test_rotation_alone_spins_the_tip_about_its_axis_in_place():
    x = run(NeedleModel("unicycle", 100.0), IDENTITY, [0.0, 2.0], 0.001, 500)
    np.testing.assert_allclose(x[:3], 0.0, atol=1e-15)
    np.testing.assert_allclose(x[3:], Rotation.from_rotvec([0, 0, 1.0]).as_quat(), atol=1e-12)


def test_bicycle_with_zero_length_is_the_unicycle():
    rng = np.random.default_rng(3)
    uni, bi = NeedleModel("unicycle", 80.0), NeedleModel("bicycle", 80.0, 0.0)
    x_u = x_b = np.concatenate([rng.normal(size=3), Rotation.random(random_state=4).as_quat()])
    for u in rng.uniform([-2, -6], [8, 6], size=(200, 2)):
        x_u, x_b = uni.step(x_u, u, 0.004), bi.step(x_b, u, 0.004)
    np.testing.assert_allclose(x_b, x_u, rtol=0, atol=1e-12)


def test_bicycle_length_shifts_the_path_along_minus_y_by_l_over_r():
    # pdot = v z_n + l (omega_n x z_n) = v z_n - (l v / r) y_n at the start (eq 4.5).
    r, length, v, h = 100.0, 2.0, 5.0, 1e-4
    x = NeedleModel("bicycle", r, length).step(IDENTITY, [v, 0.0], h)
    np.testing.assert_allclose(x[:3] / h, [0.0, -length * v / r, v], rtol=0, atol=1e-3)


@pytest.mark.parametrize("kind", ["unicycle", "bicycle"])
def test_jacobians_match_central_finite_differences(kind):
    model = NeedleModel(kind, 70.0, 3.0)
    x = np.concatenate([[1.0, 2.0, -3.0], Rotation.from_euler("xyz", [0.3, -0.7, 1.9]).as_quat()])
    u, h, eps = np.array([4.0, 1.5]), 0.01, 1e-6
    a, b = model.jacobians(x, u, h)
    assert a.shape == (7, 7) and b.shape == (7, 2)
    fd_a = np.column_stack(
        [
            (model.step(x + eps * e, u, h) - model.step(x - eps * e, u, h)) / (2 * eps)
            for e in np.eye(7)
        ]
    )
    fd_b = np.column_stack(
        [
            (model.step(x, u + eps * e, h) - model.step(x, u - eps * e, h)) / (2 * eps)
            for e in np.eye(2)
        ]
    )
    np.testing.assert_allclose(a, fd_a, rtol=0, atol=1e-7)
    np.testing.assert_allclose(b, fd_b, rtol=0, atol=1e-7)


def test_step_keeps_a_unit_quaternion():
    x = NeedleModel("bicycle", 20.0, 5.0).step(IDENTITY, [50.0, 30.0], 0.05)
    assert abs(np.linalg.norm(x[3:]) - 1.0) < 1e-15


@pytest.mark.parametrize(
    ("kind", "sizes"),
    [("bicycle", [7, 2, 1, 2]), ("kinked", [7, 2, 1, 2]), ("flexure", [11, 2, 1, 9])],
)
def test_functions_are_named_for_code_generation(kind, sizes):
    functions = step_functions(kind)
    assert [f.name() for f in functions] == [
        f"needle_{kind}_{part}" for part in ("step", "jac_x", "jac_u", "jac_p", "outputs")
    ]
    assert [functions.step.size1_in(i) for i in range(4)] == sizes
    n, m = sizes[0], sizes[3]
    assert functions.jac_p.size_out(0) == (n, m)
    assert functions.outputs.size_out(0) == (15, 1)


def test_unknown_kind_and_bad_radius_are_refused():
    with pytest.raises(ValueError, match="Expected a needle model kind"):
        NeedleModel("tricycle", 100.0)
    with pytest.raises(ValueError, match="Expected radius_mm > 0, got 0"):
        NeedleModel("unicycle", 0.0)
    with pytest.raises(ValueError, match="Expected radius_mm for the unicycle model"):
        NeedleModel("unicycle")
    with pytest.raises(ValueError, match=r"among \('c_p', .*got \['radius_mm'\]"):
        NeedleModel("flexure", radius_mm=100.0)
    with pytest.raises(ValueError, match="Expected c_p in \\[0, 1\\], got 1.5"):
        NeedleModel("flexure", c_p=1.5)
    with pytest.raises(ValueError, match=r"Expected theta_max_rad in \(0, pi/2\), got 2"):
        NeedleModel("flexure", theta_max_rad=2.0)


def test_substep_count_covers_the_step_with_steps_no_longer_than_the_maximum():
    assert substep_count(0.004, 0.001) == 4
    assert substep_count(0.025, 0.001) == 25
    assert substep_count(0.0045, 0.001) == 5
    assert substep_count(0.0005, 0.001) == 1


def test_committed_generated_c_is_up_to_date(tmp_path):
    gen = load_generator()
    gen.generate(tmp_path)
    for name in ("needle_model.c", "needle_model.h"):
        fresh = (tmp_path / name).read_bytes()
        committed = gen.DEFAULT_OUT_DIR / name
        assert committed.is_file() and committed.read_bytes() == fresh, (
            f"{committed} is stale (components/needle/model.py changed): "
            "run python tools/gen_needle_c.py"
        )


def test_the_fmu_model_enumeration_names_the_kinds_in_the_c_order():
    """fmu_needle.c runs needle_<kind>_step for the item value of <kind> (unicycle otherwise)."""
    from fmpy import read_model_description

    md = read_model_description(str(ROOT / "fmus/needle/modelDescription.xml"), validate=False)
    (model,) = [v for v in md.modelVariables if v.name == "model"]
    assert model.type == "Enumeration"
    items = {item.name: int(item.value) for item in model.declaredType.items}
    assert items == {kind: index for index, kind in enumerate(KINDS)}
    assert items == {"unicycle": 0, "bicycle": 1, "kinked": 2, "flexure": 3}
    assert int(model.start) == items["unicycle"]


# --- the flexure-tip and kinked-tip models ---------------------------------------------------

FLEXURE = NeedleModel("flexure")
THETA_MAX = FLEXURE_DEFAULTS["theta_max_rad"]


def z_axis(q):
    return Rotation.from_quat(q).apply([0.0, 0.0, 1.0])


def bent_flexure_state(angle_rad, base=None, p=(0.0, 0.0, 0.0)):
    """Flexure state with the tip bent by ``angle_rad`` about the base's x axis (toward -y)."""
    base = Rotation.identity() if base is None else base
    tip = base * Rotation.from_rotvec([angle_rad, 0.0, 0.0])
    return np.concatenate([p, base.as_quat(), tip.as_quat()])


def test_api_constants_follow_the_contract():
    assert KINDS == ("unicycle", "bicycle", "kinked", "flexure")
    assert FLEXURE_PARAMS == (
        "c_p", "c_n", "c_b", "c_t", "k_x", "k_y", "b", "beta", "theta_max_rad",
    )  # fmt: skip
    assert PARAM_NAMES["flexure"] == FLEXURE_PARAMS
    assert FLEXURE.state_size == 11 and FLEXURE.param_names == FLEXURE_PARAMS
    truth = {"k_x": 1.0, "k_y": 10.0, "c_n": 100.0, "c_b": 200.0, "c_t": 150.0, "c_p": 0.40}
    assert {k: FLEXURE.params[k] for k in truth} == truth  # Table 4.1
    assert FLEXURE.params["beta"] == 0.1
    assert FLEXURE.params["theta_max_rad"] == math.radians(20.0)
    kinked = NeedleModel("kinked")
    assert kinked.params == {"radius_mm": 110.0, "kink_deg": 20.0} and kinked.state_size == 7
    assert issubclass(HingeLimitError, TwinError)


def test_initial_state_puts_every_frame_at_the_start_pose():
    q0 = Rotation.from_euler("xyz", [0.3, 0.2, -1.0]).as_quat()
    x = FLEXURE.initial_state([1.0, 2.0, 3.0], 2.0 * q0)
    np.testing.assert_allclose(x, np.concatenate([[1.0, 2.0, 3.0], q0, q0]), atol=1e-15)
    np.testing.assert_allclose(FLEXURE.tip_pose(x), FLEXURE.base_pose(x), atol=1e-15)
    assert FLEXURE.hinge_angle(x) == 0.0
    assert NeedleModel("unicycle", 50.0).initial_state().tolist() == IDENTITY.tolist()


def test_world_angular_velocity_integrates_as_scipy_rotations():
    """Eq 4.37: qdot = 0.5 [w, 0] (x) q with w in the world frame. With v = 0 and a straight
    hinge only the spin omega z acts, the same on both frames: compare with scipy."""
    base = Rotation.from_euler("zyx", [0.7, -0.4, 1.2])
    x = FLEXURE.initial_state([0.0, 0.0, 0.0], base.as_quat())
    omega, h, n = 1.7, 0.001, 1000
    for _ in range(n):
        x = FLEXURE.step(x, [0.0, omega], h)
    expected = Rotation.from_rotvec(z_axis(base.as_quat()) * omega * h * n) * base
    for q in (x[3:7], x[7:11]):
        assert (Rotation.from_quat(q) * expected.inv()).magnitude() < 1e-12
    assert base.as_matrix()[:, 2] @ z_axis(x[7:11]) == pytest.approx(1.0, abs=1e-15)


def test_bevel_bends_the_tip_toward_minus_y_and_the_base_follows():
    x = FLEXURE.advance(FLEXURE.initial_state(), [5.0, 0.0], 1.0)
    z_t, z_n = z_axis(x[7:11]), z_axis(x[3:7])
    assert z_t[1] < -0.05 and abs(z_t[0]) < 1e-12  # planar bending about +x_t, toward -y
    assert z_n[1] < 0.0 and z_n[1] > z_t[1]  # eq 4.13: the base turns after the tip
    assert x[1] < 0.0 and x[2] > 4.9  # pdot = v v_hat, between z_n and z_t (eq 4.10)
    np.testing.assert_allclose(np.linalg.norm(x[:3]), 5.0, rtol=1e-3)


def test_the_limit_barrier_restores_the_hinge_and_grows_toward_theta_max():
    """Eq 4.24 with the restoring sign (module docstring): alone (v = 0, no spring) it straightens
    a bent hinge, the faster the closer the hinge is to theta_max."""
    barrier_only = NeedleModel("flexure", k_x=0.0, k_y=0.0)
    rates = []
    for angle in (math.radians(5.0), math.radians(15.0), math.radians(19.5)):
        x = bent_flexure_state(angle)
        after = barrier_only.step(x, [0.0, 0.0], 1e-4)
        rates.append((barrier_only.hinge_angle(after) - angle) / 1e-4)
    assert rates[0] < 0 and rates[1] < rates[0] and rates[2] < 10 * rates[1]


def test_the_hinge_stays_below_theta_max_in_the_fig_4_3_steer_without_a_clamp():
    insertion, hinge, model = load_tool("plot_fig_4_3").run()
    assert insertion[-1] == pytest.approx(60.0)
    assert hinge.max() <= THETA_MAX
    assert hinge.max() > math.radians(18.0)  # the barrier is what holds it, not slack
    assert model.params["theta_max_rad"] == THETA_MAX


@pytest.mark.parametrize("speed_mm_per_s", [20.0, 100.0])
def test_the_default_sub_step_holds_the_hinge_at_high_speed(speed_mm_per_s):
    h = 0.004
    states = simulate(
        FLEXURE, lambda t: (speed_mm_per_s, 0.0), h, n_steps=round(30 / speed_mm_per_s / h)
    )
    hinge = np.array([FLEXURE.hinge_angle(x) for x in states])
    assert hinge.max() <= THETA_MAX and hinge.max() > math.radians(19.0)


def test_a_sub_step_that_jumps_past_theta_max_raises_instead_of_clamping():
    x = FLEXURE.advance(FLEXURE.initial_state(), [20.0, 0.0], 0.5)
    with pytest.raises(
        HingeLimitError,
        match=r"^flexure hinge angle 2\d\.\d+ deg passed theta_max 20 deg in an RK4 sub-step of "
        r"0\.1 s \(the eq 4\.24 barrier changes sign there\): use a smaller max_step_s$",
    ):
        for _ in range(20):
            x = FLEXURE.advance(x, [20.0, 0.0], 0.1, max_step_s=0.1)


def test_no_min_max_or_clip_touches_the_hinge_angle():
    """Grep-proof 'never clamp': the model source and the FMU C have no clamp of any kind; the
    one max() in model.py is the sub-step count."""
    sources = {
        "model.py": (ROOT / "components/needle/model.py").read_text(),
        "fmu_needle.c": (ROOT / "fmus/needle/sources/fmu_needle.c").read_text(),
        "needle_model.c": (ROOT / "fmus/needle/sources/needle_model.c").read_text(),
    }
    clamp = re.compile(r"\b(fmin|fmax|clip|clamp|minimum|maximum|casadi_fmin|casadi_fmax)\s*\(")
    for name, text in sources.items():
        assert not clamp.findall(text), name
        calls = [line.strip() for line in text.splitlines() if re.search(r"\b(min|max)\(", line)]
        assert calls == (
            ["return max(1, math.ceil(h_s / max_step_s * (1.0 - 1e-9)))"]
            if name == "model.py"
            else []
        ), name


def test_quaternions_stay_unit_through_a_steer_with_flips():
    t = np.arange(3001) * 0.004
    insertion = 6.0 * t
    roll = np.pi * np.clip(t - 4.0, 0.0, 1.0) + np.pi * np.clip(t - 8.0, 0.0, 1.0)
    for model in (FLEXURE, NeedleModel("kinked"), NeedleModel("bicycle", 60.0, 2.0)):
        states = simulate(model, (insertion, roll), 0.004)
        for start in range(3, model.state_size, 4):
            norms = np.linalg.norm(states[:, start : start + 4], axis=1)
            assert np.max(np.abs(norms - 1.0)) < 1e-14


def test_simulate_takes_cumulative_arrays_or_rates_as_the_fmu_does():
    h = 0.004
    t = np.arange(501) * h
    insertion, roll = 5.0 * t + 0.5 * t**2, 0.8 * np.sin(t)
    states = simulate(FLEXURE, (insertion, roll), h, max_step_s=0.002)
    assert states.shape == (501, 11)
    x = FLEXURE.initial_state()
    for k in range(500):
        u = [(insertion[k + 1] - insertion[k]) / h, (roll[k + 1] - roll[k]) / h]
        x = FLEXURE.advance(x, u, h, 0.002)
    np.testing.assert_array_equal(states[-1], x)
    np.testing.assert_array_equal(
        simulate(FLEXURE, np.column_stack([insertion, roll]), h, max_step_s=0.002), states
    )
    by_rate = simulate(FLEXURE, lambda t_s: (5.0 + t_s, 0.0), h, n_steps=10)
    assert by_rate.shape == (11, 11) and by_rate[-1, 2] > 0.0
    with pytest.raises(ValueError, match="Expected n_steps with a callable u_of_t"):
        simulate(FLEXURE, lambda t_s: (1.0, 0.0), h)
    with pytest.raises(ValueError, match=r"got shape \(3, 5\)"):
        simulate(FLEXURE, np.zeros((3, 5)), h)


def test_flexure_base_follows_a_unicycle_arc_of_radius_b_over_c_n_sin_theta():
    """Section 4.2.2: when the needle progresses along z_n (c_p = 1) and the hinge is steady, the
    base is a unicycle with 1 / r = (c_n / b) |z_n x z_t| (eq 4.13; eq 4.17 reads the direction
    as the unit x_n, i.e. 1 / r = c_n / b at |z_n x z_t| = 1). Tolerance: the curvature to 1e-6
    relative, the 40 mm arc to 1e-6 mm against the unicycle of that r."""
    model = NeedleModel("flexure", c_p=1.0)
    h, v = 0.004, 5.0
    x = model.initial_state()
    for _ in range(round(30.0 / v / h)):  # 30 mm: the hinge settles
        x = model.advance(x, [v, 0.0], h)
    theta = model.hinge_angle(x)
    nxt = model.advance(x, [v, 0.0], h)
    assert abs(model.hinge_angle(nxt) - theta) < 1e-9  # steady
    radius_mm = model.params["b"] / (model.params["c_n"] * 1e-3 * math.sin(theta))
    uni = NeedleModel("unicycle", radius_mm)
    x_u = model.base_pose(x)
    worst = 0.0
    for _ in range(round(40.0 / v / h)):
        x, x_u = model.advance(x, [v, 0.0], h), uni.advance(x_u, [v, 0.0], h)
        worst = max(worst, float(np.max(np.abs(model.base_pose(x) - x_u))))
    assert worst < 1e-6
    assert 100.0 < radius_mm < 200.0  # b = c_n r sin(theta_max) with r = 110 mm: near 110 mm


def test_kinked_tip_is_the_unicycle_with_the_kink_applied_to_the_tip_only():
    kinked, uni = NeedleModel("kinked"), NeedleModel("unicycle", 110.0)
    start = np.concatenate([[1.0, 2.0, 3.0], Rotation.from_euler("xyz", [0.4, 0.1, 2.0]).as_quat()])
    x_k = x_u = start
    for u in ([5.0, 0.0], [5.0, 3.0], [2.0, -1.0]):
        x_k, x_u = kinked.advance(x_k, u, 0.5), uni.advance(x_u, u, 0.5)
    np.testing.assert_array_equal(x_k, x_u)
    np.testing.assert_array_equal(kinked.base_pose(x_k), x_k)
    tip = Rotation.from_quat(x_k[3:]) * Rotation.from_rotvec([math.radians(20.0), 0.0, 0.0])
    assert (Rotation.from_quat(kinked.tip_pose(x_k)[3:]) * tip.inv()).magnitude() < 1e-14
    np.testing.assert_array_equal(kinked.tip_pose(x_k)[:3], x_k[:3])
    assert kinked.hinge_angle(x_k) == pytest.approx(math.radians(20.0), abs=1e-12)
    assert NeedleModel("kinked", kink_deg=0.0).hinge_angle(x_k) == 0.0


def finite_difference(f, at, eps):
    return np.column_stack(
        [(f(at + eps * e) - f(at - eps * e)) / (2 * eps) for e in np.eye(len(at))]
    )


@pytest.mark.parametrize(
    ("kind", "params"),
    [
        ("unicycle", {"radius_mm": 70.0}),
        ("bicycle", {"radius_mm": 70.0, "length_mm": 3.0}),
        ("kinked", {}),
        ("flexure", {}),
    ],
)
def test_state_input_and_parameter_jacobians_match_finite_differences(kind, params):
    model = NeedleModel(kind, **params)
    base = Rotation.from_euler("xyz", [0.3, -0.7, 1.9])
    if kind == "flexure":
        tip = base * Rotation.from_rotvec([0.25, -0.08, 0.02])
        x = np.concatenate([[1.0, 2.0, -3.0], base.as_quat(), tip.as_quat()])
    else:
        x = np.concatenate([[1.0, 2.0, -3.0], base.as_quat()])
    u, h = np.array([4.0, 1.5]), 0.01
    a, b = model.jacobians(x, u, h)
    jac_p = model.param_jacobian(x, u, h)
    n, m = model.state_size, len(model.param_names)
    assert a.shape == (n, n) and b.shape == (n, 2) and jac_p.shape == (n, m)
    p0 = model.param_vector

    def step_with(p):
        return np.asarray(step_functions(kind).step(x, u, h, p)).ravel()

    scale = np.maximum(np.abs(p0), 1.0)
    fd_p = finite_difference(lambda s: step_with(s * scale), p0 / scale, 1e-6) / scale
    np.testing.assert_allclose(
        a, finite_difference(lambda y: model.step(y, u, h), x, 1e-6), atol=1e-7
    )
    np.testing.assert_allclose(
        b, finite_difference(lambda w: model.step(x, w, h), u, 1e-6), atol=1e-7
    )
    np.testing.assert_allclose(jac_p, fd_p, rtol=1e-5, atol=1e-9)
    if kind == "flexure":
        assert np.all(np.any(np.abs(jac_p[:, :6]) > 1e-8, axis=0))  # every pi of eq 4.26 acts


@pytest.mark.parametrize("kind", KINDS)
def test_compiled_step_outputs_and_jacobians_give_casadis_bits(kind):
    model = NeedleModel(kind, 80.0, 3.0) if kind in ("unicycle", "bicycle") else NeedleModel(kind)
    f, p = step_functions(kind), model.param_vector
    rng = np.random.default_rng(11)
    for _ in range(50):
        x = model.initial_state(
            rng.normal(size=3) * 10, Rotation.random(random_state=rng).as_quat()
        )
        x[3:] += rng.normal(size=len(x) - 3) * 1e-3  # off the unit sphere, as a state drifts
        u = rng.normal(size=2) * [5.0, 3.0]
        h = float(rng.uniform(0.001, 0.05))
        x_next, a, b = model.step_and_jacobians(x, u, h)
        reference = {  # CasADi's own evaluation, argument by argument
            "step": np.asarray(f.step(x, u, h, p)).reshape(-1),
            "a": np.asarray(f.jac_x(x, u, h, p)),
            "b": np.asarray(f.jac_u(x, u, h, p)),
            "outputs": np.asarray(f.outputs(x, p)).reshape(-1),
        }
        found = {"step": model.step(x, u, h), "a": a, "b": b, "outputs": model.outputs(x)}
        for name, ref in reference.items():
            got = found[name]
            assert got.shape == ref.shape and got.flags.c_contiguous, name
            assert got.tobytes() == ref.tobytes(), name
        assert x_next.tobytes() == reference["step"].tobytes()
    # with gcc (the FMUs need it too) the calls go through the compiled C
    native = shutil.which("gcc") is not None
    assert all(isinstance(c, NativeFunction) == native for c in model._flat_calls.values())
    assert set(model._flat_calls) == {"step", "step_jac", "outputs"}


def _tiny_function():
    import casadi as ca

    z = ca.SX.sym("z", 2)
    return ca.Function("tiny_twice", [z], [2 * z])


def test_a_damaged_cached_library_is_built_again_and_without_gcc_casadi_is_kept(
    tmp_path, monkeypatch
):
    from components.needle import native

    monkeypatch.setenv(native.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(native, "_LIBRARIES", {})
    function = _tiny_function()
    library = native.compiled_library(function)
    if shutil.which("gcc") is None:
        assert library is None
        return
    (built,) = (tmp_path / "casadi").glob("tiny_twice-*.so")
    damaged = tmp_path / "damaged"
    damaged.write_bytes(b"not a shared library")
    os.replace(damaged, built)  # a new file in its place (the loaded one stays mapped)
    monkeypatch.setattr(native, "_LIBRARIES", {})
    again = native.compiled_library(function)
    assert again is not None
    np.testing.assert_array_equal(
        native.NativeFunction(function, again)(np.array([1.0, 2.0])), [2, 4]
    )
    monkeypatch.setattr(native, "_LIBRARIES", {})
    monkeypatch.setattr(native, "CC", str(tmp_path / "no-such-compiler"))
    assert native.compiled_library(function) is None  # a new digest, nothing to build it with
