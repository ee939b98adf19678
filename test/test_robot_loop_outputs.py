"""sim_node's outputs for a robot carrying the container: on a settled tank, the wrench the liquid puts
on the container is its weight (force and moment about the container origin), the centre of mass
sits at half the fill depth, the probes read the liquid and /diagnostics carries the liquid's figures;
a recording holds these messages with the clouds, read back by `sph_ros.io.bag`'s loaders and by an
independent reader (rosbags). One node serves the module; SIGINT ends it and closes the bag.
"""
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Vector3, WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, TimeReference
from std_msgs.msg import Header

from conftest import REPO, NodeProcess, SimProbe, diagnostics_values, ros_environment, wait_for
from sph_ros.io import messages as layout
from sph_ros.io.messages import quaternion_to_matrix, time_msg_to_ns

DOMAIN = 55
G = 9.81
FILL_DEPTH = 0.1          # the tank preset's water, m
SETTLE_S = 1.0            # simulated seconds before the liquid counts as settled
RUN_S = 8.0               # simulated seconds the node runs
# Flat out, with a few clouds per wall second: each wrench is the mean over a long simulated
# interval, so the coarse liquid's ripple averages out.
PUBLISH_RATE = 2.0
PROBES = [{"name": "floor_centre", "pressure": [0.0, 0.0, 0.0]},
          {"name": "surface_centre", "elevation": [0.05, 0.0]}]
# The container's orientation for world output: rolled 90 degrees about x (the IMU's body force
# stays the scene's gravity, so the liquid stays at rest: only the output turns).
ROLL_90 = (np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))


def _rolled_imu():
    msg = Imu(header=Header(frame_id="container"), linear_acceleration=Vector3(z=G))
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = ROLL_90
    msg.angular_velocity_covariance[0] = -1.0   # no angular velocity: the container does not turn
    return msg


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("robot_loop")
    scene = yaml.safe_load((REPO / "config" / "scenes" / "tank.yaml").read_text())
    scene.update(particle_spacing=0.02, time_step=0.001, probes=PROBES)
    scene_path = folder / "tank_probes.yaml"
    scene_path.write_text(yaml.safe_dump(scene))
    bag = folder / "bag"
    node = NodeProcess([sys.executable, "-m", "sph_ros.nodes.sim_node", "--ros-args",
                        "-p", f"scene:={scene_path}", "-p", "real_time_factor:=0.0",
                        "-p", f"publish_rate:={PUBLISH_RATE}", "-p", f"record:={bag}"],
                       ros_environment(DOMAIN, NUMBA_NUM_THREADS=1), folder, "sim_node")
    probe = SimProbe(DOMAIN, name="robot_loop_probe")
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    got = {"wrench": probe.subscribe(WrenchStamped, layout.WRENCH_TOPIC, qos),
           "com": probe.subscribe(PointStamped, layout.CENTER_OF_MASS_TOPIC, qos),
           "probes": probe.subscribe(DiagnosticArray, layout.PROBES_TOPIC, qos),
           "sim_time": probe.subscribe(TimeReference, layout.SIM_TIME_TOPIC, qos),
           "diagnostics": probe.subscribe(DiagnosticArray, layout.DIAGNOSTICS_TOPIC, 10)}
    try:
        def running(predicate):
            def check():
                if not node.alive():
                    raise AssertionError(f"sim_node ended with status {node.proc.returncode}")
                return predicate()
            return check
        try:
            wait_for(running(lambda: any(time_msg_to_ns(m.time_ref) >= RUN_S * 1e9
                                         for m in got["sim_time"].all())),
                     timeout=300, what=f"{RUN_S} s of simulated time")
            wait_for(running(lambda: any(_liquid(m) for m in got["diagnostics"].all())),
                     what="/diagnostics with the liquid's figures")
            # then world output, the IMU giving the orientation: taken before the switch, so that
            # every world-frame output is turned by it
            imu_pub = probe.publisher(Imu, layout.IMU_TOPIC, QoSProfile(depth=10))
            clouds = got["sim_time"].count()

            def imu_sent():  # again and again: the node's IMU subscription is best effort
                imu_pub.publish(_rolled_imu())
                return got["sim_time"].count() >= clouds + 2
            wait_for(running(imu_sent), interval=0.1, what="two clouds")
            assert probe.set_parameters("sim_node", output_frame="world")[0][0]
            wait_for(running(lambda: sum(m.header.frame_id == "world"
                                         for m in got["wrench"].all()) >= 2),
                     what="wrenches in the world frame")
        except AssertionError as error:
            raise AssertionError(f"{error}; sim_node's output:\n{node.output()}") from None
        node.signal(signal.SIGINT)
        code = node.wait(10.0)
    except BaseException:
        node.kill()
        probe.close()
        raise
    from sph_ros.scene import build_scene
    built = build_scene(str(scene_path))
    mass = built.particle_count * built.config["particle_mass"]
    received = {k: c.all() for k, c in got.items()}
    probe.close()
    yield {"bag": bag, "node": node, "code": code, "mass": mass, **received}
    if node.alive():
        node.kill()


