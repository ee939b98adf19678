"""view: the liquid in a web browser, live from sim_node or from a recorded bag (viser).

    view                                # live: serves http://127.0.0.1:8080 for the sim_node here
    view --node sim2 --port 8081        # another node's services, another port (0: any free one)
    view runs/tilt1                     # play a bag (directory or .mcap) with a time slider
    view runs/tilt1 --screenshot v.png --at 50   # the page at 50 s of the bag, as a PNG
    view --ros-args -r __ns:=/robot     # ROS arguments go after --ros-args

The page (viser's web client ships inside its wheel, so it works offline) shows the particles as a
point cloud coloured by speed, pressure, density or height, with the colour range in SI units, and
the container as a translucent mesh; z is up.

Live mode is an rclpy node `view`: it subscribes to `particles` (best effort, which receives
reliable and best-effort publishers alike), `particles/sim_time`, `container` (reliable, transient
local), `surface` (the liquid's surface, drawn when sim_node's `publish_surface` is on) and
`/diagnostics`; the panel shows the simulated time, the achieved real-time factor and
the node's status; Pause, Resume and Reset call `<node>/pause` and `<node>/reset` (`--node`,
relative names resolved in the viewer's namespace); the roll and pitch sliders (degrees) publish
`gravity` as `tilt --roll R --pitch P` does.

Bag mode needs no ROS graph: the frames come from `sph_ros.io.bag.load_particles` and the container
from the bag's marker; a time slider (seconds since the first frame, as recorded) and Play/Pause
step through them, each frame's simulated time shown.

Threads: the ROS executor (main thread) only stores the latest messages and, when woken by a guard
condition, publishes or sends the requests the page queued; viser's server thread only queues those
requests; a render thread decodes the latest cloud and updates the page at `RENDER_HZ`, so neither
side ever waits for the other.

Exit status: 0 on Ctrl-C or SIGTERM; 2 when the bag cannot be read or the address cannot be served.
"""
import argparse
import contextlib
import errno
import io
import math
import queue
import socket
import sys
import threading
import time
import warnings

import matplotlib
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3, Vector3Stamped
from sensor_msgs.msg import PointCloud2, TimeReference
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from ..io import messages as layout
from ..io.bag import BagDamageWarning, BagError, BagReader, load_particles
from ..io.pointcloud import particle_values, unpack_particles
from ..io.render import FIELDS, field_values, marker_mesh, value_range
from . import tilt
from .ros_session import SHUTDOWN_ERRORS, is_shutdown_signal, ros_initialised

RENDER_HZ = 25.0
STATUS_PERIOD_S = 0.25   # the panel's text changes at most this often: it is read, not watched
STALE_S = 3.0            # no cloud for this long is said in the panel
CLOUD_FRAME_S = 2.0      # without a container marker by then, the camera frames the cloud
COLORMAP = "viridis"     # as `render`'s previews
# Neutral glass: a tinted container would blend with the colour map and misread the legend.
CONTAINER_RGB = (170, 170, 170)
CONTAINER_OPACITY = 0.18
# The liquid's surface in a blue that no field's colour map shares. Opaque: the browser draws
# translucent meshes after opaque ones by distance, so a translucent surface inside the translucent
# container would vanish behind the container's near walls.
SURFACE_RGB = (40, 110, 230)
CAMERA_DIRECTION = np.array([0.35, -1.0, 0.6])   # from the target: in front (-y), right, above
# The framed box sits left of centre by this fraction of its size, clear of the panel on the right.
CAMERA_SHIFT = 0.2
POINT_SIZE = 0.8   # of the particle spacing: neighbours touch without hiding each other
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


class ViewError(Exception):
    """The viewer cannot start; the message names the path or address and why."""


