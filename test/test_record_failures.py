"""Recording when things go wrong: a SIGKILLed node leaves a bag readable up to its last flush; a
bag path that cannot be created and a file that cannot grow (disk full, here the file size limit
RLIMIT_FSIZE: writes fail with EFBIG like they fail with ENOSPC on a full disk) are reported in the
log and /diagnostics, and the node keeps simulating.
"""
import ctypes
import os
import resource
import signal
import subprocess
import sys

import numpy as np
import pytest

from sensor_msgs.msg import Imu
from rclpy.qos import QoSProfile

from conftest import NodeProcess, SimProbe, ros_environment, wait_for
from sph_ros.io.bag import BagReader, BagReadError, load_particles
from sph_ros.io.pointcloud import unpack_particles
from sph_ros.nodes.inputs import quaternion_from_rpy, quaternion_to_matrix
from test_record_node import TILT, recorder_values, resting_imu, sim_node_argv

KILL_DOMAIN = 71
FAIL_DOMAIN = 72
FILE_SIZE_LIMIT = 3 * 1024 * 1024

PR_CAPBSET_DROP = 24
CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH = 1, 2


class LimitedNode(NodeProcess):
    """A node process started with `preexec` (rlimits, capabilities) applied in the child."""

    def __init__(self, argv, env, log_dir, name, preexec):
        import subprocess as sp
        self.argv = [str(a) for a in argv]
        self.out_path = log_dir / f"{name}.out"
        self.err_path = log_dir / f"{name}.err"
        self._out = open(self.out_path, "wb")
        self._err = open(self.err_path, "wb")
        self.proc = sp.Popen(self.argv, env=env, stdout=self._out, stderr=self._err,
                             stdin=sp.DEVNULL, start_new_session=True, preexec_fn=preexec)


