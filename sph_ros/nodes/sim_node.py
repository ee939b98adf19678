"""sim_node: the live SPH fluid as a ROS 2 node (an adapter: parameters in, messages out).

Topics (names in `sph_ros.io.messages`):
- in  `gravity` (geometry_msgs/Vector3Stamped, reliable) and `imu` (sensor_msgs/Imu, best effort),
  validated by `sph_ros.nodes.inputs`; the latest valid input wins and is applied before the next step.
- out `particles` (sensor_msgs/PointCloud2) and `particles/sim_time` (sensor_msgs/TimeReference,
  published just before each cloud, same stamp, `time_ref` = the cloud's simulated time) at
  `publish_rate`; `container` (visualization_msgs/Marker TRIANGLE_LIST, transient local);
  `/diagnostics` (1 Hz); `/clock` when `publish_clock` is true.
- QoS: particles and particles/sim_time use `reliability` (default reliable, which RViz's PointCloud2
  display expects; best_effort for sensor-data graphs), history depth 2 (a late cloud is worth less
  than the next one). container is reliable and transient local (depth 1) whatever `reliability`
  says, since DDS replays a latched sample to a late subscriber only over a reliable link;
  /diagnostics and /clock are reliable, depth 10 (reliable publishers also serve best-effort
  subscribers, such as rclpy's own /clock subscription).
Services: `~/reset` (std_srvs/Trigger), `~/pause` (std_srvs/SetBool), `~/record` (std_srvs/SetBool:
true starts recording into the `record` parameter's path, or `sph_ros_<date>-<time>` when it is
empty; false closes the bag).

Recording (`record`, `record_rate`, `record_flush_s`; what a bag holds: `sph_ros.io.recorder`): the
node hands every message it publishes or receives to a `Recorder`, whose own thread serialises,
compresses and writes; a recording that fails (unwritable path, disk full) is logged, reported in
/diagnostics (status "<node>: recorder") and stopped, and the simulation goes on.

Threading: the solver runs in `SolverRunner`'s own thread (see `sph_ros.nodes.runner` for why);
every ROS callback here runs in a single-threaded executor and only posts requests to the runner, so
none of them waits for a step. The solver thread itself takes a snapshot every 1 / `publish_rate`
wall seconds, between two steps, and packs, publishes and records it there, as it records each
applied input, so clouds and inputs reach the bag in the order the solver produced them (one lock,
`_output_lock`, keeps that apart from the executor's recording and container marker). Why not in the
executor: numba's OpenMP threads take every core, and a parallel loop waits for its slowest thread,
so Python running beside a step delays the whole step. Measured (tank, 2 cores, `bench node`, real-time
factor at 30 Hz): 0.115-0.118 with the clouds published in the executor, 0.122-0.125 from the
solver thread, 0.138 at 1 Hz; without a subscriber, 30 Hz and 1 Hz read the same.

Stamps: with `publish_clock` false every output is stamped with the node clock at publish time; with
true, with the simulated time (the ROS simulator convention for `use_sim_time` graphs), and `/clock`
carries the same value just before each cloud. Either way `particles/sim_time` gives the exact
simulated time of each cloud (see `sph_ros.io.messages`).
"""
import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Quaternion, Vector3, Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, PointCloud2, TimeReference
from std_msgs.msg import ColorRGBA, Header
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from ..io import messages as layout
from ..io.msgdefs import type_name_of
from ..io.pointcloud import pack_particles
from ..io.recorder import (APPLIED_GRAVITY_TOPIC, APPLIED_RESET_TOPIC, RecordError, Recorder,
                           describe_run)
from .inputs import InputRejected, parse_gravity, parse_imu
from .parameters import NODE_PARAMETERS, check_value, cross_check, descriptor, scene_override_specs
from .runner import SolverRunner

NODE_NAME = "sim_node"
RECORD_SERVICE = "~/record"
RECORDER_STOP_TIMEOUT_S = 10.0
OUTPUT_DEPTH = 2
WARN_THROTTLE_S = 2.0


class StartupError(Exception):
    """The node cannot start; the message says why (bad parameter, bad scene)."""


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


