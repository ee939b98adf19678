"""sim_node: the live SPH fluid as a ROS 2 node (an adapter: parameters in, messages out).

Topics (names in `sph_ros.io.messages`):
- in  `gravity` (geometry_msgs/Vector3Stamped, reliable) and `imu` (sensor_msgs/Imu, best effort),
  validated by `sph_ros.nodes.inputs`; the latest valid input wins and is applied before the next step.
  The IMU's angular velocity, and the container's world poses on `container_pose`
  (geometry_msgs/PoseStamped) or `container_odom` (nav_msgs/Odometry), both best effort, turn the
  container frame: `sph_ros.motion` estimates the body force at the container origin and the
  frame's turning (docs/robot_loop_inputs.md), applied together; a pose also sets the orientation.
- out `particles` (sensor_msgs/PointCloud2) and `particles/sim_time` (sensor_msgs/TimeReference,
  published just before each cloud, same stamp, `time_ref` = the cloud's simulated time) at
  `publish_rate`; with each cloud (its stamp and frame) the liquid's outputs `container/wrench`
  (geometry_msgs/WrenchStamped, the mean wrench on the container since the previous cloud),
  `liquid/center_of_mass` (geometry_msgs/PointStamped) and, for a scene with probes, `liquid/probes`
  (diagnostic_msgs/DiagnosticArray; layouts in `sph_ros.io.messages`, docs/robot_loop_outputs.md);
  `container` (visualization_msgs/Marker TRIANGLE_LIST, transient local);
  `/diagnostics` (1 Hz); `/clock` when `publish_clock` is true; `surface` (Marker TRIANGLE_LIST)
  when `publish_surface` is true, and `/tf` world_frame -> frame_id of the container's pose (the
  orientation of the IMU or container_pose, the position of container_pose) where
  tf2_msgs imports (`sph_ros.nodes.visual_outputs`).
- QoS: particles, particles/sim_time and the liquid's outputs use `reliability` (default reliable,
  which RViz's PointCloud2 display expects; best_effort for sensor-data graphs), history depth 2 (a
  late cloud is worth less than the next one). container is reliable and transient local (depth
  1) whatever `reliability` says, since DDS replays a latched sample to a late subscriber only over
  a reliable link;
  /diagnostics and /clock are reliable, depth 10 (reliable publishers also serve best-effort
  subscribers, such as rclpy's own /clock subscription).
Services: `~/reset` (std_srvs/Trigger), `~/pause` (std_srvs/SetBool), `~/record` (std_srvs/SetBool:
true starts recording into the `record` parameter's path, or `sph_ros_<date>-<time>` when it is
empty; false closes the bag), `~/save_povray` (std_srvs/Trigger: a POV-Ray scene of the latest
published particles in `povray_dir`, its path in the response).

The guard (`guard`, on by default; `sph_ros.core.guard`): a step that blows up is rolled back inside
the simulation and retried with a smaller step. Every rollback is logged (WARN: cause, detail,
count) and published at once on /diagnostics (status WARN, message and keys naming the cause); the 1 Hz
status stays WARN while the step is reduced and for `ROLLBACK_WARN_S` after the last rollback. When
the step itself fails (the guard paused the run after repeated failures, or with the guard off the
first blow-up), the node does not end: the solver halts, /diagnostics says ERROR with the reason
(published at once and at 1 Hz), the last good cloud is published again at `publish_rate`, every
service and input keeps working, and `~/reset` starts the simulation over, as does setting a
`scene_overrides.<key>` (a smaller time_step, another solver): that rebuilds the simulation from the
scene with the new overrides in the solver thread, checked first (a set whose scene does not load is
refused with the reason), and a recording in progress goes on in a new bag, since a bag holds one
scene. A recording holds the /diagnostics messages of each event, so a reader of the bag sees when
and why each rollback and halt came.

Recording (`record`, `record_rate`, `record_flush_s`): the node hands every message it publishes or
receives to a `sph_ros.io.recording.RunRecording` (what a bag holds: `sph_ros.io.recorder`), whose
recorder thread serialises, compresses and writes; a recording that fails (unwritable path, disk
full) is logged, reported in /diagnostics (status "<node>: recorder") and stopped, and the
simulation goes on.

Threading: the solver runs in `SolverRunner`'s own thread (see `sph_ros.nodes.runner` for why);
every ROS callback here runs in a single-threaded executor and only posts requests to the runner, so
none of them waits for a step. The solver thread itself takes a snapshot every 1 / `publish_rate`
wall seconds, between two steps, and packs, publishes and records it there, as it records each
applied input, so clouds and inputs reach the bag in the order the solver produced them. Why not in
the executor: numba's OpenMP threads take every core, and a parallel loop waits for its slowest
thread, so Python running beside a step delays the whole step (figures: docs/node_design.md,
"Publishing from the solver thread").

The rule of the locks, which every callback follows (the executor's, and `_on_snapshot`,
`_on_applied`, `_on_solver_error` in the solver thread):
- `_output_lock` guards the output side: the IMU orientation (`_orientation`), the orientation of
  the published marker, and the order of publishing and recording. A callback that publishes a
  message, hands one to the recording, or reads or sets the orientation holds it across all of
  these, so the bag holds messages in the order they were published and each cloud is rotated by
  the orientation recorded before it. Nothing under it waits for a step or for the disk.
- `_values` (the parameters) is replaced whole by the on-set callback and never changed in place,
  so it needs no lock: a thread that reads it gets a complete, validated set.
- `runner` (SolverRunner) and `recording` (RunRecording, which also starts and stops bags) carry
  locks of their own and are called from any thread without `_output_lock`; `_rejected` is touched
  by executor callbacks only, `_solver_error` is written once by the solver thread.

Stamps: with `publish_clock` false every output is stamped with the node clock at publish time; with
true, with the simulated time (the ROS simulator convention for `use_sim_time` graphs), and `/clock`
carries the same value just before each cloud. Between two resets these never go backwards: after a
rollback the solver publishes no cloud until its simulated time is back past the last one
(`sph_ros.nodes.runner`), and other outputs are stamped no earlier than the latest stamp given
out; a reset starts the simulated time, and the stamps, again at 0. Either way
`particles/sim_time` gives the exact simulated time of each cloud (see `sph_ros.io.messages`).
"""
import sys
import threading
import time
import traceback

