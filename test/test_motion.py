"""The container's motion from IMU readings and world poses (sph_ros.motion, no ROS): circles,
spins and spin-ups give the accelerations of their formulas, the IMU's mounting point converts to
the origin and back, and bad samples are rejected with the reason."""
import math

import numpy as np
import pytest

from sph_ros.core.frame import FrameMotion
from sph_ros.motion import (ContainerMotion, ImuMotion, InputRejected, PoseTracker,
                            origin_body_force, rotation_vector)

G_W = np.array([0.0, 0.0, -9.81])
RATE = 100.0   # samples per second


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ns(t):
    return int(round(t * 1e9))


def track(pose, duration=1.0, rate=RATE, **options):
    """The tracker's last ContainerMotion after sampling `pose(t)` -> (position, R)."""
    tracker = PoseTracker(**options)
    motion = None
    for k in range(int(duration * rate) + 1):
        t = k / rate
        motion = tracker.update(ns(t), *pose(t))
    return motion, tracker


def test_a_circle_gives_the_centripetal_acceleration():
    """An origin on a circle of radius R at rate w, orientation fixed: |a| = w^2 R toward the
    centre, so the body force is g plus w^2 R outward; no turning."""
    radius, rate = 0.3, 2.0

    def pose(t):
        return radius * np.array([math.cos(rate * t), math.sin(rate * t), 0.0]), np.eye(3)
    motion, tracker = track(pose)
    # the fit's acceleration is the window's mean: that of its middle, half a window back
    t = 1.0 - tracker.window / 2
    outward = np.array([math.cos(rate * t), math.sin(rate * t), 0.0])
    np.testing.assert_allclose(motion.body_force, G_W + rate ** 2 * radius * outward,
                               atol=2e-3 * rate ** 2 * radius)
    np.testing.assert_allclose(motion.frame_motion.angular_velocity, 0.0, atol=1e-9)
    np.testing.assert_allclose(motion.frame_motion.angular_acceleration, 0.0, atol=1e-9)


def test_a_turntable_gives_a_steady_body_force_and_rate_in_the_container_frame():
    """A glass on a turntable (circle and spin at the same rate): in the container frame the
    centripetal acceleration points along a fixed axis (outward as it was half a window back, in the
    latest container frame), w is the rate about z and dw = 0."""
    radius, rate = 0.2, 3.0

    def pose(t):
        return radius * np.array([math.cos(rate * t), math.sin(rate * t), 0.0]), rz(rate * t)
    motion, tracker = track(pose)
    lag = rate * tracker.window / 2
    np.testing.assert_allclose(motion.body_force,
                               G_W + rate ** 2 * radius * np.array([math.cos(lag), -math.sin(lag), 0]),
                               atol=2e-3 * rate ** 2 * radius)
    np.testing.assert_allclose(motion.frame_motion.angular_velocity, [0.0, 0.0, rate], atol=1e-9)
    np.testing.assert_allclose(motion.frame_motion.angular_acceleration, 0.0, atol=1e-6)
    np.testing.assert_allclose(motion.orientation, rz(rate * 1.0), atol=1e-12)


def test_a_constant_rate_about_a_tilted_axis_is_exact():
    """A tilted container spinning at a constant rate about its own axis: w in the container frame
    is the rate about its z, dw is 0, and the body force is gravity rotated into it."""
    tilt, rate = 0.4, 5.0

    def pose(t):
        return np.zeros(3), rx(tilt) @ rz(rate * t)
    motion, _ = track(pose)
    np.testing.assert_allclose(motion.frame_motion.angular_velocity, [0.0, 0.0, rate], atol=1e-9)
    np.testing.assert_allclose(motion.frame_motion.angular_acceleration, 0.0, atol=1e-6)
    np.testing.assert_allclose(motion.body_force, motion.orientation.T @ G_W, atol=1e-9)


def test_a_spin_up_ramp_gives_its_angular_acceleration():
    """A spin-up at a constant angular acceleration alpha about z: w = alpha t and dw = alpha."""
    alpha = 4.0

    def pose(t):
        return np.zeros(3), rz(0.5 * alpha * t * t)
    motion, _ = track(pose, duration=1.0)
    np.testing.assert_allclose(motion.frame_motion.angular_velocity, [0.0, 0.0, alpha], atol=1e-6)
    np.testing.assert_allclose(motion.frame_motion.angular_acceleration, [0.0, 0.0, alpha],
                               atol=1e-6)


