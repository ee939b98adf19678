"""`replay` against bags it did not write: a reference bag from rosbags' own rosbag2 writer (version
9, MCAP) is played into a test node, which receives the same messages in order, with the recorded
QoS and timing; topic selection and remapping; a type that is not installed is named and skipped;
truncated bags play up to the damage, corrupt chunks are skipped and named, and both exit 1; bad
paths exit 2; particle clouds whose counts fall replay with their ids.

Timing tolerance (a loaded 2-core machine): the arrival span of a 1.4 s sequence must be within
0.35 s of 1.4 s / rate, and the median gap within 40 % of 100 ms / rate.
"""
import statistics
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from geometry_msgs.msg import Vector3Stamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_msgs.msg import String

from conftest import RosProbe, ros_environment, wait_for

DOMAIN = 74
T0 = 1_790_000_000_000_000_000
SPACING_NS = 100_000_000
COUNT = 15
SPAN_TOLERANCE_S = 0.35
GAP_TOLERANCE = 0.4
THING_MSG = "float64 value\nstring label\n"


def replay_argv(*args):
    return [sys.executable, "-m", "sph_ros.nodes.replay", *[str(a) for a in args]]


def start_replay(*args):
    return subprocess.Popen(replay_argv(*args), env=ros_environment(DOMAIN), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def finish(process, timeout=120):
    out, err = process.communicate(timeout=timeout)
    return process.returncode, out, err


class TimedCollector:
    """Messages with their arrival times (monotonic)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.items = []

    def __call__(self, msg):
        with self.lock:
            self.items.append((time.monotonic(), msg))

    def messages(self):
        with self.lock:
            return [m for _, m in self.items]

    def times(self):
        with self.lock:
            return [t for t, _ in self.items]


@pytest.fixture(scope="module")
def reference_bag(tmp_path_factory):
    """A bag written by rosbags' rosbag2 writer, and the messages in it."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
    from rosbags.interfaces import QosTime
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(THING_MSG, "my_msgs/msg/Thing"))
    infinite = QosTime(9223372036, 854775807)

    def qos(reliability, durability):
        return Qos(QosHistory.KEEP_LAST, 10, reliability, durability, infinite, infinite,
                   QosLiveliness.AUTOMATIC, infinite, False)

    V3S = store.types["geometry_msgs/msg/Vector3Stamped"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Vector3 = store.types["geometry_msgs/msg/Vector3"]
    Str = store.types["std_msgs/msg/String"]
    ImuT = store.types["sensor_msgs/msg/Imu"]
    Quaternion = store.types["geometry_msgs/msg/Quaternion"]
    Thing = store.types["my_msgs/msg/Thing"]
    path = tmp_path_factory.mktemp("reference") / "reference"
    vectors, imus = [], []
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c_vec = writer.add_connection("/ref/vector", V3S.__msgtype__, typestore=store,
                                      offered_qos_profiles=[qos(QosReliability.RELIABLE,
                                                                QosDurability.VOLATILE)])
        c_imu = writer.add_connection("/ref/imu", ImuT.__msgtype__, typestore=store,
                                      offered_qos_profiles=[qos(QosReliability.BEST_EFFORT,
                                                                QosDurability.VOLATILE)])
        c_str = writer.add_connection("/ref/latched", Str.__msgtype__, typestore=store,
                                      offered_qos_profiles=[qos(QosReliability.RELIABLE,
                                                                QosDurability.TRANSIENT_LOCAL)])
        c_thing = writer.add_connection("/ref/thing", Thing.__msgtype__, typestore=store)
        writer.write(c_str, T0, store.serialize_cdr(Str(data="the latched one"), Str.__msgtype__))
        for k in range(COUNT):
            t = T0 + SPACING_NS * (k + 1)
            msg = V3S(header=Header(stamp=Time(sec=k, nanosec=7 * k), frame_id=f"f{k}"),
                      vector=Vector3(x=k * 0.5, y=-k * 1.25, z=1e-3 * k))
            vectors.append(msg)
            writer.write(c_vec, t, store.serialize_cdr(msg, V3S.__msgtype__))
            if k % 3 == 0:
                imu = ImuT(header=Header(stamp=Time(sec=k, nanosec=0), frame_id="imu"),
                           orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                           orientation_covariance=np.zeros(9),
                           angular_velocity=Vector3(x=0.0, y=0.0, z=0.1 * k),
                           angular_velocity_covariance=np.zeros(9),
                           linear_acceleration=Vector3(x=0.0, y=0.25 * k, z=9.81),
                           linear_acceleration_covariance=np.zeros(9))
                imus.append(imu)
                writer.write(c_imu, t + 1, store.serialize_cdr(imu, ImuT.__msgtype__))
            if k < 3:
                writer.write(c_thing, t + 2, store.serialize_cdr(Thing(value=k, label="x"),
                                                                 Thing.__msgtype__))
    return {"path": path, "vectors": vectors, "imus": imus}


@pytest.fixture(scope="module")
def probe():
    probe = RosProbe(DOMAIN, "replay_probe")
    yield probe
    probe.close()


def subscribe(probe, msg_type, topic, reliable=True, latched=False):
    collector = TimedCollector()
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE if reliable
                     else ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                     else DurabilityPolicy.VOLATILE)
    subscription = probe.node.create_subscription(msg_type, topic, collector, qos)
    return collector, subscription


