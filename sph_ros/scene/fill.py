"""The initial fluid: one cubic lattice over all fluid regions, clipped to the container's interior.

Lattice points sit at anchor + spacing * (i + 1/2, j + 1/2, k + 1/2), one lattice for all regions, so
overlapping regions share points (each point is kept once). The first region sets the anchor: a box
or mesh region its lower corner (so it is filled from region_min + spacing/2), a cylinder the lattice
symmetric about its axis in x and y and its z_min in z. A point is kept when it lies in a region,
inside the container (`sample_inside`) and at least spacing/2 from every wall, less a relative 1e-6
for round-off. The distance test uses the field's trilinear phi (as the solver samples it) where that
decides it (trilinear phi is within sqrt(3) cells of the true distance), and the exact distance to the
container mesh for the points within sqrt(3) cells of the threshold: trilinear phi under-estimates
the distance at concave edges (floor meets wall), and would otherwise drop the lattice rows along
every such edge whenever the grid's nodes do not line up with the lattice.
"""
import math

import numba as nb
import numpy as np

from ..core.boundary import sample_distance
from ..core.geometry import mesh_inside_grid, mesh_signed_distance

# relative slack of the "phi >= spacing / 2" test, for points exactly spacing/2 from a flat wall
PHI_SLACK = 1e-6
# lattice points handled at once
CHUNK_POINTS = 1 << 20


@nb.njit(inline="always", cache=True)
def _inside_at(phi, inside, gx, gy, gz):
    """Interior flag at grid coordinates (gx, gy, gz): that of the enclosing cell's most fluid-side
    corner (so a point beside a wall is judged by the node on its own side of the wall)."""
    nx, ny, nz = phi.shape
    i = min(max(int(math.floor(gx)), 0), nx - 2)
    j = min(max(int(math.floor(gy)), 0), ny - 2)
    k = min(max(int(math.floor(gz)), 0), nz - 2)
    best = -np.inf
    flag = 0
    for a in range(2):
        for b in range(2):
            for c in range(2):
                value = phi[i + a, j + b, k + c]
                if value > best:
                    best = value
                    flag = inside[i + a, j + b, k + c]
    return flag


@nb.njit(cache=True)  # serial: a few ms for 1e5 points, and seconds less to compile
def _sample(points, phi, inside, origin, cell_size):
    """(phi, inside) at each point; phi = -inf and inside = 0 off the grid."""
    n = points.shape[0]
    values = np.empty(n)
    flags = np.zeros(n, np.uint8)
    inverse = 1.0 / cell_size
    nx, ny, nz = phi.shape
    for p in range(n):
        gx = (points[p, 0] - origin[0]) * inverse
        gy = (points[p, 1] - origin[1]) * inverse
        gz = (points[p, 2] - origin[2]) * inverse
        if not (gx >= 0.0 and gy >= 0.0 and gz >= 0.0
                and gx <= nx - 1 and gy <= ny - 1 and gz <= nz - 1):
            values[p] = -np.inf
            continue
        value, _, _, _ = sample_distance(phi, origin, inverse, points[p, 0], points[p, 1], points[p, 2])
        values[p] = value
        flags[p] = _inside_at(phi, inside, gx, gy, gz)
    return values, flags


def sample_phi(field, points):
    """Trilinear phi (m) of a DistanceField at points (N, 3); -inf off the grid."""
    points = np.ascontiguousarray(np.atleast_2d(points), dtype=np.float64)
    return _sample(points, field.phi, field.inside, field.origin, field.cell_size)[0]


def sample_inside(field, points):
    """True where points (N, 3) lie inside the container: on the grid, phi > 0, and the most
    fluid-side corner of the enclosing cell is an interior node."""
    points = np.ascontiguousarray(np.atleast_2d(points), dtype=np.float64)
    values, flags = _sample(points, field.phi, field.inside, field.origin, field.cell_size)
    return (values > 0.0) & (flags == 1)


