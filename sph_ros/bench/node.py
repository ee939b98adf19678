"""`bench node`: the achieved real-time factor of sim_node itself while it publishes clouds, read from
its /diagnostics (the solver alone is `bench speed`). Starts `sim_node` as a child process."""
import os
import shutil
import signal
import subprocess
import sys
import time


def measure_node(scene="tank", seconds=20.0, publish_rate=30.0, domain_id=None):
    """Run sim_node on `scene` for `seconds` after its first diagnostics; return the figures."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import PointCloud2

    executable = shutil.which("sim_node", path=os.path.dirname(sys.executable) + os.pathsep
                              + os.environ.get("PATH", ""))
    if executable is None:
        raise RuntimeError("sim_node is not installed (run `make venv` or `colcon build`)")
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id or env.get("ROS_DOMAIN_ID", "91"))
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    child = subprocess.Popen([executable, "--ros-args", "-p", f"scene:={scene}",
                              "-p", f"publish_rate:={publish_rate}"], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node("bench_node_probe")
    samples, clouds = [], []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: samples.append(
        (time.monotonic(), {kv.key: kv.value for s in m.status for kv in s.values})), 10)
    # raw: the probe counts clouds without deserialising them (its CPU is taken from the node's)
    node.create_subscription(PointCloud2, "particles", lambda m: clouds.append(time.monotonic()), 10,
                             raw=True)
    try:
        deadline = time.monotonic() + 120.0
        while not samples and time.monotonic() < deadline and child.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.1)
        if not samples:
            raise RuntimeError("sim_node published no diagnostics within 120 s")
        start = time.monotonic()
        first = len(samples)
        while time.monotonic() - start < seconds:
            rclpy.spin_once(node, timeout_sec=0.1)
        window = [values for t, values in samples[first:]]
        received = [t for t in clouds if t >= start]
        last = window[-1]
        return {
            "scene": scene,
            "particles": int(last["particles"]),
            "real_time_factor_achieved": float(last["real_time_factor_achieved"]),
            "steps_per_second": float(last["steps_per_second"]),
            "dt_s": float(last["dt_s"]),
            "density_error_avg": float(last["density_error_avg"]),
            "clouds_per_second": len(received) / seconds,
            "seconds": seconds,
        }
    finally:
        node.destroy_node()
        rclpy.shutdown()
        child.send_signal(signal.SIGINT)
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