def check_timing(times, rate):
    span = times[-1] - times[0]
    expected = (COUNT - 1) * SPACING_NS / 1e9 / rate
    assert abs(span - expected) <= SPAN_TOLERANCE_S, f"span {span:.3f} s, expected {expected:.3f} s"
    gap = statistics.median(b - a for a, b in zip(times, times[1:]))
    expected_gap = SPACING_NS / 1e9 / rate
    assert abs(gap - expected_gap) <= GAP_TOLERANCE * expected_gap, \
        f"median gap {gap * 1e3:.1f} ms, expected {expected_gap * 1e3:.1f} ms"


def test_replay_is_where_ros2_run_looks(colcon_workspace):
    """colcon installs replay where `ros2 run sph_ros replay` looks for it."""
    exe = colcon_workspace.executable("sph_ros", "replay")
    assert exe == colcon_workspace.root / "install" / "sph_ros" / "lib" / "sph_ros" / "replay"


def test_a_rosbags_reference_bag_replays_in_order_with_its_qos_and_timing(reference_bag, probe):
    """A bag written by rosbags replays in order, with its recorded QoS and timing."""
    vectors, sub1 = subscribe(probe, Vector3Stamped, "/ref/vector")
    imus, sub2 = subscribe(probe, Imu, "/ref/imu", reliable=False)
    latched, sub3 = subscribe(probe, String, "/ref/latched", latched=True)
    try:
        process = start_replay(reference_bag["path"], "--wait-for-subscribers")
        infos = wait_for(lambda: (i := {t: probe.node.get_publishers_info_by_topic(t) for t in
                                        ("/ref/vector", "/ref/imu", "/ref/latched")})
                         and all(i.values()) and i, what="the replay publishers")
        code, out, err = finish(process)
        assert code == 0, out + err
        assert infos["/ref/vector"][0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
        assert infos["/ref/imu"][0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert infos["/ref/latched"][0].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        # the type that is not installed is named; the rest plays
        assert "skipping topic /ref/thing" in err and "my_msgs" in err
        assert f"played {1 + COUNT + len(reference_bag['imus'])} messages" in out
        wait_for(lambda: len(vectors.messages()) == COUNT and len(imus.messages()) == len(
            reference_bag["imus"]) and latched.messages(), what="every replayed message")
        for got, want in zip(vectors.messages(), reference_bag["vectors"]):
            assert (got.header.stamp.sec, got.header.stamp.nanosec, got.header.frame_id) == \
                (want.header.stamp.sec, want.header.stamp.nanosec, want.header.frame_id)
            assert (got.vector.x, got.vector.y, got.vector.z) == (want.vector.x, want.vector.y,
                                                                  want.vector.z)
        for got, want in zip(imus.messages(), reference_bag["imus"]):
            assert got.linear_acceleration.y == want.linear_acceleration.y
            assert got.angular_velocity.z == want.angular_velocity.z
        assert latched.messages()[0].data == "the latched one"
        check_timing(vectors.times(), rate=1.0)
    finally:
        for sub in (sub1, sub2, sub3):
            probe.node.destroy_subscription(sub)


def test_rate_two_halves_the_spacing(reference_bag, probe):
    """--rate 2 halves the spacing between replayed messages."""
    vectors, sub = subscribe(probe, Vector3Stamped, "/ref/vector")
    try:
        code, out, err = finish(start_replay(reference_bag["path"], "--rate", "2", "--topics",
                                             "/ref/vector", "--wait-for-subscribers"))
        assert code == 0, out + err
        wait_for(lambda: len(vectors.messages()) == COUNT, what="the replayed vectors")
        check_timing(vectors.times(), rate=2.0)
    finally:
        probe.node.destroy_subscription(sub)


def test_topics_filter_and_remap(reference_bag, probe):
    """--topics plays only the topics named and --remap renames them."""
    remapped, sub1 = subscribe(probe, Vector3Stamped, "/elsewhere/vector")
    imus, sub2 = subscribe(probe, Imu, "/ref/imu", reliable=False)
    try:
        code, out, err = finish(start_replay(reference_bag["path"], "--rate", "0", "--topics",
                                             "/ref/vector", "--remap",
                                             "/ref/vector:=/elsewhere/vector",
                                             "--wait-for-subscribers"))
        assert code == 0, out + err
        assert "/ref/vector -> /elsewhere/vector: 15" in out
        wait_for(lambda: len(remapped.messages()) == COUNT, what="the remapped vectors")
        assert [m.vector.x for m in remapped.messages()] == [v.vector.x for v in
                                                             reference_bag["vectors"]]
        time.sleep(0.2)
        assert imus.messages() == []
    finally:
        probe.node.destroy_subscription(sub1)
        probe.node.destroy_subscription(sub2)


def test_start_end_and_loop(reference_bag, probe):
    """--start and --end play a window of the bag and --loop repeats it until stopped."""
    import signal

    vectors, sub = subscribe(probe, Vector3Stamped, "/ref/vector")
    try:
        # offsets from the bag's first message (the latched string at T0): vectors 5..9
        code, out, err = finish(start_replay(reference_bag["path"], "--rate", "0", "--topics",
                                             "/ref/vector", "--start", "0.55", "--end", "1.05",
                                             "--wait-for-subscribers"))
        assert code == 0, out + err
        wait_for(lambda: len(vectors.messages()) == 5, timeout=30, what="five vectors")
        assert [m.vector.x for m in vectors.messages()] == [k * 0.5 for k in range(5, 10)]
        process = start_replay(reference_bag["path"], "--rate", "4", "--topics", "/ref/vector",
                               "--loop", "--wait-for-subscribers")
        wait_for(lambda: len(vectors.messages()) >= 5 + 2 * COUNT, timeout=60,
                 what="two passes")
        process.send_signal(signal.SIGINT)
        code, out, err = finish(process, timeout=30)
        assert code == 130, out + err
        looped = [m.vector.x for m in vectors.messages()[5:5 + 2 * COUNT]]
        assert looped == [v.vector.x for v in reference_bag["vectors"]] * 2
    finally:
        probe.node.destroy_subscription(sub)


def own_bag(tmp_path, name, count=40, per_chunk=10):
    """A bag of `count` Vector3Stamped written by BagWriter, one chunk per `per_chunk` messages."""
    from rclpy.serialization import serialize_message
    from sph_ros.io.bag import BagWriter

    writer = BagWriter(tmp_path / name)
    writer.add_topic("/own/vector", "geometry_msgs/msg/Vector3Stamped", [QoSProfile(depth=10)])
    for k in range(count):
        msg = Vector3Stamped()
        msg.vector.x = float(k)
        writer.write("/own/vector", serialize_message(msg), T0 + k * 1_000_000)
        if (k + 1) % per_chunk == 0:
            writer.flush(fsync=False)
    writer.close()
    return writer.file_path


def test_a_truncated_bag_plays_what_can_be_read_then_says_where_it_stopped(tmp_path, probe):
    """A truncated bag plays what can be read, then says where and why it stopped."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    from mcap.reader import make_reader

    mcap_path = own_bag(tmp_path, "truncated")
    with open(mcap_path, "rb") as handle:
        third = make_reader(handle).get_summary().chunk_indexes[2]
    data = mcap_path.read_bytes()
    cut = third.chunk_start_offset + third.chunk_length // 2     # inside the third chunk
    mcap_path.write_bytes(data[:cut])
    (mcap_path.parent / "metadata.yaml").unlink()     # as a killed recorder leaves it
    expected = 0
    with open(mcap_path, "rb") as handle:
        try:
            for record in StreamReader(handle, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    expected += 10
        except Exception:
            pass
    assert expected == 20
    vectors, sub = subscribe(probe, Vector3Stamped, "/own/vector")
    try:
        code, out, err = finish(start_replay(mcap_path.parent, "--rate", "0",
                                             "--wait-for-subscribers"))
        assert code == 1, out + err
        assert f"stopped: {mcap_path}: stopped at byte" in err
        assert f"truncated at {cut} bytes" in err
        assert f"played {expected} messages" in out
        wait_for(lambda: len(vectors.messages()) == expected, timeout=30,
                 what="the readable messages")
        assert [m.vector.x for m in vectors.messages()] == [float(k) for k in range(expected)]
    finally:
        probe.node.destroy_subscription(sub)


def test_a_corrupt_chunk_is_skipped_and_named_and_the_rest_plays(tmp_path, probe):
    """A corrupt chunk is named and skipped; the messages before and after it play."""
    from mcap.reader import make_reader

    mcap_path = own_bag(tmp_path, "corrupt")
    with open(mcap_path, "rb") as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    assert len(chunks) == 4
    data = bytearray(mcap_path.read_bytes())
    second = chunks[1]
    middle = second.chunk_start_offset + second.chunk_length - second.compressed_size // 2
    for offset in range(middle, middle + 8):
        data[offset] ^= 0xFF
    mcap_path.write_bytes(bytes(data))
    vectors, sub = subscribe(probe, Vector3Stamped, "/own/vector")
    try:
        code, out, err = finish(start_replay(mcap_path, "--rate", "0", "--wait-for-subscribers"))
        assert code == 1, out + err
        assert f"skipped: {mcap_path}: chunk at byte {second.chunk_start_offset}" in err
        assert err.count(f"{mcap_path}: chunk at byte") == 1
        assert "played 30 messages" in out
        wait_for(lambda: len(vectors.messages()) == 30, timeout=30,
                 what="the messages of the three intact chunks")
        assert [m.vector.x for m in vectors.messages()] == [float(k) for k in range(40)
                                                            if not 10 <= k < 20]
    finally:
        probe.node.destroy_subscription(sub)


def test_clouds_whose_particles_leave_replay_with_their_ids(tmp_path, probe):
    """A bag of particle clouds whose counts fall (particles left the run) replays cloud by cloud:
    each arrives with the count, the ids and the values recorded."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Header

    from sph_ros.io.bag import BagWriter
    from sph_ros.io.messages import ns_to_time_msg
    from sph_ros.io.pointcloud import pack_particles, particle_values, unpack_particles

    rng = np.random.default_rng(26)
    writer = BagWriter(tmp_path / "spilling")
    writer.add_topic("/particles", "sensor_msgs/msg/PointCloud2", [QoSProfile(depth=10)])
    ids, recorded = np.arange(300), []
    for k in range(8):
        values = rng.random((len(ids), 8)).astype(np.float32)
        cloud = pack_particles(values[:, 0:3], values[:, 3:6], values[:, 6], values[:, 7],
                               Header(stamp=ns_to_time_msg(k + 1), frame_id="container"),
                               particle_id=ids)
        writer.write("/particles", serialize_message(cloud), T0 + k * 10_000_000)
        recorded.append((ids, values))
        ids = np.sort(rng.choice(ids, len(ids) - 30, replace=False))
    writer.close()
    clouds, sub = subscribe(probe, PointCloud2, "/particles")
    try:
        code, out, err = finish(start_replay(writer.path, "--rate", "0",
                                             "--wait-for-subscribers"))
        assert code == 0, out + err
        wait_for(lambda: len(clouds.messages()) == len(recorded), timeout=30,
                 what="every cloud")
        for cloud, (ids, values) in zip(clouds.messages(), recorded):
            records = unpack_particles(cloud)
            assert cloud.width == len(ids)
            np.testing.assert_array_equal(records["id"], ids)
            np.testing.assert_array_equal(particle_values(records), values)
    finally:
        probe.node.destroy_subscription(sub)


def test_bad_paths_exit_2_with_the_reason(tmp_path):
    """A missing path or a file that is not MCAP makes replay exit with status 2 and the reason."""
    result = subprocess.run(replay_argv(tmp_path / "missing"), env=ros_environment(DOMAIN),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and f"{tmp_path / 'missing'}: no such bag" in result.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file")
    result = subprocess.run(replay_argv(junk), env=ros_environment(DOMAIN), capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 2 and f"{junk} is not an MCAP file" in result.stderr
    result = subprocess.run(replay_argv(junk, "--rate", "-1"), env=ros_environment(DOMAIN),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--rate -1: must be >= 0" in result.stderr
