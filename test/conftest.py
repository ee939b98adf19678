"""Shared fixtures for tests that start ROS: the environment rules, a colcon build of the package in a
temporary workspace, `ros2 run`-style executable resolution, node subprocesses and a test-side rclpy
node that collects messages in a background executor.

Every ROS process here runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID chosen
by its test module (60..101, one per module), and an AMENT_PREFIX_PATH that holds the venv prefix.
"""
import collections
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
VENV_PREFIX = Path(sys.prefix)
WAIT_S = 120.0  # generous: a loaded 2-core machine, first-run numba compilation, DDS discovery

# The scenes whose kernels `pytest_sessionstart` compiles into Numba's cache: every solver, and the
# wall models and container kinds the presets use.
WARM_SCENES = [("tank", {"solver": solver, "particle_spacing": 0.03})
               for solver in ("dfsph", "wcsph", "muller2003")] + [
    ("glass", {"particle_spacing": 0.01}), ("sealed_tank", {"particle_spacing": 0.03}),
    ("dam_break", None), ("l_tank", None)]


def pytest_sessionstart(session):
    """Compile the kernels into Numba's cache in a separate process before any test runs, so that
    every test process (this one and the nodes it starts) loads the same cached machine code: a
    freshly compiled kernel can differ from its cached copy in the last bits, and the tests that
    compare a re-simulation with its recording to the bit would otherwise depend on which process
    happened to compile first."""
    script = ("import sys; sys.path.insert(0, sys.argv[1])\n"
              "from sph_ros.simulation import Simulation\n"
              "from sph_ros.nodes.runner import warm_up\n"
              f"for scene, overrides in {WARM_SCENES!r}:\n"
              "    warm_up(Simulation.from_scene(scene, overrides, guard=True))\n")
    result = subprocess.run([sys.executable, "-W", "ignore", "-c", script, str(REPO)],
                            capture_output=True, text=True, timeout=900)
    if result.returncode != 0:
        raise pytest.UsageError(f"compiling the kernels failed:\n{result.stderr[-4000:]}")


# This process (the test-side nodes) keeps DDS traffic on the loopback as well.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
if str(VENV_PREFIX) not in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
        p for p in (os.environ.get("AMENT_PREFIX_PATH"), str(VENV_PREFIX)) if p)


def ros_environment(domain_id, base=None, **extra):
    """The environment of a ROS subprocess on `domain_id` (a copy of `base` or os.environ)."""
    assert 1 <= domain_id <= 101, domain_id
    env = dict(os.environ if base is None else base)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain_id),
               PYTHONUNBUFFERED="1")
    prefixes = env.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    if str(VENV_PREFIX) not in prefixes:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([p for p in prefixes if p] + [str(VENV_PREFIX)])
    env.update({k: str(v) for k, v in extra.items()})
    return env


