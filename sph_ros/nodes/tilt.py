"""tilt: publish `gravity` (or `imu` with --imu) for sim_node, for users without `ros2 topic pub`.

    tilt --roll 20                          # a fixed 20-degree roll (about x)
    tilt --roll-amplitude 10 --period 2     # sinusoidal roll, for sloshing
    tilt --shake-x 0.01 --frequency 2       # shake the container along world x (amplitude m, Hz)
    tilt --imu --pitch 15                   # the same as an IMU fixed to the container would see
    tilt --pose --spin --angular-rate 10    # container_pose: a glass spun about its axis
    tilt --pose --circle-radius 0.3 --angular-rate 2 --spin   # a glass on a turntable, off-centre
    tilt --pose --pick-place 0.4 --peak-acceleration 3         # to x = 0.4 m and back, repeatedly

The container's orientation in the world is R = Rz(0) Ry(pitch) Rx(roll(t)) and its position along
world x is shake_x sin(2 pi f t) (acceleration a_w). World gravity g_w = (0, 0, -g).
- `gravity` (Vector3Stamped in the container frame): the body force on the liquid, R^T (g_w - a_w).
- `imu` (Imu, REP 145): specific force R^T (a_w - g_w) as linear_acceleration (+g on z at rest),
  orientation R; angular velocity is not provided (covariance[0] = -1).
- `container_pose` (PoseStamped in `--world-frame`, with --pose): the container origin's world
  position and its orientation Rz(yaw) R, for sim_node to differentiate (REP 105). The origin runs
  on a circle of `--circle-radius` in the world xy plane at `--angular-rate` rad/s; `--spin` also
  turns the container about z at that rate (yaw = rate t), like a glass on a turntable (radius 0: a
  glass spun about its axis). `--pick-place D --peak-acceleration A` moves it along world x to D and
  back, each way a cycloidal move (acceleration A sin(2 pi t / T), T = sqrt(2 pi D / A)) followed by
  a rest of `motion.PICK_PLACE_REST_S`.
In a terminal the arrow keys add to the tilt (left/right: roll, up/down: pitch, by --step degrees),
space or 0 clears the offsets, q quits. Ctrl-C (SIGINT) or SIGTERM exits cleanly with status 0.
"""
import argparse
import math
import os
import select
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from geometry_msgs.msg import Point, PoseStamped, Quaternion, Vector3, Vector3Stamped
from sensor_msgs.msg import Imu
from std_msgs.msg import Header

from ..io.messages import CONTAINER_POSE_TOPIC, GRAVITY_TOPIC, IMU_TOPIC
from ..motion import PoseTrajectory
from .inputs import quaternion_from_rpy, quaternion_to_matrix
from .parameters import NODE_PARAMETERS
from .ros_session import SHUTDOWN_ERRORS, is_shutdown_signal, ros_initialised

KEYS = {"\x1b[D": ("roll", -1), "\x1b[C": ("roll", +1), "\x1b[A": ("pitch", +1),
        "\x1b[B": ("pitch", -1)}

# sim_node's default container frame, which the published gravity names
CONTAINER_FRAME = next(spec.default for spec in NODE_PARAMETERS if spec.name == "frame_id")


def positive(text):
    value = float(text)
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number")
    return value