def _liquid(array):
    values = diagnostics_values(array)
    if values is None or not np.isfinite(float(values.get("liquid_mass_kg", "nan"))):
        return None
    return values


def _sim_times(run):
    """{stamp ns: simulated time ns} of the clouds' particles/sim_time messages."""
    return {time_msg_to_ns(m.header.stamp): time_msg_to_ns(m.time_ref) for m in run["sim_time"]}


def _vector(v):
    return np.array([v.x, v.y, v.z])


def settled_wrenches(run, frame="container"):
    """[(start s, end s, force, torque, centre of mass)] of the wrenches in `frame` whose interval
    starts after the settling time: each interval runs from the previous cloud's simulated time."""
    times = _sim_times(run)
    ordered = sorted(times.values())
    com = {time_msg_to_ns(m.header.stamp): _vector(m.point) for m in run["com"]}
    out = []
    for msg in run["wrench"]:
        if msg.header.frame_id != frame:
            continue
        stamp = time_msg_to_ns(msg.header.stamp)
        end = times[stamp]
        start = ordered[ordered.index(end) - 1]
        if start >= SETTLE_S * 1e9:
            out.append((start / 1e9, end / 1e9, _vector(msg.wrench.force),
                        _vector(msg.wrench.torque), com[stamp]))
    return out


def test_the_settled_liquid_weighs_on_the_container(run):
    """After settling, each published wrench is the liquid's weight: force z = -m g within 2%, no
    sideways force, and the moment of the weight at the centre of mass about the origin; the
    centre of mass sits at half the fill depth, in the container frame."""
    assert run["code"] == 0, run["node"].output()
    wrenches = settled_wrenches(run)
    assert len(wrenches) >= 2, f"{len(wrenches)} settled wrenches"
    weight = run["mass"] * G
    for start, end, force, torque, centre in wrenches:
        span = f"over [{start:.3f}, {end:.3f}] s"
        assert force[2] == pytest.approx(-weight, rel=0.02), f"{force} N {span}, weight {weight} N"
        assert np.all(np.abs(force[:2]) < 0.02 * weight), f"{force} N {span}"
        expected = np.cross(centre, [0.0, 0.0, -weight])
        # 2% of the weight's moment arm across the half-depth
        assert np.all(np.abs(torque - expected) < 0.02 * weight * FILL_DEPTH / 2), \
            f"torque {torque} N m, centre of mass x weight {expected} N m {span}"
        assert centre[2] == pytest.approx(FILL_DEPTH / 2, rel=0.05), centre
        assert np.all(np.abs(centre[:2]) < 0.005), centre
    assert {m.header.frame_id for m in run["wrench"] + run["com"]} == {"container", "world"}


def test_world_output_rotates_the_wrench_and_the_centre_of_mass(run):
    """With output_frame world, the wrench and the centre of mass are turned by the IMU's
    orientation, as the points are: the weight of the rolled container's liquid points along its
    rotated z axis."""
    rotation = quaternion_to_matrix(*ROLL_90)
    weight = run["mass"] * G
    wrenches = settled_wrenches(run, "world")
    assert len(wrenches) >= 2
    for start, end, force, torque, centre in wrenches:
        load = rotation @ [0.0, 0.0, -weight]
        assert np.all(np.abs(force - load) < 0.02 * weight), f"{force} N, expected {load} N"
        assert np.allclose(centre, rotation @ [0.0, 0.0, FILL_DEPTH / 2], atol=0.0025), centre
        expected = np.cross(centre, load)
        assert np.all(np.abs(torque - expected) < 0.02 * weight * FILL_DEPTH / 2), \
            f"torque {torque} N m, centre of mass x weight {expected} N m"


