"""The seed's wall rule, generalised to any closed container by a signed distance field (SDF).

The field `phi` lives on a grid (node (i,j,k) at origin + (i,j,k) * cell_size, metres): positive on the
fluid side, negative in wall material; nothing is modelled off the grid (a particle there leaves the
run: `collide` marks it spilled or leaked). A particle with phi(x) < 0 is
behind the wall: it is projected back along the wall normal n = grad phi / |grad phi| (the seed's
x' = x - (n.(x - x_s)) n, with n.(x - x_s) = -phi), and if it moves into the wall its velocity is
reflected with restitution e_wall and friction mu_fric (the seed's
v' = (1 - mu_fric)(v - (1 + e_wall)(n.v) n)). The cost does not depend on the facet count.

The wall-particle variants below add the walls' share to the fluid's density and pressure forces
(Akinci et al. 2012, "Versatile rigid-fluid coupling for incompressible SPH", eqs. 4, 5 and 10;
Adami et al. 2012 for the mirrored pressure) and keep this rule as their guard.
"""
import math
from collections import namedtuple

import numba as nb
import numpy as np

from . import kernels
from .grid import cell_coordinates, occupied_around, row_range


@nb.njit(inline="always", cache=True)
def sample_distance(phi, origin, inverse_cell_size, x, y, z):
    """Trilinear phi at (x, y, z) and its gradient (the exact derivative of the trilinear form).
    Points outside the grid are sampled at the nearest border cell (extrapolated linearly)."""
    nx, ny, nz = phi.shape
    gx = (x - origin[0]) * inverse_cell_size
    gy = (y - origin[1]) * inverse_cell_size
    gz = (z - origin[2]) * inverse_cell_size
    i = min(max(int(math.floor(gx)), 0), nx - 2)
    j = min(max(int(math.floor(gy)), 0), ny - 2)
    k = min(max(int(math.floor(gz)), 0), nz - 2)
    fx = gx - i
    fy = gy - j
    fz = gz - k
    c000 = phi[i, j, k]
    c100 = phi[i + 1, j, k]
    c010 = phi[i, j + 1, k]
    c110 = phi[i + 1, j + 1, k]
    c001 = phi[i, j, k + 1]
    c101 = phi[i + 1, j, k + 1]
    c011 = phi[i, j + 1, k + 1]
    c111 = phi[i + 1, j + 1, k + 1]
    c00 = c000 + (c100 - c000) * fx
    c10 = c010 + (c110 - c010) * fx
    c01 = c001 + (c101 - c001) * fx
    c11 = c011 + (c111 - c011) * fx
    c0 = c00 + (c10 - c00) * fy
    c1 = c01 + (c11 - c01) * fy
    value = c0 + (c1 - c0) * fz
    dx0 = (c100 - c000) + ((c110 - c010) - (c100 - c000)) * fy
    dx1 = (c101 - c001) + ((c111 - c011) - (c101 - c001)) * fy
    grad_x = (dx0 + (dx1 - dx0) * fz) * inverse_cell_size
    grad_y = ((c10 - c00) + ((c11 - c01) - (c10 - c00)) * fz) * inverse_cell_size
    grad_z = (c1 - c0) * inverse_cell_size
    return value, grad_x, grad_y, grad_z


@nb.njit(inline="always", cache=True)
def reflect(vx, vy, vz, nx, ny, nz, restitution, friction):
    """The seed's wall response for a particle moving into the wall (n.v < 0); n is unit, into the fluid."""
    vn = vx * nx + vy * ny + vz * nz
    if vn >= 0.0:
        return vx, vy, vz
    keep = 1.0 - friction
    push = (1.0 + restitution) * vn
    return keep * (vx - push * nx), keep * (vy - push * ny), keep * (vz - push * nz)