def finite(text):
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def nonnegative(text):
    value = float(text)
    if not value >= 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number >= 0")
    return value


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="tilt", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--roll", type=finite, default=0.0, help="fixed roll about x, degrees")
    parser.add_argument("--pitch", type=finite, default=0.0, help="fixed pitch about y, degrees")
    parser.add_argument("--roll-amplitude", type=finite, default=0.0,
                        help="sinusoidal roll amplitude, degrees (with --period)")
    parser.add_argument("--period", type=positive, default=2.0, help="roll period, s (default 2)")
    parser.add_argument("--shake-x", type=finite, default=0.0,
                        help="shake amplitude along world x, m (with --frequency)")
    parser.add_argument("--frequency", type=positive, default=1.0, help="shake frequency, Hz")
    parser.add_argument("--imu", action="store_true", help="publish sensor_msgs/Imu on imu")
    parser.add_argument("--pose", action="store_true",
                        help="publish geometry_msgs/PoseStamped on container_pose")
    parser.add_argument("--circle-radius", type=nonnegative, default=0.0,
                        help="with --pose: the origin's circle in the world xy plane, m")
    parser.add_argument("--angular-rate", type=finite, default=0.0,
                        help="with --pose: rate along the circle (and of --spin), rad/s")
    parser.add_argument("--spin", action="store_true",
                        help="with --pose: the container also turns about z at --angular-rate")
    parser.add_argument("--pick-place", type=positive, default=None, metavar="DISTANCE",
                        help="with --pose: move along world x by DISTANCE m and back, repeatedly")
    parser.add_argument("--peak-acceleration", type=positive, default=2.0,
                        help="peak acceleration of --pick-place, m/s^2 (default 2)")
    parser.add_argument("--world-frame", default="world",
                        help="header.frame_id of --pose (default world)")
    parser.add_argument("--topic", default=None, help="topic (default gravity, or imu with --imu)")
    parser.add_argument("--frame", default=CONTAINER_FRAME,
                        help=f"header.frame_id (default {CONTAINER_FRAME})")
    parser.add_argument("--g", type=positive, default=9.81, help="gravity magnitude, m/s^2")
    parser.add_argument("--rate", type=positive, default=50.0, help="messages per second")
    parser.add_argument("--step", type=positive, default=2.0, help="degrees per arrow key press")
    parser.add_argument("--duration", type=positive, default=None, help="exit after this many s")
    parser.add_argument("--no-keys", action="store_true", help="ignore the keyboard")
    args = parser.parse_args(argv)
    if args.pose and args.imu:
        parser.error("--pose and --imu publish different topics: choose one")
    if not args.pose and (args.circle_radius or args.angular_rate or args.spin
                          or args.pick_place is not None):
        parser.error("--circle-radius, --angular-rate, --spin and --pick-place need --pose")
    return args


def tilted_gravity(roll_deg, pitch_deg, g=9.81):
    """The gravity (m/s^2, container frame) on a resting container rolled by `roll_deg` and
    pitched by `pitch_deg` degrees (R = Ry(pitch) Rx(roll), REP 103): R^T (0, 0, -g)."""
    q = quaternion_from_rpy(math.radians(roll_deg), math.radians(pitch_deg))
    return quaternion_to_matrix(*q).T @ np.array([0.0, 0.0, -g])


class Motion:
    """The container's prescribed motion: orientation R(t) and world acceleration a_w(t)."""

    def __init__(self, args):
        self.args = args
        self.offset = {"roll": 0.0, "pitch": 0.0}
        self.trajectory = PoseTrajectory(
            roll=args.roll, pitch=args.pitch, roll_amplitude=args.roll_amplitude,
            period=args.period, shake_x=args.shake_x, frequency=args.frequency,
            circle_radius=args.circle_radius, angular_rate=args.angular_rate, spin=args.spin,
            pick_place=args.pick_place, peak_acceleration=args.peak_acceleration)

    def angles(self, t):
        """(roll, pitch) in radians at `t` s, the arrow keys' offsets added."""
        roll, pitch = self.trajectory.roll_pitch(t)
        return roll + math.radians(self.offset["roll"]), pitch + math.radians(self.offset["pitch"])

    def at(self, t):
        """(quaternion (x, y, z, w), R (3x3), world acceleration (3,)) at time t (s)."""
        roll, pitch = self.angles(t)
        q = quaternion_from_rpy(roll, pitch)
        omega = 2 * math.pi * self.args.frequency
        accel = np.array([-self.args.shake_x * omega * omega * math.sin(omega * t), 0.0, 0.0])
        return q, quaternion_to_matrix(*q), accel

    def body_force(self, t):
        """The body force per mass on the liquid in the container frame."""
        _, rotation, accel = self.at(t)
        return rotation.T @ (np.array([0.0, 0.0, -self.args.g]) - accel)

    def imu(self, t, header):
        q, rotation, accel = self.at(t)
        msg = Imu(header=header)
        msg.orientation = Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
        f = rotation.T @ (accel - np.array([0.0, 0.0, -self.args.g]))
        msg.linear_acceleration = Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2]))
        msg.angular_velocity_covariance[0] = -1.0
        return msg


