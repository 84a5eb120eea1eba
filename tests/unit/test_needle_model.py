"""The CasADi needle model (seed eqs 4.2-4.6) and its generated C."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.needle import KINDS, NeedleModel, step_functions, substep_count

ROOT = Path(__file__).resolve().parents[2]


def load_generator():
    spec = importlib.util.spec_from_file_location("gen_needle_c", ROOT / "tools/gen_needle_c.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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


def test_functions_are_named_for_code_generation():
    step, jac_x, jac_u = step_functions("bicycle")
    assert (step.name(), jac_x.name(), jac_u.name()) == (
        "needle_bicycle_step",
        "needle_bicycle_jac_x",
        "needle_bicycle_jac_u",
    )
    assert [step.size1_in(i) for i in range(4)] == [7, 2, 1, 2]


def test_unknown_kind_and_bad_radius_are_refused():
    with pytest.raises(ValueError, match="Expected a needle model kind"):
        NeedleModel("tricycle", 100.0)
    with pytest.raises(ValueError, match="Expected radius_mm > 0, got 0"):
        NeedleModel("unicycle", 0.0)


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
    """fmu_needle.c runs needle_bicycle_step for item value 1, the unicycle otherwise."""
    from fmpy import read_model_description

    md = read_model_description(str(ROOT / "fmus/needle/modelDescription.xml"), validate=False)
    (model,) = [v for v in md.modelVariables if v.name == "model"]
    assert model.type == "Enumeration"
    items = {item.name: int(item.value) for item in model.declaredType.items}
    assert (
        items == {kind: index for index, kind in enumerate(KINDS)} == {"unicycle": 0, "bicycle": 1}
    )
    assert int(model.start) == items["unicycle"]
