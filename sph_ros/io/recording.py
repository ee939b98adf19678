"""A run's recordings, as sim_node's `record` parameter and `~/record` service make them: which topics
a bag declares and with which QoS, the scene attachments and metadata, what is recorded when, and
the recorder's own diagnostics status. The node hands over its resolved topic names, the QoS of its
publishers and its settings; what a bag holds is described in `sph_ros.io.recorder`.

A `RunRecording` outlives its recordings: it keeps the inputs applied since the last reset and the
latest container marker, so that a recording started mid-run begins with them (the marker is
latched; the inputs bring a fresh simulation to the recorded frames, `replay --resimulate`).
Every method may be called from any thread: one lock guards the current recording and that state,
and it is never held while the disk is waited for.
"""
import threading
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3, Vector3Stamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from . import messages as layout
from .msgdefs import type_name_of
from ..core.frame import STILL
from .recorder import (APPLIED_ANGULAR_ACCELERATION_TOPIC, APPLIED_ANGULAR_VELOCITY_TOPIC,
                       APPLIED_GRAVITY_TOPIC, APPLIED_RESET_TOPIC, RecordError, Recorder,
                       describe_run)

STOP_TIMEOUT_S = 10.0
# applied inputs are recorded only, never published: the QoS a bag declares for them
APPLIED_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@dataclass(frozen=True)
class RecordedTopics:
    """The node's resolved topic names that a recording declares, with their message types."""

    particles: str
    sim_time: str
    container: str
    diagnostics: str
    clock: str
    applied_gravity: str
    applied_reset: str
    applied_angular_velocity: str
    applied_angular_acceleration: str
    wrench: str
    center_of_mass: str
    probes: str

    @classmethod
    def resolved(cls, resolve):
        """The default names of `sph_ros.io.messages` resolved by `resolve` (the node's
        `resolve_topic_name`)."""
        return cls(particles=resolve(layout.PARTICLES_TOPIC), sim_time=resolve(layout.SIM_TIME_TOPIC),
                   container=resolve(layout.CONTAINER_TOPIC),
                   diagnostics=resolve(layout.DIAGNOSTICS_TOPIC), clock=resolve(layout.CLOCK_TOPIC),
                   applied_gravity=resolve(APPLIED_GRAVITY_TOPIC),
                   applied_reset=resolve(APPLIED_RESET_TOPIC),
                   applied_angular_velocity=resolve(APPLIED_ANGULAR_VELOCITY_TOPIC),
                   applied_angular_acceleration=resolve(APPLIED_ANGULAR_ACCELERATION_TOPIC),
                   wrench=resolve(layout.WRENCH_TOPIC),
                   center_of_mass=resolve(layout.CENTER_OF_MASS_TOPIC),
                   probes=resolve(layout.PROBES_TOPIC))

    def outputs(self):
        """[(topic, message type)] of everything the node publishes that a bag holds."""
        return [(self.particles, "sensor_msgs/msg/PointCloud2"),
                (self.sim_time, "sensor_msgs/msg/TimeReference"),
                (self.container, "visualization_msgs/msg/Marker"),
                (self.diagnostics, "diagnostic_msgs/msg/DiagnosticArray"),
                (self.clock, "rosgraph_msgs/msg/Clock"),
                (self.wrench, "geometry_msgs/msg/WrenchStamped"),
                (self.center_of_mass, "geometry_msgs/msg/PointStamped"),
                (self.probes, "diagnostic_msgs/msg/DiagnosticArray")]


@dataclass(frozen=True)
class RecordingSettings:
    """What a new recording is made with: `path` (a new directory), `flush_s` (seconds between
    flushes to disk), `record_rate` (Hz of simulated time), `frame_id` (of the applied-input
    messages) and `parameters` (the node's, stored in the metadata record)."""

    path: str
    flush_s: float
    record_rate: float
    frame_id: str
    parameters: dict


