"""The recorder behind sim_node's `record` parameter and `~/record` service: a bag (see
`sph_ros.io.bag`) written by a thread of its own, so that neither the executor nor the solver ever
waits for compression or the disk.

What a recording holds (topic names as the node resolves them; the default names shown):
- every message the node publishes while recording: `/clock` (recorded even when the node does not
  publish it live; then with the same simulated-time stamp it would carry), `/particles/sim_time`,
  `/container` (the latest marker is recorded when the recording starts, since it is latched),
  `/diagnostics`, and `/particles` at `record_rate` (below), each recorded cloud with the liquid's
  outputs published with it (`/container/wrench`, `/liquid/center_of_mass`, `/liquid/probes`);
- every input message the node receives on `gravity`, `imu`, `container_pose` and
  `container_odom` (accepted or rejected);
- `/sim_node/applied/gravity` and `/sim_node/applied/reset` (geometry_msgs/Vector3Stamped, recorded
  only): each change of the body force that took effect between two solver steps, stamped with the
  exact simulated time it took effect, `vector` = the body force in the container frame (m/s^2) in
  force from then on; a reset (stamp 0) also carries the body force in force after it. When a
  recording starts mid-run, the changes since the last reset come first, so that a fresh simulation
  can be brought to the recorded frames exactly (`replay --resimulate`);
- `/sim_node/applied/angular_velocity` and `/sim_node/applied/angular_acceleration`
  (Vector3Stamped, recorded only, container frame, rad/s and rad/s^2): the container's turning in
  force from the same stamp, recorded just after the applied gravity or reset it came with,
  whenever the container turns or has just stopped turning;
- the scene: attachment `sph_ros/scene.yaml` (the resolved scene, `Scene.to_yaml()`), every mesh
  file it names as attachment `sph_ros/files/<n>/<file name>`, and an MCAP metadata record `sph_ros`
  (scene name, node parameters, the mesh attachment of each scene key).

`record_rate` (Hz of simulated time): of the published clouds, the first one at or after each
multiple of 1/record_rate of simulated time is recorded (with its `particles/sim_time`); a node that
publishes fewer clouds than that per simulated second has all of them recorded, and a paused node
records no new frame (its simulated time stands still). A bag's frames are thus evenly spaced in
simulated time and its size per simulated second does not depend on the machine's speed.

Every message gets a strictly increasing log time (the system clock at hand-over, nanoseconds), so
reading in log-time order is reading in the order the node handed the messages over.

Durability and errors: the writer thread ends the chunk in progress (hands it to the operating
system) at least every `chunk_s` seconds while messages come, and flushes (ends the chunk, fsync)
every `flush_s` seconds; a killed process thus loses at most about `chunk_s` of messages, a power
loss at most `flush_s`, and `sph_ros.io.bag` reads what is left. `stop()` writes the summary and
metadata.yaml. An OSError (disk full, file size limit, I/O error)
stops the recording: what reached the disk stays readable, the error (naming the file) is kept in
`status()` and passed to `on_error`, and later messages are ignored. If the writer falls behind, up
to `max_queue_bytes` of messages wait; beyond that, particle frames are dropped (counted in
`status()['dropped']`), never inputs.
"""
import collections
import math
import os
import threading
import time
from pathlib import Path

from . import msgdefs
from .bag import DEFAULT_CHUNK_SIZE, BagError, BagWriter

SCENE_ATTACHMENT = "sph_ros/scene.yaml"
FILE_ATTACHMENT_PREFIX = "sph_ros/files/"
SPH_METADATA = "sph_ros"
APPLIED_GRAVITY_TOPIC = "~/applied/gravity"
APPLIED_RESET_TOPIC = "~/applied/reset"
APPLIED_ANGULAR_VELOCITY_TOPIC = "~/applied/angular_velocity"
APPLIED_ANGULAR_ACCELERATION_TOPIC = "~/applied/angular_acceleration"
DEFAULT_MAX_QUEUE_BYTES = 256 * 1024 * 1024
DEFAULT_CHUNK_S = 0.25


class RecordError(Exception):
    """A recording cannot start; the message names the path and the reason."""


def scene_files(config):
    """[(dotted key, absolute path)] of every mesh file a resolved scene config names."""
    found = []

    def walk(node, path):
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "file" and isinstance(value, str):
                    found.append((".".join(path + [key]), value))
                else:
                    walk(value, path + [str(key)])
        elif isinstance(node, list):
            for index, item in enumerate(node):
                walk(item, path[:-1] + [f"{path[-1]}[{index}]"] if path else [f"[{index}]"])

    walk(config, [])
    return found


