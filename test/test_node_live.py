"""sim_node as a real process: built with colcon in a temporary workspace, resolved the way `ros2 run`
resolves it, started with the shipped params file, and talked to from an rclpy test node.

One node serves the whole module (a start builds the scene and loads the kernels); every test sets up the
state it needs (pause, reset, gravity) itself. The last test stops it with SIGINT.
"""
import math
import signal
import time

import numpy as np
import pytest

from geometry_msgs.msg import Vector3, Vector3Stamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from conftest import FAST_SCENE, SimProbe, start_sim_node, wait_for
from sph_ros.io.messages import CLOUD_FIELDS, SIM_TIME_SOURCE, time_msg_to_ns
from sph_ros.io.pointcloud import unpack_particles
from sph_ros.nodes.inputs import quaternion_from_rpy, quaternion_to_matrix

DOMAIN = 62
TILT = math.radians(20.0)
G = 9.81


@pytest.fixture(scope="module")
def node(colcon_workspace, tmp_path_factory):
    params = colcon_workspace.root / "install" / "sph_ros" / "share" / "sph_ros" / "config" / \
        "sim_node.yaml"
    assert params.is_file()
    process = start_sim_node(colcon_workspace, tmp_path_factory.mktemp("live"), DOMAIN,
                             "--params-file", str(params), *FAST_SCENE,
                             "-p", "publish_rate:=20")
    yield process
    if process.alive():
        process.kill()


@pytest.fixture(scope="module")
def probe(node):
    probe = SimProbe(DOMAIN)
    try:
        probe.wait_cloud(timeout=300, what="the first cloud (start-up, numba compilation)")
    except AssertionError:
        raise AssertionError("no cloud from sim_node; its output:\n" + node.output())
    yield probe
    probe.close()


def positions(cloud):
    p = unpack_particles(cloud)
    return np.column_stack([p["x"], p["y"], p["z"]]).astype(np.float64)


def pause(probe, paused):
    """~/pause; when pausing, also wait until the node reports it paused, so that every cloud
    received afterwards shows the paused state (the service only posts the request)."""
    response = probe.call(SetBool, "/sim_node/pause", SetBool.Request(data=paused))
    assert response.success
    if paused:
        probe.wait_diagnostics(lambda v: v["paused"] == "true", what="the node paused")


def reset(probe):
    response = probe.call(Trigger, "/sim_node/reset", Trigger.Request())
    assert response.success and "reset" in response.message


def gravity_msg(vector, frame="container"):
    x, y, z = (float(c) for c in vector)
    return Vector3Stamped(header=Header(frame_id=frame), vector=Vector3(x=x, y=y, z=z))


def resting_imu(roll=0.0, pitch=0.0):
    """An IMU fixed to a container tilted by roll/pitch, at rest (REP 145)."""
    q = quaternion_from_rpy(roll, pitch)
    rotation = quaternion_to_matrix(*q)
    f = rotation.T @ np.array([0.0, 0.0, G])
    msg = Imu(header=Header(frame_id="container"))
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
    msg.linear_acceleration = Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2]))
    return msg, rotation


def restart_from_initial_state(probe, input_publish):
    """Pause, reset, apply an input, run; the first cloud at simulated time 0 and the last one."""
    pause(probe, True)
    reset(probe)
    t0, cloud0 = probe.wait_cloud(lambda t, c: t == 0, what="a cloud at simulated time 0")
    input_publish()
    pause(probe, False)
    return t0, cloud0


def test_colcon_reports_an_ament_python_package(colcon_workspace):
    """colcon lists sph_ros as an ament_python package."""
    assert "sph_ros" in colcon_workspace.listing
    line = [row for row in colcon_workspace.listing.splitlines() if row.startswith("sph_ros")][0]
    assert "(ros.ament_python)" in line


