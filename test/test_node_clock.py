"""sim_node with publish_clock true and best-effort output: stamps are the simulated time, /clock
carries each cloud's stamp, and SIGTERM ends the node cleanly."""
import signal

import pytest

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import Marker

from conftest import FAST_SCENE, SimProbe, start_sim_node, wait_for
from sph_ros.io.messages import time_msg_to_ns

DOMAIN = 63


@pytest.fixture(scope="module")
def node(colcon_workspace, tmp_path_factory):
    process = start_sim_node(colcon_workspace, tmp_path_factory.mktemp("clock"), DOMAIN,
                             *FAST_SCENE, "-p", "publish_clock:=true",
                             "-p", "reliability:=best_effort", "-p", "publish_rate:=20.0")
    yield process
    if process.alive():
        process.kill()


@pytest.fixture(scope="module")
def probe(node):
    probe = SimProbe(DOMAIN, reliable=False)
    probe.clock = probe.subscribe(Clock, "/clock", 100, keep=5000)
    try:
        probe.wait_cloud(timeout=300, what="the first cloud")
    except AssertionError:
        raise AssertionError("no cloud from sim_node; its output:\n" + node.output())
    yield probe
    probe.close()


def test_outputs_are_best_effort_as_configured(probe):
    """With reliability best_effort the clouds are best effort while /clock and the latched
    marker stay reliable."""
    infos = probe.node.get_publishers_info_by_topic("/particles")
    assert infos and all(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
    [clock_info] = probe.node.get_publishers_info_by_topic("/clock")
    assert clock_info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    [marker_info] = probe.node.get_publishers_info_by_topic("/container")
    assert marker_info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert marker_info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_stamps_are_the_simulated_time_and_clock_carries_them(probe):
    """With publish_clock, every cloud is stamped with its simulated time and /clock carries the
    same values."""
    start = probe.clouds.count()
    probe.clouds.wait_count(start + 5, what="clouds")
    timed = probe.timed_clouds(start)
    assert len(timed) >= 4
    clock_values = {time_msg_to_ns(c.clock) for c in probe.clock.all()}
    for sim_time, cloud in timed:
        assert time_msg_to_ns(cloud.header.stamp) == sim_time   # the stamp IS the simulated time
        assert sim_time in clock_values                          # /clock published it first
    assert timed[-1][0] > timed[0][0]
    # Other outputs are stamped with simulated time as well (far from the wall clock's 1.7e18 ns).
    diagnostics = probe.diagnostics.wait_count(1, what="diagnostics")[-1]
    assert time_msg_to_ns(diagnostics.header.stamp) < 10**12
    markers = probe.subscribe(Marker, "container", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    marker = markers.wait_count(1, what="the container marker")[-1]
    assert time_msg_to_ns(marker.header.stamp) < 10**12


def test_sigterm_ends_the_node_within_two_seconds_with_status_0(node, probe):
    """SIGTERM ends the node within two seconds with exit status 0."""
    wait_for(lambda: probe.clock.count() > 0, what="/clock")
    node.signal(signal.SIGTERM)
    assert node.wait(2.0) == 0, node.output()
