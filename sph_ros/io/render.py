"""Off-screen previews of recorded frames: the particles coloured by a field, in their translucent
container, from a chosen camera, drawn with matplotlib's Agg canvas (no display needed).

    content = read_render_input("runs/tilt1")              # frames, container meshes, spacing
    lower, upper = content.bounds()
    renderer = FrameRenderer(lower, upper, field="speed",
                             value_range=value_range(content.frames, "speed"),
                             spacing=content.spacing)
    renderer.set_container(*content.container(0))
    image = renderer.draw(positions, field_values(values, "speed"), sim_time)   # (H, W, 3) uint8

One figure serves every frame: the axes, the container and the colour bar are drawn once into a
background that each frame restores, and only the particles (and the container faces in front of
them) and the title are drawn again (blitting). The 3D scatter draws the particles back to front,
so nearer ones cover farther ones.

The bag side: `read_render_input` loads the particle frames (`sph_ros.io.bag.load_particles`), the
container mesh of the bag's `container` Marker (TRIANGLE_LIST: each three points a triangle, posed
by the marker's pose, duplicate corners merged into shared vertices) and the particle spacing of the
recorded scene. The marker and the clouds are in the same frame; a marker published again (a world
output whose orientation changed) applies to the frames recorded after it.
"""
import dataclasses
import math

import numpy as np

from .messages import quaternion_to_matrix
from .povray import DEFAULT_AZIMUTH, DEFAULT_ELEVATION

# field name -> (label, SI unit)
FIELDS = {
    "speed": ("speed", "m/s"),
    "pressure": ("pressure", "Pa"),
    "density": ("density", "kg/m^3"),
    "height": ("height z", "m"),
}
DEFAULT_FIELD = "speed"
DEFAULT_SIZE = (800, 600)
DEFAULT_CMAP = "viridis"
CONTAINER_TOPIC_SUFFIX = "container"
MARKER_TYPE = "visualization_msgs/msg/Marker"
SCENE_ATTACHMENT = "sph_ros/scene.yaml"
# corners closer than this (m) are one vertex when a marker's triangles are merged into a mesh
MERGE_TOLERANCE = 1e-7


class RenderError(Exception):
    """A bag cannot be rendered (no particles, no container marker); the message names the bag."""


def field_values(values, field):
    """(N,) values of `field` (a key of FIELDS) for particle rows `values` (N, 8) in the layout of
    `sph_ros.io.messages.PARTICLE_FIELDS` (x y z vx vy vz density pressure): speed |v| in m/s,
    pressure in Pa, density in kg/m^3, height z in m."""
    values = np.asarray(values)
    if field == "speed":
        return np.linalg.norm(values[:, 3:6], axis=1)
    if field == "pressure":
        return values[:, 7]
    if field == "density":
        return values[:, 6]
    if field == "height":
        return values[:, 2]
    raise ValueError(f"unknown field {field!r}; known: {', '.join(FIELDS)}")


def value_range(frames, field, percentiles=(0.5, 99.5)):
    """(low, high) of `field` over every particle of every frame of `frames` (ParticleFrames, or
    its `data` array (frames, particles, 8) or a part of it), in the field's SI unit: the given
    percentiles, so that a few outliers do not wash out the colours of the rest; a range of zero
    width is widened so the colour bar stays readable."""
    data = np.asarray(getattr(frames, "data", frames))
    data = data.reshape(-1, data.shape[-1])
    values = field_values(data, field)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return 0.0, 1.0
    low, high = (float(v) for v in np.percentile(values, percentiles))
    if not high > low:
        pad = max(abs(low) * 1e-3, 1e-6)
        low, high = low - pad, high + pad
    return low, high


def quaternion_matrix(x, y, z, w):
    """Rotation matrix (3, 3) of the quaternion (x, y, z, w) (normalised first; identity if 0)."""
    q = np.array([x, y, z, w], dtype=float)
    norm = np.linalg.norm(q)
    if norm == 0:
        return np.eye(3)
    return quaternion_to_matrix(*(q / norm))


