"""Input validation and frame maths of sim_node (no ROS graph): gravity/IMU parsing, quaternions,
parameter checks and descriptors."""
import math

import numpy as np
import pytest

from geometry_msgs.msg import Vector3, Vector3Stamped
from sensor_msgs.msg import Imu
from std_msgs.msg import Header

from sph_ros.nodes.inputs import (InputRejected, parse_gravity, parse_imu, quaternion_from_rpy,
                                  quaternion_to_matrix)
from sph_ros.nodes.parameters import NODE_PARAMETERS, check_value, cross_check, descriptor
from sph_ros.nodes.visual_outputs import rotation_to_quaternion


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_quaternions_match_rotation_matrices():
    """Quaternions from roll, pitch and yaw and back agree with the rotation matrices."""
    for roll, pitch, yaw in [(0.3, 0, 0), (0, -0.4, 0), (0, 0, 1.2), (0.35, -0.2, 2.9)]:
        q = quaternion_from_rpy(roll, pitch, yaw)
        assert math.isclose(np.linalg.norm(q), 1.0, rel_tol=1e-12)
        expected = rz(yaw) @ ry(pitch) @ rx(roll)
        np.testing.assert_allclose(quaternion_to_matrix(*q), expected, atol=1e-12)
        back = rotation_to_quaternion(expected)
        np.testing.assert_allclose(quaternion_to_matrix(*back), expected, atol=1e-12)


def gravity_msg(x, y, z, frame=""):
    return Vector3Stamped(header=Header(frame_id=frame), vector=Vector3(x=x, y=y, z=z))


def test_gravity_in_container_and_world_frames():
    """A gravity message in the container frame is taken as is, one in the world frame is turned
    by the container's orientation."""
    g = parse_gravity(gravity_msg(0.0, -3.355, -9.218, "container"), "container", "world", 100.0)
    np.testing.assert_array_equal(g.in_container(rx(0.5)), [0.0, -3.355, -9.218])
    g = parse_gravity(gravity_msg(0.0, 0.0, -9.81), "container", "world", 100.0)
    assert g.frame == "container"
    g = parse_gravity(gravity_msg(0.0, 0.0, -9.81, "world"), "container", "world", 100.0)
    roll = math.radians(20.0)
    # A container rolled by +20 degrees sees world gravity rotated by -20 degrees: toward -y.
    np.testing.assert_allclose(g.in_container(rx(roll)),
                               [0.0, -9.81 * math.sin(roll), -9.81 * math.cos(roll)], atol=1e-12)


@pytest.mark.parametrize("vector, frame, reason", [
    ((math.nan, 0.0, -9.81), "", "not finite"),
    ((0.0, math.inf, -9.81), "", "not finite"),
    ((0.0, 0.0, -1e9), "", "exceeds max_acceleration"),
    ((0.0, 0.0, -9.81), "base_link", "unknown frame_id 'base_link'"),
])
def test_bad_gravity_is_rejected_with_the_reason(vector, frame, reason):
    """A non-finite, too large or wrongly framed gravity is rejected with the reason and the
    allowed values."""
    with pytest.raises(InputRejected, match=reason) as info:
        parse_gravity(gravity_msg(*vector, frame), "container", "world", 100.0)
    assert str(info.value).startswith("gravity:")
    assert "allowed" in str(info.value)


def test_zero_gravity_is_weightlessness_not_an_error():
    """A zero gravity vector (weightlessness) is applied as it is, in either frame."""
    for frame in ("", "world"):
        g = parse_gravity(gravity_msg(0.0, 0.0, 0.0, frame), "container", "world", 100.0)
        np.testing.assert_array_equal(g.in_container(rx(0.7)), [0.0, 0.0, 0.0])


def imu_msg(roll, g=9.81, frame="", orientation=True):
    msg = Imu(header=Header(frame_id=frame))
    q = quaternion_from_rpy(roll, 0.0)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
    f = rx(roll).T @ np.array([0.0, 0.0, g])   # REP 145: +g on z at rest, in the sensor frame
    msg.linear_acceleration = Vector3(x=f[0], y=f[1], z=f[2])
    if not orientation:
        msg.orientation_covariance[0] = -1.0
    return msg


def test_imu_body_force_is_minus_the_specific_force():
    """The body force from an IMU is minus its specific force, and its orientation comes with it."""
    force, rotation = parse_imu(imu_msg(0.0), "container", 100.0)
    np.testing.assert_allclose(force, [0.0, 0.0, -9.81])
    np.testing.assert_allclose(rotation, np.eye(3), atol=1e-15)
    roll = math.radians(20.0)
    force, rotation = parse_imu(imu_msg(roll, frame="container"), "container", 100.0)
    np.testing.assert_allclose(force, [0.0, -9.81 * math.sin(roll), -9.81 * math.cos(roll)],
                               atol=1e-12)
    np.testing.assert_allclose(rotation, rx(roll), atol=1e-12)
    force, rotation = parse_imu(imu_msg(roll, orientation=False), "container", 100.0)
    assert rotation is None


def test_bad_imu_is_rejected():
    """An IMU message with non-finite values, a non-unit quaternion or a wrong frame is rejected
    with the reason."""
    msg = imu_msg(0.1)
    msg.linear_acceleration.x = math.nan
    with pytest.raises(InputRejected, match="imu: linear_acceleration .* not finite"):
        parse_imu(msg, "container", 100.0)
    msg = imu_msg(0.1)
    msg.orientation.w = 5.0
    with pytest.raises(InputRejected, match="unit quaternion"):
        parse_imu(msg, "container", 100.0)
    with pytest.raises(InputRejected, match="unknown frame_id 'world'"):
        parse_imu(imu_msg(0.1, frame="world"), "container", 100.0)
    with pytest.raises(InputRejected, match="exceeds max_acceleration"):
        parse_imu(imu_msg(0.1, g=500.0), "container", 100.0)


SPECS = {spec.name: spec for spec in NODE_PARAMETERS}


def test_parameter_values_are_checked_and_coerced():
    """Node parameter values are coerced to their type or refused with the reason."""
    assert check_value(SPECS["publish_rate"], 30) == 30.0
    assert isinstance(check_value(SPECS["publish_rate"], 30), float)
    assert check_value(SPECS["output_frame"], "world") == "world"
    for name, value, reason in [("publish_rate", -1.0, "below the minimum"),
                                ("publish_rate", "fast", "is a string"),
                                ("publish_rate", True, "is a bool"),
                                ("publish_rate", math.nan, "not finite"),
                                ("real_time_factor", 5000.0, "above the maximum"),
                                ("output_frame", "moon", "not a choice"),
                                ("reliability", "sometimes", "not a choice"),
                                ("frame_id", "/container", "not a valid frame id"),
                                ("frame_id", "", "not a valid frame id"),
                                ("publish_clock", "yes", "is a string")]:
        with pytest.raises(ValueError, match=reason) as info:
            check_value(SPECS[name], value)
        assert f"parameter {name}" in str(info.value) and "allowed" in str(info.value)
    with pytest.raises(ValueError, match="frame_id and world_frame"):
        cross_check({"frame_id": "a", "world_frame": "a"})


def test_descriptors_carry_description_and_range():
    """Parameter descriptors carry the description, the range and the allowed values."""
    d = descriptor(SPECS["publish_rate"])
    assert d.description and "Hz" in d.description
    assert d.floating_point_range[0].from_value == 0.1
    assert d.floating_point_range[0].to_value == 1000.0
    assert descriptor(SPECS["scene"]).read_only
    assert "'container', 'world'" in descriptor(SPECS["output_frame"]).additional_constraints
