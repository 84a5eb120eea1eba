"""Trumpet reachability, the synthetic lung and the needle planner."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from components.planning import (
    Capsules,
    NeedleLimits,
    NeedlePlanner,
    PlannerConfig,
    capsule_chain,
    check_trajectory,
    in_reachable_workspace,
    in_trumpet,
    make_synthetic_lung,
    reachable_with_aiming,
    replan_waypoints,
    tangent_arcs,
)
from components.rotations import POSE_IDENTITY, join_pose, quat_from_rotvec, quat_multiply

IDENTITY = np.array(POSE_IDENTITY)
LIMITS = NeedleLimits()


def _arc_end(kappa, s, roll):
    """End of an arc of curvature kappa and length s, tangent to +z at 0, bending toward roll."""
    if kappa == 0.0:
        return np.array([0.0, 0.0, s])
    lateral = (1 - math.cos(kappa * s)) / kappa
    return np.array(
        [lateral * math.cos(roll), lateral * math.sin(roll), math.sin(kappa * s) / kappa]
    )


def test_tangent_arc_recovers_curvature_and_length():
    rng = np.random.default_rng(0)
    for _ in range(200):
        kappa, s, roll = rng.uniform(0, 0.05), rng.uniform(1, 60), rng.uniform(-3, 3)
        arc = tangent_arcs([0, 0, 0], [0, 0, 1], _arc_end(kappa, s, roll))
        assert arc.curvature_per_mm[0] == pytest.approx(kappa, rel=1e-9, abs=1e-12)
        assert arc.length_mm[0] == pytest.approx(s, rel=1e-9)
    straight = tangent_arcs([1, 2, 3], [0, 0, 1], [1, 2, 13])
    assert straight.curvature_per_mm[0] == 0 and straight.length_mm[0] == pytest.approx(10)
    assert np.isinf(tangent_arcs([0, 0, 0], [0, 0, 1], [0, 0, -5]).length_mm[0])


def test_trumpet_closed_form_matches_brute_force_arcs():
    # Brute force in the plane holding the axis: the endpoints of arcs with curvature in
    # [0, 1/r] and length in [0, L] on a fine grid. A point is reachable when one lies within
    # the grid's resolution; compare where the two agree up to that resolution.
    r, length = 50.0, 60.0
    kappas = np.linspace(0.0, 1.0 / r, 401)
    lengths = np.linspace(0.0, length, 601)
    k, s = np.meshgrid(kappas, lengths)
    with np.errstate(divide="ignore", invalid="ignore"):
        lat = np.where(k > 0, (1 - np.cos(k * s)) / k, 0.0)
        ax = np.where(k > 0, np.sin(k * s) / k, s)
    ends = np.stack([lat.ravel(), ax.ravel()], axis=1)
    rng = np.random.default_rng(1)
    points = rng.uniform([0.0, -5.0], [35.0, 65.0], size=(600, 2))
    nearest, _ = cKDTree(ends).query(points)
    roll = rng.uniform(-math.pi, math.pi, size=len(points))
    points3 = np.stack(
        [points[:, 0] * np.cos(roll), points[:, 0] * np.sin(roll), points[:, 1]], axis=1
    )
    inside = in_trumpet(IDENTITY, points3, r, length)
    assert np.all(nearest[inside] < 0.2)
    assert not np.any(inside[nearest >= 0.2])
    assert np.mean(inside[nearest < 0.02]) > 0.95
    assert 50 < inside.sum() < 550


def test_trumpet_agrees_with_the_workspace_of_a_needle_at_the_origin():
    rng = np.random.default_rng(2)
    points = rng.uniform([-25, -25, 40], [25, 25, 75], size=(5000, 3))
    old = in_reachable_workspace(points, (40.0, 75.0), 200.0)
    new = in_trumpet(IDENTITY, points, 200.0, 1e9)
    assert np.array_equal(old, new)


def test_trumpet_follows_the_launch_pose():
    pose = join_pose([5.0, 1.0, -2.0], Rotation.from_rotvec([0.4, -0.3, 0.2]).as_quat())
    local = np.array([[3.0, -2.0, 40.0], [30.0, 0.0, 40.0], [0.0, 0.0, -1.0]])
    rotation = Rotation.from_quat(pose[3:])
    world = pose[:3] + rotation.apply(local)
    assert list(in_trumpet(pose, world, 110.0, 100.0)) == list(
        in_trumpet(IDENTITY, local, 110.0, 100.0)
    )


def test_reachability_with_aiming():
    lung = make_synthetic_lung(4)
    reach = reachable_with_aiming(lung.scope2world, lung.target_mm)
    assert reach.reachable and reach.command.flexion_rad <= math.radians(25.0) + 1e-12
    assert in_trumpet(reach.launch2world, lung.target_mm, 110.0, 100.0)
    # Off to the side at 60 deg: beyond 25 deg of aiming plus what a 110 mm needle turns.
    side = reachable_with_aiming(IDENTITY, [60 * math.sin(1.05), 0, 60 * math.cos(1.05)])
    assert not side.reachable
    assert not reachable_with_aiming(IDENTITY, [0.0, 0.0, -30.0]).reachable


def test_capsule_signed_distance():
    caps = capsule_chain([[0, 0, 0], [10, 0, 0], [10, 10, 0]], 1.0, "vessel")
    d = caps.signed_distance(np.array([[5, 3, 0], [5, 0, 0], [-3, 0, 0], [13, 12, 0]]))
    assert np.allclose(d, [2.0, -1.0, 2.0, math.hypot(3, 2) - 1.0])
    empty = Capsules(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), ())
    assert np.isinf(empty.signed_distance([1.0, 2.0, 3.0]))


def test_synthetic_lung_is_seeded_and_blocks_the_straight_line():
    a, b = make_synthetic_lung(7), make_synthetic_lung(7)
    assert np.array_equal(a.obstacles.starts, b.obstacles.starts)
    assert np.array_equal(a.target_mm, b.target_mm)
    assert np.min(a.clearance_mm(a.witness_mm)) >= 2.6
    blocked = 0
    for seed in range(10):
        lung = make_synthetic_lung(seed)
        line = np.linspace(0, 1, 400)[:, None] * lung.target_mm
        blocked += np.min(lung.clearance_mm(line)) < LIMITS.required_clearance_mm
    assert blocked >= 8


def _independent_check(result, lung, launch, limits=LIMITS):
    """Curvature from the segments and clearance every 0.1 mm, apart from check_trajectory."""
    traj = result.trajectory
    assert np.allclose(traj.poses[0], launch)
    assert np.allclose(traj.positions_mm[-1], lung.target_mm, atol=1e-6)
    assert traj.arc_length_mm[0] == 0 and np.all(np.diff(traj.arc_length_mm) > 0)
    assert traj.length_mm <= limits.max_insertion_mm + 1e-9
    for seg in traj.segments:
        assert seg.curvature_per_mm <= limits.max_curvature_per_mm * (1 + 1e-12)
        s = np.linspace(0, seg.length_mm, int(seg.length_mm / 0.1) + 2)
        clearance = lung.clearance_mm(seg.pose_at(s)[:, :3])
        assert np.min(clearance) >= limits.required_clearance_mm
    for first, second in zip(traj.segments[:-1], traj.segments[1:], strict=True):
        end = first.pose_at(first.length_mm)[0]
        assert np.allclose(end[:3], second.start_pose[:3], atol=1e-6)
        z_end = Rotation.from_quat(end[3:]).apply([0, 0, 1])
        z_start = Rotation.from_quat(second.start_pose[3:]).apply([0, 0, 1])
        assert np.allclose(z_end, z_start, atol=1e-9)
    check = check_trajectory(traj, lung.clearance_mm, limits)
    assert check.ok, check.problem


@pytest.fixture(scope="module")
def plans():
    out = []
    for seed in range(10):
        lung = make_synthetic_lung(seed)
        planner = NeedlePlanner(lung.clearance_mm)
        command, result = planner.plan_with_aiming(
            lung.scope2world, lung.target_mm, np.random.default_rng(seed)
        )
        out.append((lung, planner, command, result))
    return out


def test_plans_respect_curvature_and_clear_obstacles_on_10_problems(plans):
    for lung, _, command, result in plans:
        assert result.success, (lung.seed, result.reason)
        assert command.flexion_rad <= math.radians(25.0) + 1e-12
        _independent_check(result, lung, result.trajectory.poses[0])


def test_replanning_from_a_perturbed_launch_pose(plans, capsys):
    times, successes = [], 0
    for lung, planner, _, result in plans:
        rng = np.random.default_rng(100 + lung.seed)
        actual = result.trajectory.poses[0].copy()
        actual[:3] += rng.normal(scale=0.5, size=3)
        actual[3:] = quat_multiply(
            actual[3:], quat_from_rotvec(np.radians(1.5) * rng.normal(size=3))
        )
        again = planner.plan(actual, lung.target_mm, rng, replan_waypoints(result.trajectory))
        times.append(again.planning_time_s)
        if again.success:
            successes += 1
            _independent_check(again, lung, actual)
        else:
            assert again.reason
    with capsys.disabled():
        print(
            f"\nreplanning ({len(times)} problems, 0.5 mm / 1.5 deg launch error): "
            f"success {successes}/{len(times)}, median {1e3 * np.median(times):.1f} ms, "
            f"max {1e3 * np.max(times):.1f} ms"
        )
    assert successes >= 7


def test_plans_repeat_with_the_seed():
    lung = make_synthetic_lung(12)
    planner = NeedlePlanner(lung.clearance_mm)
    a = planner.plan_with_aiming(lung.scope2world, lung.target_mm, np.random.default_rng(5))[1]
    b = planner.plan_with_aiming(lung.scope2world, lung.target_mm, np.random.default_rng(5))[1]
    assert np.array_equal(a.trajectory.poses, b.trajectory.poses)


def test_rrt_bends_around_a_vessel_on_the_axis():
    # A vessel crossing 1 mm beside the axis; the needle must roll and bend around it.
    vessel = capsule_chain([[-30, 1.8, 30], [30, 1.8, 30]], 0.8, "vessel")
    target = np.array([0.0, 0.0, 60.0])
    planner = NeedlePlanner(vessel.signed_distance, NeedleLimits(min_radius_mm=60.0))
    result = planner.plan(IDENTITY, target, np.random.default_rng(0))
    assert result.success and result.method == "rrt", result.reason
    assert len(result.trajectory.segments) >= 2
    check = check_trajectory(result.trajectory, vessel.signed_distance, planner.limits)
    assert check.ok and check.max_curvature_per_mm <= 1 / 60.0 * (1 + 1e-6)


def test_segments_curve_toward_minus_y():
    planner = NeedlePlanner(lambda p: np.full(len(p), 100.0))
    result = planner.plan(IDENTITY, np.array([8.0, 0.0, 50.0]), np.random.default_rng(0))
    (segment,) = result.trajectory.segments
    # Bending toward +x needs the tip's -y along +x: a roll of +90 deg.
    assert segment.roll_rad == pytest.approx(math.pi / 2)
    middle = segment.pose_at(10.0)[0]
    assert middle[0] > 0 and abs(middle[1]) < 1e-12


def test_unreachable_targets_fail_cleanly():
    lung = make_synthetic_lung(3)
    planner = NeedlePlanner(lung.clearance_mm, config=PlannerConfig(max_iterations=300))
    launch = join_pose([0.0, 0.0, 14.0], [0.0, 0.0, 0.0, 1.0])
    behind = planner.plan(launch, np.array([0.0, 0.0, -40.0]), np.random.default_rng(0))
    assert not behind.success and behind.trajectory is None
    assert "outside the needle's trumpet workspace" in behind.reason
    far = planner.plan(launch, np.array([0.0, 0.0, 200.0]), np.random.default_rng(0))
    assert "beyond the maximum insertion 100 mm" in far.reason
    inside = planner.plan(launch, lung.obstacles.starts[5], np.random.default_rng(0))
    assert inside.reason.startswith("target in collision")
    start_inside = join_pose(lung.obstacles.starts[5], [0.0, 0.0, 0.0, 1.0])
    assert planner.plan(start_inside, lung.target_mm, np.random.default_rng(0)).reason.startswith(
        "launch point in collision"
    )
    # A wall of vessels across the whole trumpet.
    rows = [capsule_chain([[-60, y, 40], [60, y, 40]], 1.0, "vessel") for y in range(-60, 61, 2)]
    wall = Capsules(
        np.concatenate([c.starts for c in rows]),
        np.concatenate([c.ends for c in rows]),
        np.concatenate([c.radii for c in rows]),
        tuple("vessel" for _ in rows),
    )
    walled = NeedlePlanner(wall.signed_distance, config=PlannerConfig(max_iterations=300))
    blocked = walled.plan(IDENTITY, np.array([0.0, 0.0, 60.0]), np.random.default_rng(0))
    assert (
        not blocked.success and blocked.reason == "no collision-free path found in 300 iterations"
    )
    aimed = walled.plan_with_aiming(IDENTITY, np.array([0.0, 0.0, 60.0]), np.random.default_rng(0))
    assert aimed[0] is None and not aimed[1].success