# ---- the page, shared by both modes ------------------------------------------------------------
class Colours:
    """Values to colours through a matplotlib colour map, and the legend that explains them."""

    def __init__(self, name=COLORMAP):
        samples = matplotlib.colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3]
        self.lut = np.round(samples * 255).astype(np.uint8)

    def __call__(self, values, span=None):
        """(N, 3) uint8 colours of `values` over `span` (lo, hi), by default their own finite
        range, and that (lo, hi)."""
        if span is None:
            finite = values[np.isfinite(values)]
            span = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 0.0)
        lo, hi = span
        span = hi - lo if hi > lo else 1.0
        index = np.nan_to_num((values - lo) * (255.0 / span), nan=0.0)
        return self.lut[np.clip(index, 0, 255).astype(np.intp)], (lo, hi)

    def legend(self, field, lo, hi):
        label, unit = FIELDS[field]
        stops = ", ".join(f"rgb({r},{g},{b})" for r, g, b in self.lut[::32].tolist()
                          + [self.lut[-1].tolist()])
        return (f'<div style="font-size:0.85em;padding:0 0.75em">'
                f'<div>colour: {label} ({unit})</div>'
                f'<div style="height:0.8em;border-radius:3px;'
                f'background:linear-gradient(to right, {stops})"></div>'
                f'<div style="display:flex;justify-content:space-between">'
                f'<span class="legend-min">{lo:.4g}</span><span class="legend-max">{hi:.4g}</span>'
                f'</div></div>')



def check_address(host, port):
    """ViewError unless `host`:`port` can be bound now (viser would quietly take the next port)."""
    probe = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
    try:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
        probe.bind((host, port))
    except OSError as error:
        reason = "in use" if error.errno == errno.EADDRINUSE else (error.strerror or str(error))
        raise ViewError(f"cannot serve on {host}:{port}: {reason}") from None
    finally:
        probe.close()