import numpy as np
import rclpy
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (Point, PointStamped, PoseStamped, Vector3, Vector3Stamped, Wrench,
                               WrenchStamped)
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, PointCloud2, TimeReference
from std_msgs.msg import ColorRGBA, Header
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from ..io import messages as layout
from ..io.pointcloud import pack_particles
from ..io.recording import RecordedTopics, RecordingSettings, RunRecording
from ..motion import ImuMotion, PoseTracker
from .inputs import (InputRejected, check_body_force, parse_gravity, parse_imu,
                     parse_imu_angular_velocity, parse_pose)
from .parameters import (NODE_PARAMETERS, OVERRIDE_PREFIX, check_value, cross_check, descriptor,
                         scene_override_specs)
from .ros_session import SHUTDOWN_ERRORS, is_shutdown_signal, ros_initialised
from .runner import RunnerCallbacks, SolverRunner, solver_summary
from .visual_outputs import SurfacePublisher, TransformOutput, save_povray, triangle_list_marker

NODE_NAME = "sim_node"
RECORD_SERVICE = "~/record"
OUTPUT_DEPTH = 2
WARN_THROTTLE_S = 2.0
# The status stays WARN this long (wall s) after a rollback, so that a 1 Hz reader sees it.
ROLLBACK_WARN_S = 10.0


def traceback_text(error):
    return "".join(traceback.format_exception(type(error), error, error.__traceback__)).rstrip()


class StartupError(Exception):
    """The node cannot start; the message says why (bad parameter, bad scene)."""


