"""`replay <bag> --resimulate`: rebuild the recorded scene, feed the recorded inputs to a fresh
simulation at their recorded simulated times, and compare with the recorded particles frame by
frame.

What is read from the bag (written by sim_node, see `sph_ros.io.recorder`): the resolved scene
(attachment `sph_ros/scene.yaml`) with its mesh files (attachments `sph_ros/files/...`, extracted to
a temporary folder and put in place of the recorded absolute paths), the node's parameters (metadata
record `sph_ros`), the applied inputs (`<node>/applied/gravity` and `<node>/applied/reset`: the body
force that took effect at each exact simulated time, and each reset; `<node>/applied/angular_velocity`
and `.../angular_acceleration`: the container's turning that took effect with them), and the frames (`particles`,
with `particles/sim_time` for each cloud's exact simulated time). With `output_frame: world`, the
recorded `imu` orientations (and those of `container_pose` / `container_odom`, through the node's
pose tracker) are tracked in the bag's order (as the node tracked them) and the
re-simulated state is rotated into the world frame the same way before comparing.

The fresh simulation starts the way the node starts (`runner.warm_up`: one step, then a reset),
then walks the bag in log-time order: an applied input is applied before the first step that starts
at or after its simulated time, a reset resets, and a frame is compared with the state after the
first step that ends at or after its simulated time. Per frame it prints the maximum and RMS
distance between the recorded and re-simulated particle positions (the re-simulated state is packed
exactly as the node packs a cloud, float32, before comparing), particle by particle id: particles
leave a run (spilled over an open container's rim), so the clouds' rows are matched by the ids the
clouds carry, over the ids in both, and a frame whose id sets differ says how many are in one only.
Clouds recorded before the id field are matched row by row when the counts agree.

Determinism: with the recorded scene, solver and settings unchanged (no `--set`), the re-simulated
positions equal the recorded ones bit for bit (difference 0): stepping is deterministic for a given
scene and start, for any numba thread count, and every input is applied at exactly the step at which
the node applied it. With `--set` (another solver, spacing or time step) the differences measure the
model change; a re-simulated scene with another initial particle count than the recorded one
(another spacing or fluid) has other particles under the same ids, and is compared by the centre
of mass instead (so is a frame of the layout before the id field whose count differs).
`--output BAG` writes the re-simulated frames as a new bag (recorded stamps and log times, so it
replays in step with the original).

A damaged bag (see `sph_ros.io.bag`) is re-simulated from what can be read: damaged parts and
messages that do not decode are skipped and named, and the exit status is 1. Inputs recorded in a
skipped part are missing, so frames after it may differ for that reason alone.
"""
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from ..io.bag import BagError, BagReader, BagReadError, BagWriter, Damage
from ..io.recorder import FILE_ATTACHMENT_PREFIX, SCENE_ATTACHMENT, SPH_METADATA


class ResimulationError(Exception):
    """The bag cannot be re-simulated; the message says why."""


def load_recorded_scene(reader, folder):
    """(scene config dict with mesh paths pointing at extracted attachments, sph_ros metadata)."""
    from ..scene.loader import set_dotted

    meta = reader.metadata_records().get(SPH_METADATA)
    if meta is None:
        raise ResimulationError(f"{reader.path}: not recorded by sph_ros sim_node (no MCAP "
                                f"metadata record {SPH_METADATA!r}); cannot re-simulate")
    attachments = {a.name: a for a in reader.attachments()}
    scene_name = meta.get("scene_attachment", SCENE_ATTACHMENT)
    if scene_name not in attachments:
        raise ResimulationError(f"{reader.path}: the scene attachment {scene_name!r} is missing "
                                f"(attachments: {', '.join(sorted(attachments)) or 'none'})")
    config = yaml.safe_load(attachments[scene_name].data.decode("utf-8"))
    files = yaml.safe_load(meta.get("scene_files", "{}")) or {}
    for key, name in files.items():
        if not str(name).startswith(FILE_ATTACHMENT_PREFIX) or name not in attachments:
            raise ResimulationError(f"{reader.path}: scene key {key}: its mesh file was not "
                                    f"recorded ({name})")
        target = Path(folder, *name[len(FILE_ATTACHMENT_PREFIX):].split("/"))
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(attachments[name].data)
        set_dotted(config, key, str(target), reader.path)
    return config, meta


