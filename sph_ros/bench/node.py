"""`bench node`: the achieved real-time factor of sim_node itself while it publishes clouds, read from
its /diagnostics (the solver alone is `bench speed`). Starts `sim_node` as a child process."""
import os
import shutil
import signal
import subprocess
import sys
import time


ROLL_INPUT_RATE_HZ = 100.0  # how often the probe publishes the rolled gravity, as `tilt` does


def measure_node(scene="tank", seconds=20.0, publish_rate=30.0, domain_id=None, roll_amplitude=0.0,
                 period=1.0):
    """Run sim_node on `scene` for `seconds` after its first diagnostics; return the figures. With
    `roll_amplitude` (degrees) the probe rolls the container sinusoidally with `period` (s) through
    `gravity`, as `tilt --roll-amplitude A --period T` does, from the start of the window."""
    import numpy as np
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3, Vector3Stamped
    from sensor_msgs.msg import PointCloud2

    from ..nodes.tilt import Motion, parse_args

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
        if roll_amplitude:
            motion = Motion(parse_args(["--roll-amplitude", str(roll_amplitude),
                                        "--period", str(period)]))
            publisher = node.create_publisher(Vector3Stamped, "gravity", 10)

            def publish_gravity():
                force = motion.body_force(time.monotonic() - start)
                message = Vector3Stamped(vector=Vector3(x=float(force[0]), y=float(force[1]),
                                                        z=float(force[2])))
                message.header.stamp = node.get_clock().now().to_msg()
                publisher.publish(message)

            node.create_timer(1.0 / ROLL_INPUT_RATE_HZ, publish_gravity)
        while time.monotonic() - start < seconds:
            rclpy.spin_once(node, timeout_sec=0.1)
        window = [values for t, values in samples[first:]]
        received = [t for t in clouds if t >= start]
        last = window[-1]

        def mean(key):
            return float(np.mean([float(values[key]) for values in window]))

        return {
            "scene": scene,
            "particles": int(last["particles"]),
            "real_time_factor_achieved": mean("real_time_factor_achieved"),
            "steps_per_second": mean("steps_per_second"),
            "dt_s": mean("dt_s"),
            "density_error_avg": mean("density_error_avg"),
            "compression_avg": mean("compression_avg"),
            "clouds_per_second": len(received) / seconds,
            "seconds": seconds,
            "roll_amplitude_deg": roll_amplitude,
            "roll_period_s": period if roll_amplitude else None,
        }
    finally:
        node.destroy_node()
        rclpy.shutdown()
        child.send_signal(signal.SIGINT)
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
