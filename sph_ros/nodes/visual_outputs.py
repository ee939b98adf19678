"""sim_node's optional outputs for viewers: the world-to-container transform on /tf, the liquid's
reconstructed surface on `surface`, and POV-Ray scenes of the current particles (`~/save_povray`).

Each one takes what the node already publishes (a snapshot and the container's orientation) and
adds nothing to a step: the surface is reconstructed in a thread of its own at `surface_rate`, so
a slow reconstruction delays only the next surface, never the solver or a ROS callback.
"""
import os
import threading
import time

import numpy as np

from geometry_msgs.msg import Point, Quaternion, TransformStamped, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker

from ..io import messages as layout

STATIC_TRANSFORM_HINT = ("ros2 run tf2_ros static_transform_publisher --frame-id {world} "
                         "--child-frame-id {container}")


def rotation_to_quaternion(matrix):
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(matrix, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        return ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    i = int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    q[3] = (m[k, j] - m[j, k]) / s
    return tuple(q)


def quaternion_msg(rotation):
    """geometry_msgs/Quaternion of a rotation matrix (identity for None)."""
    x, y, z, w = rotation_to_quaternion(rotation) if rotation is not None else (0., 0., 0., 1.)
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def container_transform(rotation, stamp, world_frame, container_frame, position=(0.0, 0.0, 0.0)):
    """The TransformStamped world_frame -> container_frame of the container's orientation
    `rotation` (container -> world) with its origin at `position` (m, world frame): where the
    container_pose input puts it, and the world's origin for an IMU, which gives no position."""
    transform = TransformStamped()
    transform.header = Header(stamp=stamp, frame_id=world_frame)
    transform.child_frame_id = container_frame
    x, y, z = (float(c) for c in position)
    transform.transform.translation = Vector3(x=x, y=y, z=z)
    transform.transform.rotation = quaternion_msg(rotation)
    return transform


class TransformOutput:
    """/tf (tf2_msgs/TFMessage) of the container's pose (orientation from the IMU or
    container_pose, position from container_pose), where tf2_msgs imports (apt
    ROS); on the pip route, where it does not, `available` is False and `missing_reason()` says
    which static transform to publish instead."""

    def __init__(self, node):
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            self._message, self._publisher = None, None
            return
        from rclpy.qos import QoSProfile
        self._message = TFMessage
        # tf2_ros's TransformBroadcaster: /tf, reliable, volatile, depth 100
        self._publisher = node.create_publisher(TFMessage, layout.TF_TOPIC, QoSProfile(depth=100))

    @property
    def available(self):
        return self._publisher is not None

    @staticmethod
    def missing_reason(world_frame, container_frame):
        hint = STATIC_TRANSFORM_HINT.format(world=world_frame, container=container_frame)
        return (f"publish_tf: tf2_msgs is not installed (the pip route), so /tf is not published; "
                f"for a container that does not turn, publish the static transform: {hint}")

    def publish(self, rotation, stamp, world_frame, container_frame, position=(0.0, 0.0, 0.0)):
        message = self._message(transforms=[container_transform(rotation, stamp, world_frame,
                                                                container_frame, position)])
        self._publisher.publish(message)


def triangle_list_marker(header, namespace, points, colour, rotation=None):
    """visualization_msgs/Marker TRIANGLE_LIST of `points` (geometry_msgs/Point, three per
    triangle) in the frame of `header`, turned by `rotation` (container -> world, or None), in the
    ColorRGBA `colour`."""
    marker = Marker()
    marker.header = header
    marker.ns = namespace
    marker.id = 0
    marker.type = Marker.TRIANGLE_LIST
    marker.action = Marker.ADD
    marker.pose.orientation = quaternion_msg(rotation)
    marker.scale.x = marker.scale.y = marker.scale.z = 1.0
    marker.color = colour
    marker.points = points
    return marker


def surface_marker(vertices, triangles, header, rotation=None):
    """The Marker of a surface mesh (vertices (V, 3) m, triangles (T, 3) indices), in the frame of
    `header`, turned by `rotation` as the container marker is."""
    corners = np.asarray(vertices, dtype=float)[np.asarray(triangles).reshape(-1)]
    points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in corners]
    return triangle_list_marker(header, "sph_ros/surface", points,
                                ColorRGBA(r=0.15, g=0.45, b=0.9, a=0.8), rotation)


class SurfacePublisher:
    """The liquid's surface on `surface`, reconstructed from the latest snapshot in a thread of
    its own, at most `rate` times a wall second; `offer()` (any thread) hands it the newest
    particles and never waits."""

    def __init__(self, publisher, rate, log):
        self._publisher = publisher
        self._period = 1.0 / rate
        self._log = log
        self._condition = threading.Condition()
        self._pending = None
        self._stopping = False
        self.published = 0
        self._thread = threading.Thread(target=self._run, name="surface", daemon=True)
        self._thread.start()

    def set_rate(self, rate):
        self._period = 1.0 / rate

    def offer(self, position, spacing, header, rotation):
        """The newest particles (positions (N, 3) m, container frame, at `spacing` m; a
        snapshot's own array, which nobody changes, so it is kept without a copy) with the header
        and rotation of their cloud."""
        with self._condition:
            self._pending = (position, spacing, header, rotation)
            self._condition.notify()

    def stop(self, timeout=2.0):
        with self._condition:
            self._stopping = True
            self._condition.notify()
        self._thread.join(timeout)

    def _run(self):
        from ..io.surface import reconstruct_surface
        while True:
            with self._condition:
                while self._pending is None and not self._stopping:
                    self._condition.wait()
                if self._stopping:
                    return
                position, spacing, header, rotation = self._pending
                self._pending = None
            started = time.monotonic()
            try:
                if len(position):
                    vertices, triangles = reconstruct_surface(position, spacing)
                    self._publisher.publish(surface_marker(vertices, triangles, header, rotation))
                    self.published += 1
            except Exception as error:  # a failed surface is reported; the node goes on
                self._log("error", f"surface reconstruction failed: {type(error).__name__}: "
                                   f"{error}")
            time.sleep(max(0.0, self._period - (time.monotonic() - started)))


def save_povray(directory, snapshot, scene):
    """Write a POV-Ray 3.7 scene of `snapshot`'s particles in `scene`'s container (container
    frame) into `directory` (created if missing); returns its absolute path. OSError (naming the
    path) if it cannot be written."""
    from ..io.povray import write_povray_scene
    os.makedirs(directory, exist_ok=True)
    path = os.path.abspath(os.path.join(
        directory, f"{scene.name}_{time.strftime('%Y%m%d-%H%M%S')}_t{snapshot.time:09.4f}.pov"))
    write_povray_scene(path, snapshot.position, scene.container_vertices,
                       scene.container_faces, scene.config["particle_spacing"])
    return path