class SimNode(Node):
    """The fluid node. Construct, then `start()` the solver; `close()` stops it."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._live = False
        self._specs = {spec.name: spec for spec in NODE_PARAMETERS}
        self._override_specs = {spec.name: spec for spec in scene_override_specs()}
        self._values = {}
        self.add_on_set_parameters_callback(self._validate_parameters)
        self._declare_parameters()
        self._warn_unknown_overrides()
        v = self._values

        overrides = self._overrides(v)
        # Built and warmed up (numba's compilation: seconds on a cold cache, holding the GIL) in the
        # solver's own thread before the node serves ROS, so that a live node answers signals and
        # callbacks promptly, and so that the main thread never starts an OpenMP pool of its own
        # (see `sph_ros.nodes.runner`).
        self._output_lock = threading.RLock()  # see the rule of the locks, module docstring
        try:
            self.runner = SolverRunner.building(
                self._simulation_factory(v), v["real_time_factor"],
                callbacks=RunnerCallbacks(
                    on_snapshot=self._on_snapshot, on_applied=self._on_applied,
                    on_guard_event=self._on_guard_event, on_halted=self._on_halted,
                    on_rebuilt=self._on_rebuilt, on_error=self._on_solver_error),
                snapshot_period=1.0 / v["publish_rate"])
        except (ValueError, OSError) as error:
            raise StartupError(f"parameter scene {v['scene']!r}: {error}") from error
        self.sim = self.runner.sim
        self.get_logger().info(
            f"scene {self.sim.scene.name!r}: {self.sim.particle_count} particles"
            + (f", overrides {overrides}" if overrides else "")
            + f"; solver ready in {self.runner.warm_up_s:.1f} s")
        self.get_logger().info(solver_summary(self.sim, self.runner.expected_cost))

        self._orientation = np.eye(3)          # container -> world, from the IMU
        self._orientation_known = False        # an IMU message or a pose has given an orientation
        self._position = np.zeros(3)           # the container's origin in the world (poses only)
        self._last_snapshot = None             # the latest published state (~/save_povray)
        self._marker_orientation = None        # orientation of the last published world marker
        self._rejected = {layout.GRAVITY_TOPIC: 0, layout.IMU_TOPIC: 0,
                          layout.CONTAINER_POSE_TOPIC: 0, layout.CONTAINER_ODOM_TOPIC: 0}
        self._make_motion_estimators()
        self._solver_error = None
        self._stamp_floor_ns = 0   # the latest simulated-time stamp given out since the reset
        self._rebuild_error = ""   # why the last requested rebuild failed ("" if it did not)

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
        self._surface_pub = self.create_publisher(Marker, layout.SURFACE_TOPIC, QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self._surface = None
        self._set_surface(v["publish_surface"])
        # the liquid's outputs go with each cloud, so they share its QoS
        self._wrench_pub = self.create_publisher(WrenchStamped, layout.WRENCH_TOPIC, output_qos)
        self._center_of_mass_pub = self.create_publisher(PointStamped, layout.CENTER_OF_MASS_TOPIC,
                                                         output_qos)
        self._probes_pub = self.create_publisher(DiagnosticArray, layout.PROBES_TOPIC, output_qos)
        self._transform = TransformOutput(self)
        if v["publish_tf"] and not self._transform.available:
            self.get_logger().info(self._transform.missing_reason(v["world_frame"], v["frame_id"]))

        topics = RecordedTopics.resolved(self.resolve_topic_name)
        self.recording = RunRecording(
            topics, self.sim.scene, self.get_fully_qualified_name(),
            offered_qos=lambda topic: self._publishers_qos(topic, own=True),
            default_qos={topics.particles: output_qos, topics.sim_time: output_qos,
                         topics.container: latched_qos, topics.diagnostics: status_qos,
                         topics.clock: status_qos, topics.wrench: output_qos,
                         topics.center_of_mass: output_qos, topics.probes: output_qos},
            publishers_qos=self._publishers_qos, log=self._log)
        self._gravity_sub = self.create_subscription(
            Vector3Stamped, layout.GRAVITY_TOPIC, self._on_gravity,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._imu_sub = self.create_subscription(Imu, layout.IMU_TOPIC, self._on_imu,
                                                 qos_profile_sensor_data)
        # rclpy takes one message type per topic: a pose and an odometry topic, the same tracking
        # (best effort, as the IMU: it also hears reliable publishers)
        self._pose_sub = self.create_subscription(
            PoseStamped, layout.CONTAINER_POSE_TOPIC,
            lambda msg: self._on_pose(msg, layout.CONTAINER_POSE_TOPIC, self._pose_sub),
            qos_profile_sensor_data)
        self._odom_sub = self.create_subscription(
            Odometry, layout.CONTAINER_ODOM_TOPIC,
            lambda msg: self._on_pose(msg, layout.CONTAINER_ODOM_TOPIC, self._odom_sub),
            qos_profile_sensor_data)
        self.create_service(Trigger, layout.RESET_SERVICE, self._on_reset)
        self.create_service(SetBool, layout.PAUSE_SERVICE, self._on_pause)
        self.create_service(SetBool, RECORD_SERVICE, self._on_record)
        self.create_service(Trigger, layout.SAVE_POVRAY_SERVICE, self._on_save_povray)

        self._marker_points = self._container_points(self.sim.scene)
        self._diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._publish_container()
        if v["record"]:
            self._start_recording(v["record"])
        self._live = True   # from now on, parameter sets are run-time changes

    @staticmethod
    def _container_points(scene):
        return [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                for p in scene.container_vertices[scene.container_faces.reshape(-1)]]

    def _overrides(self, values):
        """{dotted scene key: value} of the scene overrides set in `values`."""
        return {name[len(OVERRIDE_PREFIX):]: value for name, value in values.items()
                if name in self._override_specs and value is not None}

    def _simulation_factory(self, values):
        """What builds the simulation of the parameter set `values` (in the solver thread)."""
        from ..simulation import Simulation
        scene, overrides, guard = values["scene"], self._overrides(values) or None, values["guard"]

        def build():
            sim = Simulation.from_scene(scene, overrides, guard=guard)
            for warning in sim.scene.warnings:  # what the build repaired: overlapping regions, ...
                self._log("warn", f"scene {scene!r}: {warning}")
            return sim
        return build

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
            if self._live and any(p.name in self._override_specs for p in parameters):
                self._check_scene(values)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._values = values
        return SetParametersResult(successful=True)

    def _check_scene(self, values):
        """Load (without building) the scene with the overrides of `values`: SceneError (a
        ValueError naming the key and what is allowed) if it does not load."""
        from ..scene.loader import load_scene
        load_scene(values["scene"], self._overrides(values) or None)

    def _apply_parameters(self, parameters):
        """post-set callback: make accepted run-time changes take effect."""
        names = {p.name for p in parameters}
        if names & set(self._override_specs):
            overrides = self._overrides(self._values)
            self.get_logger().info(f"rebuilding the simulation with overrides {overrides}")
            self.runner.request_rebuild(self._simulation_factory(self._values))
        if "publish_rate" in names:
            self.runner.set_snapshot_period(1.0 / self._values["publish_rate"])
        if "real_time_factor" in names:
            self.runner.set_real_time_factor(self._values["real_time_factor"])
        if names & {"frame_id", "output_frame", "world_frame"}:
            with self._output_lock:
                self._marker_orientation = None
                self._publish_container()
        if names & {"record_rate", "publish_rate"}:
            self.recording.set_record_rate(self._record_rate())
        if "record_flush_s" in names:
            self.recording.set_flush_s(self._values["record_flush_s"])
        if names & {"imu_position", "imu_angular_acceleration_time_constant", "pose_window"}:
            self._make_motion_estimators()
        if names & {"publish_surface", "surface_rate"}:
            self._set_surface(self._values["publish_surface"])
        if "record" in names:
            if self._values["record"]:
                self._start_recording(self._values["record"])
            else:
                self.recording.stop()

    # ---- lifecycle ----------------------------------------------------------------------------
    def start(self):
        self.runner.start()

    def close(self, timeout=1.5):
        """Stop the solver thread (after its current step) and destroy the node."""
        stopped = self.runner.stop(timeout)
        if not stopped:
            self.get_logger().error(f"solver thread did not stop within {timeout} s")
        self._set_surface(False)
        self.recording.stop()
        self.destroy_node()
        return stopped

    @property
    def solver_error(self):
        return self._solver_error

    def _on_solver_error(self, error):  # solver thread, which ends: a defect of the node itself
        self._solver_error = error
        self.get_logger().fatal(f"the solver thread failed: {type(error).__name__}: {error}")
        self.context.try_shutdown()

    def _on_guard_event(self, event):  # solver thread, after the step that rolled back
        s = self.runner.statistics()
        what = "paused the simulation" if event.paused else "rolled back"
        self.get_logger().warning(
            f"guard {what} at t = {event.time:.6g} s (step {event.step}): {event.cause}: "
            f"{event.detail}; time step x{event.scale:.3g}; {s['rollbacks']} rollbacks since the "
            "reset")
        self._publish_diagnostics(event=event)

    def _on_rebuilt(self, sim, error):  # solver thread, before the new simulation's first step
        if sim is None:
            self._rebuild_error = f"{type(error).__name__}: {error}"
            self.get_logger().error(f"could not rebuild the simulation ({self._rebuild_error}); "
                                    "the current one goes on")
            return
        self._rebuild_error = ""
        with self._output_lock:
            self.sim = sim
            self._marker_points = self._container_points(sim.scene)
            self._marker_orientation = None
            self._publish_container()
        self.recording.set_scene(sim.scene)
        self.get_logger().info(f"scene {sim.scene.name!r} rebuilt: {sim.particle_count} particles"
                               f", overrides {self._overrides(self._values)}; simulated time "
                               "starts over")
        if self.recording.active:  # a bag holds one scene: the new one goes into a new bag
            self._start_recording(self._values["record"] or self.recording.path)

    def _on_halted(self, reason, error):  # solver thread: it stops stepping until a reset
        from ..simulation import SimulationUnstable
        if error is not None and not isinstance(error, SimulationUnstable):
            self.get_logger().error(f"the solver step failed: {traceback_text(error)}")
        self.get_logger().error(f"simulation halted: {reason}; still publishing the last good "
                                "cloud; ~/reset or a new scene override starts over")
        self._publish_diagnostics(halted=True)

    # ---- inputs -------------------------------------------------------------------------------
    def _reject(self, topic, error):
        self._rejected[topic] += 1
        self.get_logger().warning(f"rejected: {error} (keeping the last good value; "
                                  f"{self._rejected[topic]} rejected on {topic})",
                                  throttle_duration_sec=WARN_THROTTLE_S)

    def _on_gravity(self, msg):
        with self._output_lock:
            self.recording.input(self._gravity_sub.topic_name, msg)
            orientation = self._orientation
        v = self._values
        try:
            gravity = parse_gravity(msg, v["frame_id"], v["world_frame"], v["max_acceleration"])
        except InputRejected as error:
            self._reject(layout.GRAVITY_TOPIC, error)
            return
        self.runner.set_gravity(gravity.in_container(orientation))

    def _make_motion_estimators(self):
        """The IMU's and the poses' motion estimators, from the parameters (anew when they
        change: their history was filtered with the old settings). World gravity points down the
        world z with the scene's gravity's length (REP 103)."""
        v = self._values
        self._imu_motion = ImuMotion(v["imu_position"], v["imu_angular_acceleration_time_constant"],
                                     topic=layout.IMU_TOPIC)
        g_w = (0.0, 0.0, -float(np.linalg.norm(self.sim.scene.config["gravity"])))
        self._pose_trackers = {topic: PoseTracker(v["pose_window"], g_w, topic=topic)
                               for topic in (layout.CONTAINER_POSE_TOPIC,
                                             layout.CONTAINER_ODOM_TOPIC)}

    def _apply_motion(self, topic, motion):
        if motion.note:
            self.get_logger().info(motion.note, throttle_duration_sec=WARN_THROTTLE_S)
        self.runner.set_motion(motion.body_force, motion.frame_motion)

    def _on_imu(self, msg):
        v = self._values
        # recorded and taken as the world orientation in one hold of the lock, so that a cloud the
        # solver thread publishes meanwhile is rotated by the orientation the bag holds before it,
        # which `replay --resimulate` relies on (docs/node_design.md, "The IMU message")
        with self._output_lock:
            self.recording.input(self._imu_sub.topic_name, msg)
            try:
                force, orientation = parse_imu(msg, v["frame_id"], v["max_acceleration"])
                motion = self._imu_motion.update(layout.time_msg_to_ns(msg.header.stamp), force,
                                                 parse_imu_angular_velocity(msg))
                check_body_force(layout.IMU_TOPIC, motion.body_force, v["max_acceleration"])
            except InputRejected as error:
                self._reject(layout.IMU_TOPIC, error)
                return
            if orientation is not None:
                self._orientation = orientation
                self._orientation_known = True
        self._apply_motion(layout.IMU_TOPIC, motion)

    def _on_pose(self, msg, topic, subscription):
        """container_pose / container_odom: the container's world pose gives its motion (body
        force at the origin, turning) and its orientation, for world output and /tf as the IMU's."""
        v = self._values
        with self._output_lock:  # recorded and taken as the orientation at once, as in _on_imu
            self.recording.input(subscription.topic_name, msg)
            try:
                stamp, position, rotation = parse_pose(msg, v["frame_id"], v["world_frame"], topic)
                motion = self._pose_trackers[topic].update(stamp, position, rotation)
                check_body_force(topic, motion.body_force, v["max_acceleration"])
            except InputRejected as error:
                self._reject(topic, error)
                return
            self._orientation = motion.orientation
            self._position = position
            self._orientation_known = True
        self._apply_motion(topic, motion)

    def _on_reset(self, request, response):
        self.runner.request_reset()
        response.success = True
        response.message = ("reset: particles and simulated time return to the scene's initial "
                            "state before the next step")
        return response

    def _on_save_povray(self, request, response):
        with self._output_lock:
            snapshot = self._last_snapshot
        if snapshot is None:
            response.success, response.message = False, "no particles published yet"
            return response
        try:
            path = save_povray(self._values["povray_dir"], snapshot, self.sim.scene)
        except OSError as error:
            response.success = False
            response.message = (f"parameter povray_dir {self._values['povray_dir']!r}: cannot "
                                f"write the scene: {error}")
            return response
        response.success, response.message = True, path
        return response

    def _set_surface(self, on):
        """Start, retune or stop the surface thread to match publish_surface / surface_rate."""
        if on and self._surface is None:
            self._surface = SurfacePublisher(self._surface_pub, self._values["surface_rate"],
                                             self._log)
        elif on:
            self._surface.set_rate(self._values["surface_rate"])
        elif self._surface is not None:
            self._surface.stop()
            self._surface = None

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
                if applied.kind == "reset":
                    self._stamp_floor_ns = 0
                self.recording.applied(applied, self._values["frame_id"])
        except Exception as error:  # as in _on_snapshot: the solver goes on
            if self.context.ok():
                self.get_logger().error(f"could not record the applied {applied.kind}: "
                                        f"{type(error).__name__}: {error}",
                                        throttle_duration_sec=WARN_THROTTLE_S)

    def _stamp(self, time_ns=None):
        """The stamp of an output (of a cloud at simulated time `time_ns`); with publish_clock, the
        simulated time, never before the latest one given out since the reset."""
        if self._values["publish_clock"]:
            if time_ns is None:
                time_ns = self.runner.statistics()["time_ns"]
            with self._output_lock:
                time_ns = self._stamp_floor_ns = max(self._stamp_floor_ns, time_ns)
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
                               snapshot.pressure, header, rotation, snapshot.particle_id)
        self._particles_pub.publish(cloud)
        liquid = self._publish_liquid(snapshot, header, rotation)
        self.recording.frame(snapshot.time_ns, layout.ns_to_time_msg(snapshot.time_ns), sim_time,
                             cloud, liquid)
        self._last_snapshot = snapshot
        v = self._values
        if (v["publish_tf"] and self._transform.available and self._orientation_known
                and v["output_frame"] == "container"):
            self._transform.publish(self._orientation, stamp, v["world_frame"], v["frame_id"],
                                    self._position)
        if self._surface is not None:
            self._surface.offer(snapshot.position, self.sim.scene.config["particle_spacing"],
                                header, rotation)
        if rotation is not None and (self._marker_orientation is None
                                     or not np.array_equal(self._marker_orientation, rotation)):
            self._publish_container(stamp)

    def _publish_liquid(self, snapshot, header, rotation):
        """Publish the liquid's outputs of `snapshot` with its cloud's `header` (rotated to world by
        `rotation`, as the points are): the wrench on the container (when the snapshot has one), the
        centre of mass and the probes (a scene with probes; container frame, their points' frame).
        Returns them as [(recorded topic, message)] for the recording's frame."""
        topics = self.recording.topics
        out = []
        if snapshot.wrench is not None:
            force, torque = snapshot.wrench.force, snapshot.wrench.torque
            if rotation is not None:
                force, torque = rotation @ force, rotation @ torque
            wrench = WrenchStamped(header=header, wrench=Wrench(force=_vector3(force),
                                                                torque=_vector3(torque)))
            self._wrench_pub.publish(wrench)
            out.append((topics.wrench, wrench))
        if snapshot.liquid is not None:
            centre = snapshot.liquid.center_of_mass
            if rotation is not None:
                centre = rotation @ centre
            x, y, z = (float(c) for c in centre)
            point = PointStamped(header=header, point=Point(x=x, y=y, z=z))
            self._center_of_mass_pub.publish(point)
            out.append((topics.center_of_mass, point))
        if snapshot.probes is not None:
            probes = layout.probe_array(Header(stamp=header.stamp,
                                               frame_id=self._values["frame_id"]),
                                        self.sim.probes, snapshot.probes)
            self._probes_pub.publish(probes)
            out.append((topics.probes, probes))
        return out

    def _publish_container(self, stamp=None):
        frame, rotation = self._output_frame()
        marker = triangle_list_marker(Header(stamp=stamp or self._stamp(), frame_id=frame),
                                      "sph_ros/container", self._marker_points,
                                      ColorRGBA(r=0.6, g=0.8, b=1.0, a=0.25), rotation)
        self._container_pub.publish(marker)
        self.recording.container(marker)
        self._marker_orientation = None if rotation is None else rotation.copy()

    def _publish_diagnostics(self, event=None, halted=False):
        """The /diagnostics array, also recorded: from the 1 Hz timer, and at once from the solver
        thread for a guard `event` (its figures in the last_rollback_* keys) or a halt."""
        s = self.runner.statistics()
        level, summary = self._simulation_status(s, event)
        last = {"cause": s["last_rollback_cause"], "detail": s["last_rollback_detail"],
                "time": s["last_rollback_time"]}
        if event is not None:
            last = {"cause": event.cause, "detail": event.detail, "time": float(event.time)}
        occasion = ("pause" if event.paused else "rollback") if event is not None else \
            "halt" if halted else ""
        values = {
            "simulated_time_s": repr(float(s["time"])),
            "simulated_time_ns": str(s["time_ns"]),
            "steps": str(s["steps"]),
            "real_time_factor_target": repr(float(self._values["real_time_factor"])),
            "real_time_factor_achieved": repr(float(s["achieved_real_time_factor"])),
            "steps_per_second": repr(float(s["steps_per_second"])),
            "dt_s": repr(float(s["dt"])),
            "particles": str(s.get("particles", self.sim.particle_count)),
            "density_error_avg": repr(float(s.get("density_error_avg", float("nan")))),
            "density_error_max": repr(float(s.get("density_error_max", float("nan")))),
            "compression_avg": repr(float(s.get("compression_avg", float("nan")))),
            "kinetic_energy_j": repr(float(s.get("kinetic_energy", float("nan")))),
            "particles_outside": str(s.get("outside_count", 0)),
            "particles_spilled": str(s.get("spilled_count", 0)),
            "particles_leaked": str(s.get("leaked_count", 0)),
            "nonfinite_values": str(s.get("nonfinite_count", 0)),
            "guard": str(bool(self._values["guard"])).lower(),
            "rollbacks": str(s["rollbacks"]),
            "last_rollback_cause": last["cause"],
            "last_rollback_detail": last["detail"],
            "last_rollback_time_s": repr(last["time"]),
            "time_step_scale": repr(float(s.get("time_step_scale", 1.0))),
            "halted": str(s["halted"] is not None).lower(),
            "halted_reason": s["halted"] or "",
            "rebuild_error": self._rebuild_error,
            "rejected_inputs": str(sum(self._rejected.values())),
            "rejected_gravity": str(self._rejected[layout.GRAVITY_TOPIC]),
            "rejected_imu": str(self._rejected[layout.IMU_TOPIC]),
            "paused": str(bool(s["paused"])).lower(),
            "scene": self.sim.scene.name,
            "event": occasion,
            **self._liquid_values(),
        }
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: simulation",
                                  message=summary, hardware_id=f"sph_ros/{self.sim.scene.name}",
                                  values=[KeyValue(key=k, value=val) for k, val in values.items()])
        recorder_status = self.recording.status(f"{self.get_name()}: recorder",
                                                f"sph_ros/{self.sim.scene.name}", self._record_rate())
        with self._output_lock:
            array = DiagnosticArray(header=Header(stamp=self._stamp()),
                                    status=[status, recorder_status])
            self._diagnostics_pub.publish(array)
            self.recording.diagnostics(array)

    def _liquid_values(self):
        """The /diagnostics keys of the liquid in the latest published snapshot (container frame;
        NaN before the first one)."""
        with self._output_lock:
            snapshot = self._last_snapshot
        liquid = None if snapshot is None else snapshot.liquid
        nan = float("nan")
        centre = (nan, nan, nan) if liquid is None else liquid.center_of_mass
        return {"liquid_mass_kg": repr(nan if liquid is None else float(liquid.mass)),
                "spilled_mass_kg": repr(nan if liquid is None else float(liquid.spilled_mass)),
                "fill_fraction": repr(nan if liquid is None else float(liquid.fill_fraction)),
                **{f"center_of_mass_{axis}_m": repr(float(c)) for axis, c in zip("xyz", centre)}}

    def _simulation_status(self, s, event):
        """(level, message) of the simulation status from the runner's statistics `s`; for a guard
        `event`, that event's."""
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
        scale = float(s.get("time_step_scale", 1.0))
        recent = time.monotonic() - s["last_rollback_wall"] < ROLLBACK_WARN_S
        if s["rollbacks"] and (recent or scale < 1.0):
            level, summary = DiagnosticStatus.WARN, (
                f"{s['rollbacks']} rollbacks since the reset, the last at t = "
                f"{s['last_rollback_time']:.6g} s: {s['last_rollback_cause']}; time step "
                f"x{scale:.3g}")
        if event is not None and not event.paused:
            level, summary = DiagnosticStatus.WARN, (
                f"rollback {s['rollbacks']} at t = {event.time:.6g} s (step {event.step}): "
                f"{event.cause}: {event.detail}; time step x{event.scale:.3g}")
        if s["halted"]:
            level, summary = DiagnosticStatus.ERROR, (
                f"simulation halted: {s['halted']}; the last good cloud is published; ~/reset or "
                "a new scene override starts over")
        if s["error"]:
            level, summary = DiagnosticStatus.ERROR, f"solver thread failed: {s['error']}"
        return level, summary

    # ---- recording ------------------------------------------------------------------------------
    def _record_rate(self):
        v = self._values
        return v["record_rate"] or v["publish_rate"]

    def _publishers_qos(self, topic, own=False):
        """The QoS profiles of the publishers of `topic` as the graph reports them (what rosbag2
        records); `own`: only this node's."""
        return [i.qos_profile for i in self.get_publishers_info_by_topic(topic)
                if not own or (i.node_name == self.get_name()
                               and i.node_namespace == self.get_namespace())]

    def _start_recording(self, path):
        v = self._values
        return self.recording.start(RecordingSettings(
            path=path, flush_s=v["record_flush_s"], record_rate=self._record_rate(),
            frame_id=v["frame_id"], parameters=v))

    def _log(self, level, message):
        """Log at `level` ("info", "warn" or "error"), also while shutting down (rclpy's logger then
        cannot reach /rosout)."""
        if not self.context.ok():
            print(f"[{level.upper()}] [{self.get_name()}]: {message}", file=sys.stderr, flush=True)
        elif level == "error":  # a call site per severity: rclpy refuses one whose severity changes
            self.get_logger().error(message)
        elif level == "warn":
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    def _on_record(self, request, response):
        if request.data:
            if self.recording.active:
                response.success = True
                response.message = f"already recording to {self.recording.path}"
                return response
            path = self._values["record"] or time.strftime("sph_ros_%Y%m%d-%H%M%S")
            response.success, response.message = self._start_recording(path)
        else:
            response.success, response.message = self.recording.stop()
        return response


def _vector3(values):
    x, y, z = (float(c) for c in values)
    return Vector3(x=x, y=y, z=z)


def main(args=None):
    """`sim_node [--ros-args ...]`: run until SIGINT/SIGTERM (exit 0); a bad parameter or scene
    exits 2 with the reason."""
    node = None
    code = 0
    with ros_initialised(args):
        try:
            node = SimNode()
            node.start()
            rclpy.spin(node)
        except StartupError as error:
            print(f"{NODE_NAME}: cannot start: {error}", file=sys.stderr, flush=True)
            code = 2
        except SHUTDOWN_ERRORS as error:
            if not is_shutdown_signal(error):
                raise
        finally:
            if node is not None:
                if node.solver_error is not None:
                    code = 1
                node.close()
    return code


if __name__ == "__main__":
    sys.exit(main())
