"""The breathing displacement field of components.lung (CT frame LPS: +x left, +y posterior,
+z cranial) and the TissueMotion component, alone and driven by the lung FMU's volume."""

import numpy as np
import pytest

from components.lung import (
    DEFAULT_PARAMS,
    LungFieldError,
    LungFieldParams,
    TissueMotion,
    displacement_jacobian,
    displacement_mm,
    inspiration_field_mm,
)
from twin.core.component import ComponentContext
from twin.core.errors import ScenarioError
from twin.fmu.wrapper import FmuComponent


def lung_points(n=500, seed=0, params=DEFAULT_PARAMS):
    """Uniform points in the lung box, mm."""
    rng = np.random.default_rng(seed)
    low = [params.center_x_mm - params.half_width_mm, params.anterior_y_mm, params.base_z_mm]
    high = [params.center_x_mm + params.half_width_mm, params.posterior_y_mm, params.apex_z_mm]
    return rng.uniform(low, high, (n, 3))


def test_no_motion_at_the_ct_volume_and_linear_in_volume():
    points = lung_points()
    np.testing.assert_array_equal(displacement_mm(points, 750.0), 0.0)
    end_expiration = displacement_mm(points, 0.0)
    np.testing.assert_allclose(displacement_mm(points, 375.0), 0.5 * end_expiration, rtol=1e-12)
    np.testing.assert_allclose(end_expiration, -inspiration_field_mm(points), rtol=1e-12)


def test_tidal_amplitudes_10_mm_at_the_base_2_to_3_mm_at_the_apex():
    d = displacement_mm(lung_points(4000), 0.0)  # end expiration vs the end-inspiratory CT
    base = np.array([[0.0, 0.0, -100.0]])
    apex = np.array([[0.0, 0.0, 100.0]])
    np.testing.assert_allclose(displacement_mm(base, 0.0), [[0.0, 1.5, 10.0]], atol=1e-12)
    np.testing.assert_allclose(displacement_mm(apex, 0.0), [[0.0, 1.5, 2.5]], atol=1e-12)
    # Cranio-caudal dominates: every point moves cranially on expiration, 2.25 to 11 mm.
    assert d[:, 2].min() > 2.2 and d[:, 2].max() <= 11.0
    # Upper third of the lung: 2.25 to (2.5 + 7.5 / 9) * 1.1 = 3.67 mm cranio-caudal.
    upper = lung_points(4000)[:, 2] > 100.0 - 200.0 / 3.0
    assert d[upper, 2].max() <= (2.5 + 7.5 / 9.0) * 1.1 + 1e-12
    # Smaller anterior-posterior and lateral motions.
    assert np.abs(d[:, 1]).max() <= 3.0 and np.abs(d[:, 0]).max() <= 1.0
    assert np.linalg.norm(d, axis=1).max() < 12.0


def test_inspiration_moves_the_base_caudally_and_the_front_anteriorly():
    u = inspiration_field_mm([[0.0, -80.0, -100.0], [0.0, 80.0, -100.0]])
    assert u[0, 2] < 0 and u[1, 2] < u[0, 2]  # caudal, more dorsally
    assert u[0, 1] == pytest.approx(-3.0) and u[1, 1] == 0.0  # ventral forward, dorsal fixed


def test_spatial_jacobian_matches_central_differences():
    params = LungFieldParams(dorsal_gain=0.4, lr_mm=1.5, center_x_mm=7.0)
    points = lung_points(200, seed=1, params=params)
    volumes = np.random.default_rng(2).uniform(0.0, 800.0, len(points))
    jac = displacement_jacobian(points, volumes, params)
    h = 1e-3
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        numeric = (
            displacement_mm(points + step, volumes, params)
            - displacement_mm(points - step, volumes, params)
        ) / (2 * h)
        np.testing.assert_allclose(jac[:, :, j], numeric, rtol=1e-7, atol=1e-10)


def test_volume_derivative_is_the_field_over_the_tidal_volume():
    points = lung_points(50)
    numeric = (displacement_mm(points, 400.5) - displacement_mm(points, 399.5)) / 1.0
    np.testing.assert_allclose(numeric, inspiration_field_mm(points) / 750.0, rtol=1e-9)