def test_probes_and_diagnostics_describe_the_liquid(run):
    """liquid/probes carries each probe (name, kind, value, unit, point) with the cloud's stamp; the
    elevation probe finds the free surface at the fill depth, the floor reads a positive pressure;
    /diagnostics carries the liquid's mass, spilled mass, fill fraction and centre of mass."""
    times = _sim_times(run)
    assert run["probes"] and all(time_msg_to_ns(m.header.stamp) in times for m in run["probes"])
    last = layout.probe_readings(run["probes"][-1])
    assert list(last) == ["floor_centre", "surface_centre"]
    kind, value, unit, point = last["surface_centre"]
    # within half a particle spacing of the fill depth
    assert (kind, unit) == ("elevation", "m") and value == pytest.approx(FILL_DEPTH, abs=0.01)
    assert np.allclose(point[:2], [0.05, 0.0])
    kind, value, unit, point = last["floor_centre"]
    assert (kind, unit) == ("pressure", "Pa") and 0.0 < value < 1.5 * 1000.0 * G * FILL_DEPTH
    assert np.array_equal(point, [0.0, 0.0, 0.0])
    values = [v for m in run["diagnostics"] if (v := _liquid(m))][-1]
    assert float(values["liquid_mass_kg"]) == pytest.approx(run["mass"])
    assert float(values["spilled_mass_kg"]) == 0.0
    assert 0.2 < float(values["fill_fraction"]) < 0.5      # 0.1 m of the 0.3 m tank
    assert float(values["center_of_mass_z_m"]) == pytest.approx(FILL_DEPTH / 2, rel=0.05)


def test_the_bag_holds_the_outputs_for_both_readers(run):
    """The bag holds each recorded cloud's wrench, centre of mass and probes with the cloud's stamp;
    `load_wrench`, `load_center_of_mass` and `load_probes` give them with their simulated times,
    the same values the node published and rosbags decodes."""
    from rosbags.highlevel import AnyReader

    from sph_ros.io.bag import load_center_of_mass, load_particles, load_probes, load_wrench

    bag = run["bag"]
    frames = load_particles(bag)
    wrench, com, probes = load_wrench(bag), load_center_of_mass(bag), load_probes(bag)
    assert len(frames) >= 3 and not wrench.damage and not com.damage
    # one wrench per recorded cloud but the first (no interval before it), at the clouds' exact
    # simulated times
    assert np.array_equal(wrench.sim_time_ns, frames.sim_time_ns[1:])
    assert np.array_equal(com.sim_time_ns, frames.sim_time_ns)
    assert list(probes) == ["floor_centre", "surface_centre"]
    for series in probes.values():
        assert np.array_equal(series.sim_time_ns, frames.sim_time_ns)
    assert probes["surface_centre"].kind == "elevation" and probes["floor_centre"].unit == "Pa"
    # the published messages, by stamp (the test's subscription may have missed the first ones)
    live = {time_msg_to_ns(m.header.stamp): m for m in run["wrench"]}
    both = [(stamp, force, torque) for stamp, force, torque
            in zip(wrench.stamp_ns, wrench.force, wrench.torque) if stamp in live]
    assert len(both) >= 2
    for stamp, force, torque in both:
        assert np.array_equal(force, _vector(live[stamp].wrench.force))
        assert np.array_equal(torque, _vector(live[stamp].wrench.torque))
    # the centre of mass agrees with the recorded particles' mean position
    assert np.allclose(com.position, np.nanmean(frames.position, axis=1), atol=1e-5)
    # rosbags, reading the bag's own schemas
    decoded = {}
    with AnyReader([Path(bag)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        wanted = [c for c in reader.connections if c.topic in (
            "/container/wrench", "/liquid/center_of_mass", "/liquid/probes")]
        for connection, _, raw in reader.messages(connections=wanted):
            decoded.setdefault(connection.topic, []).append(
                reader.deserialize(raw, connection.msgtype))
    assert types["/container/wrench"] == "geometry_msgs/msg/WrenchStamped"
    assert types["/liquid/center_of_mass"] == "geometry_msgs/msg/PointStamped"
    assert types["/liquid/probes"] == "diagnostic_msgs/msg/DiagnosticArray"
    forces = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]
                       for m in decoded["/container/wrench"]])
    assert np.array_equal(forces, wrench.force)
    points = np.array([[m.point.x, m.point.y, m.point.z] for m in decoded["/liquid/center_of_mass"]])
    assert np.array_equal(points, com.position)
    for array, index in zip(decoded["/liquid/probes"], range(len(frames))):
        readings = {s.name: {kv.key: kv.value for kv in s.values} for s in array.status}
        assert [s.hardware_id for s in array.status] == ["pressure", "elevation"]
        for name, series in probes.items():
            assert float(readings[name]["value"]) == series.values[index]
            assert readings[name]["unit"] == series.unit