def _positions(records):
    return np.column_stack([records["x"], records["y"], records["z"]])


def match_by_id(recorded_id, simulated_id):
    """(recorded rows, simulated rows) of the ids in both (unique) id arrays, in id order."""
    _, recorded_rows, simulated_rows = np.intersect1d(recorded_id, simulated_id,
                                                      assume_unique=True, return_indices=True)
    return recorded_rows, simulated_rows


def compare(recorded_xyz, simulated_xyz):
    """Per-particle distances between two (N,3) position arrays: (max, rms) in metres."""
    difference = np.linalg.norm(recorded_xyz.astype(np.float64)
                                - simulated_xyz.astype(np.float64), axis=1)
    if len(difference) == 0:
        return 0.0, 0.0
    return float(difference.max()), float(np.sqrt(np.mean(difference ** 2)))


class Resimulation:
    """The walk through a recorded bag (see the module docstring); `run()` yields one result dict
    per compared frame."""

    def __init__(self, reader, overrides=None, folder=None, max_frames=None):
        from ..simulation import Simulation
        from .runner import warm_up

        self.reader = reader
        self._folder = folder or tempfile.mkdtemp(prefix="sph_ros_resim_")
        self.config, self.meta = load_recorded_scene(reader, self._folder)
        self.parameters = yaml.safe_load(self.meta.get("parameters", "{}")) or {}
        self.overrides = dict(overrides or {})
        try:
            # the recording node's guard, so that a run it rolled back re-simulates through the
            # same rollbacks (bags from before the guard have none)
            self.sim = Simulation.from_scene(self.config, self.overrides or None,
                                             guard=bool(self.parameters.get("guard", False)))
        except ValueError as error:
            raise ResimulationError(f"cannot build the recorded scene: {error}") from None
        warm_up(self.sim)     # the node's start-up
        self.max_frames = max_frames
        topics = reader.topics()
        node = self.meta.get("node", "/sim_node")
        self.gravity_topic = self.meta.get("applied_gravity_topic", node + "/applied/gravity")
        self.reset_topic = self.meta.get("applied_reset_topic", node + "/applied/reset")
        self.angular_velocity_topic = self.meta.get("applied_angular_velocity_topic",
                                                    node + "/applied/angular_velocity")
        self.angular_acceleration_topic = self.meta.get("applied_angular_acceleration_topic",
                                                        node + "/applied/angular_acceleration")
        particles = [t for t in topics.values() if t.type == "sensor_msgs/msg/PointCloud2"
                     and t.name.endswith("particles")]
        if not particles:
            raise ResimulationError(f"{reader.path}: no particles topic to compare with")
        self.particles_topic = sorted((t.name for t in particles), key=len)[0]
        self.sim_time_topic = self.particles_topic + "/sim_time"
        self.imu_topic = None
        if self.parameters.get("output_frame") == "world":
            imu = [t.name for t in topics.values() if t.type == "sensor_msgs/msg/Imu"]
            self.imu_topic = imu[0] if imu else None
        # the container's poses, which set the orientation of world output as the IMU's does
        self.pose_types = {}
        if self.parameters.get("output_frame") == "world":
            self.pose_types = {t.name: t.type for t in topics.values()
                               if t.type in ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry")}
        self.topics = [t for t in (self.gravity_topic, self.reset_topic,
                                   self.angular_velocity_topic, self.angular_acceleration_topic,
                                   self.particles_topic, self.sim_time_topic, self.imu_topic,
                                   *self.pose_types) if t in topics]
        self.particles_qos = topics[self.particles_topic].qos_profiles
        # the same initial particles: the recorded ids name the re-simulated particles
        recorded_count = self.meta.get("particles")
        self.same_particles = (recorded_count is None
                               or str(recorded_count) == str(self.sim.scene.particle_count))
        self.stopped = None   # BagReadError naming the damaged parts of the bag, if any
        self.skipped = []     # Damage: messages that did not decode

    def _advance_to(self, time_ns):
        from ..io.messages import seconds_to_ns

        while seconds_to_ns(self.sim.time) < time_ns:
            self.sim.step()

    def run(self, on_frame=None):
        from rclpy.serialization import deserialize_message

        from ..io.messages import seconds_to_ns, time_msg_to_ns
        from ..io.pointcloud import has_particle_ids, particle_records
        from .inputs import InputRejected, parse_imu

        from ..core.frame import FrameMotion
        from ..motion import PoseTracker
        from .inputs import check_body_force, parse_pose

        refs = {}
        orientation = np.eye(3)
        angular_velocity = np.zeros(3)   # the applied turning's first half, until its second
        # the node's trackers: a pose it rejected did not set its orientation
        g_w = (0.0, 0.0, -float(np.linalg.norm(self.sim.scene.config["gravity"])))
        trackers = {topic: PoseTracker(float(self.parameters.get("pose_window", 0.1)), g_w,
                                       topic=topic) for topic in self.pose_types}
        frames = 0
        try:
            for message in self.reader.messages(topics=self.topics):
                try:
                    decoded = self._decode(message, deserialize_message)
                except Exception as error:  # a damaged message: rclpy or the layout check
                    self.skipped.append(Damage(
                        message.file, None, f"message on {message.topic}",
                        f"log time {message.log_time} ns, in the record at byte "
                        f"{message.offset}: {type(error).__name__}: {error}; skipped"))
                    continue
                if message.topic == self.sim_time_topic:
                    ref = decoded
                    refs[time_msg_to_ns(ref.header.stamp)] = time_msg_to_ns(ref.time_ref)
                elif message.topic == self.gravity_topic:
                    applied = decoded
                    self._advance_to(time_msg_to_ns(applied.header.stamp))
                    v = applied.vector
                    self.sim.gravity = (v.x, v.y, v.z)
                elif message.topic == self.reset_topic:
                    applied = decoded
                    self.sim.reset()
                    v = applied.vector
                    self.sim.gravity = (v.x, v.y, v.z)
                elif message.topic == self.angular_velocity_topic:
                    self._advance_to(time_msg_to_ns(decoded.header.stamp))
                    v = decoded.vector
                    angular_velocity = np.array([v.x, v.y, v.z])
                elif message.topic == self.angular_acceleration_topic:
                    self._advance_to(time_msg_to_ns(decoded.header.stamp))
                    v = decoded.vector
                    self.sim.frame_motion = FrameMotion(angular_velocity=angular_velocity,
                                                        angular_acceleration=(v.x, v.y, v.z))
                elif message.topic in trackers:
                    try:
                        stamp, position, rotation = parse_pose(
                            decoded, self.parameters.get("frame_id", "container"),
                            self.parameters.get("world_frame", "world"), message.topic)
                        motion = trackers[message.topic].update(stamp, position, rotation)
                        check_body_force(message.topic, motion.body_force,
                                         float(self.parameters.get("max_acceleration", 100.0)))
                    except InputRejected:
                        continue
                    orientation = motion.orientation
                elif message.topic == self.imu_topic:
                    try:
                        _, rotation = parse_imu(
                            decoded,
                            self.parameters.get("frame_id", "container"),
                            float(self.parameters.get("max_acceleration", 100.0)))
                    except InputRejected:
                        continue
                    if rotation is not None:
                        orientation = rotation
                elif message.topic == self.particles_topic:
                    cloud, records = decoded
                    with_ids = has_particle_ids(cloud)
                    stamp = time_msg_to_ns(cloud.header.stamp)
                    if stamp not in refs:
                        continue      # no exact simulated time for this cloud
                    time_ns = refs[stamp]
                    self._advance_to(time_ns)
                    recorded = _positions(records)
                    world = cloud.header.frame_id == self.parameters.get("world_frame", "world") \
                        and self.parameters.get("output_frame") == "world"
                    state = self.sim.state
                    simulated_id = state.particle_id
                    # the state as the node would have packed it (float32, rotated like the node)
                    simulated = _positions(particle_records(
                        state.position, state.velocity, state.density, state.pressure,
                        orientation if world else None))
                    result = {"frame": frames, "time_ns": time_ns,
                              "sim_time_ns": seconds_to_ns(self.sim.time),
                              "recorded_count": len(records), "count": self.sim.particle_count,
                              "recorded_only": 0, "simulated_only": 0,
                              "stamp": cloud.header.stamp, "frame_id": cloud.header.frame_id,
                              "log_time": message.log_time, "particle_id": simulated_id,
                              "rotation": orientation.copy() if world else None}
                    if with_ids and self.same_particles:
                        recorded_rows, simulated_rows = match_by_id(records["id"], simulated_id)
                        result["recorded_only"] = len(records) - len(recorded_rows)
                        result["simulated_only"] = len(simulated_id) - len(simulated_rows)
                        result["max"], result["rms"] = compare(recorded[recorded_rows],
                                                               simulated[simulated_rows])
                    elif not with_ids and len(records) == self.sim.particle_count:
                        result["max"], result["rms"] = compare(recorded, simulated)
                    else:
                        result["max"] = result["rms"] = None
                        result["com_difference"] = float(np.linalg.norm(
                            recorded.astype(np.float64).mean(axis=0)
                            - simulated.astype(np.float64).mean(axis=0)))
                    if on_frame is not None:
                        on_frame(result, state)
                    yield result
                    frames += 1
                    if self.max_frames is not None and frames >= self.max_frames:
                        return
        except BagReadError as error:
            self.stopped = error

    def _decode(self, message, deserialize_message):
        """The message as a ROS message (a cloud: (cloud, its particle records))."""
        from geometry_msgs.msg import Vector3Stamped
        from sensor_msgs.msg import Imu, PointCloud2, TimeReference

        from ..io.pointcloud import unpack_particles

        if message.topic == self.particles_topic:
            cloud = deserialize_message(message.data, PointCloud2)
            return cloud, unpack_particles(cloud)
        if message.topic == self.sim_time_topic:
            return deserialize_message(message.data, TimeReference)
        if message.topic == self.imu_topic:
            return deserialize_message(message.data, Imu)
        if message.topic in self.pose_types:
            from geometry_msgs.msg import PoseStamped
            from nav_msgs.msg import Odometry
            kind = PoseStamped if self.pose_types[message.topic].endswith("PoseStamped") else Odometry
            return deserialize_message(message.data, kind)
        return deserialize_message(message.data, Vector3Stamped)

    @property
    def damage(self):
        """Every damaged part met: of the bag (`stopped`) and messages skipped."""
        return (self.stopped.damage if self.stopped is not None else []) + self.skipped


def _format(result):
    t = result["time_ns"] / 1e9
    if result["max"] is not None:
        text = (f"frame {result['frame']:4d}  t = {t:9.6f} s  max {result['max']:.3e} m  "
                f"rms {result['rms']:.3e} m")
        if result["recorded_only"] or result["simulated_only"]:
            text += (f"  (over the ids in both: {result['recorded_only']} recorded only, "
                     f"{result['simulated_only']} re-simulated only)")
    else:
        text = (f"frame {result['frame']:4d}  t = {t:9.6f} s  {result['recorded_count']} recorded "
                f"vs {result['count']} particles: centre-of-mass difference "
                f"{result['com_difference']:.3e} m")
    if result["sim_time_ns"] != result["time_ns"]:
        text += f"  (compared at t = {result['sim_time_ns'] / 1e9:.6f} s)"
    return text


def resimulate(arguments, out=sys.stdout, err=sys.stderr):
    """The --resimulate command (arguments from `replay.parse_arguments`); exit status."""
    from ..scene.loader import parse_override

    try:
        overrides = dict(parse_override(item) for item in arguments.set)
    except ValueError as error:
        print(f"replay: --set: {error}", file=err, flush=True)
        return 2
    try:
        reader = BagReader(arguments.bag)
    except BagError as error:
        print(f"replay: {error}", file=err, flush=True)
        return 2
    writer = None
    try:
        with tempfile.TemporaryDirectory(prefix="sph_ros_resim_") as folder:
            try:
                job = Resimulation(reader, overrides, folder, arguments.max_frames)
            except (ResimulationError, BagError) as error:
                print(f"replay: {error}", file=err, flush=True)
                return 2
            print(f"re-simulating {reader.path}: scene {job.sim.scene.name!r}, "
                  f"{job.sim.particle_count} particles"
                  + (f", overrides {overrides}" if overrides else ", as recorded"), file=out,
                  flush=True)
            on_frame = None
            if arguments.output:
                writer = _ResultBag(arguments.output, job, overrides)
                on_frame = writer.frame
                print(f"writing {writer.path}", file=out, flush=True)
            worst, squares, compared, frames = 0.0, 0.0, 0, 0
            for result in job.run(on_frame):
                frames += 1
                if not arguments.quiet:
                    print(_format(result), file=out, flush=True)
                if result["max"] is not None:
                    worst = max(worst, result["max"])
                    squares += result["rms"] ** 2
                    compared += 1
            if compared:
                print(f"{compared} frames compared: maximum position difference {worst:.3e} m, "
                      f"RMS over frames {math.sqrt(squares / compared):.3e} m"
                      + ("  (identical)" if worst == 0.0 else ""), file=out, flush=True)
            elif frames:
                print(f"{frames} frames re-simulated; particle counts differ, compared by centre "
                      "of mass", file=out, flush=True)
            else:
                print("no frame to compare (no particles with particles/sim_time in the bag)",
                      file=out, flush=True)
            if writer is not None:
                writer.close()
                print(f"wrote {writer.path}", file=out, flush=True)
                writer = None
            code = 0
            if job.damage:
                for damage in job.damage:
                    kind = "stopped" if damage.what == "stopped" else "skipped"
                    print(f"replay: {kind}: {damage}", file=err, flush=True)
                print(f"replay: damaged bag: {len(job.damage)} damaged parts skipped; inputs "
                      "recorded in them are missing, so frames after the first one may differ "
                      "for that reason", file=err, flush=True)
                code = 1
            if arguments.tolerance is not None and worst > arguments.tolerance:
                print(f"replay: maximum difference {worst:.3e} m exceeds --tolerance "
                      f"{arguments.tolerance:g} m", file=err, flush=True)
                code = 3
            return code
    except KeyboardInterrupt:
        return 130
    finally:
        if writer is not None:
            writer.close()
        reader.close()


class _ResultBag:
    """The re-simulated run as a bag: particles (+ sim_time, /clock), the applied inputs as
    recorded, and the re-simulated scene."""

    def __init__(self, path, job, overrides):
        from ..io import msgdefs

        self.job = job
        self.writer = BagWriter(path, custom_data={"sph_ros.resimulated_from":
                                                   str(job.reader.path)})
        self.path = self.writer.path
        w = self.writer
        w.add_topic(job.particles_topic, "sensor_msgs/msg/PointCloud2", job.particles_qos)
        w.add_topic(job.sim_time_topic, "sensor_msgs/msg/TimeReference", job.particles_qos)
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock", [])
        w.attach(SCENE_ATTACHMENT, "application/yaml", job.sim.scene.to_yaml().encode("utf-8"))
        w.add_metadata(SPH_METADATA, dict(job.meta, resimulated_from=str(job.reader.path),
                                          overrides=yaml.safe_dump(overrides,
                                                                   default_flow_style=True).strip(),
                                          scene_files="{}"))
        self._msgdefs = msgdefs

    def frame(self, result, state):
        from rclpy.serialization import serialize_message
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import TimeReference
        from std_msgs.msg import Header

        from ..io.messages import SIM_TIME_SOURCE, ns_to_time_msg
        from ..io.pointcloud import pack_particles

        header = Header(stamp=result["stamp"], frame_id=result["frame_id"])
        rotation = result["rotation"]
        cloud = pack_particles(state.position, state.velocity, state.density, state.pressure,
                               header, rotation, result["particle_id"])
        sim_ns = result["sim_time_ns"]
        log = result["log_time"]
        self.writer.write("/clock", serialize_message(Clock(clock=ns_to_time_msg(sim_ns))), log - 2)
        self.writer.write(self.job.sim_time_topic, serialize_message(TimeReference(
            header=header, time_ref=ns_to_time_msg(sim_ns), source=SIM_TIME_SOURCE)), log - 1)
        self.writer.write(self.job.particles_topic, serialize_message(cloud), log)

    def close(self):
        self.writer.close()
