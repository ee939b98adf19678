"""Neighbour search: a uniform grid with cells as wide as the search radius (h, plus the Verlet skin
if any), a counting sort of the particles by cell (O(N) per step, against the O(N^2) of testing
every pair), and the neighbour lists built from it once per step, which every SPH pass then reads.

Cells are numbered x fastest, so the three cells (cx-1..cx+1, cy, cz) of a row are consecutive and
their particles form ONE contiguous index range after sorting: a particle's candidates are 9 ranges.
Positions are structure-of-arrays, shape (3, N), metres.
"""
import time
from collections import namedtuple

import numba as nb
import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros


# The grid's geometry as compiled code reads it (`NeighbourGrid.geometry`): origin (3,) m, the
# inverse of the cell size (1/m) and the cell counts (3,).
GridGeometry = namedtuple("GridGeometry", ("origin", "inverse_cell_size", "dims"))


class NeighbourGrid:
    """Geometry of the grid: `origin` (3,) m, `cell_size` m (>= the kernel support h), `dims` (3,) cells.

    Positions outside the box are clamped into the border cells, which keeps every pair closer than
    `cell_size` in the same or adjacent cells (clamping never separates two cells by more than one)."""

    def __init__(self, origin, cell_size, dims):
        self.origin = np.ascontiguousarray(origin, dtype=np.float64)
        self.cell_size = float(cell_size)
        self.dims = np.ascontiguousarray(dims, dtype=np.int64)
        self.cell_count = int(np.prod(self.dims))

    @property
    def geometry(self):
        """The grid as a `GridGeometry`, the bundle compiled passes take."""
        return GridGeometry(self.origin, 1.0 / self.cell_size, self.dims)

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


_MASK_BITS = 64  # candidates per mask (a row of 3 cells holds about 24 at rest)


@nb.njit(inline="always", cache=True)
def _append_close(point, targets, begin, end, r2max, row, k):
    """Append the slots j in [begin, end) of `targets` (the tuple of the targets' x, y, z arrays)
    with |point - x_j|^2 < r2max to `row` from position k (rows overflowing keep counting, writing
    their last slot); returns the new k. `point` is (x, y, z), m.

    Each block of up to 64 candidates is tested into the bits of one mask (a loop the compiler
    vectorises, with no store), and then the set bits are written out in order, lowest first
    (count trailing zeros, clear the lowest bit). Testing each candidate with a branch mispredicts
    on about every close one (whether a candidate is close is random in a moving fluid), and writing
    every candidate to the row's next slot without a branch makes each store's address wait for the
    comparisons before it, which holds back the loads after it (figures: docs/speed_notes.md, the
    masks of "The searches test the candidates of a cell row")."""
    xi, yi, zi = point
    tx, ty, tz = targets
    last = row.shape[0] - 1
    one = np.uint64(1)
    while begin < end:
        stop = min(begin + _MASK_BITS, end)
        xs = tx[begin:stop]
        ys = ty[begin:stop]
        zs = tz[begin:stop]
        mask = np.uint64(0)
        for m in range(xs.shape[0]):
            rx = xi - xs[m]
            ry = yi - ys[m]
            rz = zi - zs[m]
            mask |= np.uint64(rx * rx + ry * ry + rz * rz < r2max) << np.uint64(m)
        while mask != 0:
            row[min(k, last)] = begin + trailing_zeros(mask)
            k += 1
            mask &= mask - one
        begin = stop
    return k