class FrameThinner:
    """Which clouds to record at `rate` Hz of simulated time (see the module docstring)."""

    def __init__(self, rate):
        self.rate = float(rate)
        self._next_ns = None
        self._last_ns = None

    def take(self, sim_time_ns):
        if self._last_ns is not None and sim_time_ns < self._last_ns:
            self._next_ns = None          # a reset: simulated time starts again
        if self._last_ns is not None and sim_time_ns == self._last_ns:
            return False                  # paused: the same state again
        if self._next_ns is not None and sim_time_ns < self._next_ns:
            return False
        self._last_ns = sim_time_ns
        if self.rate > 0:
            period = 1e9 / self.rate
            self._next_ns = int(math.floor(sim_time_ns / period) + 1) * period
        else:
            self._next_ns = None
        return True


class Recorder:
    """One recording. `start()`, then `topic()`/`message()`/`frame()`/`attach()`/`metadata()` from
    any thread (in the order given, they reach the file), `status()`, `stop()`. `flush_s` and
    `chunk_s` (seconds) and `chunk_size` (bytes of uncompressed records per chunk): see the module
    docstring; `clock` gives the log times (ns)."""

    def __init__(self, path, flush_s=1.0, record_rate=30.0, max_queue_bytes=DEFAULT_MAX_QUEUE_BYTES,
                 on_error=None, custom_data=None, clock=time.time_ns, frame_topics=(),
                 chunk_s=DEFAULT_CHUNK_S, chunk_size=DEFAULT_CHUNK_SIZE):
        self.requested_path = str(path)
        self.path = None
        self._flush_s = float(flush_s)
        self._chunk_s = float(chunk_s)
        self._chunk_size = int(chunk_size)
        self._thinner = FrameThinner(record_rate)
        self._max_queue_bytes = int(max_queue_bytes)
        self._on_error = on_error
        self._custom_data = custom_data
        self._clock = clock
        self._frame_topics = set(frame_topics)
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._queue = collections.deque()
        self._queued_bytes = 0
        self._last_log_ns = 0
        self._stopping = False
        self._thread = None
        self._writer = None
        self._declared = {}
        self._stats = {"messages": 0, "bytes": 0, "on_disk_messages": 0, "dropped": 0,
                       "flushes": 0, "error": None, "closed": False, "writer_cpu_s": 0.0}

    # ---- control ----------------------------------------------------------------------------
    def start(self):
        """Create the bag (RecordError naming the path if impossible) and start the writer thread;
        returns the bag directory actually used."""
        try:
            self._writer = BagWriter(self.requested_path, chunk_size=self._chunk_size,
                                     custom_data=self._custom_data)
        except BagError as error:
            raise RecordError(str(error)) from None
        self.path = self._writer.path
        self._thread = threading.Thread(target=self._run, name="sph-recorder", daemon=True)
        self._thread.start()
        return self.path

    def stop(self, timeout=10.0):
        """Write what is queued, close the file (summary, metadata.yaml); True if it finished in
        time. Safe to call more than once."""
        with self._cond:
            self._stopping = True
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(timeout)
            return not self._thread.is_alive()
        return True

    @property
    def active(self):
        with self._lock:
            return (self._thread is not None and not self._stopping
                    and self._stats["error"] is None)

    def status(self):
        with self._lock:
            return dict(self._stats, path=str(self.path) if self.path else self.requested_path,
                        queued_bytes=self._queued_bytes, active=self._thread is not None
                        and not self._stopping and self._stats["error"] is None)

    def set_record_rate(self, rate):
        with self._lock:
            self._thinner.rate = float(rate)

    def set_flush_s(self, seconds):
        with self._cond:
            self._flush_s = float(seconds)
            self._cond.notify()

    # ---- content (any thread) -------------------------------------------------------------------
    def topic(self, name, type_name, qos_profiles=()):
        """Declare a topic (before its first message); `qos_profiles`: rclpy QoSProfiles."""
        profiles = [p if isinstance(p, dict) else msgdefs.qos_to_dict(p) for p in qos_profiles]
        with self._lock:
            if name in self._declared:
                return
            self._declared[name] = type_name
        self._put(("topic", name, type_name, profiles), 0, force=True)

    def declared(self, name):
        with self._lock:
            return name in self._declared

    def message(self, topic, msg, publish_time_ns=None):
        """Record a message (a ROS message object, serialised in the writer thread, or bytes) on a
        declared topic; the object must not be changed afterwards."""
        size = _size_of(msg)
        self._put(("message", topic, msg, publish_time_ns), size,
                  force=topic not in self._frame_topics)

    def frame(self, sim_time_ns, items):
        """A published cloud and its companions [(topic, msg)]: recorded if `record_rate` takes
        this simulated time; True if taken."""
        with self._lock:
            take = self._thinner.take(int(sim_time_ns))
        if take:
            for topic, msg in items:
                self.message(topic, msg)
        return take

    def attach(self, name, media_type, data):
        self._put(("attach", name, media_type, bytes(data)), len(data), force=True)

    def metadata(self, name, mapping):
        self._put(("metadata", name, dict(mapping)), 0, force=True)

    def _put(self, item, size, force):
        with self._cond:
            if self._stopping or self._stats["error"] is not None or self._thread is None:
                return False
            if not force and self._queued_bytes + size > self._max_queue_bytes:
                self._stats["dropped"] += 1
                return False
            now = max(self._clock(), self._last_log_ns + 1)
            self._last_log_ns = now
            self._queue.append((now, size, item))
            self._queued_bytes += size
            self._cond.notify()
            return True

    # ---- the writer thread ---------------------------------------------------------------------
    def _run(self):
        from rclpy.serialization import serialize_message

        writer = self._writer
        last_flush = last_chunk = time.monotonic()
        try:
            while True:
                with self._cond:
                    while not self._queue and not self._stopping:
                        remaining = self._flush_s - (time.monotonic() - last_flush)
                        if remaining <= 0:
                            break
                        self._cond.wait(remaining)
                    batch = list(self._queue)
                    self._queue.clear()
                    stopping = self._stopping
                cpu_start = time.thread_time()
                for log_ns, size, item in batch:
                    kind = item[0]
                    if kind == "topic":
                        _, name, type_name, profiles = item
                        writer.add_topic(name, type_name, profiles)
                    elif kind == "message":
                        _, topic, msg, publish_ns = item
                        data = (msg if isinstance(msg, (bytes, bytearray))
                                else serialize_message(msg))
                        writer.write(topic, data, log_ns, log_ns if publish_ns is None
                                     else publish_ns)
                        with self._lock:
                            self._stats["messages"] += 1
                            self._stats["bytes"] += len(data)
                    elif kind == "attach":
                        _, name, media_type, data = item
                        writer.attach(name, media_type, data, log_ns)
                    elif kind == "metadata":
                        _, name, mapping = item
                        writer.add_metadata(name, mapping)
                    with self._lock:
                        self._queued_bytes -= size
                if stopping:
                    writer.close()
                    with self._lock:
                        self._stats["writer_cpu_s"] += time.thread_time() - cpu_start
                        self._stats["on_disk_messages"] = writer.message_count
                        self._stats["closed"] = True
                    return
                now = time.monotonic()
                if now - last_flush >= self._flush_s:
                    writer.flush()
                    last_flush = last_chunk = time.monotonic()
                    with self._lock:
                        self._stats["on_disk_messages"] = writer.message_count
                        self._stats["flushes"] += 1
                elif now - last_chunk >= self._chunk_s:
                    # the chunk in progress lives in this process: hand it to the OS, so that a
                    # killed process loses at most chunk_s (fsync, for power loss, stays at flush_s)
                    writer.flush(fsync=False)
                    last_chunk = now
                with self._lock:
                    self._stats["writer_cpu_s"] += time.thread_time() - cpu_start
        except Exception as error:  # never die silently: report, keep what is on disk
            self._fail(error)

    def _fail(self, error):
        writer = self._writer
        if isinstance(error, OSError):
            from .bag import _os_reason
            reason = f"{writer.file_path}: {_os_reason(error)}"
        else:
            reason = f"{writer.file_path}: {type(error).__name__}: {error}"
        writer.abort()
        with self._lock:
            self._stats["error"] = f"recording stopped: {reason}; the bag keeps what was on disk"
            self._queue.clear()
            self._queued_bytes = 0
        if self._on_error is not None:
            self._on_error(self._stats["error"])