class PoseMotion(Motion):
    """--pose: the container's world pose (`motion.PoseTrajectory`), the keys' offsets added to its
    tilt."""

    def position(self, t):
        return self.trajectory.position(t)

    def pose(self, t, header):
        roll, pitch = self.angles(t)
        q = quaternion_from_rpy(roll, pitch, self.trajectory.yaw(t))
        p = self.position(t)
        msg = PoseStamped(header=header)
        msg.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        msg.pose.orientation = Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
        return msg


class Keyboard:
    """Arrow keys from a terminal in cbreak mode (Ctrl-C still raises SIGINT); no-op otherwise."""

    def __init__(self, enabled):
        self.fd = None
        self.saved = None
        if enabled and sys.stdin.isatty():
            import termios
            import tty
            self.fd = sys.stdin.fileno()
            self.saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)

    def keys(self):
        if self.fd is None:
            return []
        chunk = ""
        while select.select([self.fd], [], [], 0)[0]:
            data = os.read(self.fd, 64)
            if not data:
                break
            chunk += data.decode(errors="ignore")
        keys, i = [], 0
        while i < len(chunk):
            if chunk.startswith("\x1b[", i) and i + 2 < len(chunk):
                keys.append(chunk[i:i + 3])
                i += 3
            else:
                keys.append(chunk[i])
                i += 1
        return keys

    def restore(self):
        if self.fd is not None:
            import termios
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)
            self.fd = None


class TiltNode(Node):
    def __init__(self, args, keyboard):
        super().__init__("tilt")
        self.args = args
        self.motion = PoseMotion(args) if args.pose else Motion(args)
        self.keyboard = keyboard
        self.start = time.monotonic()
        self.done = False
        if args.pose:
            self.pub = self.create_publisher(PoseStamped, args.topic or CONTAINER_POSE_TOPIC,
                                             qos_profile_sensor_data)
        elif args.imu:
            self.pub = self.create_publisher(Imu, args.topic or IMU_TOPIC, qos_profile_sensor_data)
        else:
            self.pub = self.create_publisher(Vector3Stamped, args.topic or GRAVITY_TOPIC,
                                             QoSProfile(depth=10,
                                                        reliability=ReliabilityPolicy.RELIABLE))
        self.create_timer(1.0 / args.rate, self.tick)
        if keyboard.fd is not None:
            print("arrow keys: left/right roll, up/down pitch; space clears; q quits", flush=True)

    def tick(self):
        for key in self.keyboard.keys():
            if key in KEYS:
                axis, sign = KEYS[key]
                self.motion.offset[axis] += sign * self.args.step
            elif key in (" ", "0"):
                self.motion.offset = {"roll": 0.0, "pitch": 0.0}
            elif key in ("q", "Q"):
                self.done = True
            else:
                continue
            print(f"\rroll {self.args.roll + self.motion.offset['roll']:+.1f} deg, pitch "
                  f"{self.args.pitch + self.motion.offset['pitch']:+.1f} deg   ", end="", flush=True)
        t = time.monotonic() - self.start
        if self.args.duration is not None and t >= self.args.duration:
            self.done = True
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=self.args.frame)
        if self.args.pose:
            header.frame_id = self.args.world_frame
            self.pub.publish(self.motion.pose(t, header))
        elif self.args.imu:
            self.pub.publish(self.motion.imu(t, header))
        else:
            g = self.motion.body_force(t)
            self.pub.publish(Vector3Stamped(header=header,
                                            vector=Vector3(x=float(g[0]), y=float(g[1]),
                                                           z=float(g[2]))))


def main(argv=None):
    argv = sys.argv if argv is None else argv
    ros_args = rclpy.utilities.remove_ros_args(argv)
    args = parse_args(ros_args[1:])
    with ros_initialised(argv):
        keyboard = Keyboard(enabled=not args.no_keys)
        node = None
        try:
            node = TiltNode(args, keyboard)
            while rclpy.ok() and not node.done:
                rclpy.spin_once(node, timeout_sec=0.1)
        except SHUTDOWN_ERRORS as error:
            if not is_shutdown_signal(error):
                raise
        finally:
            keyboard.restore()
            if node is not None:
                node.destroy_node()
    return 0


if __name__ == "__main__":
    sys.exit(main())