def test_field_is_smooth_and_never_folds_the_tissue():
    points = lung_points(2000, seed=3)
    for volume in (0.0, 1500.0):
        jac = displacement_jacobian(points, volume)
        assert np.abs(jac).max() < 0.1
        assert np.linalg.det(np.eye(3) + jac).min() > 0.85
    # The Jacobian itself varies slowly: Lipschitz with a small constant (second derivatives).
    h = np.array([0.0, 1.0, 1.0])
    change = displacement_jacobian(points + h, 0.0) - displacement_jacobian(points, 0.0)
    assert np.abs(change).max() < 1e-3 * np.linalg.norm(h)


def test_bad_points_volumes_and_parameters_are_refused():
    with pytest.raises(LungFieldError, match=r"^Expected points of shape \(N, 3\), got \(3,\)$"):
        displacement_mm([0.0, 0.0, 0.0], 0.0)
    with pytest.raises(LungFieldError, match=r"^Expected a volume of shape \(\) or \(2,\)"):
        displacement_mm(np.zeros((2, 3)), [0.0, 1.0, 2.0])
    with pytest.raises(LungFieldError, match=r"apex_z_mm: expected above base_z_mm"):
        LungFieldParams(apex_z_mm=-200.0)
    with pytest.raises(LungFieldError, match=r"^tidal_volume_ml: expected > 0, got 0"):
        LungFieldParams(tidal_volume_ml=0)


def make_motion(**params):
    return TissueMotion("motion", 25_000_000, params, ComponentContext("motion", 0))


def test_tissue_motion_outputs_the_target_displacement_and_position():
    target = [30.0, 20.0, -60.0]
    motion = make_motion(target_ct_mm=target, cc_base_mm=12.0)
    out = motion.step(0, {"volume_ml": np.array([100.0])})
    expected = displacement_mm([target], 100.0, LungFieldParams(cc_base_mm=12.0))[0]
    np.testing.assert_allclose(out["target_displacement"], expected, rtol=1e-15)
    np.testing.assert_allclose(out["target"], np.add(target, expected), rtol=1e-15)
    ports = {p.name: p.fields for p in (*TissueMotion.INPUTS, *TissueMotion.OUTPUTS)}
    assert ports == {
        "volume_ml": ("volume_ml",),
        "target_displacement": ("x_mm", "y_mm", "z_mm"),
        "target": ("x_mm", "y_mm", "z_mm"),
    }


def test_tissue_motion_names_its_bad_parameters():
    with pytest.raises(ScenarioError, match=r"motion\.half_width_mm: expected > 0, got -1"):
        make_motion(half_width_mm=-1.0)


def test_driven_by_the_lung_fmu_the_target_breathes_and_holds_still(built_fmus):
    period_ns = 25_000_000
    lung = FmuComponent(
        "lung", period_ns, {"fmu": str(built_fmus["lung"].path)}, ComponentContext("lung", 0)
    )
    motion = make_motion(target_ct_mm=[0.0, 0.0, -90.0])
    z = []
    try:
        volume = lung.initialize(0)["volume_ml"]
        for n in range(round(24.0 / 0.025)):
            t_ns = n * period_ns
            hold = 1.0 if 12.0 <= t_ns / 1e9 < 21.0 else 0.0
            z.append(motion.step(t_ns, {"volume_ml": volume})["target_displacement"][2])
            volume = lung.step(t_ns, {"breath_hold": np.array([hold])})["volume_ml"]
    finally:
        lung.terminate()
    z = np.array(z)
    t = np.arange(len(z)) * 0.025
    tidal = z[t < 12.0]
    # Tidal breathing swings the near-base target by about 9 mm (plus the per-breath variation).
    assert 8.5 < tidal.max() - tidal.min() < 9.5
    # In the hold (13.33 s to 21 s, before the leak) it stays within 0.5 mm of the CT position.
    holding = (t > 13.4) & (t < 21.0)
    assert np.ptp(z[holding]) == 0.0 and abs(z[holding]).max() < 0.5