class SimNode(Node):
    """The fluid node. Construct, then `start()` the solver; `close()` stops it."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._specs = {spec.name: spec for spec in NODE_PARAMETERS}
        self._override_specs = {spec.name: spec for spec in scene_override_specs()}
        self._values = {}
        self.add_on_set_parameters_callback(self._validate_parameters)
        self._declare_parameters()
        self._warn_unknown_overrides()
        v = self._values

        from ..simulation import Simulation
        overrides = {name[len("scene_overrides."):]: value for name, value in v.items()
                     if name in self._override_specs and value is not None}
        # Built and warmed up (numba's compilation: seconds on a cold cache, holding the GIL) in the
        # solver's own thread before the node serves ROS, so that a live node answers signals and
        # callbacks promptly, and so that the main thread never starts an OpenMP pool of its own
        # (see `sph_ros.nodes.runner`).
        self._output_lock = threading.RLock()  # outputs and recorder, solver thread vs executor
        self._applied_history = []             # Applied since the last reset
        self._recorder = None
        try:
            self.runner = SolverRunner.building(
                lambda: Simulation.from_scene(v["scene"], overrides or None), v["real_time_factor"],
                on_snapshot=self._on_snapshot, on_error=self._on_solver_error,
                on_applied=self._on_applied, snapshot_period=1.0 / v["publish_rate"])
        except (ValueError, OSError) as error:
            raise StartupError(f"parameter scene {v['scene']!r}: {error}") from error
        self.sim = self.runner.sim
        self.get_logger().info(
            f"scene {self.sim.scene.name!r}: {self.sim.particle_count} particles"
            + (f", overrides {overrides}" if overrides else "")
            + f"; solver ready in {self.runner.warm_up_s:.1f} s")

        self._orientation = np.eye(3)          # container -> world, from the IMU
        self._marker_orientation = None        # orientation of the last published world marker
        self._rejected = {layout.GRAVITY_TOPIC: 0, layout.IMU_TOPIC: 0}
        self._solver_error = None
        self._record_error = None
        self._last_marker = None

        reliability = (ReliabilityPolicy.RELIABLE if v["reliability"] == "reliable"
                       else ReliabilityPolicy.BEST_EFFORT)
        output_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=OUTPUT_DEPTH,
                                reliability=reliability, durability=DurabilityPolicy.VOLATILE)
        # Always reliable: DDS hands a latched sample to late subscribers only over a reliable link.
        latched_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
        status_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                reliability=ReliabilityPolicy.RELIABLE)
        self._particles_pub = self.create_publisher(PointCloud2, layout.PARTICLES_TOPIC, output_qos)
        self._sim_time_pub = self.create_publisher(TimeReference, layout.SIM_TIME_TOPIC, output_qos)
        self._container_pub = self.create_publisher(Marker, layout.CONTAINER_TOPIC, latched_qos)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, layout.DIAGNOSTICS_TOPIC,
                                                      status_qos)
        self._clock_pub = (self.create_publisher(Clock, layout.CLOCK_TOPIC, status_qos)
                           if v["publish_clock"] else None)

        self._qos = {self._particles_pub: output_qos, self._sim_time_pub: output_qos,
                     self._container_pub: latched_qos, self._diagnostics_pub: status_qos}
        self._status_qos = status_qos
        self._gravity_sub = self.create_subscription(
            Vector3Stamped, layout.GRAVITY_TOPIC, self._on_gravity,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._imu_sub = self.create_subscription(Imu, layout.IMU_TOPIC, self._on_imu,
                                                 qos_profile_sensor_data)
        self.create_service(Trigger, layout.RESET_SERVICE, self._on_reset)
        self.create_service(SetBool, layout.PAUSE_SERVICE, self._on_pause)
        self.create_service(SetBool, RECORD_SERVICE, self._on_record)

        self._marker_points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                               for p in self.sim.scene.container_vertices[
                                   self.sim.scene.container_faces.reshape(-1)]]
        self._diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._publish_container()
        if v["record"]:
            self._start_recording(v["record"])

    # ---- parameters ---------------------------------------------------------------------------
    def _declare_parameters(self):
        try:
            for spec in NODE_PARAMETERS:
                self.declare_parameter(spec.name, spec.default, descriptor(spec))
            for spec in self._override_specs.values():
                self.declare_parameter(spec.name, None, descriptor(spec))
        except (InvalidParameterValueException, InvalidParameterTypeException,
                ParameterException) as error:
            raise StartupError(str(error)) from error

    def _warn_unknown_overrides(self):
        known = set(self._specs) | set(self._override_specs) | {"use_sim_time"}
        for name in sorted(set(self._parameter_overrides) - known):
            self.get_logger().warning(
                f"parameter {name!r} is not a parameter of {NODE_NAME} and is ignored; known: "
                f"{', '.join(sorted(self._specs))}, scene_overrides.<scene key>")

    def _validate_parameters(self, parameters):
        """on-set callback (at declaration and at run time): check every value and the constraints
        between them; refuse the whole set with the reason."""
        values = dict(self._values)
        for parameter in parameters:
            spec = self._specs.get(parameter.name) or self._override_specs.get(parameter.name)
            if spec is None:
                continue
            try:
                if parameter.value is None and parameter.name in self._override_specs:
                    values[parameter.name] = None
                else:
                    values[parameter.name] = check_value(spec, parameter.value)
            except ValueError as error:
                return SetParametersResult(successful=False, reason=str(error))
        try:
            cross_check(values)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._values = values
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters):
        """post-set callback: make accepted run-time changes take effect."""
        names = {p.name for p in parameters}
        if "publish_rate" in names:
            self.runner.set_snapshot_period(1.0 / self._values["publish_rate"])
        if "real_time_factor" in names:
            self.runner.set_real_time_factor(self._values["real_time_factor"])
        if names & {"frame_id", "output_frame", "world_frame"}:
            with self._output_lock:
                self._marker_orientation = None
                self._publish_container()
        if self._recorder is not None:
            if names & {"record_rate", "publish_rate"}:
                self._recorder.set_record_rate(self._record_rate())
            if "record_flush_s" in names:
                self._recorder.set_flush_s(self._values["record_flush_s"])
        if "record" in names:
            if self._values["record"]:
                self._start_recording(self._values["record"])
            else:
                self._stop_recording()

    # ---- lifecycle ----------------------------------------------------------------------------
    def start(self):
        self.runner.start()

    def close(self, timeout=1.5):
        """Stop the solver thread (after its current step) and destroy the node."""
        stopped = self.runner.stop(timeout)
        if not stopped:
            self.get_logger().error(f"solver thread did not stop within {timeout} s")
        self._stop_recording()
        self.destroy_node()
        return stopped

    @property
    def solver_error(self):
        return self._solver_error

    def _on_solver_error(self, error):  # solver thread
        self._solver_error = error
        self.get_logger().fatal(f"the solver stopped: {type(error).__name__}: {error}")
        self.context.try_shutdown()

    # ---- inputs -------------------------------------------------------------------------------
    def _reject(self, topic, error):
        self._rejected[topic] += 1
        self.get_logger().warning(f"rejected: {error} (keeping the last good value; "
                                  f"{self._rejected[topic]} rejected on {topic})",
                                  throttle_duration_sec=WARN_THROTTLE_S)

    def _on_gravity(self, msg):
        self._record_input(self._gravity_sub.topic_name, msg)
        v = self._values
        try:
            gravity = parse_gravity(msg, v["frame_id"], v["world_frame"], v["max_acceleration"])
        except InputRejected as error:
            self._reject(layout.GRAVITY_TOPIC, error)
            return
        self.runner.set_gravity(gravity.in_container(self._orientation))

    def _on_imu(self, msg):
        v = self._values
        # recorded and taken as the world orientation at once, so that a cloud the solver thread
        # publishes meanwhile is rotated by the orientation the bag holds before it (else
        # --resimulate, which tracks the bag's imu messages, once read 6 cm off in one frame)
        with self._output_lock:
            self._record_input(self._imu_sub.topic_name, msg)
            try:
                force, orientation = parse_imu(msg, v["frame_id"], v["max_acceleration"])
            except InputRejected as error:
                self._reject(layout.IMU_TOPIC, error)
                return
            if orientation is not None:
                self._orientation = orientation
        self.runner.set_gravity(force)

    def _on_reset(self, request, response):
        self.runner.request_reset()
        response.success = True
        response.message = ("reset: particles and simulated time return to the scene's initial "
                            "state before the next step")
        return response

    def _on_pause(self, request, response):
        self.runner.set_paused(request.data)
        response.success = True
        response.message = "paused" if request.data else "running"
        return response

    # ---- outputs ------------------------------------------------------------------------------
    def _on_snapshot(self, snapshot):  # solver thread, between two steps
        try:
            with self._output_lock:
                self._publish_snapshot(snapshot)
        except Exception as error:  # the solver goes on; a shutdown in progress is not an error
            if self.context.ok():
                self.get_logger().error(f"could not publish the particles: {type(error).__name__}: "
                                        f"{error}", throttle_duration_sec=WARN_THROTTLE_S)

    def _on_applied(self, applied):  # solver thread: an input or reset took effect
        try:
            with self._output_lock:
                self._note_applied(applied)
        except Exception as error:  # as in _on_snapshot: the solver goes on
            if self.context.ok():
                self.get_logger().error(f"could not record the applied {applied.kind}: "
                                        f"{type(error).__name__}: {error}",
                                        throttle_duration_sec=WARN_THROTTLE_S)

    def _stamp(self, time_ns=None):
        if self._values["publish_clock"]:
            if time_ns is None:
                time_ns = self.runner.statistics()["time_ns"]
            return layout.ns_to_time_msg(time_ns)
        return self.get_clock().now().to_msg()

    def _output_frame(self):
        v = self._values
        return (v["world_frame"], self._orientation) if v["output_frame"] == "world" \
            else (v["frame_id"], None)

    def _publish_snapshot(self, snapshot):
        frame, rotation = self._output_frame()
        stamp = self._stamp(snapshot.time_ns)
        header = Header(stamp=stamp, frame_id=frame)
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=stamp))
        sim_time = TimeReference(header=header, time_ref=layout.ns_to_time_msg(snapshot.time_ns),
                                 source=layout.SIM_TIME_SOURCE)
        self._sim_time_pub.publish(sim_time)
        cloud = pack_particles(snapshot.position, snapshot.velocity, snapshot.density,
                               snapshot.pressure, header, rotation)
        self._particles_pub.publish(cloud)
        recorder = self._recorder
        if recorder is not None:
            recorder.message(self._clock_topic(),
                             Clock(clock=layout.ns_to_time_msg(snapshot.time_ns)))
            recorder.frame(snapshot.time_ns, [(self._sim_time_pub.topic_name, sim_time),
                                              (self._particles_pub.topic_name, cloud)])
        if rotation is not None and (self._marker_orientation is None
                                     or not np.array_equal(self._marker_orientation, rotation)):
            self._publish_container(stamp)

    def _publish_container(self, stamp=None):
        frame, rotation = self._output_frame()
        marker = Marker()
        marker.header = Header(stamp=stamp or self._stamp(), frame_id=frame)
        marker.ns = "sph_ros/container"
        marker.id = 0
        marker.type = Marker.TRIANGLE_LIST
        marker.action = Marker.ADD
        x, y, z, w = rotation_to_quaternion(rotation) if rotation is not None else (0., 0., 0., 1.)
        marker.pose.orientation = Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))
        marker.scale.x = marker.scale.y = marker.scale.z = 1.0
        marker.color = ColorRGBA(r=0.6, g=0.8, b=1.0, a=0.25)
        marker.points = self._marker_points
        self._container_pub.publish(marker)
        self._last_marker = marker
        if self._recorder is not None:
            self._recorder.message(self._container_pub.topic_name, marker)
        self._marker_orientation = None if rotation is None else rotation.copy()

    def _publish_diagnostics(self):
        s = self.runner.statistics()
        target = self._values["real_time_factor"]
        achieved = s["achieved_real_time_factor"]
        level, summary = DiagnosticStatus.OK, "running"
        if s["paused"]:
            summary = "paused"
        elif target > 0 and achieved < 0.95 * target:
            level, summary = DiagnosticStatus.WARN, (f"behind the target real-time factor "
                                                     f"({achieved:.3f} of {target:g})")
        if s.get("outside_count", 0) or s.get("nonfinite_count", 0):
            level, summary = DiagnosticStatus.WARN, (
                f"{s.get('outside_count', 0)} particles outside the container, "
                f"{s.get('nonfinite_count', 0)} non-finite values")
        if s["error"]:
            level, summary = DiagnosticStatus.ERROR, f"solver stopped: {s['error']}"
        values = {
            "simulated_time_s": repr(float(s["time"])),
            "simulated_time_ns": str(s["time_ns"]),
            "steps": str(s["steps"]),
            "real_time_factor_target": repr(float(target)),
            "real_time_factor_achieved": repr(float(achieved)),
            "steps_per_second": repr(float(s["steps_per_second"])),
            "dt_s": repr(float(s["dt"])),
            "particles": str(s.get("particles", self.sim.particle_count)),
            "density_error_avg": repr(float(s.get("density_error_avg", float("nan")))),
            "density_error_max": repr(float(s.get("density_error_max", float("nan")))),
            "kinetic_energy_j": repr(float(s.get("kinetic_energy", float("nan")))),
            "particles_outside": str(s.get("outside_count", 0)),
            "particles_spilled": str(s.get("spilled_count", 0)),
            "nonfinite_values": str(s.get("nonfinite_count", 0)),
            "rejected_inputs": str(sum(self._rejected.values())),
            "rejected_gravity": str(self._rejected[layout.GRAVITY_TOPIC]),
            "rejected_imu": str(self._rejected[layout.IMU_TOPIC]),
            "paused": str(bool(s["paused"])).lower(),
            "scene": self.sim.scene.name,
        }
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: simulation",
                                  message=summary, hardware_id=f"sph_ros/{self.sim.scene.name}",
                                  values=[KeyValue(key=k, value=val) for k, val in values.items()])
        array = DiagnosticArray(header=Header(stamp=self._stamp()),
                                status=[status, self._recorder_status()])
        self._diagnostics_pub.publish(array)
        if self._recorder is not None:
            self._recorder.message(self._diagnostics_pub.topic_name, array)

    # ---- recording ------------------------------------------------------------------------------
    def _record_rate(self):
        return self._values["record_rate"] or self._values["publish_rate"]

    def _clock_topic(self):
        return self.resolve_topic_name(layout.CLOCK_TOPIC)

    def _offered_qos(self, publisher):
        """The QoS our publisher offers, as the graph reports it (what rosbag2 records)."""
        infos = [i.qos_profile for i in self.get_publishers_info_by_topic(publisher.topic_name)
                 if i.node_name == self.get_name() and i.node_namespace == self.get_namespace()]
        return infos[:1] or [self._qos[publisher]]

    def _applied_message(self, applied):
        x, y, z = (float(c) for c in applied.gravity)
        return Vector3Stamped(header=Header(stamp=layout.ns_to_time_msg(applied.time_ns),
                                            frame_id=self._values["frame_id"]),
                              vector=Vector3(x=x, y=y, z=z))

    def _applied_topic(self, applied):
        return self.resolve_topic_name(APPLIED_RESET_TOPIC if applied.kind == "reset"
                                       else APPLIED_GRAVITY_TOPIC)

    def _note_applied(self, applied):
        """Keep the inputs since the last reset (a recording started later replays them first)
        and record the change."""
        if applied.kind == "reset":
            self._applied_history = [applied]
        else:
            self._applied_history.append(applied)
        if self._recorder is not None:
            self._recorder.message(self._applied_topic(applied), self._applied_message(applied))

    def _record_input(self, topic, msg):
        recorder = self._recorder
        if recorder is None or not recorder.active:
            return
        if not recorder.declared(topic):
            recorder.topic(topic, type_name_of(msg),
                           [i.qos_profile for i in self.get_publishers_info_by_topic(topic)])
        recorder.message(topic, msg)

    def _start_recording(self, path):
        """Start a recording into `path` (a new directory); (success, message)."""
        self._stop_recording()
        v = self._values
        recorder = Recorder(path, flush_s=v["record_flush_s"], record_rate=self._record_rate(),
                            on_error=self._on_record_error,
                            frame_topics=(self._particles_pub.topic_name,),
                            custom_data={"sph_ros.scene": self.sim.scene.name})
        try:
            bag_dir = recorder.start()
        except RecordError as error:
            self._record_error = f"cannot record: {error}"
            self.get_logger().error(f"{self._record_error}; the simulation goes on without "
                                    "recording")
            return False, self._record_error
        outputs = ((self._particles_pub, "sensor_msgs/msg/PointCloud2"),
                   (self._sim_time_pub, "sensor_msgs/msg/TimeReference"),
                   (self._container_pub, "visualization_msgs/msg/Marker"),
                   (self._diagnostics_pub, "diagnostic_msgs/msg/DiagnosticArray"))
        for publisher, type_name in outputs:
            recorder.topic(publisher.topic_name, type_name, self._offered_qos(publisher))
        clock_qos = ([i.qos_profile for i in self.get_publishers_info_by_topic(self._clock_topic())
                      if i.node_name == self.get_name()] if self._clock_pub is not None else [])
        recorder.topic(self._clock_topic(), "rosgraph_msgs/msg/Clock",
                       clock_qos[:1] or [self._status_qos])
        applied_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        applied_topics = [self.resolve_topic_name(t) for t in (APPLIED_GRAVITY_TOPIC,
                                                               APPLIED_RESET_TOPIC)]
        for topic in applied_topics:
            recorder.topic(topic, "geometry_msgs/msg/Vector3Stamped", [applied_qos])
        describe_run(recorder, self.sim.scene, v, self.get_fully_qualified_name(), applied_topics)
        with self._output_lock:  # no input applied and no cloud published between these
            for applied in self._applied_history:
                recorder.message(self._applied_topic(applied), self._applied_message(applied))
            if self._last_marker is not None:
                recorder.message(self._container_pub.topic_name, self._last_marker)
            self._recorder = recorder
        self._record_error = None
        self.get_logger().info(f"recording to {bag_dir}")
        return True, f"recording to {bag_dir}"

    def _stop_recording(self):
        """Close the current recording, if any; (success, message)."""
        with self._output_lock:
            recorder, self._recorder = self._recorder, None
        if recorder is None:
            return True, "not recording"
        finished = recorder.stop(RECORDER_STOP_TIMEOUT_S)
        status = recorder.status()
        if status["error"]:
            return False, status["error"]
        if not finished:
            message = f"bag {status['path']} did not close within {RECORDER_STOP_TIMEOUT_S:g} s"
            self.get_logger().error(message)
            return False, message
        message = (f"bag {status['path']} closed: {status['messages']} messages, "
                   f"{status['bytes'] / 1e6:.1f} MB of message data")
        self._log_info(message)
        return True, message

    def _log_info(self, message):
        """Log, also while shutting down (rclpy's logger then cannot reach /rosout)."""
        if self.context.ok():
            self.get_logger().info(message)
        else:
            print(f"[INFO] [{self.get_name()}]: {message}", file=sys.stderr, flush=True)

    def _on_record_error(self, message):  # recorder thread
        self._record_error = message
        self.get_logger().error(f"{message}; the simulation goes on without recording")

    def _on_record(self, request, response):
        if request.data:
            if self._recorder is not None and self._recorder.active:
                response.success = True
                response.message = f"already recording to {self._recorder.path}"
                return response
            path = self._values["record"] or time.strftime("sph_ros_%Y%m%d-%H%M%S")
            response.success, response.message = self._start_recording(path)
        else:
            response.success, response.message = self._stop_recording()
        return response

    def _recorder_status(self):
        recorder = self._recorder
        status = recorder.status() if recorder is not None else None
        error = (status or {}).get("error") or self._record_error
        if error:
            level, summary = DiagnosticStatus.ERROR, error
        elif status is not None:
            level, summary = DiagnosticStatus.OK, f"recording to {status['path']}"
        else:
            level, summary = DiagnosticStatus.OK, "not recording"
        status = status or {}
        values = {
            "recording": str(bool(status.get("active"))).lower(),
            "path": str(status.get("path", "")),
            "messages": str(status.get("messages", 0)),
            "message_bytes": str(status.get("bytes", 0)),
            "messages_on_disk": str(status.get("on_disk_messages", 0)),
            "flushes": str(status.get("flushes", 0)),
            "dropped_frames": str(status.get("dropped", 0)),
            "writer_cpu_s": repr(float(status.get("writer_cpu_s", 0.0))),
            "record_rate_hz": repr(float(self._record_rate())),
            "error": error or "",
        }
        return DiagnosticStatus(level=level, name=f"{self.get_name()}: recorder", message=summary,
                                hardware_id=f"sph_ros/{self.sim.scene.name}",
                                values=[KeyValue(key=k, value=val) for k, val in values.items()])


def main(args=None):
    """`sim_node [--ros-args ...]`: run until SIGINT/SIGTERM (exit 0); a bad parameter or scene
    exits 2 with the reason."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = SimNode()
        node.start()
        rclpy.spin(node)
    except StartupError as error:
        print(f"{NODE_NAME}: cannot start: {error}", file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        # a SIGINT/SIGTERM that shuts the context down while the executor builds its wait set
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            if node.solver_error is not None:
                code = 1
            node.close()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
