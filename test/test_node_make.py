"""`make run` starts the live node and its web viewer (a smoke test): a cloud arrives, the page's
address is printed and serves the page, and Ctrl-C (SIGINT to the process group, as a terminal
sends it) ends make, the node and the viewer."""
import os
import signal
import socket
import urllib.request

from conftest import REPO, NodeProcess, SimProbe, ros_environment

DOMAIN = 65


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_make_run_starts_sim_node_and_the_viewer(tmp_path):
    """`make run` starts a sim_node that publishes clouds and a viewer whose page answers at the
    address it prints."""
    env = ros_environment(DOMAIN, NUMBA_NUM_THREADS=1)
    port = free_port()
    process = NodeProcess(["make", "--no-print-directory", "-C", str(REPO), "run",
                           f"VIEW_PORT={port}",
                           "ROS_ARGS=-p scene_overrides.particle_spacing:=0.02 "
                           "-p publish_rate:=10.0"], env, tmp_path, "make_run")
    probe = SimProbe(DOMAIN)
    try:
        try:
            t, cloud = probe.wait_cloud(timeout=300, what="a cloud from `make run`")
        except AssertionError:
            raise AssertionError(process.output())
        assert cloud.width >= 1000 and cloud.header.frame_id == "container"
        assert "sim_node --ros-args -p scene:=tank" in process.output()
        address = f"http://127.0.0.1:{port}"
        assert f"view: {address}" in process.output()
        with urllib.request.urlopen(address, timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        os.killpg(process.proc.pid, signal.SIGINT)
        process.wait(30)
        assert "solver thread did not stop" not in process.output()
        assert "Traceback" not in process.output()
    finally:
        probe.close()
        process.kill()
