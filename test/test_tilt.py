"""The tilt tool, started as `ros2 run sph_ros tilt` would start it from a colcon build: the messages
it publishes, and a clean exit on SIGINT/SIGTERM."""
import math
import signal

import numpy as np
import pytest

from geometry_msgs.msg import Vector3Stamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu

from conftest import NodeProcess, RosProbe, ros_environment
from sph_ros.nodes.inputs import quaternion_to_matrix

DOMAIN = 61


@pytest.fixture(scope="module")
def probe():
    probe = RosProbe(DOMAIN, "tilt_probe")
    yield probe
    probe.close()


def start_tilt(colcon_workspace, tmp_path, *args):
    exe = colcon_workspace.executable("sph_ros", "tilt")
    return NodeProcess([exe, "--no-keys", "--rate", "20", *args],
                       ros_environment(DOMAIN, colcon_workspace.env), tmp_path, "tilt")


def stop(process, sig=signal.SIGINT):
    process.signal(sig)
    assert process.wait(10) == 0, process.output()


def test_fixed_roll_publishes_rotated_gravity(colcon_workspace, probe, tmp_path):
    """tilt --roll publishes gravity rotated by that roll."""
    received = probe.subscribe(Vector3Stamped, "gravity")
    process = start_tilt(colcon_workspace, tmp_path, "--roll", "20")
    try:
        msg = received.wait_count(3, what="gravity messages")[-1]
    finally:
        stop(process)
    roll = math.radians(20.0)
    assert msg.header.frame_id == "container"
    np.testing.assert_allclose([msg.vector.x, msg.vector.y, msg.vector.z],
                               [0.0, -9.81 * math.sin(roll), -9.81 * math.cos(roll)], atol=1e-12)


def test_imu_mode_publishes_a_resting_tilted_imu(colcon_workspace, probe, tmp_path):
    """tilt --imu publishes the IMU message of a resting, tilted container."""
    received = probe.subscribe(Imu, "imu", qos_profile_sensor_data)
    process = start_tilt(colcon_workspace, tmp_path, "--imu", "--pitch", "15")
    try:
        msg = received.wait_count(3, what="imu messages")[-1]
    finally:
        stop(process, signal.SIGTERM)
    q = msg.orientation
    rotation = quaternion_to_matrix(q.x, q.y, q.z, q.w)
    pitch = math.radians(15.0)
    np.testing.assert_allclose(rotation, [[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0],
                                          [-math.sin(pitch), 0, math.cos(pitch)]], atol=1e-12)
    f = msg.linear_acceleration
    # Specific force at rest (REP 145): world +g z seen in the sensor frame.
    np.testing.assert_allclose([f.x, f.y, f.z], rotation.T @ [0.0, 0.0, 9.81], atol=1e-12)
    assert msg.orientation_covariance[0] != -1.0
    assert msg.angular_velocity_covariance[0] == -1.0


def test_shake_and_sinusoidal_roll_vary_within_their_amplitudes(colcon_workspace, probe, tmp_path):
    """A shake and a sinusoidal roll vary the gravity within their amplitudes."""
    received = probe.subscribe(Vector3Stamped, "gravity")
    process = start_tilt(colcon_workspace, tmp_path, "--shake-x", "0.01", "--frequency", "2",
                         "--roll-amplitude", "10", "--period", "1")
    try:
        messages = received.wait_count(20, what="gravity messages")
    finally:
        stop(process)
    g = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in messages])
    peak_shake = 0.01 * (2 * math.pi * 2.0) ** 2
    assert np.all(np.abs(g[:, 0]) <= peak_shake + 1e-9)
    assert np.ptp(g[:, 0]) > 0.1 * peak_shake           # it does shake
    roll = np.degrees(np.arctan2(-g[:, 1], -g[:, 2]))   # the roll each message encodes
    assert np.all(np.abs(roll) <= 10.0 + 1e-9)
    assert np.ptp(roll) > 2.0                            # and it does roll


def test_bad_arguments_exit_with_the_reason(colcon_workspace, tmp_path):
    """A bad argument makes tilt exit with status 2 and the reason."""
    process = start_tilt(colcon_workspace, tmp_path, "--period", "-1")
    assert process.wait(60) == 2
    assert "--period" in process.output() and "not a positive number" in process.output()


def test_arrow_keys_in_a_terminal_change_the_tilt_and_q_quits(colcon_workspace, probe, tmp_path):
    """In a terminal, the arrow keys change the tilt and q quits."""
    import os
    import pty
    import subprocess

    from sph_ros.nodes.inputs import quaternion_from_rpy

    received = probe.subscribe(Vector3Stamped, "gravity")
    master, slave = pty.openpty()
    exe = colcon_workspace.executable("sph_ros", "tilt")
    proc = subprocess.Popen([str(exe), "--rate", "20", "--step", "5"], stdin=slave, stdout=slave,
                            stderr=slave, env=ros_environment(DOMAIN, colcon_workspace.env),
                            start_new_session=True)
    os.close(slave)

    def expected(roll_deg, pitch_deg):
        q = quaternion_from_rpy(math.radians(roll_deg), math.radians(pitch_deg))
        return quaternion_to_matrix(*q).T @ np.array([0.0, 0.0, -9.81])

    def wait_vector(vector):
        def seen():
            return any(np.allclose([m.vector.x, m.vector.y, m.vector.z], vector, atol=1e-9)
                       for m in received.all()[-5:])
        from conftest import wait_for
        wait_for(seen, what=f"gravity {vector}")

    try:
        wait_vector(expected(0.0, 0.0))
        os.write(master, b"\x1b[C")            # right arrow: roll +5 degrees
        wait_vector(expected(5.0, 0.0))
        os.write(master, b"\x1b[A\x1b[A")      # up arrow twice: pitch +10 degrees
        wait_vector(expected(5.0, 10.0))
        os.write(master, b" ")                 # space clears the offsets
        wait_vector(expected(0.0, 0.0))
        os.write(master, b"q")
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        os.close(master)