def wait_for(predicate, timeout=WAIT_S, interval=0.05, what="condition"):
    """Poll `predicate` until it returns a truthy value (returned) or fail after `timeout` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


# ---- colcon workspace and `ros2 run` resolution ----------------------------------------------
class Workspace:
    def __init__(self, root, env, listing):
        self.root = root
        self.env = env            # the environment after sourcing install/setup.sh
        self.listing = listing    # `colcon list` output

    def executable(self, package, name):
        """The path `ros2 run package name` runs (ros2pkg get_executable_paths / ros2run):
        the ament index prefix of the package, then the executable file of that basename under
        prefix/lib/package (dot-folders skipped); exactly one match."""
        prefix = None
        for entry in self.env["AMENT_PREFIX_PATH"].split(os.pathsep):
            marker = Path(entry, "share", "ament_index", "resource_index", "packages", package)
            if entry and marker.is_file():
                prefix = Path(entry)
                break
        if prefix is None:
            raise LookupError(f"package {package!r} not found in the ament index")
        matches = []
        for dirpath, dirnames, filenames in os.walk(prefix / "lib" / package):
            dirnames[:] = [d for d in dirnames if not d.startswith(".")]
            for filename in filenames:
                path = Path(dirpath, filename)
                if filename == name and os.access(path, os.X_OK):
                    matches.append(path)
        if len(matches) != 1:
            raise LookupError(f"{len(matches)} executables {name!r} in {prefix / 'lib' / package}")
        return matches[0]


@pytest.fixture(scope="session")
def colcon_workspace(tmp_path_factory):
    """`colcon build --symlink-install` of this package into a temporary workspace, sourced like
    install/setup.sh. Symlinked, the installed modules are the checkout's files and share its Numba
    cache; a copied install would compile every kernel again in each test run."""
    root = tmp_path_factory.mktemp("colcon_ws")
    colcon = VENV_PREFIX / "bin" / "colcon"
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV_PREFIX))
    env.pop("PYTHONPATH", None)
    build = subprocess.run(
        [str(colcon), "build", "--symlink-install", "--base-paths", str(REPO),
         "--build-base", str(root / "build"), "--install-base", str(root / "install"),
         "--event-handlers", "console_direct-"],
        cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout + build.stderr
    listing = subprocess.run([str(colcon), "list", "--base-paths", str(REPO)], cwd=root, env=env,
                             capture_output=True, text=True, timeout=120)
    assert listing.returncode == 0, listing.stderr
    sourced = subprocess.run(
        ["bash", "-c", f". '{root / 'install' / 'setup.sh'}' && env -0"], cwd=root, env=env,
        capture_output=True, timeout=120)
    assert sourced.returncode == 0, sourced.stderr
    ws_env = dict(item.split("=", 1) for item in sourced.stdout.decode().split("\0") if "=" in item)
    return Workspace(root, ws_env, listing.stdout)


# ---- processes ---------------------------------------------------------------------------------
class NodeProcess:
    """A subprocess (its own session) with stdout/stderr in files, so pipes never fill up."""

    def __init__(self, argv, env, log_dir, name="node"):
        self.argv = [str(a) for a in argv]
        self.out_path = Path(log_dir, f"{name}.out")
        self.err_path = Path(log_dir, f"{name}.err")
        self._out = open(self.out_path, "wb")
        self._err = open(self.err_path, "wb")
        self.proc = subprocess.Popen(self.argv, env=env, stdout=self._out, stderr=self._err,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    def output(self):
        for stream in (self._out, self._err):
            if not stream.closed:
                stream.flush()
        return self.out_path.read_text(errors="replace") + self.err_path.read_text(errors="replace")

    def alive(self):
        return self.proc.poll() is None

    def signal(self, sig):
        self.proc.send_signal(sig)

    def wait(self, timeout):
        try:
            return self.proc.wait(timeout)
        finally:
            if self.proc.poll() is not None:
                self._out.close()
                self._err.close()

    def kill(self):
        """Last resort cleanup: SIGKILL this process's own group (it has a session of its own)."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
        self._out.close()
        self._err.close()


# ---- the test-side ROS node ------------------------------------------------------------------
class Collector:
    """Messages received on one subscription, in arrival order; the latest `keep` are kept, and
    `count()` is the total ever received (an absolute index for `since`)."""

    def __init__(self, keep=400):
        self.lock = threading.Lock()
        self.messages = collections.deque(maxlen=keep)
        self.total = 0

    def __call__(self, msg):
        with self.lock:
            self.messages.append(msg)
            self.total += 1

    def all(self):
        with self.lock:
            return list(self.messages)

    def since(self, start):
        """The kept messages with absolute index >= start."""
        with self.lock:
            first = self.total - len(self.messages)
            return list(self.messages)[max(0, start - first):]

    def count(self):
        with self.lock:
            return self.total

    def last(self):
        with self.lock:
            return self.messages[-1] if self.messages else None

    def wait_count(self, count, timeout=WAIT_S, what="messages"):
        wait_for(lambda: self.count() >= count, timeout, what=f"{count} {what}")
        return self.all()


class RosProbe:
    """An rclpy node in its own context on `domain_id`, spun by a background executor thread."""

    def __init__(self, domain_id, name="test_probe"):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException
        try:
            while not self._stop and self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except (ExternalShutdownException, Exception):
            pass

    def subscribe(self, msg_type, topic, qos=10, keep=400):
        collector = Collector(keep)
        self.node.create_subscription(msg_type, topic, collector, qos)
        return collector

    def publisher(self, msg_type, topic, qos=10, wait_subscribers=True):
        pub = self.node.create_publisher(msg_type, topic, qos)
        if wait_subscribers:
            wait_for(lambda: pub.get_subscription_count() > 0, what=f"a subscriber on {topic}")
        return pub

    def call(self, srv_type, name, request, timeout=WAIT_S):
        client = self.node.create_client(srv_type, name)
        try:
            assert client.wait_for_service(timeout_sec=timeout), f"service {name} not available"
            future = client.call_async(request)
            wait_for(future.done, timeout, what=f"the response of {name}")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def close(self):
        self._stop = True
        self.thread.join(10)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


# ---- sim_node helpers --------------------------------------------------------------------------
# A coarse tank keeps node tests quick; one numba thread leaves a core to the test side.
FAST_SCENE = ("-p", "scene_overrides.particle_spacing:=0.02", "-p", "scene_overrides.time_step:=0.001")


