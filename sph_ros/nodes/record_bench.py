"""Measure recording: the real-time factor of a live sim_node without, with and again without
recording (one node, `~/record` toggled, so the runs share machine and warm-up), the bag size per
simulated second, and replay throughput (as fast as possible, into a subscriber).

    python -m sph_ros.nodes.record_bench [--scene tank] [--window 20] [--folder DIR] [-p k:=v]

Needs AMENT_PREFIX_PATH with the ROS packages; keeps DDS on the loopback and uses ROS_DOMAIN_ID
(default 79 here). Prints one line per phase and a summary.
"""
import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path


def _values(array, suffix):
    for status in array.status:
        if status.name.endswith(suffix):
            return {kv.key: kv.value for kv in status.values}
    return None


def main(argv=None):
    parser = argparse.ArgumentParser(prog="record_bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="tank")
    parser.add_argument("--window", type=float, default=20.0, help="wall seconds per phase")
    parser.add_argument("--folder", default=None, help="where the bag goes (default: a temp dir)")
    parser.add_argument("-p", action="append", default=[], metavar="NAME:=VALUE",
                        help="extra sim_node parameter")
    arguments = parser.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", "79")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    folder = Path(arguments.folder or tempfile.mkdtemp(prefix="sph_ros_record_bench_"))
    folder.mkdir(parents=True, exist_ok=True)

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import PointCloud2
    from std_srvs.srv import SetBool

    params = [f"scene:={arguments.scene}", *arguments.p]
    argv_node = [sys.executable, "-m", "sph_ros.nodes.sim_node", "--ros-args"]
    for p in params:
        argv_node += ["-p", p]
    # `record` is empty: ~/record true records into sph_ros_<date>-<time> in the node's folder
    log = open(folder / "sim_node.log", "w")
    node_process = subprocess.Popen(argv_node, stdout=log, stderr=log, cwd=folder)
    rclpy.init()
    probe = rclpy.create_node("record_bench")
    samples = []
    lock = threading.Lock()

    def on_diagnostics(msg):
        values = _values(msg, ": simulation")
        if values is not None:
            with lock:
                samples.append((time.monotonic(), float(values["real_time_factor_achieved"]),
                                float(values["simulated_time_s"]), _values(msg, ": recorder")))

    probe.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    executor = SingleThreadedExecutor()
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    client = probe.create_client(SetBool, "/sim_node/record")
    results = {}
    try:
        if not client.wait_for_service(timeout_sec=300):
            raise SystemExit("record_bench: sim_node did not come up; see "
                             f"{folder / 'sim_node.log'}")
        time.sleep(5.0)     # let pacing settle after start-up

        def phase(name):
            start = time.monotonic()
            time.sleep(arguments.window)
            with lock:
                window = [s for s in samples if s[0] >= start + 1.5]
            factors = [s[1] for s in window]
            results[name] = statistics.mean(factors) if factors else float("nan")
            print(f"{name:>18}: achieved real-time factor {results[name]:.4f} "
                  f"({len(factors)} one-second windows)", flush=True)
            return window

        def call(data):
            future = client.call_async(SetBool.Request(data=data))
            deadline = time.monotonic() + 60
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.02)
            response = future.result()
            print(f"{'':>18}  ~/record {str(data).lower()}: {response.message}", flush=True)
            return response

        phase("without recording")
        call(True)
        phase("with recording")
        call(False)
        phase("without, again")
    finally:
        node_process.terminate()
        try:
            node_process.wait(30)
        except subprocess.TimeoutExpired:
            node_process.kill()

    from ..io.bag import BagReader, load_particles
    [bag] = [p for p in folder.iterdir() if p.is_dir()]
    with BagReader(bag) as reader:
        topics = reader.topics()
        first, last = reader.time_range()
        frames = load_particles(reader)
    size = sum(f.stat().st_size for f in bag.iterdir())
    sim_span = (frames.sim_time_ns[-1] - frames.sim_time_ns[0]) / 1e9 if len(frames) > 1 else 0
    cloud_bytes = frames.data.shape[1] * 32
    print(f"bag {bag}: {size / 1e6:.1f} MB, {len(frames)} frames of {frames.data.shape[1]} "
          f"particles ({cloud_bytes / 1e3:.0f} kB each), {sim_span:.3f} simulated s, "
          f"{(last - first) / 1e9:.1f} wall s", flush=True)
    if sim_span > 0:
        print(f"bag size per simulated second: {size / 1e6 / sim_span:.2f} MB "
              f"(raw cloud data {len(frames) * cloud_bytes / 1e6 / sim_span:.2f} MB)", flush=True)
    base = (results["without recording"] + results["without, again"]) / 2
    print(f"recording overhead on the real-time factor: {results['with recording']:.4f} vs "
          f"{base:.4f} without ({(results['with recording'] / base - 1) * 100:+.1f} %)", flush=True)

    # replay throughput, into a raw subscriber of /particles
    received = [0]
    probe.create_subscription(PointCloud2, "/particles", lambda m: received.__setitem__(
        0, received[0] + 1), 100, raw=True)
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.replay", str(bag), "--rate", "0",
                             "--quiet", "--wait-for-subscribers", "--topics", "/particles"],
                            capture_output=True, text=True)
    print(result.stdout.strip(), flush=True)
    print(f"subscriber received {received[0]} of {topics['/particles'].count} clouds "
          f"(process wall time {time.monotonic() - started:.1f} s incl. start-up)", flush=True)
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.replay", str(bag), "--rate", "0",
                             "--quiet"], capture_output=True, text=True)
    print("all topics, no subscriber: " + result.stdout.strip().splitlines()[0], flush=True)
    executor.shutdown()
    probe.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
