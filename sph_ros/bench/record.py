"""`bench record`: the cost of recording. The real-time factor of a live sim_node with and without
recording (one node, `~/record` toggled off/on/off/on/.../off, each "on" phase compared with its
two neighbours, so the phases share machine, warm-up and most of the load drift), the recorder
thread's CPU time, the bag size per simulated second, and replay throughput (as fast as possible,
into a subscriber).

    bench record [--scene tank] [--window 20] [--cycles 3] [--folder DIR] [-p NAME:=VALUE]

Needs AMENT_PREFIX_PATH with the ROS packages; keeps DDS on the loopback and uses ROS_DOMAIN_ID
(default 79 here). Prints one line per phase and a summary.
"""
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


def measure_recording(arguments):
    """Run the phases of the module docstring with `arguments` (scene, window, cycles, folder, p:
    see `bench record --help`) and print their figures; 0."""
    os.environ.setdefault("ROS_DOMAIN_ID", "79")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    folder = Path(arguments.folder or tempfile.mkdtemp(prefix="sph_ros_bench_record_"))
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
    probe = rclpy.create_node("bench_record_probe")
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
    try:
        if not client.wait_for_service(timeout_sec=300):
            raise SystemExit("bench record: sim_node did not come up; see "
                             f"{folder / 'sim_node.log'}")
        time.sleep(5.0)     # let pacing settle after start-up

        def phase(name):
            start = time.monotonic()
            time.sleep(arguments.window)
            with lock:
                window = [s for s in samples if s[0] >= start + 1.5]
            factors = [s[1] for s in window]
            factor = statistics.mean(factors) if factors else float("nan")
            print(f"{name:>12}: achieved real-time factor {factor:.4f} "
                  f"({len(factors)} one-second windows)", flush=True)
            return factor, window

        def call(data):
            future = client.call_async(SetBool.Request(data=data))
            deadline = time.monotonic() + 60
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.02)
            response = future.result()
            print(f"{'':>12}  ~/record {str(data).lower()}: {response.message}", flush=True)
            return response

        # off, on, off, on, ... off: each "on" is compared with the mean of its two neighbours,
        # which cancels slow drifts of the machine's load
        off = [phase("without")[0]]
        on, writer_cpu = [], []
        for cycle in range(arguments.cycles):
            call(True)
            factor, window = phase("with")
            on.append(factor)
            recorder = [s[3] for s in window if s[3] and s[3]["recording"] == "true"]
            writer_cpu.append(float(recorder[-1]["writer_cpu_s"]) if recorder else float("nan"))
            call(False)
            off.append(phase("without")[0])
    finally:
        node_process.terminate()
        try:
            node_process.wait(30)
        except subprocess.TimeoutExpired:
            node_process.kill()

    from ..io.bag import BagReader, load_particles
    from ..io.messages import POINT_STEP
    bags = sorted(p for p in folder.iterdir() if p.is_dir())
    total_size, total_frames, total_sim, cpu = 0, 0, 0.0, 0.0
    for index, bag in enumerate(bags):
        with BagReader(bag) as reader:
            frames = load_particles(reader)
        size = sum(f.stat().st_size for f in bag.iterdir())
        sim_span = (frames.sim_time_ns[-1] - frames.sim_time_ns[0]) / 1e9 if len(frames) > 1 else 0
        cloud_bytes = frames.data.shape[1] * POINT_STEP
        print(f"bag {bag.name}: {size / 1e6:.1f} MB, {len(frames)} frames of "
              f"{frames.data.shape[1]} particles ({cloud_bytes / 1e3:.0f} kB each), "
              f"{sim_span:.3f} simulated s; writer thread CPU {writer_cpu[index]:.2f} s",
              flush=True)
        total_size += size
        total_frames += len(frames)
        total_sim += sim_span
        cpu += writer_cpu[index]
    if total_sim > 0:
        print(f"bag size per simulated second: {total_size / 1e6 / total_sim:.2f} MB "
              f"({total_frames / total_sim:.1f} frames per simulated second, raw cloud data "
              f"{total_frames * cloud_bytes / 1e6 / total_sim:.2f} MB)", flush=True)
        print(f"writer thread CPU: {cpu / total_frames * 1e3:.1f} ms per recorded frame, "
              f"{cpu / total_sim:.3f} CPU s per simulated second", flush=True)
    ratios = [on[i] / ((off[i] + off[i + 1]) / 2) for i in range(len(on))]
    print("recording overhead on the real-time factor: with/without (neighbour mean) = "
          + ", ".join(f"{r:.3f}" for r in ratios)
          + f"; mean {statistics.mean(ratios):.3f} ({(statistics.mean(ratios) - 1) * 100:+.1f} %)",
          flush=True)
    bag = bags[0]
    with BagReader(bag) as reader:
        topics = reader.topics()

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