@nb.njit(parallel=True, cache=True, nogil=True)
def occupied_around(cell_start, dims, near):
    """near[c] = 1 where one of the 27 cells around cell c (c included) holds a point of the
    cell-sorted set that `cell_start` describes, else 0 (`find_neighbours` skips the others)."""
    for c in nb.prange(dims[0] * dims[1] * dims[2]):
        cx, cy, cz = cell_coordinates(c, dims)
        found = 0
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                begin, end = row_range(cell_start, dims, cx, cy, cz, dy, dz)
                if end > begin:
                    found = 1
        near[c] = found


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def find_neighbours(position, cell, dims, target_position, target_cell_start, target_near, radius,
                    index, count):
    """For each particle i of `position` (3, N, cell-sorted with cells `cell`), the slots j of the
    targets (3, M, cell-sorted on the same grid with `target_cell_start`) with |x_i - x_j| < radius,
    in slot order: index[i, :count[i]]. Rows hold at most index.shape[1]; count[i] is the full
    number, so a caller sees when rows must grow. A particle whose cell has no target around it
    (`target_near`, `occupied_around`) gets an empty row without scanning the 9 cell rows: for the
    walls, much of the fluid (figures: docs/core_design.md, "grid.find_neighbours")."""
    r2max = radius * radius
    targets = (target_position[0], target_position[1], target_position[2])
    for i in nb.prange(position.shape[1]):
        if target_near[cell[i]] == 0:
            count[i] = 0
            continue
        cx, cy, cz = cell_coordinates(cell[i], dims)
        k = 0
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                begin, end = row_range(target_cell_start, dims, cx, cy, cz, dy, dz)
                k = _append_close((position[0, i], position[1, i], position[2, i]), targets, begin,
                                  end, r2max, index[i], k)
        count[i] = k


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def find_forward_neighbours(position, cell, dims, cell_start, radius, index, count):
    """Half of the particles' list of each other: for particle i only the slots j > i closer than
    `radius`, so each pair is found once. With cells numbered x fastest these are the rows
    (dy, dz) = (1, 0), (-1..1, 1), whole, and the slots after i in its own row (0, 0): 4.5 of the 9
    rows. index[i, :count[i]] as in `find_neighbours`."""
    r2max = radius * radius
    tx = position[0]
    ty = position[1]
    tz = position[2]
    targets = (tx, ty, tz)
    for i in nb.prange(position.shape[1]):
        cx, cy, cz = cell_coordinates(cell[i], dims)
        point = (tx[i], ty[i], tz[i])
        begin, end = row_range(cell_start, dims, cx, cy, cz, 0, 0)
        k = _append_close(point, targets, i + 1, end, r2max, index[i], 0)
        for r in range(4):
            dy, dz = (1, 0) if r == 0 else (r - 2, 1)
            begin, end = row_range(cell_start, dims, cx, cy, cz, dy, dz)
            k = _append_close(point, targets, begin, end, r2max, index[i], k)
        count[i] = k


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def find_forward_neighbours_branching(position, cell, dims, cell_start, radius, index, count):
    """`find_forward_neighbours` testing each candidate as it comes and writing only the close
    ones: the same rows, and on some CPUs the faster search (`ForwardSearch` times both)."""
    r2max = radius * radius
    tx = position[0]
    ty = position[1]
    tz = position[2]
    last = index.shape[1] - 1
    for i in nb.prange(position.shape[1]):
        cx, cy, cz = cell_coordinates(cell[i], dims)
        xi = tx[i]
        yi = ty[i]
        zi = tz[i]
        k = 0
        for r in range(5):
            if r == 0:
                begin, end = row_range(cell_start, dims, cx, cy, cz, 0, 0)
                begin = i + 1
            else:
                dy, dz = (1, 0) if r == 1 else (r - 3, 1)
                begin, end = row_range(cell_start, dims, cx, cy, cz, dy, dz)
            for j in range(begin, end):
                rx = xi - tx[j]
                ry = yi - ty[j]
                rz = zi - tz[j]
                if rx * rx + ry * ry + rz * rz < r2max:
                    index[i, min(k, last)] = j
                    k += 1
        count[i] = k