def merge_vertices(corners, tolerance=MERGE_TOLERANCE):
    """(vertices (V, 3), faces (F, 3) int64) of a triangle soup `corners` (3F, 3) m: corners that
    lie within `tolerance` m of each other become one vertex, so the mesh is connected again."""
    corners = np.asarray(corners, dtype=float).reshape(-1, 3)
    usable = len(corners) - len(corners) % 3
    corners = corners[:usable]
    if usable == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    keys = np.round(corners / tolerance).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    vertices = corners[first]
    faces = inverse.reshape(-1, 3).astype(np.int64)
    # a triangle whose corners merged into fewer than three vertices has no area
    keep = ((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
            & (faces[:, 0] != faces[:, 2]))
    return vertices, faces[keep]


def marker_mesh(marker):
    """(vertices (V, 3) m, faces (F, 3) int64) of a visualization_msgs/Marker TRIANGLE_LIST in
    the marker's header frame: its points scaled by `scale`, rotated and moved by `pose`, then
    merged (`merge_vertices`)."""
    points = np.array([(p.x, p.y, p.z) for p in marker.points], dtype=float).reshape(-1, 3)
    scale = np.array([marker.scale.x, marker.scale.y, marker.scale.z], dtype=float)
    scale[scale == 0] = 1.0          # an unset scale means the points as they are
    o, p = marker.pose.orientation, marker.pose.position
    rotation = quaternion_matrix(o.x, o.y, o.z, o.w)
    posed = (points * scale) @ rotation.T + np.array([p.x, p.y, p.z])
    return merge_vertices(posed)


@dataclasses.dataclass
class RenderInput:
    """What a bag gives a renderer: `frames` (ParticleFrames), `containers` [(log time ns,
    vertices (V, 3) m, faces (F, 3))] in log-time order, `spacing` (m, the recorded scene's
    particle spacing) and `path` (the bag)."""

    frames: object
    containers: list
    spacing: float
    path: str

    def container(self, index):
        """(vertices, faces) of the container at frame `index`: the latest marker recorded at or
        before the frame, else the first one."""
        if not self.containers:
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        log_ns = int(self.frames.log_time_ns[index])
        chosen = self.containers[0]
        for entry in self.containers:
            if entry[0] <= log_ns:
                chosen = entry
        return chosen[1], chosen[2]

    def bounds(self):
        """(lower (3,), upper (3,)) m of every container mesh, or of the particles when the bag
        has no container marker."""
        points = [vertices for _, vertices, _ in self.containers if len(vertices)]
        if points:
            stacked = np.concatenate(points)
        else:
            stacked = self.frames.position.reshape(-1, 3)
            stacked = stacked[np.isfinite(stacked).all(axis=1)]
        if len(stacked) == 0:
            return -np.ones(3) * self.spacing, np.ones(3) * self.spacing
        return stacked.min(axis=0), stacked.max(axis=0)


def _scene_spacing(reader):
    """The particle spacing (m) of the scene attached to the bag, or None."""
    import yaml
    for attachment in reader.attachments():
        if attachment.name == SCENE_ATTACHMENT:
            try:
                config = yaml.safe_load(bytes(attachment.data).decode("utf-8"))
                return float(config["particle_spacing"])
            except (yaml.YAMLError, UnicodeDecodeError, KeyError, TypeError, ValueError):
                return None
    return None


def _estimated_spacing(frames):
    """A spacing (m) guessed from the first frame: the cube root of its bounding box's volume per
    particle (for bags without a scene attachment)."""
    for index in range(len(frames)):
        _, values = frames.frame(index)
        points = values[:, :3][np.isfinite(values[:, :3]).all(axis=1)]
        if len(points) > 1:
            extent = np.maximum(points.max(axis=0) - points.min(axis=0), 1e-6)
            return float((np.prod(extent) / len(points)) ** (1.0 / 3.0))
    return 0.01


def read_render_input(bag, start=None, end=None):
    """`RenderInput` of the bag directory (or .mcap) `bag`, frames from `start` to `end`
    simulated seconds (inclusive). BagError when the bag cannot be read; RenderError when it holds
    no particle frame in that span."""
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import Marker

    from .bag import BagReader, load_particles

    with BagReader(bag) as reader:
        frames = load_particles(reader, start=start, end=end)
        if len(frames) == 0:
            first = f"{start:g} s" if start is not None else "the start"
            last = f"{end:g} s" if end is not None else "the end"
            span = "" if start is None and end is None else f" from {first} to {last}"
            raise RenderError(f"{reader.path}: no particle frame{span}")
        topics = [t.name for t in reader.topics().values() if t.type == MARKER_TYPE
                  and t.name.rstrip("/").endswith(CONTAINER_TOPIC_SUFFIX)]
        containers = []
        if topics:
            topic = sorted(topics, key=len)[0]
            for message in reader.messages(topics=[topic]):
                marker = deserialize_message(message.data, Marker)
                if marker.type != Marker.TRIANGLE_LIST or marker.action != Marker.ADD:
                    continue
                vertices, faces = marker_mesh(marker)
                containers.append((message.log_time, vertices, faces))
        spacing = _scene_spacing(reader) or _estimated_spacing(frames)
        path = str(reader.path)
    return RenderInput(frames, containers, spacing, path)


def _feature_edges(vertices, faces, angle_deg=20.0):
    """(E, 2, 3) segments of the mesh's outline: edges with one face, or whose two faces meet at
    more than `angle_deg` (so a wall's triangulation diagonals are not drawn)."""
    if len(faces) == 0:
        return np.zeros((0, 2, 3))
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(len(faces)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, owner = edges[order], owner[order]
    _, start, counts = np.unique(edges, axis=0, return_index=True, return_counts=True)
    keep = []
    cos_limit = math.cos(math.radians(angle_deg))
    for s, c in zip(start, counts):
        if c != 2 or float(normals[owner[s]] @ normals[owner[s + 1]]) < cos_limit:
            keep.append(s)
    chosen = edges[keep]
    return vertices[chosen]


class FrameRenderer:
    """One reusable matplotlib figure (Agg, off screen) that draws frames of particles.

    `lower`/`upper` (3,) m: the box the view is fitted to (the container's bounds), drawn at equal
    scale on every axis; `field` (a key of FIELDS) and `value_range` (low, high) in its SI unit set
    the colours and the colour bar; `elevation`/`azimuth` degrees the camera (matplotlib's 3D
    view, orthographic); `size` (width, height) pixels; `spacing` (m) the particles' drawn
    diameter. `set_container(vertices, faces)` sets the translucent container; `draw(...)` renders
    a frame and returns it as an (H, W, 3) uint8 image."""

    def __init__(self, lower, upper, field=DEFAULT_FIELD, value_range=(0.0, 1.0),
                 elevation=DEFAULT_ELEVATION, azimuth=DEFAULT_AZIMUTH, size=DEFAULT_SIZE,
                 spacing=0.01, dpi=100, cmap=DEFAULT_CMAP):
        from matplotlib import colormaps
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize
        from matplotlib.figure import Figure

        if field not in FIELDS:
            raise ValueError(f"unknown field {field!r}; known: {', '.join(FIELDS)}")
        self.field = field
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.elevation, self.azimuth = float(elevation), float(azimuth)
        self.width, self.height = int(size[0]), int(size[1])
        self.spacing = float(spacing)
        self.dpi = dpi
        self.figure = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi,
                             facecolor="white")
        self.canvas = FigureCanvasAgg(self.figure)
        ax = self.figure.add_axes((0.0, 0.02, 0.84, 0.9), projection="3d", proj_type="ortho",
                                  computed_zorder=False)
        self.axes = ax
        extent = np.maximum(self.upper - self.lower, 1e-6)
        margin = 0.02 * extent.max()
        ax.set_xlim(self.lower[0] - margin, self.upper[0] + margin)
        ax.set_ylim(self.lower[1] - margin, self.upper[1] + margin)
        ax.set_zlim(self.lower[2] - margin, self.upper[2] + margin)
        ax.set_box_aspect(extent + 2 * margin)
        ax.view_init(elev=self.elevation, azim=self.azimuth)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.tick_params(labelsize=7)
        self.norm = Normalize(vmin=float(value_range[0]), vmax=float(value_range[1]))
        self.cmap = colormaps[cmap]
        label, unit = FIELDS[field]
        colorbar_axes = self.figure.add_axes((0.85, 0.12, 0.025, 0.72))
        bar = self.figure.colorbar(ScalarMappable(norm=self.norm, cmap=self.cmap),
                                   cax=colorbar_axes, extend="both")
        bar.set_label(f"{label} ({unit})", fontsize=9)
        bar.ax.tick_params(labelsize=7)
        # the range in words as well: the ticks need not land on its ends
        self.figure.text(0.875, 0.9, f"{self.norm.vmin:.4g} to {self.norm.vmax:.4g} {unit}",
                         ha="center", va="center", fontsize=7)
        self._back = None
        self._front = None
        self._outline = None
        self._scatter = ax.scatter([], [], [], c=np.zeros(0), cmap=self.cmap, norm=self.norm,
                                   s=1.0, depthshade=False, edgecolors="none", zorder=2,
                                   animated=True)
        self._title = self.figure.text(0.42, 0.955, "", ha="center", va="center", fontsize=11,
                                       animated=True)
        self._background = None
        self._marker_area = None

    # ---- the static parts ---------------------------------------------------------------------
    def set_container(self, vertices, faces):
        """The container mesh (vertices (V, 3) m, faces (F, 3) int), drawn translucent: the faces
        behind the container's centre under the particles, those in front of it over them."""
        from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

        for artist in (self._back, self._front, self._outline):
            if artist is not None:
                artist.remove()
        self._back = self._front = self._outline = None
        vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(faces):
            triangles = vertices[faces]
            eye = self._eye()
            centre_depth = 0.5 * (self.lower + self.upper) @ eye
            in_front = triangles.mean(axis=1) @ eye > centre_depth
            style = dict(facecolors=(0.55, 0.75, 0.95, 0.12), edgecolors="none",
                         linewidths=0.0)
            self._back = Poly3DCollection(triangles[~in_front], zorder=1, **style)
            self._front = Poly3DCollection(triangles[in_front], zorder=3, animated=True, **style)
            self.axes.add_collection3d(self._back)
            self.axes.add_collection3d(self._front)
            self._outline = Line3DCollection(_feature_edges(vertices, faces),
                                             colors=[(0.25, 0.35, 0.5, 0.6)], linewidths=0.8,
                                             zorder=4, animated=True)
            self.axes.add_collection3d(self._outline)
        self._background = None

    def _eye(self):
        e, a = math.radians(self.elevation), math.radians(self.azimuth)
        return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])

    def _prepare(self):
        """Draw the static figure once and keep it as the background of every frame."""
        from mpl_toolkits.mplot3d import proj3d

        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)
        # the particle's drawn diameter: `spacing` m across the screen, in points
        centre = 0.5 * (self.lower + self.upper)
        a = math.radians(self.azimuth)
        across = centre + self.spacing * np.array([-math.sin(a), math.cos(a), 0.0])
        xs, ys, _ = proj3d.proj_transform(np.array([centre[0], across[0]]),
                                          np.array([centre[1], across[1]]),
                                          np.array([centre[2], across[2]]), self.axes.get_proj())
        pixels = self.axes.transData.transform(np.column_stack([xs, ys]))
        diameter_px = float(np.linalg.norm(pixels[1] - pixels[0]))
        self._marker_area = max(diameter_px * 72.0 / self.dpi, 0.5) ** 2
        self._scatter.set_sizes([self._marker_area])

    # ---- frames -------------------------------------------------------------------------------
    def draw(self, positions, values, sim_time=None):
        """The image (H, W, 3) uint8 of one frame: particles at `positions` (N, 3) m coloured by
        `values` (N,) in the field's SI unit (rows with NaN are left out), the simulated time
        `sim_time` (s) in the title."""
        if self._background is None:
            self._prepare()
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        values = np.asarray(values, dtype=float).reshape(-1)
        keep = np.isfinite(positions).all(axis=1) & np.isfinite(values)
        positions, values = positions[keep], values[keep]
        scatter = self._scatter
        scatter.set_array(values)
        scatter.set_offsets(positions[:, :2])
        scatter.set_3d_properties(positions[:, 2], "z")
        label, unit = FIELDS[self.field]
        title = f"{label} ({unit})"
        if sim_time is not None:
            title = f"t = {float(sim_time):.3f} s    {title}"
        self._title.set_text(title)
        self.canvas.restore_region(self._background)
        for artist in (scatter, self._front, self._outline):
            if artist is not None:
                artist.do_3d_projection()
                self.axes.draw_artist(artist)
        self.figure.draw_artist(self._title)
        image = np.asarray(self.canvas.buffer_rgba())
        return np.array(image[:, :, :3])

    def close(self):
        """Release the figure."""
        self.figure.clear()