class Page:
    """The viser server and what both modes show: the cloud, its colours and legend, the container
    and the camera framing it."""

    def __init__(self, host, port, title):
        try:
            import viser
        except ImportError:
            raise ViewError("viser is not installed (pip install viser)") from None
        check_address(host, port)
        # viser prints a banner of its own; the one address line is ours.
        with contextlib.redirect_stdout(io.StringIO()):
            self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        if port and self.server.get_port() != port:
            self.stop()
            raise ViewError(f"cannot serve on {host}:{port}: in use")
        self.url = f"http://{host}:{self.server.get_port()}"
        self.server.scene.set_up_direction("+z")
        # No environment map (its lighting shifts the colours off the legend; docs/viewer_design.md)
        # and no shadows (a translucent tank casts none worth seeing).
        self.server.scene.configure_environment_map(None)
        self.server.scene.configure_default_lights(cast_shadow=False)
        self.colours = Colours()
        self._lock = threading.Lock()    # the cloud, mesh and camera handles
        self._cloud = None
        self._cloud_count = 0
        self._point_size = None
        self._mesh = None
        self._mesh_vertices = None
        self._surface = None
        self._framing = None             # (look_at, position), and what gave it
        self._framed_by = None
        self._legend_text = None
        gui = self.server.gui
        self.field = gui.add_dropdown("colour by", tuple(FIELDS), initial_value="speed")
        self.legend = gui.add_html(self.colours.legend("speed", 0.0, 0.0))
        self.dirty = threading.Event()   # the field changed: draw the current frame again
        self.field.on_update(lambda _: self.dirty.set())
        self.server.on_client_connect(self._on_client)

    # The camera of a client is known only once it has reported it; until then the initial camera
    # (which viser gives new clients) is the framing.
    def _on_client(self, client):
        deadline = time.monotonic() + 10.0
        while client.camera.update_timestamp == 0.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        with self._lock:
            framing = self._framing
        if framing is not None:
            self._point_camera(client, framing)

    @staticmethod
    def _point_camera(client, framing):
        look_at, position = framing
        try:
            client.camera.look_at = look_at
            client.camera.position = position
            client.camera.look_at = look_at
        except (AssertionError, ValueError):   # the client has not reported its camera yet
            pass

    @property
    def framed(self):
        return self._framed_by is not None

    def frame(self, lo, hi, source):
        """Point the camera at the box lo..hi (m) once; a container's framing replaces a cloud's
        (the fallback of a run without a container)."""
        with self._lock:
            if self._framed_by == "container" or (self._framed_by and source != "container"):
                return
            centre = (np.asarray(lo) + np.asarray(hi)) / 2.0
            size = float(np.linalg.norm(np.asarray(hi) - np.asarray(lo))) or 1.0
            fov = self.server.initial_camera.fov
            distance = 0.6 * size / math.tan(fov / 2.0)
            direction = CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION)
            right = np.cross(-direction, (0.0, 0.0, 1.0))
            look_at = centre + CAMERA_SHIFT * size * right / np.linalg.norm(right)
            position = look_at + distance * direction
            self._framing = (tuple(look_at), tuple(position))
            self._framed_by = source
            self.server.initial_camera.look_at = tuple(look_at)
            self.server.initial_camera.position = tuple(position)
            self.server.initial_camera.near = max(size * 1e-3, 1e-4)
            framing = self._framing
        for client in self.server.get_clients().values():
            self._point_camera(client, framing)

    def show_container(self, marker):
        """Draw a container Marker (TRIANGLE_LIST, in the particles' frame) as a mesh."""
        vertices, faces = marker_mesh(marker)
        with self._lock:
            if self._mesh is not None and np.array_equal(self._mesh_vertices, vertices):
                return
            if self._mesh is not None:
                self._mesh.remove()
            self._mesh = self.server.scene.add_mesh_simple(
                "/container", vertices, faces, color=CONTAINER_RGB, opacity=CONTAINER_OPACITY,
                side="double", flat_shading=True, cast_shadow=False, receive_shadow=False)
            self._mesh_vertices = vertices
        if len(vertices):
            self.frame(vertices.min(axis=0), vertices.max(axis=0), "container")

    def show_surface(self, marker):
        """Draw a surface Marker (TRIANGLE_LIST, in the particles' frame) in place of the last."""
        vertices, faces = marker_mesh(marker)
        with self._lock:
            if self._surface is not None:
                self._surface.remove()
                self._surface = None
            if len(faces):
                self._surface = self.server.scene.add_mesh_simple(
                    "/surface", vertices, faces, color=SURFACE_RGB, side="double",
                    flat_shading=False, cast_shadow=False, receive_shadow=False)

    def show_particles(self, values, span=None):
        """Draw the (N, 8) particle rows (m, m/s, kg/m^3, Pa), coloured by the chosen field over
        `span` (lo, hi) in its unit, by default the frame's own range; the points drawn (m)."""
        values = values[np.isfinite(values[:, :3]).all(axis=1)]
        field = self.field.value
        colours, (lo, hi) = self.colours(field_values(values, field).astype(np.float64), span)
        points = np.ascontiguousarray(values[:, :3], dtype=np.float32)
        with self._lock:
            count = len(points)
            if self._point_size is None or abs(count - self._cloud_count) > 0.25 * max(count, 1):
                self._point_size = self._spacing(points)
            if self._cloud is None or count != self._cloud_count:
                if self._cloud is not None:
                    self._cloud.remove()
                self._cloud = self.server.scene.add_point_cloud(
                    "/particles", points, colours, point_size=self._point_size,
                    point_shape="circle", precision="float32",
                    point_shading="flat")   # shading would shift colours off the legend
                self._cloud_count = count
            else:
                with self.server.atomic():
                    self._cloud.points = points
                    self._cloud.colors = colours
        legend = self.colours.legend(field, lo, hi)
        if legend != self._legend_text:
            self._legend_text = legend
            self.legend.content = legend
        return points

    @staticmethod
    def _spacing(points):
        """A point size (m) near the particle spacing: the cube root of the volume per particle of
        the cloud's bounding box (right for a liquid at rest)."""
        if len(points) < 2:
            return 0.01
        extent = np.maximum(points.max(axis=0) - points.min(axis=0), 1e-6)
        return POINT_SIZE * float(np.cbrt(np.prod(extent) / len(points)))

    def stop(self):
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()


