"""From a scene file to the arrays the simulation starts from.

    scene = build_scene("tank")            # or a YAML path, or a mapping; overrides as in load_scene
    scene.positions                        # (N, 3) float64, m, container frame
    scene.distance_field                   # core.geometry.DistanceField of the container
    scene.container_vertices, scene.container_faces   # the container mesh (for RViz markers)
    scene.boundary_positions               # (M, 3) wall particles (scene key boundary: particles)
    scene.to_yaml()                        # the resolved scene, every key explicit
"""
import dataclasses
import math
import warnings
from typing import Optional

import numpy as np
import yaml

from ..core.geometry import DistanceField, container_distance_field, container_grid
from . import defaults
from .errors import SceneWarning
from .containers import MeshProblem, container_mesh, fluid_side as container_fluid_side, load_mesh
from .fill import Lattice, Region, estimate_count, fill
from .loader import resolve
from .walls import sample_walls

# The distance field may have at most this many nodes (8 bytes of phi and 1 of mask each).
MAX_FIELD_NODES = 50_000_000
# Grid margin around the container, cells.
MARGIN_CELLS = 2
# Before the field is computed, a scene whose regions' lattice (clipped to the field's bounds) holds
# more than ESTIMATE_FACTOR x max_particles and more than ESTIMATE_FLOOR points is refused on the
# estimate alone (below that, the exact count is cheap and is what the error reports).
ESTIMATE_FACTOR = 8
ESTIMATE_FLOOR = 20_000_000


@dataclasses.dataclass
class Scene:
    """A built scene: the resolved config, the container and its distance field, the initial particles."""

    name: str
    path: Optional[str]
    config: dict
    container_vertices: np.ndarray
    container_faces: np.ndarray
    distance_field: DistanceField
    positions: np.ndarray
    region_counts: tuple = ()
    boundary_positions: np.ndarray = dataclasses.field(default_factory=lambda: np.empty((0, 3)))
    warnings: tuple = ()  # SceneWarning: what the build repaired (regions that overlap, cross walls)

    @property
    def fluid_side(self):
        """'inside' where the container mesh encloses the fluid (a mesh with fluid_side inside, a
        closed box), 'outside' where it is the vessel's material."""
        return container_fluid_side(self.config["container"])

    @property
    def particle_count(self):
        return int(self.positions.shape[0])

    def to_yaml(self):
        """The resolved scene as YAML (every key explicit; mesh paths absolute): build_scene of the
        parsed text (yaml.safe_load) gives the same scene."""
        header = f"# sph_ros scene '{self.name}'"
        if self.path:
            header += f", resolved from {self.path}"
        body = yaml.safe_dump(self.config, sort_keys=False, default_flow_style=None, width=100)
        return header + "\n" + body

    def summary(self):
        """One line for logs."""
        nx, ny, nz = self.distance_field.dims
        return (f"scene '{self.name}': {self.particle_count} particles (spacing "
                f"{self.config['particle_spacing']:g} m), container {self.config['container']['shape']} "
                f"({len(self.container_faces)} triangles), distance field {nx}x{ny}x{nz} "
                f"(cell {self.distance_field.cell_size:g} m)")


def _fluid_regions(config, ctx):
    regions = []
    for index, region in enumerate(config["fluid"]):
        (kind, params), = region.items()
        mesh = None
        if kind == "mesh":
            try:
                loaded = load_mesh(params["file"], params["scale"], params["translation"])
            except MeshProblem as error:
                ctx.fail(("fluid", index, "mesh", "file"), str(error))
            mesh = (np.ascontiguousarray(loaded.vertices, dtype=np.float64),
                    np.ascontiguousarray(loaded.faces, dtype=np.int64), float(loaded.volume))
        regions.append(Region.from_config(region, mesh))
    return regions


