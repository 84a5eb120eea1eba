"""The registration's sensors, its fit, and the two-frame monitor, on their own (no scheduler)."""

from __future__ import annotations

import numpy as np
import pytest

from components.planning.vessels import NO_VESSELS, vessels_from_vector
from components.registration import RegistrationFit, RegistrationMeasurements
from components.registration.point import register_points
from components.registration.targeting import TwoFrameTargetingMonitor
from components.registration.transforms import transform_points
from twin.core.component import ComponentContext

PERIOD_NS = 4_000_000
PLACEMENT = np.array([5.0, -4.0, 60.0])
VESSELS = np.array(NO_VESSELS)
VESSELS[:7] = [0.0, -20.0, 30.0, 0.0, 20.0, 30.0, 1.5]


def measurements(seed=1, initial=None, **params):
    scan = RegistrationMeasurements("scan", PERIOD_NS, params, ComponentContext("scan", seed))
    scan.set_initial_inputs(initial or {"target_placement": PLACEMENT})
    return scan, scan.initialize(0)


def fit(outputs, **params):
    reg = RegistrationFit("registration", PERIOD_NS, params, ComponentContext("registration", 0))
    reg.set_initial_inputs(outputs)
    return reg, reg.initialize(0)


def test_measured_at_initialize_and_fit_near_the_true_placement():
    scan, out = measurements(seed=3, lung_motion=True)
    assert out["measured"] == [1.0]
    assert np.all(np.isfinite(out["fiducials_em"])) and np.all(np.isfinite(out["cloud_em"]))
    reg, registered = fit(out)
    m = reg.metrics()
    assert 1.5 < m["fre_mm"] < 6.0
    assert m["icp_rms_after_mm"] < m["icp_rms_before_mm"]
    tre = np.linalg.norm(registered["target_registered"] - PLACEMENT)
    assert 0.0 < tre < 5.0
    assert [name for name, _ in reg.ctx.drain_events()] == ["registered"]
    # the fit holds its result: later steps publish nothing new
    assert reg.step(PERIOD_NS, {**out}) == {}


def test_without_icp_the_registration_is_the_fiducial_fit_alone():
    _, out = measurements(seed=3, lung_motion=True)
    plain, registered = fit(out, use_icp=False)
    fiducial = register_points(
        out["fiducials_ct"].reshape(-1, 3), out["fiducials_em"].reshape(-1, 3)
    )
    np.testing.assert_array_equal(plain.ct2em, fiducial)
    assert set(plain.metrics()) == {"fre_mm"}
    (event,) = plain.ctx.drain_events()
    assert event[0] == "registered" and set(event[1]) == {"fre_mm"}
    np.testing.assert_allclose(
        registered["target_registered"], transform_points(fiducial, out["target_ct"])
    )
    refined, _ = fit(out)  # the default refines by ICP: another transform, the same FRE
    assert not np.allclose(refined.ct2em, fiducial)
    assert refined.metrics()["fre_mm"] == plain.metrics()["fre_mm"]


def test_repeats_with_the_seed_and_differs_between_seeds():
    _, a = measurements(seed=4)
    _, b = measurements(seed=4)
    _, c = measurements(seed=5)
    np.testing.assert_array_equal(a["cloud_em"], b["cloud_em"])
    assert not np.allclose(a["fiducials_em"], c["fiducials_em"])


def test_the_em_side_is_measured_in_the_hold_with_the_anatomy_where_it_is_then():
    initial = {
        "target_placement": PLACEMENT,
        "vessels_tissue": VESSELS,
        "register": np.array([0.0]),
    }
    scan, out = measurements(seed=6, initial=initial)
    assert out["measured"] == [0.0] and np.all(np.isnan(out["fiducials_em"]))
    # the CT saw the vessels: mapped into its image, they are not the tissue positions
    assert not np.allclose(out["vessels_ct"][:6], VESSELS[:6])
    moved = PLACEMENT + np.array([0.0, 1.0, 3.0])  # the target, breathing, 3.2 mm off its CT place
    measured = scan.step(PERIOD_NS, {"register": np.array([1.0]), "target_now": moved})
    assert measured["measured"] == [1.0]
    assert scan.step(2 * PERIOD_NS, {"register": np.array([1.0]), "target_now": PLACEMENT}) == {}
    reg, _ = fit({**out, "measured": np.array([0.0])})
    registered = reg.step(PERIOD_NS, {**out, **measured})
    # the registration places the target where the anatomy was in the hold (within its TRE)
    error_now = np.linalg.norm(registered["target_registered"] - moved)
    assert error_now < np.linalg.norm(registered["target_registered"] - PLACEMENT)
    assert error_now < 3.0
    # and the vessels with it, by the same transform
    vessel = vessels_from_vector(registered["vessels_registered"])
    assert len(vessel) == 1 and vessel.radii[0] == pytest.approx(1.5)
    assert np.linalg.norm(vessel.starts[0] - (VESSELS[:3] + moved - PLACEMENT)) < 3.0


def test_roles_sensor_measures_and_fit_decides():
    assert RegistrationMeasurements.ROLE == "sensor"
    assert RegistrationFit.ROLE == "decision"


def monitor_step(mon, z_tip, registered, true, stop):
    pose = np.array([0.0, 0.0, z_tip, 0.0, 0.0, 0.0, 1.0])
    return mon.step(
        0,
        {
            "tip2em": pose,
            "target_registered": np.asarray(registered, dtype=float),
            "target_true": np.asarray(true, dtype=float),
            "insertion_mm": np.array([z_tip]),
            "stop": np.array([stop]),
        },
    )


def test_monitor_scores_both_frames_when_the_system_stops():
    mon = TwoFrameTargetingMonitor("monitor", PERIOD_NS, {}, ComponentContext("monitor", 1))
    mon.initialize(0)
    registered, true = [1.0, 0.0, 50.0], [1.0, 2.0, 51.0]
    monitor_step(mon, 49.9, registered, true, 0.0)
    assert not mon.finished
    monitor_step(mon, 50.2, registered, true, 1.0)
    assert mon.finished
    m = mon.metrics()
    assert m["targeting_error_mm"] == pytest.approx(np.hypot(1.0, 0.2))
    assert m["targeting_error_tracker_mm"] == m["targeting_error_mm"]
    assert m["targeting_error_ct_mm"] == pytest.approx(np.sqrt(1.0 + 4.0 + 0.8**2))
    assert m["stop_depth_mm"] == pytest.approx(-0.2)  # past the registered target's plane
    assert m["stop_depth_ct_mm"] == pytest.approx(0.8)  # short of the true one
    assert m["registration_offset_mm"] == pytest.approx(np.sqrt(5.0))
    assert m["trajectory_length_mm"] == pytest.approx(50.2)