def _size_of(msg):
    if isinstance(msg, (bytes, bytearray)):
        return len(msg)
    data = getattr(msg, "data", None)
    try:
        return 256 + len(data) if data is not None and not isinstance(data, str) else 256
    except TypeError:
        return 256


def describe_run(recorder, scene, parameters, node_name, applied_topics):
    """Attach the scene (resolved YAML and every mesh file) and the `sph_ros` metadata record."""
    import yaml

    config = scene.config
    files = {}
    for index, (key, path) in enumerate(scene_files(config)):
        name = f"{FILE_ATTACHMENT_PREFIX}{index}/{Path(path).name}"
        try:
            with open(path, "rb") as handle:
                recorder.attach(name, "application/octet-stream", handle.read())
            files[key] = name
        except OSError as error:
            files[key] = f"unreadable: {error}"
    recorder.attach(SCENE_ATTACHMENT, "application/yaml", scene.to_yaml().encode("utf-8"))
    recorder.metadata(SPH_METADATA, {
        "scene_name": scene.name,
        "scene_attachment": SCENE_ATTACHMENT,
        "scene_files": yaml.safe_dump(files, default_flow_style=True).strip(),
        "particles": str(scene.particle_count),
        "node": node_name,
        "parameters": yaml.safe_dump({k: v for k, v in parameters.items()},
                                     default_flow_style=True, width=10000).strip(),
        "applied_gravity_topic": applied_topics[0],
        "applied_reset_topic": applied_topics[1],
        **{f"applied_{name}_topic": topic for name, topic in
           zip(("angular_velocity", "angular_acceleration"), applied_topics[2:])},
        "numba_num_threads": os.environ.get("NUMBA_NUM_THREADS", ""),
    })