def test_the_executable_is_where_ros2_run_looks(colcon_workspace):
    """colcon installs sim_node where `ros2 run sph_ros sim_node` looks for it."""
    exe = colcon_workspace.executable("sph_ros", "sim_node")
    assert exe == colcon_workspace.root / "install" / "sph_ros" / "lib" / "sph_ros" / "sim_node"


def test_clouds_decode_with_the_declared_layout(probe):
    """The live clouds decode with the declared particle layout in the container frame."""
    _, cloud = probe.wait_cloud()
    assert cloud.header.frame_id == "container"
    assert [f.name for f in cloud.fields] == list(CLOUD_FIELDS)
    assert [f.offset for f in cloud.fields] == list(range(0, 36, 4))
    assert cloud.point_step == 36 and cloud.height == 1 and not cloud.is_bigendian
    assert cloud.row_step == 36 * cloud.width and len(cloud.data) == cloud.row_step
    values = probe.wait_diagnostics()
    assert cloud.width == int(values["particles"]) >= 1000
    p = unpack_particles(cloud)
    assert cloud.is_dense and np.isfinite(p.view("<f4")).all()
    assert np.all(p["density"] > 0.0)


def test_every_cloud_carries_its_exact_simulated_time(probe):
    """Every cloud comes with one particles/sim_time message of the same stamp that holds its
    exact simulated time."""
    start = probe.clouds.count()
    clouds = probe.clouds.wait_count(start + 5, what="clouds")[-5:]
    stamps = [time_msg_to_ns(c.header.stamp) for c in clouds]
    assert len(set(stamps)) == 5
    # One particles/sim_time message per cloud, with the same stamp (the two topics may arrive
    # in either order, so wait for all five).
    refs = wait_for(lambda: (r := {time_msg_to_ns(m.header.stamp): m
                                   for m in probe.sim_times.all()}) and
                    all(s in r for s in stamps) and r, what="the clouds' sim_time messages")
    for cloud, stamp in zip(clouds, stamps):
        ref = refs[stamp]
        assert ref.source == SIM_TIME_SOURCE and ref.header.frame_id == cloud.header.frame_id
    times = [time_msg_to_ns(refs[s].time_ref) for s in stamps]
    assert times == sorted(times) and times[-1] > times[0]
    # With publish_clock false the stamp is the node clock, not the simulated time ...
    assert min(stamps) > 10**18 and all(s != t for s, t in zip(stamps, times))
    # ... and while paused, the clouds' simulated time is exactly what the node reports.
    pause(probe, True)
    t_paused, _ = probe.wait_cloud()
    assert probe.wait_cloud()[0] == t_paused
    values = probe.wait_diagnostics()
    assert values["paused"] == "true"
    assert int(values["simulated_time_ns"]) == t_paused
    assert round(float(values["simulated_time_s"]) * 1e9) == t_paused
    pause(probe, False)


def test_pause_stops_time_and_reset_restores_the_initial_state(probe):
    """Pausing stops simulated time, and a reset brings back the scene's initial particles at
    time 0."""
    from sph_ros.simulation import Simulation

    pause(probe, True)
    first = probe.wait_cloud()
    second = probe.wait_cloud()
    third = probe.wait_cloud()
    assert first[0] == second[0] == third[0] > 0
    np.testing.assert_array_equal(positions(first[1]), positions(third[1]))
    reset(probe)
    t, cloud = probe.wait_cloud(lambda t, c: t == 0, what="a cloud at simulated time 0")
    # Still paused: time stays 0. The particles are the scene's initial lattice, at rest.
    t_next, cloud_next = probe.wait_cloud()
    assert t_next == 0
    initial = Simulation.from_scene("tank", {"particle_spacing": 0.02}).state
    p = unpack_particles(cloud_next)
    np.testing.assert_array_equal(positions(cloud_next), initial.position.astype(np.float32))
    assert np.all(p["vx"] == 0) and np.all(p["vy"] == 0) and np.all(p["vz"] == 0)
    pause(probe, False)
    probe.wait_cloud(lambda t, c: t > 0, what="simulated time running again")