class RunRecording:
    """The current recording of one node (or none) and what a new one starts with.

    `topics`: `RecordedTopics`; `offered_qos(topic)`: the QoS profiles the node's own publisher of
    `topic` offers as the graph reports them (what rosbag2 records), `default_qos[topic]` the
    profile it was created with, used when the graph does not list it (yet);
    `publishers_qos(topic)`: the profiles of every publisher of an input topic;
    `scene`, `node_name`: stored with the bag; `log(level, message)`, level "info" or "error",
    must work while the node shuts down (a bag closes then).
    """

    def __init__(self, topics, scene, node_name, offered_qos, default_qos, publishers_qos, log):
        self.topics = topics
        self._scene = scene
        self._node_name = node_name
        self._offered_qos = offered_qos
        self._default_qos = default_qos
        self._publishers_qos = publishers_qos
        self._log = log
        self._lock = threading.RLock()
        self._recorder = None
        self._error = None
        self._applied_history = []
        self._frame_written = STILL   # the turning last recorded in the current recording
        self._last_marker = None

    # ---- control (executor) ---------------------------------------------------------------------
    @property
    def active(self):
        recorder = self._recorder
        return recorder is not None and recorder.active

    @property
    def path(self):
        recorder = self._recorder
        return None if recorder is None else recorder.path

    def start(self, settings):
        """Close the current recording, if any, and start one with `settings` (RecordingSettings);
        (success, message). A failure is logged and kept for `status()`; the node goes on."""
        self.stop()
        recorder = Recorder(settings.path, flush_s=settings.flush_s,
                            record_rate=settings.record_rate, on_error=self._on_recorder_error,
                            frame_topics=(self.topics.particles,),
                            custom_data={"sph_ros.scene": self._scene.name})
        try:
            bag_dir = recorder.start()
        except RecordError as error:
            with self._lock:
                self._error = f"cannot record: {error}"
            self._log("error", f"{self._error}; the simulation goes on without recording")
            return False, self._error
        for topic, type_name in self.topics.outputs():
            if topic == self.topics.probes and not self._scene.config.get("probes"):
                continue  # published only for a scene with probes
            recorder.topic(topic, type_name,
                           self._offered_qos(topic)[:1] or [self._default_qos[topic]])
        applied_topics = [self.topics.applied_gravity, self.topics.applied_reset,
                          self.topics.applied_angular_velocity,
                          self.topics.applied_angular_acceleration]
        for topic in applied_topics[:2]:  # the turning's two are declared when first recorded
            recorder.topic(topic, "geometry_msgs/msg/Vector3Stamped", [APPLIED_QOS])
        describe_run(recorder, self._scene, settings.parameters, self._node_name, applied_topics)
        with self._lock:  # no input applied and no marker recorded between these
            self._frame_written = STILL
            for applied in self._applied_history:
                self._write_applied(recorder, applied, settings.frame_id)
            if self._last_marker is not None:
                recorder.message(self.topics.container, self._last_marker)
            self._recorder = recorder
            self._error = None
        self._log("info", f"recording to {bag_dir}")
        return True, f"recording to {bag_dir}"

    def stop(self):
        """Close the current recording, if any (waiting for its writer outside the lock);
        (success, message)."""
        with self._lock:
            recorder, self._recorder = self._recorder, None
        if recorder is None:
            return True, "not recording"
        finished = recorder.stop(STOP_TIMEOUT_S)
        status = recorder.status()
        if status["error"]:
            return False, status["error"]
        if not finished:
            message = f"bag {status['path']} did not close within {STOP_TIMEOUT_S:g} s"
            self._log("error", message)
            return False, message
        message = (f"bag {status['path']} closed: {status['messages']} messages, "
                   f"{status['bytes'] / 1e6:.1f} MB of message data")
        self._log("info", message)
        return True, message

    def set_scene(self, scene):
        """The simulation was rebuilt with `scene`: later recordings hold it, and the inputs
        applied before start again with the new simulation's reset. The current recording, if
        any, is left to the caller to restart (a bag holds one scene)."""
        with self._lock:
            self._scene = scene
            self._applied_history = []

    def set_record_rate(self, rate):
        with self._lock:
            if self._recorder is not None:
                self._recorder.set_record_rate(rate)

    def set_flush_s(self, seconds):
        with self._lock:
            if self._recorder is not None:
                self._recorder.set_flush_s(seconds)

    # ---- content (any thread) -------------------------------------------------------------------
    def applied(self, applied, frame_id):
        """An input or reset that took effect (`sph_ros.nodes.runner.Applied`): kept for a later
        recording (a reset starts the list again) and recorded, stamped in `frame_id`."""
        with self._lock:
            if applied.kind == "reset":
                self._applied_history = [applied]
            else:
                self._applied_history.append(applied)
            if self._recorder is not None:
                self._write_applied(self._recorder, applied, frame_id)

    def input(self, topic, msg):
        """A message the node received on `topic`; its topic is declared with the QoS of the
        publishers the graph lists at the first one."""
        with self._lock:
            recorder = self._recorder
            if recorder is None or not recorder.active:
                return
            if not recorder.declared(topic):
                recorder.topic(topic, type_name_of(msg), self._publishers_qos(topic))
            recorder.message(topic, msg)

    def container(self, marker):
        """The container marker just published: kept (it is latched) and recorded."""
        with self._lock:
            self._last_marker = marker
            if self._recorder is not None:
                self._recorder.message(self.topics.container, marker)

    def frame(self, time_ns, clock_stamp, sim_time, cloud, companions=()):
        """A published cloud at simulated time `time_ns`: `/clock` at `clock_stamp` (recorded
        even when the node does not publish it live), and the cloud with its `sim_time` message
        and its `companions` [(topic, message)] (the liquid's outputs published with it) when
        `record_rate` takes this simulated time."""
        with self._lock:
            if self._recorder is None:
                return
            self._recorder.message(self.topics.clock, Clock(clock=clock_stamp))
            self._recorder.frame(time_ns, [(self.topics.sim_time, sim_time),
                                           (self.topics.particles, cloud), *companions])

    def diagnostics(self, array):
        with self._lock:
            if self._recorder is not None:
                self._recorder.message(self.topics.diagnostics, array)

    # ---- status ---------------------------------------------------------------------------------
    def status(self, name, hardware_id, record_rate):
        """The recorder's DiagnosticStatus `name` (OK recording or not, ERROR after a failure)."""
        with self._lock:
            recorder = self._recorder
            status = recorder.status() if recorder is not None else None
            error = (status or {}).get("error") or self._error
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
            "record_rate_hz": repr(float(record_rate)),
            "error": error or "",
        }
        return DiagnosticStatus(level=level, name=name, message=summary, hardware_id=hardware_id,
                                values=[KeyValue(key=k, value=val) for k, val in values.items()])

    # ---- helpers --------------------------------------------------------------------------------
    def _write_applied(self, recorder, applied, frame_id):
        """Record an applied input: its body force, then its turning while the container turns or
        has just stopped (a run that never turns records no turning, as before it existed)."""
        recorder.message(self._applied_topic(applied), _applied_message(applied, frame_id))
        frame = applied.frame_motion
        if frame.turning or self._frame_written.turning:
            for topic, vector in ((self.topics.applied_angular_velocity, frame.angular_velocity),
                                  (self.topics.applied_angular_acceleration,
                                   frame.angular_acceleration)):
                if not recorder.declared(topic):
                    recorder.topic(topic, "geometry_msgs/msg/Vector3Stamped", [APPLIED_QOS])
                recorder.message(topic, _vector_message(applied.time_ns, frame_id, vector))
        self._frame_written = frame

    def _applied_topic(self, applied):
        return self.topics.applied_reset if applied.kind == "reset" else self.topics.applied_gravity

    def _on_recorder_error(self, message):  # the recorder's writer thread
        with self._lock:
            self._error = message
        self._log("error", f"{message}; the simulation goes on without recording")


def _applied_message(applied, frame_id):
    """The Vector3Stamped of an applied input: the body force (m/s^2, container frame) in force
    from its simulated time on."""
    return _vector_message(applied.time_ns, frame_id, applied.gravity)


def _vector_message(time_ns, frame_id, vector):
    x, y, z = (float(c) for c in vector)
    return Vector3Stamped(header=Header(stamp=layout.ns_to_time_msg(time_ns), frame_id=frame_id),
                          vector=Vector3(x=x, y=y, z=z))