class Region:
    """One fluid region: its kind, bounds and membership test of lattice points."""

    def __init__(self, kind, params, lower, upper, mesh=None):
        self.kind = kind
        self.params = params
        self.lower = np.asarray(lower, dtype=np.float64)
        self.upper = np.asarray(upper, dtype=np.float64)
        self.mesh = mesh  # (vertices, faces, volume) for a mesh region
        self.block = None  # lattice index range [lo, hi) of the region, set by `Lattice.block`
        self.mask = None  # mesh regions: inside flags of the block's lattice points

    @classmethod
    def from_config(cls, region, mesh=None):
        (kind, p), = region.items()
        if kind == "box":
            return cls(kind, p, p["min"], p["max"])
        if kind == "cylinder":
            cx, cy = p["center"]
            r = p["radius"]
            return cls(kind, p, [cx - r, cy - r, p["z_min"]], [cx + r, cy + r, p["z_max"]])
        if kind == "mesh":
            vertices, faces, volume = mesh
            return cls(kind, p, vertices.min(axis=0), vertices.max(axis=0), mesh)
        raise ValueError(f"unknown fluid region kind {kind!r}")

    def anchor(self, spacing):
        """The lattice origin this region would choose for itself."""
        if self.kind == "cylinder":
            cx, cy = self.params["center"]
            n = math.floor(2.0 * self.params["radius"] / spacing + 1e-9)
            return np.array([cx - 0.5 * n * spacing, cy - 0.5 * n * spacing, self.params["z_min"]])
        return self.lower.copy()

    def volume_fraction(self):
        """Share of the bounding box the region fills (for estimates)."""
        if self.kind == "cylinder":
            return math.pi / 4.0
        if self.kind == "mesh":
            return min(1.0, self.mesh[2] / max(float(np.prod(self.upper - self.lower)), 1e-300))
        return 1.0

    def contains(self, points, index):
        """Membership of lattice points (N, 3) with lattice indices `index` (N, 3)."""
        if self.kind == "box":
            return np.all((points >= self.lower) & (points <= self.upper), axis=1)
        if self.kind == "cylinder":
            cx, cy = self.params["center"]
            r = self.params["radius"]
            return (((points[:, 0] - cx) ** 2 + (points[:, 1] - cy) ** 2 <= r * r)
                    & (points[:, 2] >= self.params["z_min"]) & (points[:, 2] <= self.params["z_max"]))
        lo, hi = self.block
        rel = index - lo
        valid = np.all((rel >= 0) & (rel < hi - lo), axis=1)
        out = np.zeros(len(points), dtype=bool)
        out[valid] = self.mask[rel[valid, 0], rel[valid, 1], rel[valid, 2]] == 1
        return out


class Lattice:
    """The common lattice: anchor + spacing * (index + 1/2), restricted to the grid's bounds."""

    def __init__(self, regions, spacing, grid_lower, grid_upper):
        self.spacing = float(spacing)
        self.anchor = regions[0].anchor(self.spacing)
        self.grid_lower = np.asarray(grid_lower, dtype=np.float64)
        self.grid_upper = np.asarray(grid_upper, dtype=np.float64)
        for region in regions:
            region.block = self.block(region.lower, region.upper)

    def block(self, lower, upper):
        """Index range [lo, hi) of the lattice points within [lower, upper] and the grid."""
        lower = np.maximum(lower, self.grid_lower)
        upper = np.minimum(upper, self.grid_upper)
        lo = np.ceil((lower - self.anchor) / self.spacing - 0.5 - 1e-9).astype(np.int64)
        hi = np.floor((upper - self.anchor) / self.spacing - 0.5 + 1e-9).astype(np.int64) + 1
        return lo, np.maximum(hi, lo)

    def points(self, index):
        return self.anchor + self.spacing * (index + 0.5)


def block_size(region):
    lo, hi = region.block
    return int(np.prod(hi - lo))


def estimate_count(regions):
    """Particles the regions would hold before clipping to the container (overlaps counted twice)."""
    return int(sum(block_size(r) * r.volume_fraction() for r in regions))


