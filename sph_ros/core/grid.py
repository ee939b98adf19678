"""Uniform neighbour grid with cell size h: counting sort of particles by cell (replacing the seed's
O(n^2) neighbour map) and the cell-row iteration every SPH pass uses.

Cells are numbered x fastest, so the three cells (cx-1..cx+1, cy, cz) of a row are consecutive and
their particles form ONE contiguous index range after sorting: a particle's neighbours are 9 ranges.
Positions are structure-of-arrays, shape (3, N), metres.
"""
import numba as nb
import numpy as np


class NeighbourGrid:
    """Geometry of the grid: `origin` (3,) m, `cell_size` m (>= the kernel support h), `dims` (3,) cells.

    Positions outside the box are clamped into the border cells, which keeps every pair closer than
    `cell_size` in the same or adjacent cells (clamping never separates two cells by more than one)."""

    def __init__(self, origin, cell_size, dims):
        self.origin = np.ascontiguousarray(origin, dtype=np.float64)
        self.cell_size = float(cell_size)
        self.dims = np.ascontiguousarray(dims, dtype=np.int64)
        self.cell_count = int(np.prod(self.dims))

    @classmethod
    def covering(cls, lower, upper, cell_size):
        """A grid whose cells of `cell_size` cover the box lower..upper (m)."""
        lower = np.asarray(lower, dtype=np.float64)
        extent = np.asarray(upper, dtype=np.float64) - lower
        dims = np.maximum(np.ceil(extent / cell_size).astype(np.int64), 1)
        return cls(lower, cell_size, dims)


@nb.njit(parallel=True, cache=True, nogil=True)
def compute_cells(position, origin, inverse_cell_size, dims, cell):
    """cell[i] = linear cell index of particle i (x fastest), clamped to the grid."""
    n = position.shape[1]
    nx, ny, nz = dims[0], dims[1], dims[2]
    for i in nb.prange(n):
        cx = int(np.floor((position[0, i] - origin[0]) * inverse_cell_size))
        cy = int(np.floor((position[1, i] - origin[1]) * inverse_cell_size))
        cz = int(np.floor((position[2, i] - origin[2]) * inverse_cell_size))
        cx = min(max(cx, 0), nx - 1)
        cy = min(max(cy, 0), ny - 1)
        cz = min(max(cz, 0), nz - 1)
        cell[i] = cx + nx * (cy + ny * cz)


@nb.njit(cache=True, nogil=True)
def counting_sort(cell, cell_count, cell_start, fill, order):
    """Stable counting sort: order[k] = the particle that goes to slot k; particles of cell c occupy
    slots cell_start[c] .. cell_start[c+1]-1 (`fill` is scratch of length cell_count). Serial, hence
    deterministic."""
    cell_start[:] = 0
    n = cell.shape[0]
    for i in range(n):
        cell_start[cell[i] + 1] += 1
    for c in range(cell_count):
        cell_start[c + 1] += cell_start[c]
    fill[:] = cell_start[:-1]
    for i in range(n):
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1


@nb.njit(parallel=True, cache=True, nogil=True)
def gather_columns(source, order, target):
    """target[:, k] = source[:, order[k]] for (components, N) arrays."""
    components = source.shape[0]
    for k in nb.prange(order.shape[0]):
        j = order[k]
        for c in range(components):
            target[c, k] = source[c, j]


@nb.njit(parallel=True, cache=True, nogil=True)
def gather(source, order, target):
    """target[k] = source[order[k]] for 1-D arrays."""
    for k in nb.prange(order.shape[0]):
        target[k] = source[order[k]]


@nb.njit(inline="always", cache=True)
def cell_coordinates(cell, dims):
    nx, ny = dims[0], dims[1]
    cx = cell % nx
    cy = (cell // nx) % ny
    cz = cell // (nx * ny)
    return cx, cy, cz


@nb.njit(inline="always", cache=True)
def row_range(cell_start, dims, cx, cy, cz, dy, dz):
    """Slot range [begin, end) of the particles in cells (cx-1..cx+1, cy+dy, cz+dz); empty if that row
    is off the grid."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    y = cy + dy
    z = cz + dz
    if y < 0 or y >= ny or z < 0 or z >= nz:
        return 0, 0
    x0 = max(cx - 1, 0)
    x1 = min(cx + 1, nx - 1)
    base = nx * (y + ny * z)
    return cell_start[base + x0], cell_start[base + x1 + 1]


@nb.njit(cache=True)
def _visit_pairs(position, cell, cell_start, dims, radius, pairs):
    """Count the ordered pairs (i, j), j != i, |x_i - x_j| < radius, through the grid rows; when
    `pairs` has room, also write them there. Returns the count."""
    r2max = radius * radius
    store = pairs.shape[0] > 0
    k = 0
    for i in range(position.shape[1]):
        cx, cy, cz = cell_coordinates(cell[i], dims)
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                begin, end = row_range(cell_start, dims, cx, cy, cz, dy, dz)
                for j in range(begin, end):
                    if j == i:
                        continue
                    dx = position[0, i] - position[0, j]
                    dyv = position[1, i] - position[1, j]
                    dzv = position[2, i] - position[2, j]
                    if dx * dx + dyv * dyv + dzv * dzv < r2max:
                        if store:
                            pairs[k, 0] = i
                            pairs[k, 1] = j
                        k += 1
    return k


def neighbour_pairs(position, cell, cell_start, dims, radius):
    """All ordered pairs (i, j), j != i, |x_i - x_j| < radius, found through the grid (positions sorted
    by cell; for tests and tools: the solver passes iterate the same rows inline)."""
    count = _visit_pairs(position, cell, cell_start, dims, radius, np.empty((0, 2), dtype=np.int64))
    pairs = np.empty((count, 2), dtype=np.int64)
    _visit_pairs(position, cell, cell_start, dims, radius, pairs)
    return pairs


class CellSorter:
    """Sorts particle arrays by grid cell each step, reusing preallocated buffers (no allocation in
    the step). `permute` applies the last sort to further arrays."""

    def __init__(self, grid, particle_count):
        self.grid = grid
        self.inverse_cell_size = 1.0 / grid.cell_size
        self.cell = np.empty(particle_count, dtype=np.int64)
        self.sorted_cell = np.empty(particle_count, dtype=np.int64)
        self.cell_start = np.zeros(grid.cell_count + 1, dtype=np.int64)
        self.fill = np.empty(grid.cell_count, dtype=np.int64)
        self.order = np.empty(particle_count, dtype=np.int64)

    def sort(self, position):
        """Compute cells and the cell-sorting order of `position` (3, N)."""
        compute_cells(position, self.grid.origin, self.inverse_cell_size, self.grid.dims, self.cell)
        counting_sort(self.cell, self.grid.cell_count, self.cell_start, self.fill, self.order)
        gather(self.cell, self.order, self.sorted_cell)