@nb.njit(inline="always", cache=True)
def off_interior(d, inside, gx, gy, gz, cell_size):
    """Whether a point with distance value d (m) at grid coordinates (gx, gy, gz) (in cells, on the
    grid) lies off the container's interior: near a wall (0 <= d < the cell's half diagonal) the
    nearest node may lie in the wall, so there it counts as inside; further out the nearest node
    tells cavity from exterior unambiguously. Wall material (d < 0) is not judged here."""
    return (d > 0.8660254037844386 * cell_size
            and inside[int(gx + 0.5), int(gy + 0.5), int(gz + 0.5)] == 0)


# The settings of the seed's wall response (`reflect`): restitution e_wall and friction mu_fric,
# both dimensionless.
WallResponse = namedtuple("WallResponse", ("restitution", "friction"))


@nb.njit(cache=True, nogil=True)
def interior_cells(field, grid_origin, grid_cell_size, grid_dims, interior):
    """interior[c] = 1 for the cells c of a neighbour grid (origin, cell size, dims; cells numbered
    x fastest) where the wall rule cannot act, else 0: the cell with a margin of one field node lies
    on the grid of `field` (a `geometry.FieldArrays`), and phi > 0 and inside = 1 at every field
    node there. Trilinear phi in the cell is then a mix of positive nodes and the nearest node of
    any point is inside, so `collide` leaves a particle there as it is and not outside."""
    phi, inside, origin, cell_size = field
    nx, ny, nz = grid_dims[0], grid_dims[1], grid_dims[2]
    inverse = 1.0 / cell_size
    first = np.empty(3, dtype=np.int64)
    last = np.empty(3, dtype=np.int64)
    for c in range(nx * ny * nz):
        cx = c % nx
        cy = (c // nx) % ny
        cz = c // (nx * ny)
        interior[c] = 0
        on_grid = True
        for axis, cell in ((0, cx), (1, cy), (2, cz)):
            low = grid_origin[axis] + cell * grid_cell_size
            first[axis] = int(math.floor((low - origin[axis]) * inverse)) - 1
            last[axis] = int(math.floor((low + grid_cell_size - origin[axis]) * inverse)) + 2
            on_grid = on_grid and first[axis] >= 0 and last[axis] <= phi.shape[axis] - 1
        if not on_grid:
            continue
        clear = True
        for i in range(first[0], last[0] + 1):
            for j in range(first[1], last[1] + 1):
                for k in range(first[2], last[2] + 1):
                    if not (phi[i, j, k] > 0.0 and inside[i, j, k] == 1):
                        clear = False
        interior[c] = clear


# What `collide` finds of each particle (`escaped`, uint8): still in the run, left through the
# opening of an open container (spilled), or through a wall (leaked: a defect of the step).
KEPT = 0
SPILLED = 1
LEAKED = 2
# A particle off the interior this many field cells or less below the rim counts as spilled: one that
# crosses the rim's top sideways within a step lands there, and the field does not resolve the rim
# more finely.
RIM_MARGIN_CELLS = 2.0
# How far on from a wall face `projected_outward` looks (field cells): past off_interior's
# near-wall half diagonal (0.87 cells), so that the probe tells cavity from exterior.
PROBE_CELLS = 1.5
# The name of the per-particle flag that `collide` keeps in the state (`ParticleState.carry`): 1 once
# the particle has been over an open container's rim, 0 again when it is back in the cavity.
OVER_RIM = "over_rim"


@nb.njit(inline="always", cache=True)
def escape_kind(z, over_rim, opening):
    """SPILLED for a particle off the interior of an open container (`geometry.Opening`) at height
    z (m) at or above its rim (RIM_MARGIN_CELLS), or anywhere once it has been over the rim
    (`over_rim` set by `collide`: liquid that ran over the wall's top and down its outside face);
    else LEAKED. In a closed container every escape is LEAKED."""
    rim_height, is_open, cell_size = opening
    if is_open and (z >= rim_height - RIM_MARGIN_CELLS * cell_size or over_rim != 0.0):
        return SPILLED
    return LEAKED


@nb.njit(inline="always", cache=True)
def projected_outward(phi, inside, origin, cell_size, point, normal):
    """Whether a particle projected out of wall material onto `point` (x, y, z) along the unit
    `normal` landed on the wall's exterior face: PROBE_CELLS cells on along the normal is then off
    the interior (or off the grid), where from the wall's inner face it is in the cavity."""
    inverse_cell_size = 1.0 / cell_size
    gx = (point[0] + PROBE_CELLS * cell_size * normal[0] - origin[0]) * inverse_cell_size
    gy = (point[1] + PROBE_CELLS * cell_size * normal[1] - origin[1]) * inverse_cell_size
    gz = (point[2] + PROBE_CELLS * cell_size * normal[2] - origin[2]) * inverse_cell_size
    if not (0.0 <= gx <= phi.shape[0] - 1 and 0.0 <= gy <= phi.shape[1] - 1
            and 0.0 <= gz <= phi.shape[2] - 1):
        return True
    d, _, _, _ = sample_distance(phi, origin, inverse_cell_size, origin[0] + gx * cell_size,
                                 origin[1] + gy * cell_size, origin[2] + gz * cell_size)
    return off_interior(d, inside, gx, gy, gz, cell_size)


@nb.njit(parallel=True, cache=True, nogil=True)
def collide(position, velocity, field, response, grid, interior, opening, escaped, over_rim):
    """Apply the wall rule of `field` (a `geometry.FieldArrays`) with the `WallResponse` `response`
    to every particle (position, velocity: (3, N), in place); escaped[i] (uint8) then tells whether
    particle i stays (KEPT) or lies off the container's interior (as `count_outside` judges it, wall
    material apart: a projected particle sits on a face) or off the field's grid, SPILLED or LEAKED
    by `escape_kind` with the container's `geometry.Opening` `opening`; below the rim, a particle
    that the rule projects onto a wall's outer face (`projected_outward`) is LEAKED too, a step
    before it would be found off the interior. The grid's faces are no
    walls: a particle past one is left where it is, for the caller to remove.

    over_rim (N,) is carried from step to step: set to 1 when the particle is seen in the rim band
    of an open container (RIM_MARGIN_CELLS below the rim or higher) in wall material or where the
    nearest field node is not inside (on the wall's top or beyond its outer face), and cleared to
    0 when it is seen clearly in the cavity below that band. A particle that left over the rim is
    then spilled wherever it leaves the interior, also when it slid down the wall's outer face
    (where the near-wall rule counts it as inside) to below the band, while one that goes through
    a wall below the band without having been over the rim stays LEAKED.

    Particles in a cell of the neighbour grid `grid` (a `grid.GridGeometry`) marked in `interior`
    (`interior_cells`) are skipped, unchanged and KEPT (over_rim cleared below the rim band),
    without sampling phi, whose reads miss the cache within a step (figures: docs/speed_notes.md,
    "The wall rule (`collide`, every solver's last pass) skips")."""
    phi, inside, origin, cell_size = field
    restitution, friction = response
    grid_origin, grid_inverse_cell_size, grid_dims = grid
    rim_height, is_open, _ = opening
    rim_band = rim_height - RIM_MARGIN_CELLS * cell_size
    near_wall = 0.8660254037844386 * cell_size  # off_interior's half cell diagonal
    inverse_cell_size = 1.0 / cell_size
    upper_x = origin[0] + (phi.shape[0] - 1) * cell_size
    upper_y = origin[1] + (phi.shape[1] - 1) * cell_size
    upper_z = origin[2] + (phi.shape[2] - 1) * cell_size
    lower_x, lower_y, lower_z = origin[0], origin[1], origin[2]
    cells_x, cells_y, cells_z = grid_dims[0], grid_dims[1], grid_dims[2]
    for i in nb.prange(position.shape[1]):
        x = position[0, i]
        y = position[1, i]
        z = position[2, i]
        cx = math.floor((x - grid_origin[0]) * grid_inverse_cell_size)
        cy = math.floor((y - grid_origin[1]) * grid_inverse_cell_size)
        cz = math.floor((z - grid_origin[2]) * grid_inverse_cell_size)
        if 0 <= cx < cells_x and 0 <= cy < cells_y and 0 <= cz < cells_z \
                and interior[int(cx) + cells_x * (int(cy) + cells_y * int(cz))]:
            escaped[i] = KEPT
            if z < rim_band:
                over_rim[i] = 0.0
            continue
        # off the field's grid (or not a number): nothing is modelled there
        if not (lower_x <= x <= upper_x and lower_y <= y <= upper_y and lower_z <= z <= upper_z):
            escaped[i] = escape_kind(z, over_rim[i], opening)
            continue
        d, gx, gy, gz = sample_distance(phi, origin, inverse_cell_size, x, y, z)
        ux = (x - lower_x) * inverse_cell_size
        uy = (y - lower_y) * inverse_cell_size
        uz = (z - lower_z) * inverse_cell_size
        nearest_inside = inside[int(ux + 0.5), int(uy + 0.5), int(uz + 0.5)]
        if z >= rim_band:
            if is_open and (d < 0.0 or nearest_inside == 0):
                over_rim[i] = 1.0
        elif d > near_wall and nearest_inside == 1:
            over_rim[i] = 0.0
        escaped[i] = KEPT
        if off_interior(d, inside, ux, uy, uz, cell_size):
            escaped[i] = escape_kind(z, over_rim[i], opening)
        if d < 0.0:
            g = math.sqrt(gx * gx + gy * gy + gz * gz)
            if g > 1e-12:
                nx = gx / g
                ny = gy / g
                nz = gz / g
                depth = -d / g
                position[0, i] = x + depth * nx
                position[1, i] = y + depth * ny
                position[2, i] = z + depth * nz
                vx, vy, vz = reflect(velocity[0, i], velocity[1, i], velocity[2, i], nx, ny, nz,
                                     restitution, friction)
                velocity[0, i] = vx
                velocity[1, i] = vy
                velocity[2, i] = vz
                # more than half way through a wall below the rim, it lands on the wall's outer face
                if escape_kind(z, over_rim[i], opening) == LEAKED and projected_outward(
                        phi, inside, origin, cell_size, (x + depth * nx, y + depth * ny,
                                                         z + depth * nz), (nx, ny, nz)):
                    escaped[i] = LEAKED


@nb.njit(parallel=True, cache=True, nogil=True)
def count_outside(position, phi, inside, origin, cell_size):
    """Particles in wall material (phi < -0.1 cell), off the container's interior (`off_interior`)
    or off the grid."""
    inverse_cell_size = 1.0 / cell_size
    nx, ny, nz = phi.shape
    total = 0
    for i in nb.prange(position.shape[1]):
        x = position[0, i]
        y = position[1, i]
        z = position[2, i]
        gx = (x - origin[0]) * inverse_cell_size
        gy = (y - origin[1]) * inverse_cell_size
        gz = (z - origin[2]) * inverse_cell_size
        if not (gx >= 0.0 and gy >= 0.0 and gz >= 0.0 and gx <= nx - 1 and gy <= ny - 1 and gz <= nz - 1):
            total += 1
            continue
        d, _, _, _ = sample_distance(phi, origin, inverse_cell_size, x, y, z)
        if d < -0.1 * cell_size:
            total += 1
        elif off_interior(d, inside, gx, gy, gz, cell_size):
            total += 1
    return total


# ---- boundary variants behind one interface --------------------------------------------------------
# A solver asks its boundary for `position` (3, M), `volume` (M,), `cell_start` (cells + 1, cell-sorted
# like the fluid), `contributes` (whether the passes add wall terms) and calls `guard(state)` last.


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def akinci_volumes(position, cell, cell_start, dims, kind, h, volume):
    """V_b = 1 / sum_k W(x_b - x_k) over the boundary particles k, b itself included: Akinci et al.
    2012, eq. (4). A sparse or dense sampling then weighs each wall particle by the area it stands
    for, and Psi_b = rho_0 V_b (eq. 5) is its mass-like contribution to fluid density."""
    cw, _ = kernels.kernel_coefficients(kind, h)
    for b in nb.prange(position.shape[1]):
        x = position[0, b]
        y = position[1, b]
        z = position[2, b]
        cx, cy, cz = cell_coordinates(cell[b], dims)
        total = 0.0
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                begin, end = row_range(cell_start, dims, cx, cy, cz, dy, dz)
                for k in range(begin, end):
                    rx = x - position[0, k]
                    ry = y - position[1, k]
                    rz = z - position[2, k]
                    total += kernels.kernel_value(kind, rx * rx + ry * ry + rz * rz, h, cw)
        volume[b] = 1.0 / total


class CollisionBoundary:
    """The seed's wall rule alone (`collide` against the distance field): no wall particles, so the
    passes add no wall terms."""

    name = "collision"
    contributes = False

    def __init__(self, distance_field, grid, restitution, friction):
        self.distance_field = distance_field
        self.response = WallResponse(float(restitution), float(friction))
        self.position = np.zeros((3, 0))
        self.volume = np.zeros(0)
        self.cell_start = np.zeros(grid.cell_count + 1, dtype=np.int64)
        self.cell = np.zeros(0, dtype=np.int64)
        self.escaped = np.zeros(0, dtype=np.uint8)  # of the fluid, after each `guard` (`collide`)
        self.grid = grid
        self.interior = np.zeros(grid.cell_count, dtype=np.uint8)  # `interior_cells`
        interior_cells(distance_field.arrays, grid.origin, grid.cell_size, grid.dims, self.interior)

    @property
    def count(self):
        return self.position.shape[1]

    def guard(self, state):
        """Project particles behind a wall back and reflect their wall-ward velocity (in place);
        `escaped` (N,) then marks those that left the container's interior, SPILLED through its
        opening or LEAKED through a wall (`collide`, with the state's carried OVER_RIM flags)."""
        if self.escaped.shape != (state.count,):
            self.escaped = np.zeros(state.count, dtype=np.uint8)
        collide(state.position, state.velocity, self.distance_field.arrays, self.response,
                self.grid.geometry, self.interior, self.distance_field.opening, self.escaped,
                state.carry(OVER_RIM))


class LatticeBoundary(CollisionBoundary):
    """Static wall particles (scene key boundary: particles): the fluid's lattice continued into the
    walls, each standing for one particle volume (V_b = m / rho_0). They add rho_0 V_b W_ib to the
    fluid density and push back: in wcsph with the fluid particle's own pressure (Akinci et al. 2012,
    eq. 10), in dfsph with the mirrored stiffness kappa_b = kappa_i plus its hydrostatic part (`mirror`,
    Adami et al. 2012); free slip. `collide` remains the guard. Positions (M, 3) in the container
    frame, sorted here by grid cell."""

    name = "particles"
    contributes = True
    mirror = True  # dfsph: wall stiffness mirrored from the fluid (else Akinci's kappa_i-only force)

    def __init__(self, distance_field, grid, restitution, friction, positions, kernel, h, volume):
        super().__init__(distance_field, grid, restitution, friction)
        from .grid import CellSorter, gather_columns

        points = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 3).T)
        sorter = CellSorter(grid, points.shape[1])
        sorter.sort(points)
        self.position = np.empty_like(points)
        gather_columns(points, sorter.order, self.position)
        self.cell = sorter.sorted_cell.copy()
        self.cell_start = sorter.cell_start.copy()
        self.near = np.empty(grid.cell_count, dtype=np.uint8)  # cells with wall particles around
        occupied_around(self.cell_start, grid.dims, self.near)
        self.kernel = kernel
        self.support = h
        self.volume = np.full(points.shape[1], float(volume))
        self.dims = grid.dims


class AkinciBoundary(LatticeBoundary):
    """One layer of wall particles on the container surface with the volumes of Akinci et al. 2012,
    eq. 4 (V_b = 1 / sum_k W_bk), pushing back with the fluid particle's own pressure (eq. 10)."""

    name = "akinci"
    mirror = False

    def __init__(self, distance_field, grid, restitution, friction, positions, kernel, h):
        super().__init__(distance_field, grid, restitution, friction, positions, kernel, h, 0.0)
        if self.count:
            akinci_volumes(self.position, self.cell, self.cell_start, grid.dims, kernel, h, self.volume)
