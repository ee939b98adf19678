"""sim_node through blow-ups, as a real process: with the guard a forced blow-up is rolled back,
reported on /diagnostics and in the bag, and the node goes on with monotonic stamps; a forced pause
and, without the guard, a blow-up halt the simulation (status ERROR) while the node keeps publishing
the last good cloud and serving, and `~/reset` starts it over; a jittery, bursty 1 kHz IMU stream
does not end it. The bag is read back with the mcap library and rosbags' CDR decoder.
"""
import random
import signal
import sys
import time

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from geometry_msgs.msg import Vector3, Vector3Stamped
from rcl_interfaces.srv import GetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger

from conftest import NodeProcess, SimProbe, ros_environment, wait_for
from sph_ros.core.guard import CAUSES
from sph_ros.io.messages import time_msg_to_ns
from sph_ros.io.pointcloud import unpack_particles
from sph_ros.nodes.inputs import quaternion_from_rpy, quaternion_to_matrix

ROLLBACK_DOMAIN = 2
PAUSE_DOMAIN = 3
UNGUARDED_DOMAIN = 4
G = 9.81
# A step twenty to forty times the coarse tank's stable one: particles go through the floor.
BIG_STEP_TANK = ("-p", "scene_overrides.particle_spacing:=0.02",
                 "-p", "scene_overrides.time_step:=0.04",
                 "-p", "scene_overrides.adaptive_time_step:=false")
COARSE_TANK = ("-p", "scene_overrides.particle_spacing:=0.02",
               "-p", "scene_overrides.time_step:=0.001")
SMALL_GLASS = ("-p", "scene:=glass", "-p", "scene_overrides.particle_spacing:=0.006")
# A body force no container takes: 500 g sideways (max_acceleration is raised to let it in).
SHOCK = (0.0, 5000.0, 0.0)
START_S = 120.0
OK, WARN, ERROR = 0, 1, 2   # diagnostic_msgs/DiagnosticStatus levels


def sim_node(folder, domain, *ros_args):
    """sim_node from this checkout, one numba thread (a core stays free for the test side)."""
    argv = [sys.executable, "-m", "sph_ros.nodes.sim_node", "--ros-args", *ros_args]
    return NodeProcess(argv, ros_environment(domain, NUMBA_NUM_THREADS=1), folder, "sim_node")


@pytest.fixture
def started():
    """Start a node and its probe (`started(folder, domain, *ros_args)`); both end with the test."""
    running = []

    def start(folder, domain, *ros_args):
        node = sim_node(folder, domain, *ros_args)
        probe = SimProbe(domain)
        running.append((node, probe))
        try:
            probe.wait_cloud(timeout=START_S, what="the first cloud")
        except AssertionError:
            raise AssertionError("no cloud from sim_node; its output:\n" + node.output())
        return node, probe
    yield start
    for node, probe in running:
        probe.close()
        if node.alive():
            node.kill()


def status_of(array):
    """The simulation status of a DiagnosticArray (ROS or rosbags message): (level, message,
    values), or None."""
    for status in array.status:
        if status.name.endswith(": simulation"):
            level = status.level
            level = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
            return level, status.message, {kv.key: kv.value for kv in status.values}
    return None


def wait_status(probe, predicate, what, timeout=60.0):
    """The first simulation status (level, message, values) received after this call that
    satisfies predicate(level, message, values)."""
    start = probe.diagnostics.count()

    def find():
        for array in probe.diagnostics.since(start):
            status = status_of(array)
            if status is not None and predicate(*status):
                return status
        return None
    return wait_for(find, timeout, what=what)


def finite(cloud):
    return bool(np.isfinite(unpack_particles(cloud).view("<f4")).all())


def gravity_msg(vector):
    x, y, z = (float(c) for c in vector)
    return Vector3Stamped(header=Header(frame_id="container"), vector=Vector3(x=x, y=y, z=z))


def gravity_publisher(probe):
    return probe.publisher(Vector3Stamped, "gravity",
                           QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))


def stop(node):
    node.signal(signal.SIGINT)
    return node.wait(10.0)


