"""The aiming device: forward kinematics against hand-computed poses, inverse, limit, tendon."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.planning import (
    AimingDevice,
    aim_at_point,
    aim_direction,
    flexion_from_tendon,
    launch_pose,
    tendon_displacement_mm,
)
from components.rotations import POSE_IDENTITY, join_pose, point_in_frame, quat_z_axis

IDENTITY = np.array(POSE_IDENTITY)


def test_straight_device_launches_along_the_scope_axis():
    device = AimingDevice(bend_length_mm=12.0, base_length_mm=3.0, tip_length_mm=2.0)
    pose = launch_pose(IDENTITY, 1.234, 0.0, device)
    assert np.allclose(pose[:3], [0.0, 0.0, 17.0])
    # Rotating the straight device about its axis rolls the launch frame by the plane angle.
    assert np.allclose(pose[3:], Rotation.from_euler("z", 1.234).as_quat())


def test_quarter_turn_bend_by_hand():
    # A 10 mm bend through 90 deg is a quarter circle of radius 20/pi: it ends at
    # (20/pi, 0, 20/pi) pointing along +x; a 1 mm tip then adds (1, 0, 0).
    device = AimingDevice(bend_length_mm=10.0, tip_length_mm=1.0, max_flexion_rad=math.pi / 2)
    pose = launch_pose(IDENTITY, 0.0, math.pi / 2, device)
    assert np.allclose(pose[:3], [20.0 / math.pi + 1.0, 0.0, 20.0 / math.pi])
    assert np.allclose(quat_z_axis(pose[3:]), [1.0, 0.0, 0.0])
    # Bending plane at 90 deg: the same bend toward +y.
    pose = launch_pose(IDENTITY, math.pi / 2, math.pi / 2, device)
    assert np.allclose(pose[:3], [0.0, 20.0 / math.pi + 1.0, 20.0 / math.pi])
    assert np.allclose(quat_z_axis(pose[3:]), [0.0, 1.0, 0.0])


def test_default_device_at_its_limit_by_hand():
    theta = math.radians(25.0)
    pose = launch_pose(IDENTITY, math.pi, theta)
    radius = 12.0 / theta
    x = -(radius * (1 - math.cos(theta)) + 2.0 * math.sin(theta))
    z = radius * math.sin(theta) + 2.0 * math.cos(theta)
    assert np.allclose(pose[:3], [x, 0.0, z])
    expected = Rotation.from_euler("z", math.pi) * Rotation.from_euler("y", theta)
    assert np.allclose(Rotation.from_quat(pose[3:]).as_matrix(), expected.as_matrix())


def test_launch_pose_moves_with_the_scope():
    scope = join_pose([10.0, -5.0, 3.0], Rotation.from_rotvec([0.3, -0.2, 0.9]).as_quat())
    local = launch_pose(IDENTITY, 0.7, 0.3)
    world = launch_pose(scope, 0.7, 0.3)
    rotation = Rotation.from_quat(scope[3:])
    assert np.allclose(world[:3], scope[:3] + rotation.apply(local[:3]))
    assert np.allclose(
        Rotation.from_quat(world[3:]).as_matrix(),
        (rotation * Rotation.from_quat(local[3:])).as_matrix(),
    )


def test_small_flexion_is_continuous():
    a = launch_pose(IDENTITY, 0.4, 1e-8)
    b = launch_pose(IDENTITY, 0.4, 2e-6)
    assert np.allclose(a[:3], b[:3], atol=1e-4)


def test_direction_round_trip():
    rng = np.random.default_rng(3)
    scope = join_pose([1.0, 2.0, 3.0], Rotation.from_rotvec([0.5, 0.1, -0.4]).as_quat())
    for _ in range(50):
        plane = rng.uniform(-math.pi, math.pi)
        flexion = rng.uniform(0.01, math.radians(25.0))
        axis = quat_z_axis(launch_pose(scope, plane, flexion)[3:])
        command = aim_direction(scope, 3.0 * axis)
        assert not command.saturated
        assert command.flexion_rad == pytest.approx(flexion, abs=1e-9)
        assert math.remainder(command.plane_rad - plane, 2 * math.pi) == pytest.approx(0, abs=1e-9)
        assert command.angle_error_rad == pytest.approx(0.0, abs=1e-12)


def test_direction_beyond_25_deg_is_clipped_in_its_plane():
    angle, plane = math.radians(40.0), 0.6
    wanted = [math.sin(angle) * math.cos(plane), math.sin(angle) * math.sin(plane), math.cos(angle)]
    command = aim_direction(IDENTITY, wanted)
    assert command.saturated
    assert command.flexion_rad == pytest.approx(math.radians(25.0))
    assert command.plane_rad == pytest.approx(plane)
    assert command.angle_error_rad == pytest.approx(math.radians(15.0))
    achieved = quat_z_axis(launch_pose(IDENTITY, command.plane_rad, command.flexion_rad)[3:])
    assert math.acos(np.dot(achieved, wanted)) == pytest.approx(math.radians(15.0))


def test_flexion_beyond_the_limit_is_rejected():
    with pytest.raises(ValueError, match=r"Expected a flexion in \[0, 25 deg\], got 26 deg"):
        launch_pose(IDENTITY, 0.0, math.radians(26.0))


def test_bad_device_lists_every_problem():
    with pytest.raises(ValueError, match="bend_length_mm > 0.*tendon_offset_mm > 0"):
        AimingDevice(bend_length_mm=0.0, tendon_offset_mm=-1.0)


def test_aim_at_point_points_the_launch_axis_at_the_target():
    scope = join_pose([0.0, 0.0, 0.0], Rotation.from_rotvec([0.0, 0.2, 0.0]).as_quat())
    target = np.array([15.0, -8.0, 60.0])
    command = aim_at_point(scope, target)
    assert not command.saturated and command.angle_error_rad < 1e-9
    seen = point_in_frame(launch_pose(scope, command.plane_rad, command.flexion_rad), target)
    assert np.hypot(seen[0], seen[1]) < 1e-7 and seen[2] > 0
    # A target far off the axis: flexion at its limit, error reported.
    far = aim_at_point(IDENTITY, [50.0, 0.0, 20.0])
    assert far.saturated and far.flexion_rad == pytest.approx(math.radians(25.0))
    assert far.angle_error_rad > math.radians(30.0)


def test_tendon_model_round_trip():
    device = AimingDevice(tendon_offset_mm=0.7)
    flexion = np.radians([0.0, 10.0, 25.0])
    pull = tendon_displacement_mm(flexion, device)
    assert np.allclose(pull, 0.7 * flexion)
    assert pull[-1] == pytest.approx(0.3054, abs=1e-4)
    assert np.allclose(flexion_from_tendon(pull, device), flexion)