def test_one_pose_tilts_and_two_give_velocity_only():
    """A single pose is a container at rest (a tilt); a second one gives the rate, no acceleration."""
    tracker = PoseTracker()
    first = tracker.update(ns(1.0), [0.0, 0.0, 0.0], rx(0.3))
    np.testing.assert_allclose(first.body_force, rx(0.3).T @ G_W, atol=1e-12)
    assert not first.frame_motion.turning
    second = tracker.update(ns(1.01), [0.001, 0.0, 0.0], rx(0.3) @ rz(0.02))
    np.testing.assert_allclose(second.frame_motion.angular_velocity, [0.0, 0.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(second.frame_motion.angular_acceleration, 0.0, atol=1e-12)
    np.testing.assert_allclose(second.body_force, second.orientation.T @ G_W, atol=1e-12)


def test_the_imu_gives_w_and_a_low_passed_dw():
    """From IMU angular velocities: a constant rate gives dw = 0, a ramp at alpha gives dw -> alpha
    (the low-pass settles within a few time constants)."""
    imu = ImuMotion(time_constant=0.05)
    alpha = 3.0
    motion = None
    for k in range(101):
        t = k / RATE
        motion = imu.update(ns(t), G_W, [0.0, 0.0, alpha * t])
    np.testing.assert_allclose(motion.frame_motion.angular_velocity, [0.0, 0.0, alpha], atol=1e-12)
    np.testing.assert_allclose(motion.frame_motion.angular_acceleration, [0.0, 0.0, alpha],
                               rtol=1e-6)
    steady = ImuMotion(time_constant=0.0)
    for k in range(5):
        motion = steady.update(ns(k / RATE), G_W, [0.0, 0.0, 2.0])
    np.testing.assert_array_equal(motion.frame_motion.angular_acceleration, 0.0)


def test_the_imu_mounting_point_round_trips_with_the_frame_terms():
    """An IMU at r_P reads the origin's body force plus the frame's terms at r_P
    (FrameMotion.acceleration_at), and origin_body_force takes them off again."""
    frame = FrameMotion(angular_velocity=(0.3, -1.2, 4.0), angular_acceleration=(2.0, 0.5, -1.0))
    r_p = np.array([0.1, -0.05, 0.2])
    b_o = np.array([0.5, -0.2, -9.7])
    b_p = b_o + frame.acceleration_at(r_p)
    np.testing.assert_allclose(origin_body_force(b_p, r_p, frame), b_o, atol=1e-14)
    # the same through ImuMotion: two readings at a constant rate (dw = 0), IMU at r_P
    still_dw = FrameMotion(angular_velocity=frame.angular_velocity)
    imu = ImuMotion(position=r_p, time_constant=0.0)
    imu.update(ns(0.0), b_o + still_dw.acceleration_at(r_p), frame.angular_velocity)
    motion = imu.update(ns(0.01), b_o + still_dw.acceleration_at(r_p), frame.angular_velocity)
    np.testing.assert_allclose(motion.body_force, b_o, atol=1e-12)
    # a spinning IMU off the axis reads the centripetal term: w^2 r outward is taken off
    imu = ImuMotion(position=(0.1, 0.0, 0.0))
    motion = imu.update(ns(0.0), G_W + [10.0 ** 2 * 0.1, 0.0, 0.0], [0.0, 0.0, 10.0])
    np.testing.assert_allclose(motion.body_force, G_W, atol=1e-12)


def test_an_imu_without_angular_velocity_is_not_turning():
    """angular_velocity absent (covariance[0] = -1, passed as None): no turning, no stamps needed."""
    imu = ImuMotion(position=(0.1, 0.0, 0.0))
    for _ in range(2):
        motion = imu.update(0, G_W, None)
        assert isinstance(motion, ContainerMotion) and not motion.frame_motion.turning
        np.testing.assert_array_equal(motion.body_force, G_W)


@pytest.mark.parametrize("stamp, position, rotation, reason", [
    (ns(1.0), [0.0, math.nan, 0.0], np.eye(3), "position .* not finite"),
    (ns(1.0), [0.0, 0.0, 0.0], 1.1 * np.eye(3), "not a rotation"),
    (ns(1.0), [0.0, 0.0, 0.0], np.diag([1.0, 1.0, -1.0]), "not a rotation"),
])
def test_bad_pose_samples_are_rejected_and_change_nothing(stamp, position, rotation, reason):
    """Non-finite positions and non-rotations are rejected with the topic, the value and what is
    allowed; the tracker's estimate is unchanged."""
    tracker = PoseTracker()
    for k in range(10):
        before = tracker.update(ns(0.9 * k / 9), [0.0, 0.0, 0.0], rz(2.0 * 0.9 * k / 9))
    with pytest.raises(InputRejected, match=reason) as info:
        tracker.update(stamp, position, rotation)
    assert str(info.value).startswith("container_pose:") and "allowed" in str(info.value)
    after = tracker.update(ns(1.0), [0.0, 0.0, 0.0], rz(2.0))
    np.testing.assert_allclose(after.frame_motion.angular_velocity,
                               before.frame_motion.angular_velocity, atol=1e-9)


def test_a_gap_restarts_the_estimate():
    """After a gap longer than max_gap the estimate starts again from the later sample (at rest),
    and says so; so does an earlier stamp, while a repeated one keeps the IMU's dw/dt and replaces
    the tracker's latest pose."""
    tracker = PoseTracker(max_gap=0.5)
    for k in range(5):
        tracker.update(ns(k / RATE), [0.0, 0.0, 0.0], rz(3.0 * k / RATE))
    motion = tracker.update(ns(2.0), [0.0, 0.0, 0.0], rz(1.0))
    assert "restarts" in motion.note and not motion.frame_motion.turning
    back = tracker.update(ns(1.5), [0.0, 0.0, 0.0], rz(0.5))
    assert "before the last one" in back.note and not back.frame_motion.turning
    for k in range(1, 4):
        tracker.update(ns(1.5 + k / RATE), [0.0, 0.0, 0.0], rz(0.5 + 3.0 * k / RATE))
    repeated = tracker.update(ns(1.5 + 3 / RATE), [0.0, 0.0, 0.0], rz(0.5 + 3.0 * 3 / RATE))
    assert repeated.note == ""
    np.testing.assert_allclose(repeated.frame_motion.angular_velocity, [0.0, 0.0, 3.0], atol=1e-6)
    imu = ImuMotion(time_constant=0.0)
    imu.update(ns(1.0), G_W, [0.0, 0.0, 1.0])
    ramp = imu.update(ns(1.1), G_W, [0.0, 0.0, 2.0])
    np.testing.assert_allclose(ramp.frame_motion.angular_acceleration, [0.0, 0.0, 10.0])
    same = imu.update(ns(1.1), G_W, [0.0, 0.0, 2.5])
    np.testing.assert_allclose(same.frame_motion.angular_velocity, [0.0, 0.0, 2.5])
    np.testing.assert_allclose(same.frame_motion.angular_acceleration, [0.0, 0.0, 10.0])
    earlier = imu.update(ns(0.5), G_W, [0.0, 0.0, 2.0])
    assert "before the last one" in earlier.note
    np.testing.assert_array_equal(earlier.frame_motion.angular_acceleration, 0.0)
    imu.update(ns(1.0), G_W, [0.0, 0.0, 1.0])
    with pytest.raises(InputRejected, match="imu: angular_velocity .* not finite"):
        imu.update(ns(1.1), G_W, [0.0, math.inf, 2.0])
    motion = imu.update(ns(3.0), G_W, [0.0, 0.0, 5.0])
    assert "restarts" in motion.note
    np.testing.assert_array_equal(motion.frame_motion.angular_acceleration, 0.0)


def test_rotation_vectors_round_trip_up_to_half_a_turn():
    """rotation_vector is the inverse of the exponential map, small angles and half a turn included."""
    for axis, angle in [((0, 0, 1), 1e-9), ((1, 2, 3), 0.7), ((1, 0, 0), math.pi - 1e-9),
                        ((0, 1, 0), math.pi)]:
        axis = np.array(axis, dtype=float) / np.linalg.norm(axis)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rotation = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
        phi = rotation_vector(rotation)
        assert math.isclose(np.linalg.norm(phi), angle, rel_tol=1e-6, abs_tol=1e-12)
        assert abs(abs(phi @ axis) - angle) < 1e-6