def centre_of_mass_shift(probe, publish_input, axis, seconds=0.6):
    _, cloud0 = restart_from_initial_state(probe, publish_input)
    com0 = positions(cloud0).mean(axis=0)
    t, cloud = probe.wait_cloud(lambda t, c: t >= seconds * 1e9,
                                what=f"simulated time {seconds} s")
    com = positions(cloud).mean(axis=0)
    assert cloud.is_dense
    return com[axis] - com0[axis]


def test_gravity_tilt_moves_the_fluid_to_the_low_side(probe):
    """A tilted gravity message moves the fluid's centre of mass to the low side."""
    gravity = probe.publisher(Vector3Stamped, "gravity")
    # A 20-degree roll: gravity gains a -y component, the low side is -y.
    tilted = (0.0, -G * math.sin(TILT), -G * math.cos(TILT))
    shift = centre_of_mass_shift(probe, lambda: gravity.publish(gravity_msg(tilted)), axis=1)
    assert shift < -0.002, f"centre of mass moved {shift * 1e3:.2f} mm in y, expected < -2 mm"
    gravity.publish(gravity_msg((0.0, 0.0, -G)))


def test_imu_tilt_moves_the_fluid_to_the_low_side(probe):
    """A tilted resting IMU moves the fluid's centre of mass to the low side."""
    imu = probe.publisher(Imu, "imu", QoSProfile(depth=10,
                                                 reliability=ReliabilityPolicy.RELIABLE))
    # A 20-degree pitch: the body force -f gains a +x component, the low side is +x.
    msg, _ = resting_imu(pitch=TILT)
    shift = centre_of_mass_shift(probe, lambda: [imu.publish(msg) for _ in range(3)], axis=0)
    assert shift > 0.002, f"centre of mass moved {shift * 1e3:.2f} mm in x, expected > 2 mm"
    level, _ = resting_imu()
    imu.publish(level)


def test_spilled_fluid_leaves_the_clouds_and_is_counted(probe):
    """Fluid poured over the rim leaves the clouds and is counted in /diagnostics, and a reset
    brings every particle back."""
    # gravity tipped 70 degrees pours the tank over its rim
    gravity = probe.publisher(Vector3Stamped, "gravity")
    tipped = (G * math.sin(math.radians(70.0)), 0.0, -G * math.cos(math.radians(70.0)))
    _, cloud0 = restart_from_initial_state(probe, lambda: gravity.publish(gravity_msg(tipped)))
    start = cloud0.width * cloud0.height
    values = probe.wait_diagnostics(lambda v: int(v["particles_spilled"]) > 100,
                                    what="more than 100 particles spilled")
    assert int(values["particles"]) + int(values["particles_spilled"]) == start
    # none left outside (a particle the guard leaves in a wall corner for a step counts here)
    assert int(values["particles_outside"]) <= 5
    _, cloud = probe.wait_cloud(lambda t, c: c.width * c.height < start - 100,
                                what="a cloud without the spilled particles")
    p = positions(cloud)
    # spilled ones would lie beyond the 1 cm wall's outer face; below the rim (0.3 m) a particle is
    # in the footprint or at most half the wall into it (the guard leaves one that deep at a
    # corner for the next step); only one pouring over the rim lies deeper, above the wall's top
    # (docs/node_design.md, "Spilled particles above the wall")
    assert np.all(np.abs(p[:, 0]) <= 0.21) and np.all(np.abs(p[:, 1]) <= 0.11)
    over_the_wall = (np.abs(p[:, 0]) > 0.205) | (np.abs(p[:, 1]) > 0.105)
    assert np.all(p[over_the_wall, 2] >= 0.3), p[over_the_wall]
    assert np.all(p[:, 2] >= -1e-6)
    gravity.publish(gravity_msg((0.0, 0.0, -G)))
    pause(probe, True)
    reset(probe)
    probe.wait_diagnostics(lambda v: v["particles_spilled"] == "0" and int(v["particles"]) == start,
                           what="every particle back after the reset")
    pause(probe, False)


