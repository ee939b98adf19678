"""Gravity and IMU messages -> the body force on the fluid in the container frame, with validation.

Conventions (REP 103/145):
- The container frame is fixed to the vessel (the scene's coordinates). The world frame is a fixed
  frame, z up. The container's orientation R maps container vectors into the world: v_w = R v_c.
- `gravity` (`geometry_msgs/Vector3Stamped`): the gravity vector (m/s^2). `header.frame_id` empty or
  the container frame: container coordinates. The world frame name: world coordinates, rotated into
  the container by the current orientation, g_c = R^T g_w.
- `imu` (`sensor_msgs/Imu`) of a sensor fixed to the container, axes aligned with the container frame
  (`header.frame_id` empty or the container frame): `linear_acceleration` is the specific force
  f = a - g; the body force per mass on the liquid is -f (at rest, z up, f = +9.81 z, the body force
  -9.81 z). `orientation`, unless `orientation_covariance[0] == -1`, is R (the sensor's orientation in
  the world). `angular_velocity`, unless `angular_velocity_covariance[0] == -1`, is the container's
  turning w (rad/s, container frame), from which `sph_ros.motion.ImuMotion` estimates dw/dt.
- `container_pose` (`geometry_msgs/PoseStamped`) and `container_odom` (`nav_msgs/Odometry`): the
  container frame's pose in the world (REP 105: `header.frame_id` the world frame or empty,
  Odometry's `child_frame_id` the container frame or empty), from which `sph_ros.motion.PoseTracker`
  estimates the motion. Odometry's twist is not used: its pose goes through the same fit, so that
  the two topics give the same motion for the same poses.

Every check raises `InputRejected` with a reason that names the topic, the value and what is allowed.
"""
import math

import numpy as np

from ..io.messages import quaternion_to_matrix, time_msg_to_ns
from ..motion import InputRejected

# A quaternion whose norm is this far from 1 is rejected rather than silently normalised.
QUATERNION_NORM_TOLERANCE = 1e-2

__all__ = ["InputRejected", "parse_gravity", "parse_imu", "parse_imu_angular_velocity",
           "parse_pose", "quaternion_from_rpy", "quaternion_to_matrix"]


def quaternion_from_rpy(roll, pitch, yaw=0.0):
    """(x, y, z, w) of the rotation R = Rz(yaw) Ry(pitch) Rx(roll), angles in radians (REP 103)."""
    cr, sr = math.cos(roll / 2.0), math.sin(roll / 2.0)
    cp, sp = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cy, sy = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    return (sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def _vector(topic, what, v):
    vector = np.array([v.x, v.y, v.z], dtype=np.float64)
    if not np.all(np.isfinite(vector)):
        raise InputRejected(f"{topic}: {what} {_show(vector)} is not finite (NaN or Inf); "
                            "allowed: finite numbers")
    return vector


def _show(vector):
    return "(" + ", ".join(f"{c:.6g}" for c in vector) + ")"


def check_body_force(topic, force, max_acceleration):
    """`force` (3,) if its length is at most max_acceleration m/s^2, else InputRejected. A zero
    vector is weightlessness (an IMU in free fall reads no specific force), so it is accepted."""
    norm = float(np.linalg.norm(force))
    if norm > max_acceleration:
        raise InputRejected(f"{topic}: |{_show(force)}| = {norm:.6g} m/s^2 exceeds max_acceleration "
                            f"{max_acceleration:g} m/s^2; allowed: |g| <= {max_acceleration:g}")
    return force


def _frame_of(topic, frame_id, container_frame, world_frame, allow_world):
    if frame_id in ("", container_frame):
        return "container"
    if allow_world and frame_id == world_frame:
        return "world"
    allowed = ["''", repr(container_frame)] + ([repr(world_frame)] if allow_world else [])
    raise InputRejected(f"{topic}: unknown frame_id {frame_id!r}; allowed: {', '.join(allowed)} "
                        "(parameters frame_id, world_frame)")


class Gravity:
    """A validated `gravity` message: the vector and the frame it is given in ('container'/'world')."""

    def __init__(self, vector, frame):
        self.vector = vector
        self.frame = frame

    def in_container(self, orientation):
        """The body force in the container frame, given the container orientation R (3x3)."""
        if self.frame == "world":
            return orientation.T @ self.vector
        return self.vector.copy()


def parse_gravity(msg, container_frame, world_frame, max_acceleration, topic="gravity"):
    """A `geometry_msgs/Vector3Stamped` -> `Gravity`, or InputRejected."""
    frame = _frame_of(topic, msg.header.frame_id, container_frame, world_frame, allow_world=True)
    vector = check_body_force(topic, _vector(topic, "vector", msg.vector), max_acceleration)
    return Gravity(vector, frame)


def parse_imu(msg, container_frame, max_acceleration, topic="imu"):
    """A `sensor_msgs/Imu` -> (body force in the container frame (3,), orientation R (3x3) or None
    when the message says it carries none), or InputRejected."""
    _frame_of(topic, msg.header.frame_id, container_frame, None, allow_world=False)
    specific_force = _vector(topic, "linear_acceleration", msg.linear_acceleration)
    force = check_body_force(topic, -specific_force, max_acceleration)
    if msg.orientation_covariance[0] == -1.0:
        return force, None
    return force, _rotation(topic, msg.orientation, ", or orientation_covariance[0] = -1 for none")


def _rotation(topic, q, alternative=""):
    """The rotation matrix of the geometry_msgs/Quaternion `q`, or InputRejected."""
    quaternion = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
    if not np.all(np.isfinite(quaternion)):
        raise InputRejected(f"{topic}: orientation {_show(quaternion)} is not finite; allowed: a unit "
                            f"quaternion{alternative}")
    norm = float(np.linalg.norm(quaternion))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InputRejected(f"{topic}: orientation {_show(quaternion)} has norm {norm:.6g}; allowed: a "
                            f"unit quaternion (|norm - 1| <= {QUATERNION_NORM_TOLERANCE:g})"
                            f"{alternative}")
    return quaternion_to_matrix(*(quaternion / norm))


def parse_imu_angular_velocity(msg, topic="imu"):
    """The IMU's angular velocity w (3,) rad/s in the container frame, or None when the message
    says it carries none (`angular_velocity_covariance[0] == -1`); InputRejected if not finite."""
    if msg.angular_velocity_covariance[0] == -1.0:
        return None
    return _vector(topic, "angular_velocity", msg.angular_velocity)


def parse_pose(msg, container_frame, world_frame, topic="container_pose"):
    """A `geometry_msgs/PoseStamped` or `nav_msgs/Odometry` of the container in the world ->
    (stamp ns, origin position (3,) m, orientation R (3x3)), or InputRejected."""
    if msg.header.frame_id not in ("", world_frame):
        raise InputRejected(f"{topic}: header.frame_id {msg.header.frame_id!r} is not the world "
                            f"frame; allowed: '', {world_frame!r} (parameter world_frame)")
    child = getattr(msg, "child_frame_id", None)
    if child not in (None, "", container_frame):
        raise InputRejected(f"{topic}: child_frame_id {child!r} is not the container frame; "
                            f"allowed: '', {container_frame!r} (parameter frame_id)")
    pose = msg.pose.pose if child is not None else msg.pose
    return (time_msg_to_ns(msg.header.stamp), _vector(topic, "position", pose.position),
            _rotation(topic, pose.orientation))
