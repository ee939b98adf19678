"""sim_node records a run with tilts, an IMU, a reset and a `~/record` stop/start; the bags are
read back with independent readers (rosbags' AnyReader and type system, the mcap library) and
compared with what the node published, re-simulated exactly with `replay --resimulate`, and loaded
with the Python API. One node serves the module (a start builds the scene and loads the kernels); SIGINT ends it
and closes the second bag.
"""
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from geometry_msgs.msg import Vector3, Vector3Stamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger

from conftest import FAST_SCENE, NodeProcess, SimProbe, ros_environment, wait_for
from sph_ros.io import msgdefs
from sph_ros.io.messages import time_msg_to_ns
from sph_ros.nodes.inputs import quaternion_from_rpy, quaternion_to_matrix

DOMAIN = 70
# Frames per simulated second. The node publishes 40 clouds per wall second and its simulated time
# runs at most as fast as the wall clock (real_time_factor 1), so at least 40 clouds per simulated
# second are published: more than recorded, whatever the machine's speed.
RECORD_RATE = 25.0
PUBLISH_RATE = 40.0
G = 9.81
TILT = math.radians(20.0)


def sim_node_argv(*ros_args):
    """sim_node from this checkout (the editable install), with the coarse test scene."""
    return [sys.executable, "-m", "sph_ros.nodes.sim_node", "--ros-args", *FAST_SCENE, *ros_args]


def gravity_msg(vector):
    x, y, z = (float(c) for c in vector)
    return Vector3Stamped(header=Header(frame_id="container"), vector=Vector3(x=x, y=y, z=z))


def resting_imu(roll):
    q = quaternion_from_rpy(roll, 0.0)
    f = quaternion_to_matrix(*q).T @ np.array([0.0, 0.0, G])
    msg = Imu(header=Header(frame_id="container"))
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
    msg.linear_acceleration = Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2]))
    return msg


def recorder_values(probe, since=0):
    """The key/values of the latest "sim_node: recorder" status received (from index `since`)."""
    for array in reversed(probe.diagnostics.since(since)):
        for status in array.status:
            if status.name.endswith(": recorder"):
                return dict({kv.key: kv.value for kv in status.values}, level=status.level,
                            message=status.message)
    return None


