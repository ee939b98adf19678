"""`make run` starts the live node (a smoke test): a cloud arrives, and Ctrl-C (SIGINT to the
process group, as a terminal sends it) ends make and the node."""
import os
import signal

from conftest import REPO, NodeProcess, SimProbe, ros_environment

DOMAIN = 65


def test_make_run_starts_sim_node(tmp_path):
    """`make run` starts a sim_node that publishes clouds."""
    env = ros_environment(DOMAIN, NUMBA_NUM_THREADS=1)
    process = NodeProcess(["make", "--no-print-directory", "-C", str(REPO), "run",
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
        os.killpg(process.proc.pid, signal.SIGINT)
        process.wait(30)
        assert "solver thread did not stop" not in process.output()
    finally:
        probe.close()
        process.kill()