class Renderer(threading.Thread):
    """Calls `draw()` at `RENDER_HZ` in its own thread until `stop()`."""

    def __init__(self, draw):
        super().__init__(name="view-render", daemon=True)
        self.draw = draw
        self.stopping = threading.Event()
        self.error = None

    def run(self):
        period = 1.0 / RENDER_HZ
        while not self.stopping.wait(period):
            try:
                self.draw()
            except Exception as error:  # a bad frame is reported once and the viewer goes on
                if self.error is None:
                    print(f"view: cannot draw a frame: {type(error).__name__}: {error}",
                          file=sys.stderr, flush=True)
                self.error = error

    def stop(self):
        self.stopping.set()
        self.join(5.0)


# ---- live mode ---------------------------------------------------------------------------------
def _level(level):
    value = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
    return LEVELS.get(value, str(value))


class LiveView:
    """The rclpy node and the page's live controls (see the module docstring)."""

    def __init__(self, page, target):
        self.page = page
        # A relative name resolves in this node's namespace, as the topics do.
        self.target = target.rstrip("/") or "sim_node"
        self.node = Node("view")
        self._lock = threading.Lock()    # the latest messages, shared with the render thread
        self._cloud = None
        self._cloud_seen = 0             # how many clouds came (the render thread draws the latest)
        self._cloud_drawn = 0
        self._cloud_wall = None
        self._first_cloud_wall = None    # when the first cloud came (the camera's fallback)
        self._cloud_sim_ns = None        # the simulated time of the cloud drawn last
        self._marker = None
        self._surface = None             # the latest surface Marker not yet drawn
        self._sim_times = {}             # stamp ns -> simulated time ns of the recent clouds
        self._status = None              # (level, message, values) of the target's status
        self._notice = ""
        self._requests = queue.SimpleQueue()

        best_effort = QoSProfile(depth=2, reliability=ReliabilityPolicy.BEST_EFFORT)
        node = self.node
        node.create_subscription(PointCloud2, layout.PARTICLES_TOPIC, self._on_cloud, best_effort)
        node.create_subscription(TimeReference, layout.SIM_TIME_TOPIC, self._on_sim_time,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        node.create_subscription(Marker, layout.CONTAINER_TOPIC, self._on_marker, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        node.create_subscription(Marker, layout.SURFACE_TOPIC, self._on_surface, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE))
        node.create_subscription(DiagnosticArray, layout.DIAGNOSTICS_TOPIC, self._on_diagnostics,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._gravity_pub = node.create_publisher(
            Vector3Stamped, layout.GRAVITY_TOPIC,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._pause = node.create_client(SetBool, self._service(layout.PAUSE_SERVICE))
        self._reset = node.create_client(Trigger, self._service(layout.RESET_SERVICE))
        # The page's requests wake the executor through this (thread-safe) guard condition.
        self._wake = node.create_guard_condition(self._serve_requests)

        gui = page.server.gui
        # Text of changing height goes below the controls, so that they stay where they are.
        with gui.add_folder("simulation"):
            pause = gui.add_button("Pause", icon="player-pause")
            resume = gui.add_button("Resume", icon="player-play")
            reset = gui.add_button("Reset", icon="refresh")
        with gui.add_folder("tilt (gravity)"):
            self.roll = gui.add_slider("roll (deg)", min=-45.0, max=45.0, step=0.5,
                                       initial_value=0.0)
            self.pitch = gui.add_slider("pitch (deg)", min=-45.0, max=45.0, step=0.5,
                                        initial_value=0.0)
        self.status = gui.add_markdown(f"waiting for `{self.target}` ...")
        pause.on_click(lambda _: self._request("pause", True))
        resume.on_click(lambda _: self._request("pause", False))
        reset.on_click(lambda _: self._request("reset"))
        self.roll.on_update(lambda _: self._request("gravity"))
        self.pitch.on_update(lambda _: self._request("gravity"))
        self._status_shown = None
        self._status_time = 0.0

    def _service(self, private_name):
        """The target's service of a `~/name` (its private name there)."""
        return f"{self.target}/{private_name.removeprefix('~/')}"

    # ---- ROS callbacks (executor thread): store, never draw ----
    def _on_cloud(self, msg):
        with self._lock:
            self._cloud = msg
            self._cloud_seen += 1
            self._cloud_wall = time.monotonic()

    def _on_sim_time(self, msg):
        stamp = layout.time_msg_to_ns(msg.header.stamp)
        with self._lock:
            self._sim_times[stamp] = layout.time_msg_to_ns(msg.time_ref)
            while len(self._sim_times) > 20:
                del self._sim_times[next(iter(self._sim_times))]

    def _on_marker(self, msg):
        with self._lock:
            self._marker = msg

    def _on_surface(self, msg):
        with self._lock:
            self._surface = msg

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name == f"{self.target.rsplit('/', 1)[-1]}: simulation":
                values = {kv.key: kv.value for kv in status.values}
                with self._lock:
                    self._status = (_level(status.level), status.message, values)

    # ---- the page's requests: queued by viser's threads, served by the executor ----
    def _request(self, *request):
        self._requests.put(request)
        self._wake.trigger()

    def _serve_requests(self):
        while True:
            try:
                request = self._requests.get_nowait()
            except queue.Empty:
                return
            if request[0] == "gravity":
                self._publish_gravity()
            elif request[0] == "pause":
                self._call(self._pause, SetBool.Request(data=request[1]),
                           "pause" if request[1] else "resume")
            elif request[0] == "reset":
                self._call(self._reset, Trigger.Request(), "reset")

    def _publish_gravity(self):
        g = tilt.tilted_gravity(float(self.roll.value), float(self.pitch.value))
        header = Header(stamp=self.node.get_clock().now().to_msg(),
                        frame_id=tilt.CONTAINER_FRAME)
        self._gravity_pub.publish(Vector3Stamped(
            header=header, vector=Vector3(x=float(g[0]), y=float(g[1]), z=float(g[2]))))

    def _call(self, client, request, what):
        if not client.service_is_ready():
            self._note(f"{what}: service `{client.srv_name}` is not available")
            return
        future = client.call_async(request)

        def done(future):
            try:
                response = future.result()
            except Exception as error:  # the call failed in rclpy: say so on the page
                self._note(f"{what}: {error}")
                return
            self._note(f"{what}: {response.message}" if response.success
                       else f"{what} refused: {response.message}")
        future.add_done_callback(done)
        self._note(f"{what}: sent")

    def _note(self, text):
        with self._lock:
            self._notice = text

    # ---- the render thread ----
    def draw(self):
        with self._lock:
            cloud, seen, marker, surface = self._cloud, self._cloud_seen, self._marker, self._surface
            self._marker = self._surface = None
            sim_times = dict(self._sim_times)
        if marker is not None:
            self.page.show_container(marker)
        if surface is not None:
            self.page.show_surface(surface)
        redraw = self.page.dirty.is_set()
        if cloud is not None and (seen != self._cloud_drawn or redraw):
            self.page.dirty.clear()
            points = self.page.show_particles(particle_values(unpack_particles(cloud)))
            self._cloud_drawn = seen
            # Framed by the container, which comes with the first clouds; by them without one.
            now = time.monotonic()
            self._first_cloud_wall = self._first_cloud_wall or now
            late = now - self._first_cloud_wall > CLOUD_FRAME_S
            if not self.page.framed and len(points) and late:
                self.page.frame(points.min(axis=0), points.max(axis=0), "cloud")
            self._cloud_sim_ns = sim_times.get(layout.time_msg_to_ns(cloud.header.stamp))
        now = time.monotonic()
        if now - self._status_time >= STATUS_PERIOD_S:
            self._status_time = now
            text = self.status_text(now)
            if text != self._status_shown:
                self._status_shown = text
                self.status.content = text

    def status_text(self, now):
        with self._lock:
            status, notice, wall = self._status, self._notice, self._cloud_wall
        lines = []
        if status is None:
            lines.append(f"`{self.target}`: no status on /diagnostics yet")
        else:
            level, message, values = status
            lines.append(f"`{self.target}`: **{level}** {message}")
        sim_ns = self._cloud_sim_ns
        if sim_ns is None and status is not None:
            sim_ns = int(status[2].get("simulated_time_ns", "0") or 0)
        if sim_ns is not None:
            lines.append(f"simulated time: {sim_ns / 1e9:.3f} s")
        if status is not None:
            v = status[2]
            try:
                lines.append(f"real-time factor: {float(v['real_time_factor_achieved']):.3f}")
            except (KeyError, ValueError):
                pass
            lines.append(f"paused: {v.get('paused', '?')}, rollbacks: {v.get('rollbacks', '?')}, "
                         f"halted: {v.get('halted', '?')}, particles: {v.get('particles', '?')}")
        if wall is None:
            lines.append("no particles received yet")
        elif now - wall > STALE_S:
            lines.append(f"no particles for {now - wall:.0f} s")
        if notice:
            lines.append(notice)
        return "\n\n".join(lines)


def run_live(args, ros_argv):
    with ros_initialised(ros_argv):
        page = Page(args.host, args.port, f"sph_ros: {args.node}")
        view = renderer = None
        try:
            view = LiveView(page, args.node)
            renderer = Renderer(view.draw)
            renderer.start()
            print(f"view: {page.url}", flush=True)
            spin(view.node)
        finally:
            if renderer is not None:
                renderer.stop()
            if view is not None:
                view.node.destroy_node()
            page.stop()
    return 0


def spin(node):
    """rclpy.spin until a signal, except that a RuntimeError in one take or callback is reported
    and the viewer goes on: rclpy's take can fail to convert a message under heavy load ("Unable
    to convert call argument"), and one lost message is no reason to close the page."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            try:
                executor.spin_once(timeout_sec=0.5)
            except SHUTDOWN_ERRORS as error:
                if is_shutdown_signal(error) or not isinstance(error, RuntimeError):
                    return
                print(f"view: skipped a message or callback: {error}", file=sys.stderr,
                      flush=True)
    finally:
        executor.shutdown()


# ---- bag mode ----------------------------------------------------------------------------------
def load_bag(path):
    """(ParticleFrames, [(log time ns, serialized container Marker)]) of a bag; ViewError naming
    the path. A world-frame run records the marker again whenever the container turned."""
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", BagDamageWarning)
            frames = load_particles(path)
        for warning in caught:
            print(f"view: {warning.message}", file=sys.stderr, flush=True)
        markers = []
        with BagReader(path) as reader:
            topics = sorted((t.name for t in reader.topics().values()
                             if t.type == "visualization_msgs/msg/Marker"
                             and t.name.rstrip("/").endswith(layout.CONTAINER_TOPIC)), key=len)
            if topics:
                try:
                    markers = [(m.log_time, m.data) for m in reader.messages(topics=topics[:1])]
                except BagError:   # damage: load_particles has said so; the markers read are kept
                    pass
    except BagError as error:
        raise ViewError(f"cannot read bag {path}: {error}") from None
    except OSError as error:
        raise ViewError(f"cannot read bag {path}: {error.strerror or error}") from None
    if len(frames) == 0:
        raise ViewError(f"cannot read bag {path}: it holds no particle frames")
    return frames, markers


class BagView:
    """The page's player of a bag's frames: a time slider and Play/Pause. Colours span a field's
    range over the whole bag (`sph_ros.io.render.value_range`), so they mean the same in every
    frame.

    The slider runs over the time since the first frame as recorded (log time), which always goes
    forward, also across a reset that starts the simulated time again, and plays at the pace of the
    recording, as `replay` does; each frame's simulated time is shown beside it."""

    def __init__(self, page, path, frames, markers):
        self.page = page
        self.frames = frames
        log = np.maximum.accumulate(frames.log_time_ns - frames.log_time_ns[0])
        self.times = log / 1e9
        gui = page.server.gui
        last = math.ceil(float(self.times[-1]) * 1e3) / 1e3   # on the slider's millisecond steps
        self.slider = gui.add_slider("time (s)", min=0.0, max=max(last, 1e-3), step=1e-3,
                                     initial_value=0.0,
                                     hint="seconds since the first frame, as recorded")
        self.play = gui.add_button("Play", icon="player-play")
        self.frame_text = gui.add_markdown("")
        self.status = gui.add_markdown(
            f"bag `{path}`: {len(frames)} frames over {last:.3f} s, simulated time "
            f"{np.nanmin(frames.sim_time):.3f} to {np.nanmax(frames.sim_time):.3f} s")
        self.playing = False
        self._shown = None
        self._wall = None
        self._spans = {}   # field -> its range over the bag, found when first shown
        self._markers = markers
        self._marker_times = np.array([log for log, _ in markers], dtype=np.int64)
        self._marker_shown = None
        self.play.on_click(lambda _: self._toggle())

    def _toggle(self):  # viser's thread; the render thread reads `playing` next tick
        self.playing = not self.playing
        self._wall = None
        if self.playing and self.slider.value >= float(self.times[-1]):
            self.slider.value = 0.0
        self.play.label = "Pause" if self.playing else "Play"

    def index(self, t):
        """The frame nearest to `t` (s since the first frame)."""
        i = int(np.searchsorted(self.times, t))
        if i >= len(self.times):
            return len(self.times) - 1
        if i > 0 and t - self.times[i - 1] < self.times[i] - t:
            return i - 1
        return i

    def draw(self):
        now = time.monotonic()
        if self.playing:
            t = float(self.slider.value) + (0.0 if self._wall is None else now - self._wall)
            if t >= float(self.times[-1]):
                t, self.playing = float(self.times[-1]), False
                self.play.label = "Play"
            self.slider.value = round(t, 3)
        self._wall = now
        index = self.index(float(self.slider.value))
        if index != self._shown or self.page.dirty.is_set():
            self.page.dirty.clear()
            _, values = self.frames.frame(index)
            field = self.page.field.value
            if field not in self._spans:
                self._spans[field] = value_range(self.frames, field)
            points = self.page.show_particles(values, self._spans[field])
            self._show_container(index)
            if not self.page.framed and len(points):
                self.page.frame(points.min(axis=0), points.max(axis=0), "cloud")
            self._shown = index
            self.frame_text.content = (f"frame {index + 1} of {len(self.times)}, simulated time "
                                       f"{self.frames.sim_time[index]:.3f} s")


    def _show_container(self, index):
        """The latest container marker recorded at or before frame `index` (else the first)."""
        if not self._markers:
            return
        i = max(int(np.searchsorted(self._marker_times, self.frames.log_time_ns[index],
                                    side="right")) - 1, 0)
        if i != self._marker_shown:
            self._marker_shown = i
            marker = deserialize_message(self._markers[i][1], Marker)
            if marker.type == Marker.TRIANGLE_LIST and marker.action == Marker.ADD:
                self.page.show_container(marker)


def run_bag(args):
    frames, markers = load_bag(args.bag)
    page = Page(args.host, args.port, f"sph_ros: {args.bag}")
    renderer = None
    stop = threading.Event()
    try:
        view = BagView(page, args.bag, frames, markers)
        if args.at is not None:
            view.slider.value = min(max(args.at, 0.0), float(view.slider.max))
        elif args.screenshot:
            view.slider.value = float(view.slider.max)
        renderer = Renderer(view.draw)
        renderer.start()
        print(f"view: {page.url}", flush=True)
        if args.screenshot:
            screenshot(page.url, args.screenshot, view.frame_text)
            print(f"view: {args.screenshot}", flush=True)
        else:
            _wait_for_signal(stop)
    except KeyboardInterrupt:
        pass
    finally:
        if renderer is not None:
            renderer.stop()
        page.stop()
    return 0


SCREENSHOT_SIZE = (1100, 620)
# Software WebGL (a machine without a GPU) draws the first frames late; the picture waits this long
# after the page reports its frame.
SCREENSHOT_SETTLE_S = 6.0
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader"]


def screenshot(url, path, frame_text, timeout_s=120.0):
    """Save the page at `url` as the PNG `path`, seen by headless Chromium (the system's, driven by
    playwright), once the page shows its frame; ViewError when either is missing."""
    import shutil
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise ViewError("--screenshot needs playwright (requirements-dev.txt)") from None
    browser_path = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser_path is None:
        raise ViewError("--screenshot needs Chromium (Debian package chromium)")
    deadline = time.monotonic() + timeout_s
    while not frame_text.content and time.monotonic() < deadline:
        time.sleep(0.1)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=browser_path, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport=dict(zip(("width", "height"), SCREENSHOT_SIZE)))
            page.goto(url)
            page.wait_for_selector("canvas", timeout=timeout_s * 1e3)
            page.get_by_text("frame ", exact=False).first.wait_for(timeout=timeout_s * 1e3)
            time.sleep(SCREENSHOT_SETTLE_S)
            # viser's notice of software WebGL covers a corner of the picture
            page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
            try:
                page.screenshot(path=str(path))
            except OSError as error:
                raise ViewError(f"cannot write the screenshot {path}: {error}") from None
        finally:
            browser.close()


def _wait_for_signal(stop):
    """Block until SIGINT (KeyboardInterrupt) or SIGTERM."""
    import signal
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    while not stop.wait(0.5):
        pass


# ---- the command -------------------------------------------------------------------------------
def port_number(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number (0 to 65535)")
    return value


def parse_args(argv):
    usage = "\n\n".join(__doc__.split("\n\n")[:2])   # the title and the example commands
    parser = argparse.ArgumentParser(prog="view", description=usage,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", nargs="?", default=None,
                        help="a recorded bag (directory or .mcap) to play instead of the live node")
    parser.add_argument("--node", default="sim_node",
                        help="the sim_node's name, for its pause and reset services "
                        "(default sim_node)")
    parser.add_argument("--host", default="127.0.0.1", help="address to serve on (default "
                        "127.0.0.1, this machine only)")
    parser.add_argument("--port", type=port_number, default=8080,
                        help="port to serve on (default 8080; 0: any free port)")
    parser.add_argument("--screenshot", metavar="PNG", default=None,
                        help="with a bag: save the page as this PNG (headless Chromium) and exit")
    parser.add_argument("--at", metavar="S", type=float, default=None,
                        help="with a bag: start at this time (s since the first frame; "
                        "--screenshot's default: the last frame)")
    args = parser.parse_args(argv)
    if (args.screenshot or args.at is not None) and args.bag is None:
        parser.error("--screenshot and --at need a bag")
    return args


def main(argv=None):
    argv = sys.argv if argv is None else argv
    args = parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    try:
        return run_bag(args) if args.bag is not None else run_live(args, argv)
    except ViewError as error:
        print(f"view: {error}", file=sys.stderr, flush=True)
        return 2


if __name__ == "__main__":
    sys.exit(main())
