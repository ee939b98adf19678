"""sim_node turned by an IMU's angular velocity: an IMU mounted off the axis of a glass spun at a
constant rate reads the centripetal acceleration of its own point; with `imu_position` saying
where it is, the node moves that reading to the container origin and the liquid rises evenly at
the wall, while the same readings taken as the origin's push the liquid to one side. One node
serves the module."""
import signal
import subprocess
import sys

import numpy as np
import pytest

from sensor_msgs.msg import Imu
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from conftest import NodeProcess, SimProbe, ros_environment, wait_for
from sph_ros.io.pointcloud import unpack_particles

DOMAIN = 51
RATE = 20.0          # rad/s about the glass's axis (z)
MOUNT = 0.05         # m: the IMU on the x axis, outside the 35 mm cavity (on the glass's wall)
SETTLED_S = 0.6
G = 9.81
GLASS = ("-p", "scene:=glass", "-p", "scene_overrides.particle_spacing:=0.008",
         "-p", "real_time_factor:=0.0", "-p", "publish_rate:=10.0")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("imu_turning")
    env = ros_environment(DOMAIN, NUMBA_NUM_THREADS=1)
    node = NodeProcess([sys.executable, "-m", "sph_ros.nodes.sim_node", "--ros-args", *GLASS,
                        "-p", f"imu_position:=[{MOUNT}, 0.0, 0.0]"], env, folder, "sim_node")
    probe = SimProbe(DOMAIN, name="imu_turning_probe")
    imu = probe.publisher(Imu, "imu")

    def publish():
        # REP 145 specific force at the mount, f = a - g: the centripetal -w^2 r towards the axis
        # and +g up; no orientation
        msg = Imu(header=Header(stamp=probe.node.get_clock().now().to_msg(), frame_id="container"))
        msg.linear_acceleration.x = -RATE * RATE * MOUNT
        msg.linear_acceleration.z = G
        msg.angular_velocity.z = RATE
        msg.orientation_covariance[0] = -1.0
        imu.publish(msg)

    timer = probe.node.create_timer(0.02, publish)
    try:
        yield node, probe
    finally:
        timer.cancel()
        probe.close()
        if node.alive():
            node.signal(signal.SIGINT)
            try:
                node.wait(20)
            except subprocess.TimeoutExpired:
                node.kill()


def settled(probe, what):
    """(rise of the wall's liquid over the axis's (m), mean x of the liquid (m)) at SETTLED_S after
    a reset."""
    probe.call(Trigger, "/sim_node/reset", Trigger.Request())
    probe.wait_cloud(lambda t, c: t < 0.3e9, what=f"a cloud soon after the reset ({what})")
    _, cloud = probe.wait_cloud(lambda t, c: t >= SETTLED_S * 1e9, what=f"{SETTLED_S} s ({what})")
    records = unpack_particles(cloud)
    x, y = records["x"].astype(np.float64), records["y"].astype(np.float64)
    z = records["z"].astype(np.float64)
    r = np.hypot(x, y)
    rise = np.sort(z[r > 0.022])[-10:].mean() - np.sort(z[r < 0.012])[-10:].mean()
    return rise, x.mean()


def test_an_off_axis_imu_spins_the_liquid_evenly_once_its_position_is_known(run):
    node, probe = run
    probe.wait_cloud(what="a first cloud")
    wait_for(lambda: "rejected" not in node.output(), what="the IMU's readings taken")
    rise, centre_x = settled(probe, "imu_position at the mount")
    # w^2 (r_wall^2 - r_axis^2) / 2 g is about 15 mm here; the reading's centripetal part, moved
    # to the origin, cancels: no sideways push
    assert rise > 0.008, (rise, centre_x)
    assert abs(centre_x) < 0.002, (rise, centre_x)
    assert probe.set_parameters("sim_node", imu_position=[0.0, 0.0, 0.0]) == [(True, "")]
    _, wrong_x = settled(probe, "imu_position at the origin")
    # taken as the origin's, the mount's centripetal reading is a 20 m/s^2 push along +x
    assert wrong_x > 0.005, (centre_x, wrong_x)
    assert "rejected" not in node.output()