def _block_chunks(lo, hi):
    """Lattice indices of block [lo, hi) in chunks of whole z layers (k slowest, then j, then i)."""
    nx, ny, nz = (int(n) for n in hi - lo)
    layer = max(nx * ny, 1)
    layers = max(1, CHUNK_POINTS // layer)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    plane = np.stack([i.ravel(), j.ravel()], axis=1)
    for k0 in range(0, nz, layers):
        ks = np.arange(k0, min(nz, k0 + layers))
        index = np.empty((len(ks) * len(plane), 3), dtype=np.int64)
        index[:, :2] = np.tile(plane, (len(ks), 1))
        index[:, 2] = np.repeat(ks, len(plane))
        yield index + lo


def wall_clear(field, container, points, min_phi):
    """True where the points lie on the fluid side at least `min_phi` from every wall.

    `container` = (vertices, faces, fluid_side) of the mesh the field was made from."""
    values = sample_phi(field, points)
    error = math.sqrt(3.0) * field.cell_size  # |trilinear phi - true phi| < sqrt(3) cells
    clear = values >= min_phi + error
    unsure = ~clear & (values > min_phi - error) & (values > -error)
    if unsure.any():
        vertices, faces, fluid_side = container
        exact = mesh_signed_distance(vertices, faces, points[unsure])
        if fluid_side == "inside":
            exact = -exact
        clear[unsure] = exact >= min_phi
    return clear


def wall_clearance(spacing):
    """The least distance (m) from every wall of a lattice point that holds fluid: half a spacing,
    less PHI_SLACK."""
    return 0.5 * spacing * (1.0 - PHI_SLACK)


def holds_fluid(field, container, points, spacing):
    """(P,) bool: the lattice points (P, 3) that can hold fluid, in the cavity and at least
    `wall_clearance` from every wall (`wall_clear`: exact distances where the field is unsure). The
    fill keeps these; the lattice walls are the points that are not."""
    ok = sample_inside(field, points)
    ok[ok] = wall_clear(field, container, points[ok], wall_clearance(spacing))
    return ok


class Filled:
    """What `fill` made: `positions` (P, 3) m, or None when `total` exceeds max_particles; per region
    (lists in region order) the lattice points it `kept`, those dropped `in_wall` (deeper than half a
    spacing in wall material: the region crosses a wall), `outside` (not in the container: beside
    it, or off the field's grid) and `near_wall` (in the cavity, closer than half a spacing to a
    wall: a region drawn up to a wall's surface), and `beyond`, whether it reaches past the field's
    grid (its points there are not counted: nothing is modelled there); `shared`: {(r, e): points
    of region r that an earlier region e already holds, kept once}; `total`: particles (each point
    once)."""

    def __init__(self, count):
        self.positions = None
        self.kept = [0] * count
        self.in_wall = [0] * count
        self.outside = [0] * count
        self.near_wall = [0] * count
        self.beyond = [False] * count
        self.shared = {}
        self.total = 0


def _classify(filled, r, field, points, spacing):
    """Count why the lattice points `points` of region r that cannot hold fluid are dropped."""
    phi = sample_phi(field, points)
    in_wall = np.isfinite(phi) & (phi < -0.5 * spacing)
    outside = ~in_wall & ~sample_inside(field, points)
    filled.in_wall[r] += int(in_wall.sum())
    filled.outside[r] += int(outside.sum())
    filled.near_wall[r] += int(len(points) - in_wall.sum() - outside.sum())


def fill(regions, lattice, field, container, max_particles):
    """The `Filled` lattice points of the regions, counted before storing.

    `container` = (vertices, faces, fluid_side) of the container mesh. Nothing large is allocated
    when the total exceeds `max_particles`."""
    spacing = lattice.spacing
    for region in regions:
        if region.kind == "mesh" and block_size(region) > 0:
            lo, hi = region.block
            vertices, faces, _ = region.mesh
            region.mask = mesh_inside_grid(vertices, faces, lattice.points(lo), spacing, hi - lo)
    filled = Filled(len(regions))
    parts = []
    for r, region in enumerate(regions):
        filled.beyond[r] = bool(np.any(region.lower < lattice.grid_lower)
                                or np.any(region.upper > lattice.grid_upper))
        if block_size(region) == 0:
            continue
        lo, hi = region.block
        for index in _block_chunks(lo, hi):
            points = lattice.points(index)
            member = region.contains(points, index)
            if not member.any():
                continue
            index, points = index[member], points[member]
            ok = holds_fluid(field, container, points, spacing)
            filled.kept[r] += int(ok.sum())
            if not ok.all():
                _classify(filled, r, field, points[~ok], spacing)
            for e, earlier in enumerate(regions[:r]):  # a point of an earlier region is kept there
                again = ok & earlier.contains(points, index)
                if again.any():
                    filled.shared[(r, e)] = filled.shared.get((r, e), 0) + int(again.sum())
                    ok &= ~again
            filled.total += int(ok.sum())
            if filled.total <= max_particles:
                parts.append(points[ok])
    if filled.total <= max_particles:
        positions = np.concatenate(parts) if parts else np.empty((0, 3))
        filled.positions = np.ascontiguousarray(positions, dtype=np.float64)
    return filled
