"""sim_node driven by the container's world poses (`tilt --pose`): a glass spun about its axis
lifts its liquid at the wall over the centre through the frame's centrifugal term, and not with
the scene's rotating_frame off; a bad pose is rejected with the reason and the node goes on; the
turning run's bag re-simulates exactly. One node serves the module."""
import signal
import subprocess
import sys

import numpy as np
import pytest

from geometry_msgs.msg import PoseStamped
from rclpy.qos import qos_profile_sensor_data
from std_srvs.srv import Trigger

from conftest import NodeProcess, SimProbe, ros_environment, wait_for
from sph_ros.io.pointcloud import unpack_particles

DOMAIN = 50
RATE = 20.0        # rad/s: the wall's rise over the centre, rate^2 (r_wall^2 - r_centre^2) / 2g
SETTLED_S = 0.6    # simulated seconds after a (re)start at which the liquid is measured
GLASS = ("-p", "scene:=glass", "-p", "scene_overrides.particle_spacing:=0.008",
         "-p", "real_time_factor:=0.0", "-p", "publish_rate:=10.0")


def rise(cloud):
    """Mean height of the top particles near the wall minus that of those near the axis (m)."""
    records = unpack_particles(cloud)
    r = np.hypot(records["x"], records["y"])
    z = records["z"].astype(np.float64)
    return np.sort(z[r > 0.022])[-10:].mean() - np.sort(z[r < 0.012])[-10:].mean()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("motion")
    env = ros_environment(DOMAIN, NUMBA_NUM_THREADS=1)
    node = NodeProcess([sys.executable, "-m", "sph_ros.nodes.sim_node", "--ros-args", *GLASS,
                        "-p", f"record:={folder / 'spin'}"], env, folder, "sim_node")
    tilt = NodeProcess([sys.executable, "-m", "sph_ros.nodes.tilt", "--pose", "--spin",
                        "--angular-rate", str(RATE), "--rate", "50", "--no-keys"],
                       env, folder, "tilt")
    probe = SimProbe(DOMAIN, "motion_probe")
    try:
        yield node, probe, folder
    finally:
        probe.close()
        for process in (tilt, node):
            if process.alive():
                process.signal(signal.SIGINT)
                try:
                    process.wait(20)
                except subprocess.TimeoutExpired:
                    process.kill()


def settled_rise(probe, what):
    """The rise of the first cloud at SETTLED_S or later after a (re)start seen from now on."""
    probe.wait_cloud(lambda t, c: t < 0.3e9, what=f"a cloud soon after the start ({what})")
    _, cloud = probe.wait_cloud(lambda t, c: t >= SETTLED_S * 1e9, what=f"{SETTLED_S} s ({what})")
    return rise(cloud)


def test_a_spun_glass_lifts_its_liquid_at_the_wall_only_in_a_turning_frame(run):
    """Spun about its axis at 20 rad/s from rest relative to the glass (a reset while the poses
    come), the liquid at the wall stands well above the liquid at the axis; rebuilt with
    rotating_frame false, the same poses (w only, no translation) leave the surface level."""
    node, probe, _ = run
    probe.wait_cloud(what="a first cloud")
    wait_for(lambda: "rejected" not in node.output() and probe.node.count_publishers(
        "container_pose") > 0, what="tilt's poses")
    probe.call(Trigger, "/sim_node/reset", Trigger.Request())
    turning = settled_rise(probe, "turning")
    results = probe.set_parameters("sim_node", **{"scene_overrides.rotating_frame": False})
    assert results == [(True, "")], results
    still = settled_rise(probe, "rotating_frame false")
    # 20 rad/s lifts the wall's liquid by about 15 mm over the axis's; unspun it lies level within
    # a particle spacing
    assert turning > 0.008, (turning, still)
    assert still < 0.005, (turning, still)


def test_a_bad_pose_is_rejected_with_the_reason_and_the_node_goes_on(run):
    """A pose with a non-unit quaternion and one in another frame are rejected, each with the
    topic, the value and what is allowed; clouds keep coming."""
    node, probe, _ = run
    pub = probe.publisher(PoseStamped, "container_pose", qos_profile_sensor_data)
    bad = PoseStamped()
    bad.header.frame_id = "world"
    bad.header.stamp = probe.node.get_clock().now().to_msg()
    bad.pose.orientation.w = 2.0
    other = PoseStamped()
    other.header.frame_id = "map"
    other.pose.orientation.w = 1.0
    # rejections are logged at most every 2 s (throttled): each is sent until its line shows
    for msg, text in ((bad, "rejected: container_pose: orientation (0, 0, 0, 2) has norm 2; "
                            "allowed: a unit quaternion"),
                      (other, "rejected: container_pose: header.frame_id 'map' is not the world "
                              "frame; allowed: '', 'world'")):
        def logged():
            pub.publish(msg)
            return text in node.output()
        wait_for(logged, timeout=30, interval=0.5, what=f"{text!r} in the log")
    probe.wait_cloud(what="a cloud after the bad poses")
    assert node.alive()


def test_the_turning_run_re_simulates_exactly(run):
    """The first bag (the turning run, until the rebuild) holds the applied turning, and replay
    --resimulate reproduces its frames bit for bit."""
    node, probe, folder = run
    node.signal(signal.SIGINT)
    assert node.wait(30) == 0, node.output()[-3000:]
    from sph_ros.io.bag import BagReader
    reader = BagReader(folder / "spin")
    try:
        turning = [m for m in reader.messages(topics=["/sim_node/applied/angular_velocity"])]
    finally:
        reader.close()
    assert turning, "no applied turning in the bag"
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.replay", str(folder / "spin"),
                             "--resimulate", "--tolerance", "0", "--quiet"],
                            env=ros_environment(DOMAIN, NUMBA_NUM_THREADS=1), capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "(identical)" in result.stdout, result.stdout


def test_tilt_poses_carry_their_motion_through_the_tracker():
    """tilt --pose's trajectories, sampled at 100 Hz into the node's tracker: a turntable at
    2 rad/s, 0.3 m off-centre, turns at 2 rad/s with w^2 R toward its axis; a pick-and-place of
    0.4 m peaks at the given 3 m/s^2."""
    from std_msgs.msg import Header

    from sph_ros.io.messages import quaternion_to_matrix
    from sph_ros.motion import PoseTracker
    from sph_ros.nodes.tilt import PoseMotion, parse_args

    def tracked(argv, duration):
        motion, tracker = PoseMotion(parse_args(argv)), PoseTracker()
        out = []
        for k in range(int(duration * 100) + 1):
            t = k / 100
            pose = motion.pose(t, Header(frame_id="world")).pose
            q = pose.orientation
            out.append(tracker.update(int(round(t * 1e9)), [pose.position.x, pose.position.y,
                                                            pose.position.z],
                                      quaternion_to_matrix(q.x, q.y, q.z, q.w)))
        return out

    turntable = tracked(["--pose", "--circle-radius", "0.3", "--angular-rate", "2", "--spin"], 2.0)
    last = turntable[-1]
    np.testing.assert_allclose(last.frame_motion.angular_velocity, [0.0, 0.0, 2.0], atol=1e-6)
    assert abs(np.linalg.norm(last.body_force[:2]) - 2.0 ** 2 * 0.3) < 0.01
    place = tracked(["--pose", "--pick-place", "0.4", "--peak-acceleration", "3"], 3.0)
    peak = max(abs(m.body_force[0]) for m in place)
    assert 2.8 < peak <= 3.05, peak