def without_root_file_access():
    """In the child: a root process loses the capabilities that bypass file permissions, so that a
    read-only folder is read-only for it too (a no-op for other users)."""
    if os.geteuid() == 0:
        libc = ctypes.CDLL(None, use_errno=True)
        for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
            if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
                raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def read_streaming(mcap_path):
    """Messages an independent streaming reader (mcap's StreamReader) gets from the file, and the
    exception that stopped it (None if it reached the end)."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    count, stopped = 0, None
    with open(mcap_path, "rb") as handle:
        try:
            for record in StreamReader(handle, validate_crcs=True).records:
                if isinstance(record, Message):
                    count += 1
        except Exception as error:
            stopped = error
    return count, stopped


def test_sigkill_keeps_everything_up_to_the_last_flush(tmp_path):
    """After SIGKILL the bag keeps everything up to the last flush, and a world-frame recording
    re-simulates exactly up to the damage."""
    bag = tmp_path / "killed"
    node = NodeProcess(sim_node_argv("-p", f"record:={bag}", "-p", "record_flush_s:=0.3",
                                     "-p", "record_rate:=1000.0", "-p", "publish_rate:=20.0",
                                     "-p", "output_frame:=world"),
                       ros_environment(KILL_DOMAIN, NUMBA_NUM_THREADS=1), tmp_path, "sim_node")
    probe = SimProbe(KILL_DOMAIN)
    try:
        try:
            probe.wait_cloud(timeout=300, what="the first cloud")
        except AssertionError:
            raise AssertionError("no cloud from sim_node; its output:\n" + node.output())
        imu = probe.publisher(Imu, "imu", QoSProfile(depth=10))
        start = probe.clouds.count()

        def rolled():
            # our publisher can see the node's subscription before the node has matched it, and a
            # message sent in between is lost: send the (constant) orientation until it shows
            imu.publish(resting_imu(TILT))
            return any(unpack_particles(c)["z"].min() < -0.02 for _, c in probe.timed_clouds(start))
        wait_for(rolled, interval=0.5, what="a cloud rolled by the IMU orientation")
        flushes = int(wait_for(lambda: recorder_values(probe), what="diagnostics")["flushes"])
        status = wait_for(lambda: (v := recorder_values(probe)) and
                          int(v["flushes"]) >= flushes + 2 and v,
                          what="two more flushes reported in /diagnostics")
        on_disk = int(status["messages_on_disk"])
        assert on_disk > 0
        node.signal(signal.SIGKILL)
        node.wait(10)
    finally:
        probe.close()
        node.kill()
    mcap_path = bag / "killed_0.mcap"
    assert not (bag / "metadata.yaml").exists()       # never closed
    count, stopped = read_streaming(mcap_path)
    assert count >= on_disk, f"{count} readable, {on_disk} were on disk at the last report"
    assert stopped is not None                           # no footer: the file just ends
    # our reader: the same messages, every cloud decodes, then it says where and why it stopped
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    with BagReader(bag) as reader:
        assert not reader.complete and "no readable summary" in reader.problems()[0]
        got, clouds = 0, 0
        with pytest.raises(BagReadError) as info:
            for message in reader.messages():
                got += 1
                if message.topic == "/particles":
                    unpack_particles(deserialize_message(message.data, PointCloud2))
                    clouds += 1
        assert got == count and clouds > 0
        assert str(mcap_path) in str(info.value) and "byte" in str(info.value)
    # replay plays the readable part, then exits 1 naming the file and the reason
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.replay", str(bag), "--rate", "0",
                             "--quiet"], env=ros_environment(KILL_DOMAIN), capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    assert f"stopped: {mcap_path}: stopped at byte" in result.stderr
    assert "truncated" in result.stderr
    assert f"played {count} messages" in result.stdout
    # re-simulation of what is readable: exact, in the world frame, then exit 1 for the damage
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.replay", str(bag),
                             "--resimulate", "--tolerance", "0"], env=ros_environment(KILL_DOMAIN),
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "(identical)" in result.stdout and f"stopped: {mcap_path}" in result.stderr
    frames = load_particles(bag)
    assert set(frames.frame_id) == {"world"} and len(frames) == clouds
    # the last frame is rolled by the IMU's 20 degrees: in the container frame the fluid rests on
    # the floor (z >= 0), in the world frame the tank's low side dips below it
    rotation = quaternion_to_matrix(*quaternion_from_rpy(TILT, 0.0))
    world = frames.position[-1].astype(np.float64)
    assert (world @ rotation)[:, 2].min() > -0.005 and world[:, 2].min() < -0.02


def test_unwritable_path_and_full_disk_are_reported_and_the_node_keeps_simulating(tmp_path):
    """An unwritable path or a full disk is reported in the log and /diagnostics, and the node
    keeps simulating."""
    read_only = tmp_path / "read_only"
    read_only.mkdir()
    read_only.chmod(0o555)
    full = tmp_path / "full"

    def preexec():
        without_root_file_access()
        resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE_LIMIT, FILE_SIZE_LIMIT))

    node = LimitedNode(sim_node_argv("-p", f"record:={read_only / 'bag'}", "-p",
                                     "record_rate:=1000.0", "-p", "record_flush_s:=0.2",
                                     "-p", "publish_rate:=20.0"),
                       ros_environment(FAIL_DOMAIN, NUMBA_NUM_THREADS=1), tmp_path, "sim_node",
                       preexec)
    probe = SimProbe(FAIL_DOMAIN)
    try:
        try:
            probe.wait_cloud(timeout=300, what="the first cloud")
        except AssertionError:
            raise AssertionError("no cloud from sim_node; its output:\n" + node.output())
        # the read-only path: an error naming it, in the log and in /diagnostics
        status = wait_for(lambda: recorder_values(probe), what="the recorder status")
        assert status["level"] == b"\x02" and status["recording"] == "false"
        assert f"cannot create bag directory {read_only / 'bag'}" in status["error"]
        assert "Permission denied" in status["error"]
        assert f"cannot create bag directory {read_only / 'bag'}" in node.output()
        t0, _ = probe.wait_cloud(what="a cloud")
        probe.wait_cloud(lambda t, c: t > t0 + 0.05e9, what="simulated time going on")
        # a path that works, until the file reaches the size limit
        [(ok, reason)] = probe.set_parameters("sim_node", record=str(full))
        assert ok, reason
        status = wait_for(lambda: (v := recorder_values(probe)) and "File too large" in v["error"]
                          and v, timeout=120, what="the recorder reporting the full file")
        assert status["level"] == b"\x02" and status["recording"] == "false"
        assert f"{full / 'full_0.mcap'}" in status["error"]
        assert "recording stopped" in node.output() and "File too large" in node.output()
        values = probe.wait_diagnostics(what="the simulation status")
        assert values["paused"] == "false"
        t1, _ = probe.wait_cloud(what="a cloud after the failure")
        probe.wait_cloud(lambda t, c: t > t1 + 0.05e9, what="simulated time going on")
        assert node.alive()
        node.signal(signal.SIGTERM)
        assert node.wait(10) == 0, node.output()
    finally:
        probe.close()
        node.kill()
    # the bag keeps what reached the disk, readable by a streaming reader
    size = (full / "full_0.mcap").stat().st_size
    assert size <= FILE_SIZE_LIMIT
    count, stopped = read_streaming(full / "full_0.mcap")
    assert count > 10 and stopped is not None