def test_world_output_rotates_the_points_by_the_imu_orientation(probe):
    """With output_frame world, clouds and marker are rotated by the IMU's orientation into the
    world frame."""
    imu = probe.publisher(Imu, "imu", QoSProfile(depth=10,
                                                 reliability=ReliabilityPolicy.RELIABLE))
    msg, rotation = resting_imu(roll=TILT)
    for _ in range(3):
        imu.publish(msg)
    markers = probe.subscribe(Marker, "container", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    pause(probe, True)
    try:
        t, container_cloud = probe.wait_cloud(lambda t, c: c.header.frame_id == "container")
        assert probe.set_parameters("sim_node", output_frame="world") == [(True, "")]
        expected = positions(container_cloud) @ rotation.T

        def rotated_cloud():
            # imu is best effort: on a loaded machine a sample may be lost, so send it again until
            # a world cloud shows it (the comparison itself stays exact)
            imu.publish(msg)
            t_world, cloud = probe.wait_cloud(lambda t, c: c.header.frame_id == "world",
                                              what="a cloud in the world frame")
            assert t_world == t  # paused: the same state, in another frame
            close = np.allclose(positions(cloud), expected, rtol=0, atol=2e-6)
            return cloud if close else None

        world_cloud = wait_for(rotated_cloud, what="a world cloud rotated by the IMU orientation")
        np.testing.assert_allclose(positions(world_cloud), expected, rtol=0, atol=2e-6)
        p_c, p_w = unpack_particles(container_cloud), unpack_particles(world_cloud)
        np.testing.assert_array_equal(p_w["density"], p_c["density"])
        def rotated_marker():
            # the marker is republished whenever the orientation changes: find the one with the IMU's
            for m in markers.all():
                o = m.pose.orientation
                if m.header.frame_id == "world" and np.allclose(
                        quaternion_to_matrix(o.x, o.y, o.z, o.w), rotation, atol=1e-9):
                    return m
            return None

        wait_for(rotated_marker, what="the container marker in the world frame, rotated by the IMU")
    finally:
        assert probe.set_parameters("sim_node", output_frame="container") == [(True, "")]
        imu.publish(resting_imu()[0])
        pause(probe, False)


def test_container_marker_is_latched_for_late_subscribers(probe):
    """A subscriber that comes late still gets the container marker."""
    values = probe.wait_diagnostics()
    assert values["scene"] == "tank"
    markers = probe.subscribe(Marker, "container", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    marker = markers.wait_count(1, what="the latched container marker")[-1]
    assert marker.type == Marker.TRIANGLE_LIST and marker.header.frame_id == "container"
    assert len(marker.points) > 0 and len(marker.points) % 3 == 0


def test_bad_inputs_are_rejected_counted_and_the_node_keeps_publishing(probe):
    """Bad gravity and IMU messages are rejected and counted, and the node keeps publishing."""
    gravity = probe.publisher(Vector3Stamped, "gravity")
    imu = probe.publisher(Imu, "imu", QoSProfile(depth=10,
                                                 reliability=ReliabilityPolicy.RELIABLE))
    before = probe.wait_diagnostics()
    bad = [gravity_msg((math.nan, 0.0, -G)), gravity_msg((0.0, math.inf, -G)),
           gravity_msg((0.0, 0.0, -1e9)), gravity_msg((0.0, 0.0, -G), frame="base_link")]
    for msg in bad:
        gravity.publish(msg)
    bad_imu, _ = resting_imu()
    bad_imu.linear_acceleration.z = math.nan
    imu.publish(bad_imu)
    expected_gravity = int(before["rejected_gravity"]) + len(bad)
    expected_imu = int(before["rejected_imu"]) + 1
    after = probe.wait_diagnostics(
        lambda v: int(v["rejected_gravity"]) >= expected_gravity
        and int(v["rejected_imu"]) >= expected_imu, what="the rejections counted")
    assert int(after["rejected_gravity"]) == expected_gravity
    assert int(after["rejected_imu"]) == expected_imu
    assert int(after["rejected_inputs"]) == expected_gravity + expected_imu
    # Still simulating with the last good gravity: time advances, values stay finite.
    t_now = int(after["simulated_time_ns"])
    t, cloud = probe.wait_cloud(lambda t, c: t > t_now + 100_000_000,
                                what="clouds 0.1 s of simulated time later")
    assert cloud.is_dense
    assert abs(positions(cloud).mean(axis=0)[1]) < 0.01


def test_run_time_parameters_are_validated_with_the_reason(probe):
    """A bad run-time parameter value is refused with the reason and changes nothing."""
    for values, words in [({"publish_rate": -5.0}, "publish_rate"),
                          ({"publish_rate": "fast"}, "publish_rate"),
                          ({"real_time_factor": math.inf}, "real_time_factor"),
                          ({"output_frame": "moon"}, "'container', 'world'"),
                          ({"frame_id": "world"}, "frame_id and world_frame"),
                          ({"max_acceleration": 0.0}, "max_acceleration"),
                          ({"scene": "glass"}, "read-only"),
                          ({"scene_overrides.particle_spacing": -0.01}, "must be > 0"),
                          ({"scene_overrides.solver": "sph"}, "scene_overrides.solver"),
                          ({"scene_overrides.container.shape": "mesh"},
                           "does not apply to shape 'mesh'")]:
        [(ok, reason)] = probe.set_parameters("sim_node", **values)
        assert not ok and words in reason, (values, reason)
    assert probe.get_parameters("sim_node", "publish_rate", "output_frame") == [20, "container"]
    assert probe.set_parameters("sim_node", publish_rate=25.0) == [(True, "")]
    assert probe.get_parameters("sim_node", "publish_rate") == [25.0]
    probe.wait_cloud()  # still publishing at the new rate
    assert probe.set_parameters("sim_node", publish_rate=20.0) == [(True, "")]


def cloud_spacing(probe, seconds):
    """The median spacing of the clouds' stamps (node clock at publish) over the next `seconds`."""
    start = probe.clouds.count()
    wait_for(lambda: probe.clouds.count() >= start + 1, what="a cloud")
    first = probe.clouds.count()
    deadline = time.monotonic() + seconds
    wait_for(lambda: time.monotonic() > deadline, timeout=seconds + 5, what="the window")
    stamps = [time_msg_to_ns(c.header.stamp) for c in probe.clouds.since(first)]
    assert len(stamps) >= 3, stamps
    return float(np.median(np.diff(stamps))) / 1e9


def test_clouds_follow_publish_rate_and_its_changes(probe):
    """The clouds come at publish_rate (wall time), also after it is changed."""
    assert abs(cloud_spacing(probe, 2.0) - 1 / 20) < 0.02
    assert probe.set_parameters("sim_node", publish_rate=4.0) == [(True, "")]
    wait_for(lambda: probe.get_parameters("sim_node", "publish_rate") == [4.0], what="the rate")
    try:
        assert abs(cloud_spacing(probe, 2.5) - 1 / 4) < 0.05
    finally:
        assert probe.set_parameters("sim_node", publish_rate=20.0) == [(True, "")]
    assert abs(cloud_spacing(probe, 1.0) - 1 / 20) < 0.02


def test_sigint_ends_the_node_within_two_seconds_with_status_0(node, probe):
    """SIGINT ends the node within two seconds with exit status 0."""
    probe.wait_cloud()
    node.signal(signal.SIGINT)
    assert node.wait(2.0) == 0, node.output()