def advance(probe, seconds, what):
    """Wait until the node's simulated time has advanced by `seconds` (from a fresh cloud)."""
    t0, _ = probe.wait_cloud(what=f"a cloud ({what})")
    probe.wait_cloud(lambda t, c: t >= t0 + seconds * 1e9, what=f"{seconds} s later ({what})")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The recorded session: two bags and what the node published and received meanwhile."""
    folder = tmp_path_factory.mktemp("record")
    bag = folder / "run"
    node = NodeProcess(sim_node_argv("-p", f"record:={bag}", "-p", f"record_rate:={RECORD_RATE}",
                                     "-p", f"publish_rate:={PUBLISH_RATE}",
                                     "-p", "record_flush_s:=0.5"),
                       ros_environment(DOMAIN, NUMBA_NUM_THREADS=1), folder, "sim_node")
    probe = SimProbe(DOMAIN)
    sent = {"gravity": [], "imu": []}
    try:
        try:
            probe.wait_cloud(timeout=300, what="the first cloud (start-up, numba compilation)")
        except AssertionError:
            raise AssertionError("no cloud from sim_node; its output:\n" + node.output())
        gravity_pub = probe.publisher(Vector3Stamped, "gravity",
                                      QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        imu_pub = probe.publisher(Imu, "imu", QoSProfile(depth=10))

        def send(kind, msg):
            (gravity_pub if kind == "gravity" else imu_pub).publish(msg)
            sent[kind].append(msg)

        send("gravity", gravity_msg([0.0, G * math.sin(TILT), -G * math.cos(TILT)]))
        advance(probe, 0.2, "after a gravity tilt")
        send("imu", resting_imu(-TILT))
        advance(probe, 0.2, "after an IMU tilt")
        assert probe.call(Trigger, "/sim_node/reset", Trigger.Request()).success
        probe.wait_cloud(lambda t, c: t < 0.1e9, what="a cloud after the reset")
        send("gravity", gravity_msg([G * math.sin(TILT), 0.0, -G * math.cos(TILT)]))
        advance(probe, 0.2, "after the reset and a pitch")
        stopped = probe.call(SetBool, "/sim_node/record", SetBool.Request(data=False))
        sent_first = {k: list(v) for k, v in sent.items()}
        started = probe.call(SetBool, "/sim_node/record", SetBool.Request(data=True))
        len_before = probe.diagnostics.count()
        send("gravity", gravity_msg([0.0, -G * math.sin(TILT), -G * math.cos(TILT)]))
        advance(probe, 0.2, "in the second recording")
        recorder_status = wait_for(lambda: recorder_values(probe, since=len_before),
                                   what="diagnostics of the second recording")
        node.signal(signal.SIGINT)
        t0 = time.monotonic()
        code = node.wait(10.0)
        exit_s = time.monotonic() - t0
    except BaseException:
        node.kill()
        probe.close()
        raise
    yield {"folder": folder, "bag": bag, "second": Path(str(bag) + "-2"), "node": node,
           "probe": probe, "sent": sent_first, "sent_second": sent["gravity"][len(
               sent_first["gravity"]):], "stopped": stopped, "started": started, "code": code,
           "exit_s": exit_s, "status": recorder_status}
    probe.close()
    if node.alive():
        node.kill()


def anyreader_messages(bag):
    """{topic: [(log time, message)]} and the connections, read and deserialised by rosbags."""
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([Path(bag)]) as reader:
        connections = {c.topic: c for c in reader.connections}
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (timestamp, reader.deserialize(raw, connection.msgtype)))
    return out, connections


def test_sigint_closes_the_bag_and_ends_the_node(run):
    """SIGINT closes the bag with its summary and ends the node within two seconds with status 0."""
    assert run["code"] == 0, run["node"].output()
    assert run["exit_s"] < 2.0, f"SIGINT took {run['exit_s']:.2f} s"
    for bag in (run["bag"], run["second"]):
        assert (bag / "metadata.yaml").is_file() and (bag / f"{bag.name}_0.mcap").is_file()
        from mcap.reader import make_reader
        with open(bag / f"{bag.name}_0.mcap", "rb") as handle:
            summary = make_reader(handle).get_summary()
        assert summary is not None and summary.statistics.message_count > 0


def test_record_service_stops_and_starts_a_new_bag_without_overwriting(run):
    """~/record false closes the bag and ~/record true starts a new one beside it, reported in
    /diagnostics."""
    assert run["stopped"].success and f"bag {run['bag']} closed" in run["stopped"].message
    assert run["started"].success and run["started"].message == f"recording to {run['second']}"
    status = run["status"]
    assert status["recording"] == "true" and status["path"] == str(run["second"])
    assert status["level"] == b"\x00" or status["level"] == 0, status
    assert status["error"] == "" and status["record_rate_hz"] == repr(RECORD_RATE)


def test_independent_reader_gets_the_published_messages(run):
    """An independent reader (rosbags) gets every topic the node published, with its type and
    QoS."""
    messages, connections = anyreader_messages(run["bag"])
    types = {topic: c.msgtype for topic, c in connections.items()}
    assert types == {
        "/particles": "sensor_msgs/msg/PointCloud2",
        "/particles/sim_time": "sensor_msgs/msg/TimeReference",
        "/clock": "rosgraph_msgs/msg/Clock",
        "/container": "visualization_msgs/msg/Marker",
        "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
        "/container/wrench": "geometry_msgs/msg/WrenchStamped",
        "/liquid/center_of_mass": "geometry_msgs/msg/PointStamped",
        "/gravity": "geometry_msgs/msg/Vector3Stamped",
        "/imu": "sensor_msgs/msg/Imu",
        "/sim_node/applied/gravity": "geometry_msgs/msg/Vector3Stamped",
        "/sim_node/applied/reset": "geometry_msgs/msg/Vector3Stamped",
    }
    for topic, connection in connections.items():
        assert connection.msgcount == len(messages.get(topic, [])), topic
    # every input message, in order, with its values
    for topic in ("gravity", "imu"):
        assert len(messages[f"/{topic}"]) == len(run["sent"][topic])
    for (_, got), want in zip(messages["/gravity"], run["sent"]["gravity"]):
        assert (got.vector.x, got.vector.y, got.vector.z) == (want.vector.x, want.vector.y,
                                                              want.vector.z)
        assert got.header.frame_id == want.header.frame_id
    for (_, got), want in zip(messages["/imu"], run["sent"]["imu"]):
        a, b = got.linear_acceleration, want.linear_acceleration
        assert (a.x, a.y, a.z) == (b.x, b.y, b.z)
        assert (got.orientation.x, got.orientation.w) == (want.orientation.x, want.orientation.w)
    # what took effect: the two tilts, the IMU's body force, the reset, the pitch
    applied = [np.array([m.vector.x, m.vector.y, m.vector.z]) for _, m in
               messages["/sim_node/applied/gravity"]]
    expected = [np.array([want.vector.x, want.vector.y, want.vector.z])
                for want in run["sent"]["gravity"]]
    imu = run["sent"]["imu"][0].linear_acceleration
    expected.insert(1, -np.array([imu.x, imu.y, imu.z]))
    assert len(applied) == 3
    for got, want in zip(applied, expected):
        np.testing.assert_array_equal(got, want)
    [(_, reset)] = messages["/sim_node/applied/reset"]
    assert time_msg_to_ns(reset.header.stamp) == 0
    # clouds: the values the probe received under the same stamp, and their simulated times
    probe = run["probe"]
    received = {time_msg_to_ns(c.header.stamp): c for c in probe.clouds.all()}
    refs = {time_msg_to_ns(r.header.stamp): time_msg_to_ns(r.time_ref) for r in
            probe.sim_times.all()}
    recorded_refs = {time_msg_to_ns(r.header.stamp): time_msg_to_ns(r.time_ref)
                     for _, r in messages["/particles/sim_time"]}
    # DDS delivers to a subscriber only once it has matched the publisher: the probe, started beside
    # the node, may miss the first clouds, and from its first one on it must have every one
    first_received = min(refs)
    compared = 0
    for _, cloud in messages["/particles"]:
        stamp = time_msg_to_ns(cloud.header.stamp)
        assert [f.name for f in cloud.fields] == ["x", "y", "z", "vx", "vy", "vz", "density",
                                                  "pressure", "id"]
        assert cloud.point_step == 36 and cloud.row_step == 36 * cloud.width
        if stamp >= first_received:
            assert recorded_refs[stamp] == refs[stamp]
        if stamp in received:
            live = received[stamp]
            assert cloud.width == live.width and cloud.header.frame_id == live.header.frame_id
            assert bytes(cloud.data) == bytes(live.data)
            compared += 1
    assert compared >= 10, f"only {compared} recorded clouds found among the received ones"
    # frames thinned to RECORD_RATE per simulated second (a reset restarts the count)
    # (at most one frame per 1/RECORD_RATE of simulated time: the first cloud of each period)
    times = [recorded_refs[time_msg_to_ns(c.header.stamp)] for _, c in messages["/particles"]]
    period = round(1e9 / RECORD_RATE)
    resets = [i + 1 for i, (a, b) in enumerate(zip(times, times[1:])) if b < a]
    assert len(resets) == 1, "the reset is not visible in the frames"
    for segment in (times[:resets[0]], times[resets[0]:]):
        buckets = [t // period for t in segment]
        assert buckets == sorted(set(buckets)), "two frames in one recording period"
    # thinned: over the stamps the probe received (it may match the node late, or miss the end),
    # fewer clouds were recorded than published
    last_received = max(refs)
    recorded_in_window = [s for s in (time_msg_to_ns(c.header.stamp) for _, c in messages["/particles"])
                          if first_received <= s <= last_received]
    assert len(recorded_in_window) >= 10
    assert len(recorded_in_window) < len(refs), \
        "no thinning: the node published no more than recorded"
    # /clock carries the simulated time of every recorded frame
    clock = {time_msg_to_ns(m.clock) for _, m in messages["/clock"]}
    assert set(times) <= clock
    # log times: increasing, in the wall-clock window of the run
    logs = sorted(t for items in messages.values() for t, _ in items)
    assert len(set(logs)) == len(logs)
    assert logs[-1] - logs[0] < 300e9 and logs[0] > 1.5e18


def test_mcap_layout_is_the_ros2_profile(run):
    """The MCAP file follows the ros2 profile: header, schemas, channels, metadata, attachments
    and summary."""
    from mcap.reader import make_reader

    bag = run["bag"]
    with open(bag / f"{bag.name}_0.mcap", "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a for a in reader.iter_attachments()}
        count = sum(1 for _ in reader.iter_messages())
    assert header.profile == "ros2" and "sph_ros" in header.library
    for schema in summary.schemas.values():
        assert schema.encoding == "ros2msg"
        assert schema.name.count("/msg/") == 1
        assert schema.data.decode() == msgdefs.full_text(schema.name)
        package, _, name = schema.name.split("/")
        root = (Path(msgdefs._definition_file(package, "msg", name, ".msg"))).read_text()
        assert schema.data.decode().startswith(root)
        for section in schema.data.decode().split("\n" + "=" * 80 + "\n")[1:]:
            assert section.startswith("MSG: ") and section.split("\n")[0].count("/") == 1
    qos = {}
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        qos[channel.topic] = yaml.safe_load(channel.metadata["offered_qos_profiles"])
    assert qos["/particles"][0]["reliability"] == "reliable"
    assert qos["/particles"][0]["durability"] == "volatile"
    assert qos["/container"][0]["durability"] == "transient_local"
    assert qos["/imu"][0]["reliability"] == "reliable"         # what the probe offered
    assert qos["/particles"][0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    stats = summary.statistics
    assert stats.message_count == count == sum(stats.channel_message_counts.values())
    assert stats.chunk_count == len(summary.chunk_indexes) > 0
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert stats.attachment_count == len(attachments) >= 1
    serialized = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    assert serialized["version"] == 9 and serialized["message_count"] == count
    scene = yaml.safe_load(attachments["sph_ros/scene.yaml"].data)
    assert scene["name"] == "tank" and scene["particle_spacing"] == 0.02
    assert yaml.safe_load(metadata["sph_ros"]["parameters"])["record_rate"] == RECORD_RATE
    # metadata.yaml: rosbag2 version 9, agreeing with the file
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == [f"{bag.name}_0.mcap"]
    assert info["message_count"] == count == info["files"][0]["message_count"]
    assert info["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time
    assert info["duration"]["nanoseconds"] == stats.message_end_time - stats.message_start_time
    by_topic = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    for channel in summary.channels.values():
        entry = by_topic[channel.topic]
        assert entry["message_count"] == stats.channel_message_counts.get(channel.id, 0)
        assert entry["topic_metadata"]["type"] == summary.schemas[channel.schema_id].name
        assert entry["topic_metadata"]["offered_qos_profiles"] == qos[channel.topic]


@pytest.mark.parametrize("which", ["bag", "second"])
def test_resimulation_reproduces_the_recorded_particles(run, which):
    """replay --resimulate reproduces the recorded particles exactly."""
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.replay", str(run[which]),
                             "--resimulate", "--tolerance", "0"],
                            env=ros_environment(DOMAIN), capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "(identical)" in result.stdout
    frames = [line for line in result.stdout.splitlines() if line.startswith("frame")]
    assert len(frames) >= 5 and all("max 0.000e+00 m" in line for line in frames)


def test_resimulation_with_another_time_step_writes_a_new_bag(run):
    """replay --resimulate with another time step writes a new bag of frames at the recorded
    simulated times."""
    from sph_ros.io.bag import BagReader, load_particles

    output = run["folder"] / "finer"
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.replay", str(run["bag"]),
                             "--resimulate", "--set", "time_step_max=0.0025", "--output", str(output)],
                            env=ros_environment(DOMAIN), capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "overrides {'time_step_max': 0.0025}" in result.stdout
    summary = [line for line in result.stdout.splitlines() if "frames compared" in line][0]
    assert "(identical)" not in summary
    recorded, finer = load_particles(run["bag"]), load_particles(output)
    assert finer.data.shape == recorded.data.shape
    # each frame at the first (at most 2.5 ms) step ending at or after the recorded simulated time
    assert np.all(finer.sim_time_ns >= recorded.sim_time_ns)
    assert np.all(finer.sim_time_ns - recorded.sim_time_ns <= 2_500_000)
    assert list(finer.stamp_ns) == list(recorded.stamp_ns)
    with BagReader(output) as reader:
        scene = yaml.safe_load([a for a in reader.attachments()
                                if a.name == "sph_ros/scene.yaml"][0].data)
    assert scene["time_step_max"] == 0.0025


def test_the_python_api_loads_frames_with_their_simulated_times(run):
    """load_particles gives the recorded clouds with their simulated times."""
    from sph_ros.io.bag import load_particles

    messages, _ = anyreader_messages(run["bag"])
    frames = load_particles(run["bag"])
    clouds = [c for _, c in messages["/particles"]]
    assert frames.data.shape == (len(clouds), clouds[0].width, 8)
    refs = {time_msg_to_ns(r.header.stamp): time_msg_to_ns(r.time_ref)
            for _, r in messages["/particles/sim_time"]}
    assert list(frames.sim_time_ns) == [refs[time_msg_to_ns(c.header.stamp)] for c in clouds]
    for index in (0, len(clouds) - 1):
        np.testing.assert_array_equal(frames.field("z")[index],
                                      np.frombuffer(bytes(clouds[index].data), "<f4")[2::9])
    # the tilt moved the centre of mass to +y before the reset
    before_reset = np.argmax(np.diff(frames.sim_time_ns) < 0)
    assert frames.position[before_reset, :, 1].mean() > frames.position[0, :, 1].mean() + 0.003


def test_a_bag_started_mid_run_begins_with_the_inputs_since_the_reset(run):
    """A bag started mid-run begins with the inputs applied since the last reset."""
    messages, _ = anyreader_messages(run["second"])
    [(_, reset)] = messages["/sim_node/applied/reset"]
    applied = [m for _, m in messages["/sim_node/applied/gravity"]]
    assert len(applied) == 2          # the pitch (before this bag) and the new tilt
    assert applied[1].vector.y == run["sent_second"][0].vector.y
    first_frame = min(time_msg_to_ns(r.time_ref) for _, r in messages["/particles/sim_time"])
    assert first_frame >= time_msg_to_ns(applied[0].header.stamp)
