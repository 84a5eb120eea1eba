"""Reachable workspace sampling and the target source."""

import numpy as np
import pytest
from scipy.integrate import quad

from components.planning import (
    TargetSource,
    in_reachable_workspace,
    lateral_reach_mm,
    sample_reachable_target,
)
from twin.core.component import ComponentContext
from twin.core.errors import ScenarioError

N = 20_000


@pytest.fixture(scope="module")
def samples():
    rng = np.random.default_rng(11)
    return np.array([sample_reachable_target(rng) for _ in range(N)])


def test_lateral_reach_is_the_arc_of_bounding_radius():
    # A circle of radius R tangent to +z at the origin: (R - rho)^2 + z^2 = R^2.
    z = np.array([0.0, 40.0, 75.0, 200.0])
    rho = lateral_reach_mm(z, 200.0)
    assert np.allclose((200.0 - rho) ** 2 + z**2, 200.0**2)
    assert rho[0] == 0.0 and rho[-1] == 200.0
    assert rho[2] == pytest.approx(200.0 - np.sqrt(200.0**2 - 75.0**2))


def test_samples_lie_inside_the_trumpet(samples):
    assert samples.shape == (N, 3)
    assert np.all(in_reachable_workspace(samples))
    assert samples[:, 2].min() >= 40.0 and samples[:, 2].max() <= 75.0
    rho = np.hypot(samples[:, 0], samples[:, 1])
    assert np.all(rho <= lateral_reach_mm(samples[:, 2], 200.0))


def test_samples_fill_the_trumpet_uniformly_in_volume(samples):
    z = samples[:, 2]
    ratio = np.hypot(samples[:, 0], samples[:, 1]) / lateral_reach_mm(z, 200.0)
    # Some reach the boundary and the ends of the depth interval.
    assert ratio.max() > 0.995
    assert z.min() < 40.5 and z.max() > 74.5
    # Uniform over each disk: P(rho <= a reach(z)) = a^2; std error about 0.3 % here.
    for a in (0.25, 0.5, 0.75, 0.9):
        assert np.mean(ratio <= a) == pytest.approx(a**2, abs=0.015)
    # Uniform in volume: the depth density is proportional to the disk area pi reach(z)^2.
    area = lambda d: lateral_reach_mm(d, 200.0) ** 2  # noqa: E731
    volume = quad(area, 40.0, 75.0)[0]
    mean_z = quad(lambda d: d * area(d), 40.0, 75.0)[0] / volume
    assert z.mean() == pytest.approx(mean_z, abs=4 * z.std() / np.sqrt(N))
    fraction_deep = quad(area, 65.0, 75.0)[0] / volume
    assert np.mean(z >= 65.0) == pytest.approx(fraction_deep, abs=0.015)
    # Every azimuth alike.
    azimuth = np.arctan2(samples[:, 1], samples[:, 0])
    counts, _ = np.histogram(azimuth, bins=8, range=(-np.pi, np.pi))
    assert np.all(np.abs(counts / N - 1 / 8) < 0.015)


def test_same_rng_same_targets():
    first = [sample_reachable_target(np.random.default_rng(5)) for _ in range(2)]
    assert np.array_equal(first[0], first[1])


def test_other_ranges_and_radii():
    rng = np.random.default_rng(2)
    points = np.array([sample_reachable_target(rng, (10.0, 30.0), 50.0) for _ in range(500)])
    assert np.all(in_reachable_workspace(points, (10.0, 30.0), 50.0))
    assert not np.all(in_reachable_workspace(points, (10.0, 30.0), 500.0))


@pytest.mark.parametrize(
    ("insertion", "radius", "message"),
    [
        ((75.0, 40.0), 200.0, "0 <= min < max <= bounding radius"),
        ((40.0, 250.0), 200.0, "0 <= min < max <= bounding radius"),
        ((40.0,), 200.0, r"Expected an insertion range \[min, max\]"),
        ((40.0, 75.0), 0.0, "Expected a bounding radius > 0 mm"),
    ],
)
def test_bad_workspaces_are_refused(insertion, radius, message):
    with pytest.raises(ValueError, match=message):
        sample_reachable_target(np.random.default_rng(0), insertion, radius)


def make_source(seed=3, name="target", **params):
    return TargetSource(name, 25_000_000, params, ComponentContext(name, seed))


def test_source_samples_once_from_its_rng_and_holds_the_target():
    source = make_source()
    initial = np.asarray(source.initialize(0)["target"])
    assert in_reachable_workspace(initial)
    expected = sample_reachable_target(ComponentContext("target", 3).rng)
    assert np.array_equal(initial, expected)
    for k in range(5):
        assert np.array_equal(source.step(k * 25_000_000, {})["target"], initial)
    assert source.metrics()["target_z_mm"] == initial[2]
    assert not np.array_equal(make_source(seed=4).initialize(0)["target"], initial)


def test_source_point_mode():
    source = make_source(mode="point", point_mm=[1, 2, 50])
    assert np.array_equal(source.initialize(0)["target"], [1.0, 2.0, 50.0])
    assert np.array_equal(source.step(0, {})["target"], [1.0, 2.0, 50.0])


def test_source_parameters_are_checked():
    with pytest.raises(ScenarioError, match="point_mm: expected 3 numbers"):
        make_source(mode="point", point_mm=[1.0, 2.0])
    with pytest.raises(ScenarioError, match="expected one of point, reachable_cone"):
        make_source(mode="cone")
    with pytest.raises(ScenarioError, match="insertion_mm: .*0 <= min < max"):
        make_source(insertion_mm=[40.0, 300.0])
