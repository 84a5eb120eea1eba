"""Tissue coupling: a tissue-frame needle seen in the bed-fixed EM frame of a breathing lung."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.lung.field import LungFieldParams, displacement_mm
from components.lung.tissue import TissueCoupling, polar_rotation
from components.rotations import join_pose, quat_angle_between
from twin.core.component import ComponentContext
from twin.core.errors import ScenarioError

PERIOD_NS = 4_000_000
TIP_AT_30MM = join_pose([1.0, -2.0, 30.0], Rotation.from_rotvec([0.1, 0.2, 0.3]).as_quat())
TURN_CENTER_MM = np.array([10.0, 0.0, 0.0])
TURN_RAD_PER_ML = 1e-4

NO_LATERAL_OR_AP = {"ap_mm": 0.0, "lr_mm": 0.0}
PURE_AXIAL = {**NO_LATERAL_OR_AP, "cc_apex_mm": 4.0, "cc_base_mm": 4.0, "dorsal_gain": 0.0}
PURE_LATERAL = {"ap_mm": 0.0, "lr_mm": 5.0, "cc_apex_mm": 0.0, "cc_base_mm": 0.0}


def rigid_turn_field(points, volume_ml, params):
    """Toy field: the tissue turns rigidly about the z axis through TURN_CENTER_MM."""
    turn = Rotation.from_rotvec([0.0, 0.0, TURN_RAD_PER_ML * volume_ml]).as_matrix()
    return (np.asarray(points) - TURN_CENTER_MM) @ (turn - np.eye(3)).T


def zero_field(points, volume_ml, params):
    return np.zeros_like(np.asarray(points, dtype=float))


def make(**params):
    coupling = TissueCoupling("tissue", PERIOD_NS, params, ComponentContext("tissue", 0))
    coupling.initialize(0)
    return coupling


def step(coupling, volume_ml, insertion_mm=30.0, tip=TIP_AT_30MM):
    return coupling.step(
        0,
        {
            "needle_tip2tissue": np.asarray(tip),
            "volume_ml": np.array([volume_ml]),
            "insertion_mm": np.array([insertion_mm]),
        },
    )


def assert_same_pose(actual, expected):
    np.testing.assert_allclose(actual[:3], expected[:3], atol=1e-9)
    assert quat_angle_between(actual[3:], expected[3:]) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(
    ("field", "volume_ml"),
    [("components.lung.field:displacement_mm", 750.0), (f"{__name__}:zero_field", 123.0)],
)
def test_zero_displacement_is_the_identity(field, volume_ml):
    out = step(make(field=field, target_tissue_mm=[3.0, 4.0, 60.0]), volume_ml, insertion_mm=25)
    assert_same_pose(out["tip2em"], TIP_AT_30MM)
    assert out["effective_insertion_mm"][0] == pytest.approx(25.0, abs=1e-12)
    np.testing.assert_allclose(out["target2em"], [3.0, 4.0, 60.0], atol=1e-12)
    assert out["tissue_slide_mm"][0] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(out["tip_displacement_mm"], 0.0, atol=1e-12)


def test_zero_displacement_composes_the_frames():
    tissue2ct = join_pose([5.0, -3.0, 20.0], Rotation.from_rotvec([0.0, 0.5, 0.0]).as_quat())
    ct2em = join_pose([100.0, 50.0, -40.0], Rotation.from_rotvec([0.2, 0.0, -0.4]).as_quat())
    out = step(make(tissue2ct=list(tissue2ct), ct2em=list(ct2em)), 750.0)
    expected = Rotation.from_quat(ct2em[3:]) * Rotation.from_quat(tissue2ct[3:])
    position = expected.apply(TIP_AT_30MM[:3]) + Rotation.from_quat(ct2em[3:]).apply(tissue2ct[:3])
    position += ct2em[:3]
    orientation = expected * Rotation.from_quat(TIP_AT_30MM[3:])
    assert_same_pose(out["tip2em"], np.concatenate([position, orientation.as_quat()]))


def test_a_pure_lateral_field_moves_the_tip_but_not_the_insertion():
    coupling = make(tissue2ct=[60.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], **PURE_LATERAL)
    field = LungFieldParams(**PURE_LATERAL)
    tip_ct = TIP_AT_30MM[:3] + [60.0, 0.0, 0.0]
    expected = displacement_mm(tip_ct[None], 0.0, field)[0]
    assert expected[0] == pytest.approx(-5.0 * 61.0 / 120.0)
    np.testing.assert_allclose(expected[1:], 0.0, atol=1e-12)
    out = step(coupling, 0.0, insertion_mm=30.0)
    np.testing.assert_allclose(out["tip2em"][:3], tip_ct + expected, atol=1e-9)
    np.testing.assert_allclose(out["tip_displacement_mm"], expected, atol=1e-12)
    # a stretch along x alone turns nothing
    assert quat_angle_between(out["tip2em"][3:], TIP_AT_30MM[3:]) == pytest.approx(0.0, abs=1e-9)
    assert out["effective_insertion_mm"][0] == pytest.approx(30.0, abs=1e-12)
    assert out["tissue_slide_mm"][0] == pytest.approx(0.0, abs=1e-12)


def test_vessels_fixed_in_tissue_move_with_it_as_material_points():
    from components.planning.vessels import NO_VESSELS, vessels_from_vector

    coupling = make(tissue2ct=[60.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], **PURE_LATERAL)
    vessels = np.array(NO_VESSELS)
    vessels[:7] = [0.0, -10.0, 40.0, 0.0, 10.0, 40.0, 1.5]
    inputs = {
        "needle_tip2tissue": np.asarray(TIP_AT_30MM),
        "volume_ml": np.array([0.0]),
        "insertion_mm": np.array([30.0]),
        "vessels_tissue": vessels,
    }
    moved = vessels_from_vector(coupling.step(0, inputs)["vessels2em"])
    field = LungFieldParams(**PURE_LATERAL)
    for end, tissue_end in ((moved.starts[0], vessels[0:3]), (moved.ends[0], vessels[3:6])):
        ct = tissue_end + [60.0, 0.0, 0.0]
        np.testing.assert_allclose(end, ct + displacement_mm(ct[None], 0.0, field)[0], atol=1e-9)
    assert moved.radii[0] == 1.5
    # without vessels the output is all NaN slots
    out = step(coupling, 0.0)
    assert np.all(np.isnan(out["vessels2em"]))


def test_a_pure_axial_field_at_the_entry_changes_the_effective_insertion():
    coupling = make(**PURE_AXIAL)
    # at end-expiration (V = 0, s = -1) the tissue sits 4 mm cranial (+z), forward along the shaft
    out = step(coupling, 0.0, insertion_mm=30.0)
    assert out["tissue_slide_mm"][0] == pytest.approx(4.0)
    assert out["effective_insertion_mm"][0] == pytest.approx(26.0)
    np.testing.assert_allclose(out["tip2em"][:3], TIP_AT_30MM[:3] + [0.0, 0.0, 4.0], atol=1e-9)
    # half a tidal volume above the CT's: 2 mm caudal, the tissue slides onto the needle
    out = step(coupling, 1125.0, insertion_mm=30.0)
    assert out["effective_insertion_mm"][0] == pytest.approx(32.0)
    # before the needle is in, tissue moving away cannot pull it in backwards
    out = step(coupling, 0.0, insertion_mm=2.0)
    assert out["effective_insertion_mm"][0] == 0.0


def test_the_slide_is_the_displacement_along_the_shaft_at_the_entry():
    axis = np.array([0.0, 3.0, 4.0])
    coupling = make(entry_tissue_mm=[0.0, 0.0, -5.0], entry_axis_tissue=list(axis), **PURE_AXIAL)
    out = step(coupling, 0.0, insertion_mm=30.0)
    assert out["tissue_slide_mm"][0] == pytest.approx(4.0 * 4.0 / 5.0)
    assert out["effective_insertion_mm"][0] == pytest.approx(30.0 - 3.2)


def test_the_target_moves_with_the_tissue():
    ct2em = join_pose([10.0, 20.0, 30.0], Rotation.from_rotvec([0.0, 0.0, 0.7]).as_quat())
    tissue2ct = [0.0, -40.0, -60.0, 0.0, 0.0, 0.0, 1.0]
    coupling = make(target_tissue_mm=[5.0, 5.0, 50.0], tissue2ct=tissue2ct, ct2em=list(ct2em))
    target_ct = np.array([5.0, -35.0, -10.0])
    for volume in (0.0, 300.0, 750.0):
        out = step(coupling, volume)
        moved = target_ct + displacement_mm(target_ct[None], volume)[0]
        expected = Rotation.from_quat(ct2em[3:]).apply(moved) + ct2em[:3]
        np.testing.assert_allclose(out["target2em"], expected, atol=1e-9)
    at_expiration = step(coupling, 0.0)["target2em"]
    at_hold = step(coupling, 750.0)["target2em"]
    assert np.linalg.norm(at_expiration - at_hold) > 1.0


def test_the_tip_turns_with_the_tissue():
    coupling = make(field=f"{__name__}:rigid_turn_field")
    volume = 2000.0
    turn = Rotation.from_rotvec([0.0, 0.0, TURN_RAD_PER_ML * volume])
    out = step(coupling, volume)
    position = turn.apply(TIP_AT_30MM[:3] - TURN_CENTER_MM) + TURN_CENTER_MM
    orientation = turn * Rotation.from_quat(TIP_AT_30MM[3:])
    assert_same_pose(out["tip2em"], np.concatenate([position, orientation.as_quat()]))


def test_polar_rotation_recovers_the_rotation_of_a_stretched_turn():
    turn = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    stretch = np.array([[1.2, 0.1, 0.0], [0.1, 0.9, 0.05], [0.0, 0.05, 1.1]])
    np.testing.assert_allclose(polar_rotation(turn @ stretch), turn, atol=1e-12)
    assert np.linalg.det(polar_rotation(np.diag([1.0, 1.0, -0.1]))) == pytest.approx(1.0)


def test_initialize_publishes_the_coupled_initial_inputs():
    coupling = TissueCoupling("tissue", PERIOD_NS, dict(PURE_AXIAL), ComponentContext("tissue", 0))
    coupling.set_initial_inputs(
        {
            "needle_tip2tissue": TIP_AT_30MM,
            "volume_ml": np.array([0.0]),
            "insertion_mm": np.array([10.0]),
        }
    )
    initial = coupling.initialize(0)
    assert initial["effective_insertion_mm"][0] == pytest.approx(6.0)
    assert initial["tip2em"][2] == pytest.approx(34.0)


def test_bad_parameters_are_listed():
    with pytest.raises(ScenarioError) as info:
        make(entry_axis_tissue=[0.0, 0.0, 0.0], field="nowhere:field", half_width_mm=-1.0)
    text = str(info.value)
    assert "entry_axis_tissue: expected a non-zero direction" in text
    assert "field: expected an importable field module, got 'nowhere:field'" in text
    assert "half_width_mm: expected > 0" in text


def test_the_target_input_replaces_the_parameter_and_nan_keeps_it():
    coupling = make(target_tissue_mm=[0.0, 0.0, 50.0])
    base = {
        "needle_tip2tissue": np.asarray(TIP_AT_30MM),
        "volume_ml": np.array([750.0]),
        "insertion_mm": np.array([30.0]),
    }
    kept = coupling.step(0, {**base, "target_tissue": np.full(3, np.nan)})
    moved = coupling.step(0, {**base, "target_tissue": np.array([4.0, -2.0, 65.0])})
    plain = make(target_tissue_mm=[4.0, -2.0, 65.0]).step(0, base)
    np.testing.assert_allclose(moved["target2em"], plain["target2em"])
    assert not np.allclose(kept["target2em"], moved["target2em"])
