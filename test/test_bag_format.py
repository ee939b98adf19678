"""The bag room without a node: rosbag2 message-definition text, QoS in rosbag2's version-9 form,
BagWriter read back by rosbags and the mcap library, never overwriting, bad bags, the recorder's
flushing and frame thinning, and load_particles. No ROS graph is started here (serialisation only).
"""
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from geometry_msgs.msg import Vector3Stamped
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.serialization import serialize_message
from sensor_msgs.msg import TimeReference
from std_msgs.msg import Header

from conftest import wait_for
from sph_ros.io import msgdefs
from sph_ros.io.bag import BagError, BagReader, BagWriter, claim_bag_dir, load_particles
from sph_ros.io.messages import ns_to_time_msg
from sph_ros.io.pointcloud import pack_particles
from sph_ros.io.recorder import FrameThinner, Recorder, scene_files

T0 = 1_790_000_000_000_000_000


def sections(text):
    """The dependency names of a ros2msg definition, in order."""
    return [part.split("\n", 1)[0] for part in text.split("\n" + "=" * 80 + "\n")[1:]]


def test_definition_text_is_the_root_msg_then_dependencies_depth_first_in_sorted_order():
    """A schema's text is the root .msg, then each dependency once, depth first in sorted order,
    as rosbag2 writes it."""
    text = msgdefs.full_text("sensor_msgs/msg/PointCloud2")
    root = Path(msgdefs._definition_file("sensor_msgs", "msg", "PointCloud2", ".msg")).read_text()
    assert text.startswith(root + "\n" + "=" * 80 + "\nMSG: ")
    assert sections(text) == ["MSG: sensor_msgs/PointField", "MSG: std_msgs/Header",
                              "MSG: builtin_interfaces/Time"]
    # rosbag2's walk: sorted field types per file, each type once, its own types right after it
    assert sections(msgdefs.full_text("visualization_msgs/msg/Marker")) == [
        "MSG: " + name for name in (
            "builtin_interfaces/Duration", "geometry_msgs/Point", "geometry_msgs/Pose",
            "geometry_msgs/Quaternion", "geometry_msgs/Vector3", "sensor_msgs/CompressedImage",
            "std_msgs/Header", "builtin_interfaces/Time", "std_msgs/ColorRGBA",
            "visualization_msgs/MeshFile", "visualization_msgs/UVCoordinate")]
    assert sections(msgdefs.full_text("rosgraph_msgs/msg/Clock")) == [
        "MSG: builtin_interfaces/Time"]
    with pytest.raises(LookupError, match="no_such_pkg"):
        msgdefs.full_text("no_such_pkg/msg/Thing")
    assert msgdefs.type_hash("sensor_msgs/msg/Imu").startswith("RIHS01_")


def test_rosbags_parses_the_definition_texts():
    """rosbags parses every schema text into the root type and each of its dependencies."""
    from rosbags.typesys import get_types_from_msg

    for name in ("sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/Imu",
                 "visualization_msgs/msg/Marker", "diagnostic_msgs/msg/DiagnosticArray"):
        types = get_types_from_msg(msgdefs.full_text(name), name)
        assert name in types and len(types) == 1 + len(sections(msgdefs.full_text(name)))