def start_sim_node(workspace, log_dir, domain_id, *ros_args, name="sim_node"):
    """`ros2 run sph_ros sim_node --ros-args <ros_args>` against the colcon workspace."""
    exe = workspace.executable("sph_ros", "sim_node")
    env = ros_environment(domain_id, workspace.env, NUMBA_NUM_THREADS=1)
    argv = [exe] + (["--ros-args", *ros_args] if ros_args else [])
    return NodeProcess(argv, env, log_dir, name)


def diagnostics_values(array_msg):
    """The key/value dict of sim_node's status in a DiagnosticArray (None if absent)."""
    for status in array_msg.status:
        if status.name.endswith(": simulation"):
            return {kv.key: kv.value for kv in status.values}
    return None


class SimProbe(RosProbe):
    """A RosProbe subscribed to everything sim_node publishes, pairing clouds with their
    particles/sim_time message by stamp."""

    def __init__(self, domain_id, reliable=True, name="sim_probe"):
        super().__init__(domain_id, name)
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import PointCloud2, TimeReference

        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT)
        self.clouds = self.subscribe(PointCloud2, "particles", qos)
        self.sim_times = self.subscribe(TimeReference, "particles/sim_time", qos, keep=5000)
        self.diagnostics = self.subscribe(DiagnosticArray, "/diagnostics", 10)

    def timed_clouds(self, start=0):
        """[(simulated time ns, cloud)] for the received clouds (from index `start`) whose
        particles/sim_time message has arrived."""
        from sph_ros.io.messages import time_msg_to_ns

        refs = {}
        for ref in self.sim_times.all():
            refs.setdefault(time_msg_to_ns(ref.header.stamp), []).append(ref)
        out = []
        for cloud in self.clouds.since(start):
            matches = refs.get(time_msg_to_ns(cloud.header.stamp), [])
            if matches:
                out.append((time_msg_to_ns(matches[-1].time_ref), cloud))
        return out

    def wait_cloud(self, predicate=lambda t, cloud: True, timeout=WAIT_S, what="a cloud"):
        """The first (sim time ns, cloud) received *after this call* that satisfies predicate."""
        start = self.clouds.count()

        def find():
            for t, cloud in self.timed_clouds(start):
                if predicate(t, cloud):
                    return (t, cloud)
            return None
        return wait_for(find, timeout, what=what)

    def wait_diagnostics(self, predicate=lambda values: True, timeout=WAIT_S, what="diagnostics"):
        start = self.diagnostics.count()

        def find():
            for msg in self.diagnostics.since(start):
                values = diagnostics_values(msg)
                if values is not None and predicate(values):
                    return values
            return None
        return wait_for(find, timeout, what=what)

    def set_parameters(self, node_name, **values):
        """SetParameters on `node_name`: [(successful, reason)] per parameter."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
        response = self.call(SetParameters, f"/{node_name}/set_parameters", request)
        return [(r.successful, r.reason) for r in response.results]

    def get_parameters(self, node_name, *names):
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        response = self.call(GetParameters, f"/{node_name}/get_parameters",
                             GetParameters.Request(names=list(names)))
        return [parameter_value_to_python(v) for v in response.values]


def jittered_cloud(side=15, n=None, spacing=0.01, jitter=0.2, seed=3, cell_factor=1.0):
    """A cubic lattice of side^3 points (the first n), each moved by a normal jitter x spacing, sorted
    by the cells of a grid of cell_factor x h (h = 2 spacings), with normal velocities (sigma 0.5 m/s):
    (position (3, n), velocity (3, n), sorter, grid, h), SI units."""
    from sph_ros.core.grid import CellSorter, NeighbourGrid

    rng = np.random.default_rng(seed)
    lattice = np.stack(np.meshgrid(*[np.arange(side) * spacing] * 3, indexing="ij"), -1).reshape(-1, 3)
    lattice = lattice[:n] if n is not None else lattice
    points = lattice + rng.normal(0, jitter * spacing, size=lattice.shape)
    h = 2 * spacing
    grid = NeighbourGrid.covering(points.min(0), points.max(0), cell_factor * h)
    sorter = CellSorter(grid, len(points))
    position = np.ascontiguousarray(points.T)
    sorter.sort(position)
    position = np.ascontiguousarray(position[:, sorter.order])
    velocity = np.ascontiguousarray(rng.normal(0, 0.5, size=(3, len(points))))
    return position, velocity, sorter, grid, h