class ForwardSearch:
    """Picks the faster of the two forward searches by timing them on the run's own builds: which
    one wins depends on the CPU and on the flow (figures: docs/speed_notes.md, "Which of two
    forward searches is faster can depend on the CPU"). Both write the same rows, so the choice
    changes only the speed. Builds 1 to 2 x TRIALS alternate between them, then the one with the
    smaller median time is kept, and the trial is repeated every RETRY builds (the flow changes)."""

    TRIALS = 3
    RETRY = 2000

    def __init__(self):
        self.builds = 0
        self.chosen = None
        self._times = ([], [])

    def __call__(self, position, cell, dims, cell_start, radius, index, count):
        searches = (find_forward_neighbours, find_forward_neighbours_branching)  # (looked up now)
        trial = self.builds % self.RETRY
        self.builds += 1
        if trial >= 2 * self.TRIALS and self.chosen is not None:
            searches[self.chosen](position, cell, dims, cell_start, radius, index, count)
            return
        variant = trial % 2
        started = time.perf_counter()
        searches[variant](position, cell, dims, cell_start, radius, index, count)
        self._times[variant].append(time.perf_counter() - started)
        if trial == 2 * self.TRIALS - 1:
            medians = [float(np.median(t)) for t in self._times]
            self.chosen = int(medians[1] < medians[0])
            self._times = ([], [])


@nb.njit(parallel=True, cache=True, nogil=True)
def transpose_forward(forward, forward_count, cell, cell_start, dims, chunks, index, count):
    """The full rows from the forward ones (`find_forward_neighbours`): row j holds first the i < j
    that list j forward, ascending, then its own forward slots; count[j] its length. Rows wider than
    index.shape[1] keep counting (writing their last slot). Returns the widest row.

    The rows are split into `chunks` contiguous ranges written in parallel; the sources of a range
    starting at slot J0 all lie at or after the first slot of cell (cell[J0] - 1 - nx - nx ny), the
    farthest back a forward row reaches, so each range scans only those sources, in ascending order:
    the result does not depend on the chunks. Forward rows ascend, so a source before the range
    reads only its entries from J0 on (found from its end), and one in the range stops at the
    range's end, so that a range far along the particles does not scan every row back to the
    farthest reach (figures: docs/speed_notes.md, "The transpose reads less")."""
    n = forward_count.shape[0]
    last = index.shape[1] - 1
    reach = 1 + dims[0] + dims[0] * dims[1]
    for t in nb.prange(chunks):
        first = t * n // chunks
        stop = (t + 1) * n // chunks
        if first >= stop:
            continue
        count[first:stop] = 0
        for i in range(cell_start[max(cell[first] - reach, 0)], first):
            k = forward_count[i]
            while k > 0 and forward[i, k - 1] >= first:
                k -= 1
            for k in range(k, forward_count[i]):
                j = forward[i, k]
                if j < stop:
                    index[j, min(count[j], last)] = i
                    count[j] += 1
        for i in range(first, stop):
            for k in range(forward_count[i]):
                j = forward[i, k]
                if j >= stop:
                    break
                index[j, min(count[j], last)] = i
                count[j] += 1
    for i in nb.prange(n):
        base = count[i]
        for k in range(forward_count[i]):
            index[i, min(base + k, last)] = forward[i, k]
        count[i] = base + forward_count[i]
    widest = 0
    for i in range(n):
        widest = max(widest, count[i])
    return widest


@nb.njit(parallel=True, cache=True, nogil=True)
def forward_reach(index, count):
    """max_i (j - i) over the forward rows (`find_forward_neighbours`: slots ascending, so each
    row's last); 0 when no row has a neighbour."""
    reach = 0
    for i in nb.prange(count.shape[0]):
        if count[i] > 0:
            reach = max(reach, index[i, count[i] - 1] - i)
    return reach


MAX_PAIR_CHUNKS = 1024