def test_qos_in_rosbag2_version_9_form_and_back():
    """QoS profiles turn into rosbag2's version-9 mapping and back without loss."""
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=7,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         deadline=Duration(seconds=1.5))
    mapping = msgdefs.qos_to_dict(profile)
    assert mapping["history"] == "keep_last" and mapping["depth"] == 7
    assert mapping["reliability"] == "reliable" and mapping["durability"] == "transient_local"
    assert mapping["deadline"] == {"sec": 1, "nsec": 500_000_000}
    back = msgdefs.qos_from_dict(mapping)
    assert (back.depth, back.reliability, back.durability) == (
        7, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    assert back.deadline.nanoseconds == 1_500_000_000
    infinite = {"sec": 9223372036, "nsec": 854775807}
    sensor = msgdefs.qos_from_dict(dict(msgdefs.qos_to_dict(qos_profile_sensor_data),
                                        lifespan=infinite))
    assert sensor.reliability == ReliabilityPolicy.BEST_EFFORT and sensor.lifespan.nanoseconds == 0
    # version 8 wrote integers
    old = msgdefs.qos_from_dict({"history": 1, "depth": 3, "reliability": 2, "durability": 1,
                                 "deadline": infinite, "lifespan": infinite, "liveliness": 1,
                                 "liveliness_lease_duration": infinite,
                                 "avoid_ros_namespace_conventions": False})
    assert old.reliability == ReliabilityPolicy.BEST_EFFORT
    assert old.durability == DurabilityPolicy.TRANSIENT_LOCAL
    text = msgdefs.qos_profiles_yaml([profile])
    assert "&" not in text and yaml.safe_load(text) == [mapping]
    with pytest.raises(ValueError, match="reliability: unknown value 'sometimes'"):
        msgdefs.qos_from_dict({"reliability": "sometimes"})


def vector(k):
    msg = Vector3Stamped(header=Header(stamp=ns_to_time_msg(k * 1000), frame_id=f"f{k}"))
    msg.vector.x, msg.vector.y, msg.vector.z = float(k), -0.5 * k, 1e-9 * k
    return msg


def test_writer_output_reads_back_with_rosbags_and_mcap(tmp_path):
    """A BagWriter's bag reads back, messages, times and QoS, with rosbags and with the mcap
    library."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    writer = BagWriter(tmp_path / "bag", custom_data={"purpose": "test"})
    writer.add_topic("/v", "geometry_msgs/msg/Vector3Stamped", [QoSProfile(depth=5)])
    writer.add_topic("/t", "sensor_msgs/msg/TimeReference", [qos_profile_sensor_data])
    for k in range(25):
        writer.write("/v", serialize_message(vector(k)), T0 + k * 10, T0 + k * 10 - 3)
        if k % 5 == 0:
            writer.write("/t", serialize_message(TimeReference(source=f"s{k}")), T0 + k * 10 + 1)
        if k == 12:
            writer.flush()
    writer.attach("note.txt", "text/plain", b"hello")
    writer.close()
    bag = tmp_path / "bag"
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap", "metadata.yaml"]
    with AnyReader([bag]) as reader:
        got = [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    vectors = [m for topic, _, m in got if topic == "/v"]
    assert [m.vector.x for m in vectors] == [float(k) for k in range(25)]
    assert [m.header.frame_id for m in vectors] == [f"f{k}" for k in range(25)]
    assert [m.source for topic, _, m in got if topic == "/t"] == [f"s{k}" for k in range(0, 25, 5)]
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
    with open(bag / "bag_0.mcap", "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        publish = [m.publish_time for _, c, m in reader.iter_messages() if c.topic == "/v"]
        attachments = list(reader.iter_attachments())
    assert publish == [T0 + k * 10 - 3 for k in range(25)]
    assert summary.statistics.message_count == 30 and summary.statistics.chunk_count == 2
    assert [a.name for a in attachments] == ["note.txt"] and attachments[0].data == b"hello"
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"] == {"purpose": "test"} and info["message_count"] == 30
    assert info["duration"]["nanoseconds"] == 24 * 10 + 0 and info["version"] == 9
    assert "&" not in (bag / "metadata.yaml").read_text()


def test_an_existing_bag_is_never_overwritten(tmp_path):
    """A bag path that exists gets a numbered sibling directory instead of being overwritten."""
    first = BagWriter(tmp_path / "run")
    first.close()
    before = (tmp_path / "run" / "run_0.mcap").read_bytes()
    second = BagWriter(tmp_path / "run")
    assert second.path == tmp_path / "run-2" and second.file_name == "run-2_0.mcap"
    second.close()
    assert claim_bag_dir(tmp_path / "run") == tmp_path / "run-3"
    assert (tmp_path / "run" / "run_0.mcap").read_bytes() == before
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(BagError, match=f"cannot create the folder {blocker}"):
        BagWriter(blocker / "bag")


def test_bad_bags_are_refused_with_the_reason(tmp_path):
    """A missing, empty or malformed bag is refused with a BagError that names the reason."""
    with pytest.raises(BagError, match="no such bag"):
        BagReader(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="neither metadata.yaml nor an .mcap file"):
        BagReader(tmp_path / "empty")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 5)
    with pytest.raises(BagError, match="is not an MCAP file"):
        BagReader(junk)
    writer = BagWriter(tmp_path / "listed")
    writer.close()
    (tmp_path / "listed" / "listed_0.mcap").unlink()
    with pytest.raises(BagError, match="metadata.yaml lists missing files"):
        BagReader(tmp_path / "listed")


def test_frame_thinning_by_simulated_time():
    """FrameThinner takes the first frame at or after each period of simulated time, none when
    paused, and starts again after a reset."""
    thinner = FrameThinner(10.0)              # one frame per 0.1 s of simulated time
    ms = 1_000_000
    taken = [t for t in range(0, 350 * ms, 30 * ms) if thinner.take(t)]
    assert taken == [0, 120 * ms, 210 * ms, 300 * ms]
    assert not thinner.take(300 * ms)         # paused: the same time again
    assert thinner.take(20 * ms)              # a reset: time starts again
    assert not thinner.take(50 * ms) and thinner.take(100 * ms)


def test_recorder_flushes_to_disk_while_it_runs(tmp_path):
    """What was handed over is on disk within flush_s, readable by a streaming reader while the
    recorder holds the file open."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    recorder = Recorder(tmp_path / "live", flush_s=0.2)
    path = recorder.start()
    try:
        recorder.topic("/v", "geometry_msgs/msg/Vector3Stamped", [QoSProfile(depth=10)])
        for k in range(7):
            recorder.message("/v", vector(k))
        wait_for(lambda: recorder.status()["on_disk_messages"] == 7, timeout=30,
                 what="the flush")
        count = 0
        with open(path / "live_0.mcap", "rb") as handle:
            try:
                for record in StreamReader(handle).records:
                    count += isinstance(record, Message)
            except Exception:
                pass                      # no summary yet: the file simply ends
        assert count == 7
    finally:
        assert recorder.stop()
    status = recorder.status()
    assert status["closed"] and status["messages"] == 7 and status["error"] is None
    with BagReader(path) as reader:
        assert reader.complete and reader.topics()["/v"].count == 7


def test_scene_files_are_found_in_a_resolved_config():
    """scene_files lists every mesh file of a resolved scene config with its dotted key."""
    config = {"container": {"shape": "mesh", "file": "/a/tank.stl"},
              "fluid": [{"box": {"min": [0, 0, 0]}}, {"mesh": {"file": "/b/blob.obj"}}]}
    assert scene_files(config) == [("container.file", "/a/tank.stl"),
                                   ("fluid[1].mesh.file", "/b/blob.obj")]


def test_load_particles_gives_frames_particles_fields(tmp_path):
    """load_particles gives a (frames, particles, fields) array with each frame's simulated time."""
    from sph_ros.io.messages import PARTICLE_FIELDS

    rng = np.random.default_rng(1)
    writer = BagWriter(tmp_path / "frames")
    writer.add_topic("/particles", "sensor_msgs/msg/PointCloud2")
    writer.add_topic("/particles/sim_time", "sensor_msgs/msg/TimeReference")
    expected, times = [], []
    for k in range(4):
        position, velocity = rng.random((50, 3)), rng.random((50, 3))
        density, pressure = rng.random(50) + 1000, rng.random(50)
        stamp = ns_to_time_msg(T0 + k * 33_000_000)
        header = Header(stamp=stamp, frame_id="container")
        sim_ns = 2_500_000 * k + 1
        writer.write("/particles/sim_time", serialize_message(TimeReference(
            header=header, time_ref=ns_to_time_msg(sim_ns))), T0 + 2 * k)
        writer.write("/particles", serialize_message(pack_particles(
            position, velocity, density, pressure, header)), T0 + 2 * k + 1)
        expected.append(np.column_stack([position, velocity, density, pressure]))
        times.append(sim_ns)
    writer.close()
    frames = load_particles(tmp_path / "frames")
    assert frames.data.shape == (4, 50, 8) and frames.fields == PARTICLE_FIELDS
    assert list(frames.sim_time_ns) == times and math.isclose(frames.sim_time[1], 0.0025 + 1e-9)
    np.testing.assert_array_equal(frames.data, np.array(expected, dtype=np.float32))
    np.testing.assert_array_equal(frames.position, frames.data[:, :, :3])
    np.testing.assert_array_equal(frames.field("pressure"), frames.data[:, :, 7])
    assert len(load_particles(tmp_path / "frames", start=0.004, end=0.006)) == 1