def bag_messages(bag):
    """{topic: [(log time ns, message)]} of the bag's MCAP file, in log-time order, read with the
    mcap library and decoded with rosbags' typestore."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with open(bag / f"{bag.name}_0.mcap", "rb") as handle:
        for schema, channel, message in make_reader(handle).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(
                (message.log_time, store.deserialize_cdr(message.data, schema.name)))
    return out


def test_a_blow_up_is_rolled_back_reported_and_recorded_with_monotonic_stamps(started, tmp_path):
    """A step far too large for the tank: every rollback is a WARN on /diagnostics naming its cause,
    the node goes on publishing finite clouds, and its bag holds each rollback as a /diagnostics
    message of its own, while cloud stamps, particles/sim_time and /clock never go backwards
    although the simulated time did."""
    bag = tmp_path / "guarded"
    # a cloud after nearly every step, so that a rollback goes back behind published clouds
    node, probe = started(tmp_path, ROLLBACK_DOMAIN, *BIG_STEP_TANK, "-p", "publish_rate:=100",
                          "-p", "publish_clock:=true", "-p", f"record:={bag}",
                          "-p", "record_flush_s:=0.2")
    level, message, values = wait_status(probe, lambda lv, m, v: int(v["rollbacks"]) >= 2,
                                         "two rollbacks on /diagnostics")
    assert level == WARN
    assert values["last_rollback_cause"] in CAUSES and values["guard"] == "true"
    assert values["last_rollback_cause"] in message and values["halted"] == "false"
    first = probe.clouds.count()
    probe.clouds.wait_count(first + 30, what="30 clouds after the rollbacks")
    assert node.alive()
    clouds = probe.clouds.since(first)
    assert all(finite(c) for c in clouds)
    stamps = [time_msg_to_ns(c.header.stamp) for c in probe.clouds.all()]
    assert stamps == sorted(stamps), "live cloud stamps went backwards"
    output = node.output()
    assert "guard rolled back" in output and "FATAL" not in output
    assert stop(node) == 0, node.output()

    messages = bag_messages(bag)
    events = []
    for log_ns, array in messages["/diagnostics"]:
        status = status_of(array)
        if status is not None and status[2]["event"] == "rollback":
            events.append((log_ns, status))
    assert len(events) >= 2
    for _, (level, message, values) in events:
        assert level == WARN and values["last_rollback_cause"] in CAUSES, (message, values)
        assert values["last_rollback_detail"] and values["last_rollback_cause"] in message
    assert [int(v["rollbacks"]) for _, (_, _, v) in events] == list(range(1, len(events) + 1))
    clouds = [(log, time_msg_to_ns(c.header.stamp)) for log, c in messages["/particles"]]
    refs = [time_msg_to_ns(r.time_ref) for _, r in messages["/particles/sim_time"]]
    clock = [time_msg_to_ns(c.clock) for _, c in messages["/clock"]]
    diagnostics = [time_msg_to_ns(a.header.stamp) for _, a in messages["/diagnostics"]]
    assert min(len(clouds), len(refs), len(clock)) > 30 and len(diagnostics) >= len(events)
    for name, series in (("particles", [s for _, s in clouds]), ("particles/sim_time", refs),
                         ("/clock", clock), ("/diagnostics", diagnostics)):
        assert series == sorted(series), f"{name} went backwards in the bag"
    for _, cloud in messages["/particles"]:
        assert np.isfinite(np.frombuffer(bytes(cloud.data), "<f4")).all()
    # the rule had work to do: some rollback took the simulated time back behind a recorded cloud
    behind = [log for log, (_, _, v) in events
              if int(v["simulated_time_ns"]) < max((s for l, s in clouds if l < log), default=-1)]
    assert behind, "no rollback went back behind a recorded cloud"


def resting_imu(roll, pitch, stamp_ns):
    """An IMU fixed to a container tilted by roll/pitch, at rest (REP 145)."""
    q = quaternion_from_rpy(roll, pitch)
    f = quaternion_to_matrix(*q).T @ np.array([0.0, 0.0, G])
    msg = Imu(header=Header(frame_id="container"))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
    msg.linear_acceleration = Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2]))
    return msg


def stream_imu(publisher, seconds, seed=7):
    """A 1 kHz IMU stream of a slowly rocking container for `seconds`: messages due every 1 ms
    with a random jitter, gaps of 50-200 ms (those messages never come) and bursts of 20 messages
    at once. Returns the counts of messages, gaps and bursts."""
    rng = random.Random(seed)
    start = time.monotonic()
    due = 0.0    # s after start
    counts = {"sent": 0, "gaps": 0, "bursts": 0}
    while due < seconds:
        wait = start + due + rng.gauss(0.0, 0.0003) - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        draw = rng.random()
        if draw < 0.001:
            due += rng.uniform(0.05, 0.2)
            counts["gaps"] += 1
            continue
        burst = 20 if draw < 0.006 else 1
        counts["bursts"] += burst > 1
        t = time.monotonic() - start
        roll, pitch = 0.15 * np.sin(2.0 * t), 0.1 * np.sin(3.1 * t)
        for _ in range(burst):
            publisher.publish(resting_imu(roll, pitch, time.time_ns()))
        counts["sent"] += burst
        due += burst * 0.001
    return counts


def test_an_imu_stream_and_a_guard_pause_keep_the_node_serving_until_a_reset(started, tmp_path):
    """A jittery, bursty 1 kHz IMU stream into a small glass leaves the node publishing finite
    clouds; then a shock no container takes pauses the guard: status ERROR with the reason, the
    last good cloud still published, services answering; a reset brings status OK and steps."""
    node, probe = started(tmp_path, PAUSE_DOMAIN, *SMALL_GLASS, "-p", "real_time_factor:=0.0",
                          "-p", "publish_rate:=20", "-p", "max_acceleration:=10000.0")
    imu_pub = probe.publisher(Imu, "imu", qos_profile_sensor_data)
    first = probe.clouds.count()
    sent = stream_imu(imu_pub, 3.0)
    assert sent["sent"] > 1500 and sent["gaps"] >= 1 and sent["bursts"] >= 5, sent
    during = probe.clouds.since(first)
    assert len(during) >= 20 and all(finite(c) for c in during), len(during)
    _, _, values = wait_status(probe, lambda lv, m, v: True, "diagnostics after the IMU stream")
    assert values["rejected_imu"] == "0" and values["halted"] == "false"
    assert node.alive() and "FATAL" not in node.output()

    gravity = gravity_publisher(probe)
    gravity.publish(gravity_msg(SHOCK))
    level, message, values = wait_status(probe, lambda lv, m, v: v["halted"] == "true",
                                         "the guard's pause")
    assert level == ERROR and "paused by the guard" in message and "~/reset" in message
    assert values["halted_reason"] in message and int(values["rollbacks"]) >= 1
    start = probe.clouds.count()
    held = probe.clouds.wait_count(start + 5, what="clouds while halted")[-5:]
    assert all(bytes(c.data) == bytes(held[0].data) for c in held) and finite(held[0])
    assert probe.call(SetBool, "/sim_node/pause", SetBool.Request(data=False)).success
    names = probe.call(GetParameters, "/sim_node/get_parameters",
                       GetParameters.Request(names=["guard"])).values
    assert names[0].bool_value is True
    assert node.alive() and "FATAL" not in node.output()

    gravity.publish(gravity_msg((0.0, 0.0, -G)))
    time.sleep(0.3)  # the input is applied between two iterations of the halted solver loop
    response = probe.call(Trigger, "/sim_node/reset", Trigger.Request())
    assert response.success
    level, message, values = wait_status(probe, lambda lv, m, v: lv == OK and int(v["steps"]) > 0,
                                         "status OK after the reset")
    assert values["halted"] == "false" and values["rollbacks"] == "0"
    probe.wait_cloud(lambda t, c: t > 0 and finite(c), what="a stepping cloud after the reset")
    assert stop(node) == 0, node.output()


def test_without_the_guard_a_blow_up_halts_and_a_new_scene_override_brings_it_back(started,
                                                                                tmp_path):
    """guard false: the shock's blow-up halts the simulation with the reason (status ERROR); the
    node keeps publishing the last good cloud and serving, and setting a scene override rebuilds
    the simulation (status OK, stepping), the recording going on in a new bag that holds the new
    scene."""
    bag = tmp_path / "unguarded"
    node, probe = started(tmp_path, UNGUARDED_DOMAIN, *COARSE_TANK, "-p", "guard:=false",
                          "-p", "real_time_factor:=0.0", "-p", "publish_rate:=20",
                          "-p", "max_acceleration:=10000.0", "-p", f"record:={bag}")
    gravity = gravity_publisher(probe)
    gravity.publish(gravity_msg(SHOCK))
    level, message, values = wait_status(probe, lambda lv, m, v: v["halted"] == "true",
                                         "the halt")
    assert level == ERROR and "SimulationUnstable" in message and values["guard"] == "false"
    start = probe.clouds.count()
    held = probe.clouds.wait_count(start + 5, what="clouds while halted")[-5:]
    assert all(bytes(c.data) == bytes(held[0].data) for c in held) and finite(held[0])
    assert probe.call(SetBool, "/sim_node/pause", SetBool.Request(data=False)).success
    gravity.publish(gravity_msg((0.0, 0.0, -G)))
    time.sleep(0.3)  # the input is applied between two iterations of the halted solver loop
    assert probe.set_parameters("sim_node", **{"scene_overrides.time_step": 0.002}) == \
        [(True, "")]
    level, message, values = wait_status(
        probe, lambda lv, m, v: lv == OK and v["halted"] == "false" and int(v["steps"]) > 50,
        "status OK after the rebuild")
    probe.wait_cloud(lambda t, c: t > 0 and finite(c), what="a stepping cloud after the rebuild")
    output = node.output()
    assert node.alive() and "FATAL" not in output and "simulation halted" in output
    assert "scene 'tank' rebuilt" in output
    assert stop(node) == 0, node.output()
    second = tmp_path / "unguarded-2"
    for path, step in ((bag, 0.001), (second, 0.002)):
        with open(path / f"{path.name}_0.mcap", "rb") as handle:
            reader = make_reader(handle)
            scene = yaml.safe_load(next(a for a in reader.iter_attachments()
                                        if a.name == "sph_ros/scene.yaml").data)
        assert scene["time_step"] == step, path
    halts = [s for _, a in bag_messages(bag)["/diagnostics"] if (s := status_of(a))
             and s[2]["event"] == "halt"]
    assert halts and halts[0][0] == ERROR and "SimulationUnstable" in halts[0][1]