def build_scene(source, overrides=None):
    """The `Scene` of a preset name, YAML path or mapping, with dotted-key `overrides` on top.

    Raises SceneError (naming the file and key) for every problem, before any large allocation."""
    loaded = resolve(source, overrides)
    config, ctx = loaded.config, loaded.ctx
    container = config["container"]
    try:
        mesh = container_mesh(container)
    except MeshProblem as error:
        ctx.fail(("container", "file"), str(error))
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    lower, upper = vertices.min(axis=0), vertices.max(axis=0)
    if container["headroom"] is None:
        container["headroom"] = defaults.headroom(float(upper[2] - lower[2]))
    cell = container["sdf_cell_size"]
    spacing = config["particle_spacing"]
    fluid_side = container_fluid_side(container)
    margin = _margin_cells(config, fluid_side)

    origin, dims = container_grid(lower, upper, cell, margin, container["headroom"])

    regions = _fluid_regions(config, ctx)
    grid_upper = origin + (np.asarray(dims) - 1) * cell
    lattice = Lattice(regions, spacing, origin, grid_upper)
    limit = config["max_particles"]
    estimate = estimate_count(regions)
    if estimate > max(ESTIMATE_FACTOR * limit, ESTIMATE_FLOOR):
        ctx.fail(("max_particles",),
                 f"the fluid regions would hold about {estimate:,} particles (estimated from their "
                 f"volumes within the container's bounds), more than max_particles = {limit:,}; use "
                 "a larger particle_spacing, smaller regions or a larger max_particles")
    nodes = int(np.prod(dims, dtype=np.int64))
    if nodes > MAX_FIELD_NODES:
        ctx.fail(("container", "sdf_cell_size"),
                 f"the distance field would have {nodes:,} nodes ({dims[0]}x{dims[1]}x{dims[2]}), "
                 f"more than {MAX_FIELD_NODES:,}; use a larger container.sdf_cell_size (now "
                 f"{cell:g} m) or particle_spacing")

    # exact distance wherever the solver's kernels reach (h), at least 3 cells, and past the fill's
    # spacing/2 test and its sqrt(3)-cell margin
    band = max(3.0 * cell, config["effective_radius"] + cell, 0.5 * spacing + 2.0 * cell)
    field = container_distance_field(vertices, faces, cell, fluid_side, container["headroom"],
                                     margin, band)
    if not field.inside.any():
        ctx.fail(("container",), "has no interior: no node of its distance field lies in a cavity "
                                 "that is closed at the sides and bottom (are the walls thinner than "
                                 "container.sdf_cell_size, or is fluid_side wrong?)")

    filled = fill(regions, lattice, field, (vertices, faces, fluid_side), limit)
    positions, kept = filled.positions, filled.kept
    if positions is None:
        ctx.fail(("max_particles",),
                 f"the scene makes {filled.total:,} particles, more than max_particles = {limit:,}; "
                 "use a larger particle_spacing, smaller regions or a larger max_particles")
    for index, count in enumerate(kept):
        if count == 0:
            ctx.fail(("fluid", index),
                     f"the region keeps no particle: {_dropped_words(filled, index)}; lattice points "
                     "(pitch particle_spacing = " f"{spacing:g} m) are kept inside the container at "
                     "least particle_spacing/2 from every wall: move the region into the cavity or "
                     "make it larger than particle_spacing")
    found = _repairs(filled, loaded.ctx.label)
    for warning in found:
        warnings.warn(warning, stacklevel=2)
    boundary = np.empty((0, 3))
    if config["boundary"] in ("particles", "akinci"):
        boundary = sample_walls(field, (vertices, faces, fluid_side), lattice,
                                config["effective_radius"], config["boundary"])
    _fluid_speed_defaults(config, positions)
    return Scene(
        name=config["name"],
        path=str(loaded.path) if loaded.path is not None else None,
        config=config,
        container_vertices=vertices,
        container_faces=faces,
        distance_field=field,
        positions=positions,
        region_counts=tuple(kept),
        boundary_positions=boundary,
        warnings=tuple(found),
    )


def _dropped_words(filled, r):
    """Why region r's lattice points were dropped, in words ('12 in wall material, ...')."""
    parts = [f"{count:,} {words}" for count, words in (
        (filled.in_wall[r], "lie more than particle_spacing/2 inside wall material"),
        (filled.outside[r], "lie outside the container (beside it, or off its distance field)"),
        (filled.near_wall[r], "lie in the cavity closer than particle_spacing/2 to a wall"))
        if count]
    return "; ".join(parts) if parts else "it holds no lattice point within the container's " \
                                          "distance field: it lies outside the container, or is " \
                                          "smaller than particle_spacing"


def _repairs(filled, source):
    """SceneWarnings for the repairs of the fill: regions that overlap an earlier one (shared
    points kept once) and regions that cross a wall or reach out of the container (those points
    dropped). A region drawn up to a wall's surface, whose points within half a spacing of it are
    dropped by design, is no repair."""
    found = []
    for r in range(len(filled.kept)):
        crossed = [f"{count:,} of its lattice points {words}" for count, words in (
            (filled.in_wall[r], "lie more than particle_spacing/2 inside wall material"),
            (filled.outside[r], "lie outside the container")) if count]
        if filled.beyond[r]:
            crossed.append("it reaches beyond the container's distance field")
        if crossed:
            found.append(SceneWarning(source, f"fluid[{r}]", "the region crosses the container's "
                                      f"walls: {', and '.join(crossed)}; the points off the cavity "
                                      f"are dropped (it keeps {filled.kept[r]:,} particles)"))
    for (r, e), count in sorted(filled.shared.items()):
        found.append(SceneWarning(source, f"fluid[{r}]", f"overlaps fluid[{e}]: their {count:,} "
                                  "common particles are filled once"))
    return found


def _margin_cells(config, fluid_side):
    """Grid margin (cells) around the container mesh. A mesh that encloses the fluid has its wall
    material outside it, where the wall particles must reach the kernel support h beyond the
    surface: the grid covers that too (off the grid, nothing is a wall particle)."""
    if fluid_side != "inside":
        return MARGIN_CELLS
    cell = config["container"]["sdf_cell_size"]
    return MARGIN_CELLS + int(math.ceil(config["effective_radius"] / cell - 1e-9))


def _fluid_speed_defaults(config, positions):
    """expected_max_speed and speed_of_sound where the scene leaves them out (they need the
    initial fluid's height)."""
    if config["expected_max_speed"] is None:
        config["expected_max_speed"] = defaults.expected_max_speed(config, positions)
    if config["speed_of_sound"] is None:
        config["speed_of_sound"] = defaults.speed_of_sound(config)