def pair_chunks(particle_count, reach):
    """How many contiguous slot ranges [t n / C, (t + 1) n / C) a forward list is split into for a
    pass that adds each pair into both of its rows (the seed model's, muller2003.py): every range at
    least reach + 1 slots long, so that a row's pairs land in its own range or the next one, and the
    even ranges (then the odd) can run in parallel without two writing one row; a multiple of 4
    where there are that many, so that each half splits evenly between 2 threads (figures:
    docs/speed_notes.md, "The seed model reads the forward list"). It depends on the list only, so
    the sums' order does not depend on the thread count."""
    chunks = max(1, min(particle_count // (reach + 1), MAX_PAIR_CHUNKS))
    return chunks - chunks % 4 if chunks >= 4 else chunks


class NeighbourList:
    """The neighbours within a radius of every particle: row i of `index` (int32) holds `count[i]`
    slots. Rows start `width` wide (26 neighbours on the rest lattice at h = 2 spacings, about 45
    with a 0.2 h skin) and grow to the widest row plus 8 when a particle has more. Preallocated: a
    build allocates only when rows grow or the particle count changes. A forward list
    (`find_forward`) holds each pair once, in the row of its lower slot, and `chunks` (`pair_chunks`)
    for the passes that read it."""

    def __init__(self, width=40):
        self.width = int(width)
        self.index = np.zeros((0, self.width), dtype=np.int32)
        self.count = np.zeros(0, dtype=np.int32)
        self.chunks = 1
        self._forward = None
        self._search = None  # ForwardSearch

    def _reserve(self, n):
        if self.index.shape != (n, self.width):
            self.index = np.zeros((n, self.width), dtype=np.int32)
            self.count = np.zeros(n, dtype=np.int32)

    def _fill(self, n, write):
        """Rows for n particles by `write(index, count)` (which returns the widest row, writing the
        overflowing rows' last slot), rewritten wider until every row fits with its last slot to
        spare (the search writes each candidate there before it knows whether it is close, so a row
        of exactly `width` neighbours would lose its last); returns self."""
        self._reserve(n)
        while True:
            widest = write(self.index, self.count)
            if widest < self.width:
                return self
            self.width = widest + 8  # a little room, since a rebuild costs a second search
            self._reserve(n)

    def find(self, position, cell, dims, target_position, target_cell_start, radius,
             target_near=None):
        """Fill the list for `position` against other targets (see `find_neighbours`; `target_near`
        from `occupied_around`, computed here when not given); returns self."""
        if target_near is None:
            target_near = np.empty(int(np.prod(dims)), dtype=np.uint8)
            occupied_around(target_cell_start, dims, target_near)

        def write(index, count):
            find_neighbours(position, cell, dims, target_position, target_cell_start, target_near,
                            radius, index, count)
            return int(count.max()) if count.shape[0] else 0
        return self._fill(position.shape[1], write)

    def find_forward(self, position, cell, dims, cell_start, radius):
        """Fill the list of the particles' forward neighbours among themselves: row i holds the slots
        j > i closer than `radius`, ascending (`find_forward_neighbours`), so each pair once; sets
        `chunks`. Returns self."""
        self._fill_forward(position, cell, dims, cell_start, radius)
        self.chunks = pair_chunks(position.shape[1], forward_reach(self.index, self.count))
        return self

    def _fill_forward(self, position, cell, dims, cell_start, radius):
        n = position.shape[1]
        if self._search is None:
            self._search = ForwardSearch()

        def write(index, count):
            self._search(position, cell, dims, cell_start, radius, index, count)
            return int(count.max()) if n else 0
        return self._fill(n, write)

    def transpose_of(self, forward, cell, cell_start, dims):
        """Fill the list with the full rows (j != i, both directions) of the forward list `forward`
        of the same build (`find_forward`, with the cells it was found on); returns self."""
        n = forward.count.shape[0]
        chunks = max(1, min(nb.get_num_threads(), n // 2048))
        return self._fill(n, lambda index, count: transpose_forward(
            forward.index, forward.count, cell, cell_start, dims, chunks, index, count))

    def find_mutual(self, position, cell, dims, cell_start, radius):
        """Fill the list of the particles' neighbours among themselves (j != i, slot order), finding
        each pair once (`find_forward`) and writing it into both rows, which halves the distance
        tests of searching all 9 rows per particle (figures: docs/core_design.md,
        "grid.NeighbourList.find_mutual"). Returns self."""
        n = position.shape[1]
        if self._forward is None or self._forward.count.shape[0] != n:
            self._forward = NeighbourList(max(self.width // 2 + 8, 16))
        forward = self._forward._fill_forward(position, cell, dims, cell_start, radius)
        chunks = max(1, min(nb.get_num_threads(), n // 2048))
        return self._fill(n, lambda index, count: transpose_forward(
            forward.index, forward.count, cell, cell_start, dims, chunks, index, count))


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def max_displacement_squared(position, reference):
    """max_i |x_i - x_i^ref|^2 (m^2) over (3, N) arrays."""
    largest = 0.0
    for i in nb.prange(position.shape[1]):
        dx = position[0, i] - reference[0, i]
        dy = position[1, i] - reference[1, i]
        dz = position[2, i] - reference[2, i]
        largest = max(largest, dx * dx + dy * dy + dz * dz)
    return largest


class NeighbourSearch:
    """The neighbour lists a solver's passes read: `fluid` (each particle's other fluid particles; with
    `mutual` False each pair once, in its lower slot's row) and `wall` (its boundary particles), both
    within h + `skin` (m) of it. A Verlet list (Verlet 1967):
    `update` sorts the particles by cell and rebuilds the lists only when some particle has moved
    more than skin / 2 since the last build, so every pair closer than h is in the lists until then;
    skin 0 rebuilds every step. `builds` counts the rebuilds."""

    def __init__(self, support, skin, boundary=None, mutual=True):
        self.support = float(support)
        self.skin = float(skin)
        self.boundary = boundary
        self.mutual = mutual  # False: `fluid` holds each pair once (NeighbourList.find_forward)
        self.fluid = NeighbourList()
        self.wall = NeighbourList()  # stays empty without wall particles (the passes skip it)
        self.builds = 0
        self._state = None
        self._reference = None

    def update(self, state):
        """Make the lists valid for `state`'s positions (sorting its arrays by cell when rebuilding)."""
        if self._state is state and self.skin > 0.0 and self._reference.shape == state.position.shape \
                and max_displacement_squared(state.position, self._reference) < (0.5 * self.skin) ** 2:
            return self
        state.sort_by_cell()
        sorter = state.sorter
        dims = sorter.grid.dims
        # a hair beyond h + skin: pairs at exactly h (the rest lattice has them at h = 2 spacings)
        # are then cut by each pass's own r < h test, whatever the rounding of the search
        radius = (self.support + self.skin) * (1.0 + 1e-9)
        if radius > sorter.grid.cell_size * (1.0 + 1e-6):
            raise ValueError(f"neighbour radius {radius} m exceeds the grid cell {sorter.grid.cell_size} m")
        find = self.fluid.find_mutual if self.mutual else self.fluid.find_forward
        find(state.position, sorter.sorted_cell, dims, sorter.cell_start, radius)
        b = self.boundary
        if b is not None and b.contributes:
            self.wall.find(state.position, sorter.sorted_cell, dims, b.position, b.cell_start, radius,
                           b.near)
        if self._reference is None or self._reference.shape != state.position.shape:
            self._reference = np.empty_like(state.position)
        self._reference[:] = state.position
        self._state = state
        self.builds += 1
        return self


def neighbour_pairs(position, cell, cell_start, dims, radius, width=40):
    """All ordered pairs (i, j), j != i, |x_i - x_j| < radius (positions sorted by cell), as a (P, 2)
    array: the neighbour list (rows starting `width` wide) flattened, for tests and tools."""
    found = NeighbourList(width).find_mutual(position, cell, dims, cell_start, radius)
    filled = np.arange(found.width)[None, :] < found.count[:, None]
    rows = np.nonzero(filled)[0]
    return np.stack([rows, found.index[filled].astype(np.int64)], axis=1)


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
