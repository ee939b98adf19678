"""Mesh geometry for containers: point-triangle distance, inside tests, signed distance grids.

Everything here works on plain arrays: `vertices` (V, 3) float64 in metres and `faces` (F, 3) int64
indices of a closed (watertight) triangle mesh. Grids follow one convention, shared with the solver:
node (i, j, k) sits at origin + (i, j, k) * cell_size.

- `closest_point_on_triangle`: Ericson, Real-Time Collision Detection (2005), section 5.1.5.
- `winding_number`: the generalised winding number (sum of signed solid angles / 4 pi, the solid angle
  of a triangle by Van Oosterom & Strackee 1983); about 1 inside a closed mesh, 0 outside.
- `mesh_inside_grid`: inside/outside of every node of a grid at once, by ray parity along the grid's
  x rows (one ray per row, a jitter of about 1e-6 cell off the row and a tie rule that counts a ray
  through a shared edge exactly once). Each row meets only the faces spanning its height, where the
  winding number costs nodes x faces solid angles (figures: docs/core_design.md, section
  "geometry.mesh_inside_grid").
- `mesh_signed_distance_grid`: exact distance in a narrow band around the surface (each triangle
  updates the nodes of its bounding box grown by the band), |d| clamped to the band elsewhere, sign
  from `mesh_inside_grid`; NEGATIVE inside the mesh.
- `flood_fill` and `container_distance_field`: the container's `DistanceField` (phi positive on the
  fluid side, negative in wall material, plus the mask of the container's interior).
"""
import math
from collections import namedtuple

import numba as nb
import numpy as np

# The x-row rays of `mesh_inside_grid` run this far (in cells) off the nodes' (y, z), so that a
# mesh whose vertices sit on grid lines (a box tank) is never hit exactly at a vertex or an edge.
_RAY_JITTER_Y = 1.3107e-6
_RAY_JITTER_Z = 0.7919e-6


# A triangle as three vertices, each an (x, y, z) tuple in metres: the unit the distance functions
# take, so that a call names a point and a triangle instead of twelve coordinates.
Triangle = namedtuple("Triangle", ("a", "b", "c"))


@nb.njit(inline="always", cache=True)
def mesh_triangle(vertices, faces, f):
    """Face f of the mesh (`vertices` (V, 3), `faces` (F, 3)) as a `Triangle`."""
    a = faces[f, 0]
    b = faces[f, 1]
    c = faces[f, 2]
    return Triangle((vertices[a, 0], vertices[a, 1], vertices[a, 2]),
                    (vertices[b, 0], vertices[b, 1], vertices[b, 2]),
                    (vertices[c, 0], vertices[c, 1], vertices[c, 2]))


@nb.njit(inline="always", cache=True)
def closest_point_on_triangle(point, triangle):
    """The point (x, y, z) of `triangle` closest to `point` (x, y, z), metres (Ericson 2005, 5.1.5:
    the Voronoi regions of the triangle's vertices, edges and face)."""
    px, py, pz = point
    ax, ay, az = triangle.a
    bx, by, bz = triangle.b
    cx, cy, cz = triangle.c
    abx = bx - ax
    aby = by - ay
    abz = bz - az
    acx = cx - ax
    acy = cy - ay
    acz = cz - az
    apx = px - ax
    apy = py - ay
    apz = pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az  # vertex region a
    bpx = px - bx
    bpy = py - by
    bpz = pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz  # vertex region b
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)  # edge region ab
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx = px - cx
    cpy = py - cy
    cpz = pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz  # vertex region c
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)  # edge region ac
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))  # edge region bc
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    total = va + vb + vc
    if total == 0.0:  # degenerate (zero-area) triangle that escaped the region tests: its vertex a
        return ax, ay, az
    v = vb / total  # face region
    w = vc / total
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@nb.njit(inline="always", cache=True)
def point_triangle_distance_squared(point, triangle):
    """Squared exact distance from `point` (x, y, z) to `triangle` (m^2)."""
    qx, qy, qz = closest_point_on_triangle(point, triangle)
    dx = point[0] - qx
    dy = point[1] - qy
    dz = point[2] - qz
    return dx * dx + dy * dy + dz * dz


@nb.njit(parallel=True, cache=True, nogil=True)
def mesh_unsigned_distance(vertices, faces, points):
    """Exact distance from each point (N, 3) to the mesh, brute force over all faces: O(N F)."""
    n = points.shape[0]
    out = np.empty(n)
    for p in nb.prange(n):
        px = points[p, 0]
        py = points[p, 1]
        pz = points[p, 2]
        best = np.inf
        for f in range(faces.shape[0]):
            d2 = point_triangle_distance_squared((px, py, pz), mesh_triangle(vertices, faces, f))
            if d2 < best:
                best = d2
        out[p] = math.sqrt(best)
    return out


@nb.njit(parallel=True, cache=True, nogil=True)
def winding_number(vertices, faces, points):
    """Generalised winding number of each point (N, 3): sum over faces of the signed solid angle / 4 pi.

    Solid angle of triangle (a, b, c) seen from p, with a, b, c relative to p (Van Oosterom & Strackee):
    tan(Omega / 2) = a.(b x c) / (|a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|).
    About 1 inside a closed, outward-oriented mesh and 0 outside (0.5 on the surface)."""
    n = points.shape[0]
    out = np.empty(n)
    for p in nb.prange(n):
        px = points[p, 0]
        py = points[p, 1]
        pz = points[p, 2]
        total = 0.0
        for f in range(faces.shape[0]):
            ia = faces[f, 0]
            ib = faces[f, 1]
            ic = faces[f, 2]
            ax = vertices[ia, 0] - px
            ay = vertices[ia, 1] - py
            az = vertices[ia, 2] - pz
            bx = vertices[ib, 0] - px
            by = vertices[ib, 1] - py
            bz = vertices[ib, 2] - pz
            cx = vertices[ic, 0] - px
            cy = vertices[ic, 1] - py
            cz = vertices[ic, 2] - pz
            la = math.sqrt(ax * ax + ay * ay + az * az)
            lb = math.sqrt(bx * bx + by * by + bz * bz)
            lc = math.sqrt(cx * cx + cy * cy + cz * cz)
            det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
            den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
                   + (ax * cx + ay * cy + az * cz) * lb + (bx * cx + by * cy + bz * cz) * la)
            total += 2.0 * math.atan2(det, den)
        out[p] = total / (4.0 * math.pi)
    return out


@nb.njit(inline="always", cache=True)
def _edge_sign(vertices, u, v, qy, qz):
    """Side of (qy, qz) against the yz projection of directed edge u -> v, as -1 or +1.

    The orientation is computed with the endpoints in index order, so the two faces sharing an edge
    get exactly opposite values; a point exactly on the edge (0) counts as +1 for the face that runs
    the edge in index order and -1 for the other, so a ray through the edge hits exactly one of them."""
    if u < v:
        a = u
        b = v
    else:
        a = v
        b = u
    e = ((vertices[b, 1] - vertices[a, 1]) * (qz - vertices[a, 2])
         - (vertices[b, 2] - vertices[a, 2]) * (qy - vertices[a, 1]))
    if u > v:
        e = -e
    if e > 0.0:
        return 1.0, e
    if e < 0.0:
        return -1.0, e
    if u < v:
        return 1.0, 0.0
    return -1.0, 0.0


@nb.njit(cache=True)
def _sorted(values, n):
    """values[:n] in increasing order (insertion sort: a row crosses a mesh a few times, and numba's
    np.sort would add much to the compile time)."""
    out = values[:n].copy()
    for a in range(1, n):
        x = out[a]
        b = a - 1
        while b >= 0 and out[b] > x:
            out[b + 1] = out[b]
            b -= 1
        out[b + 1] = x
    return out


@nb.njit(cache=True)
def _bin_faces_by_row(vertices, faces, origin_z, cell_size, nz):
    """CSR lists: for each row height k, the faces whose z-range covers z_k (+ jitter)."""
    nf = faces.shape[0]
    k_lo = np.empty(nf, np.int64)
    k_hi = np.empty(nf, np.int64)
    counts = np.zeros(nz + 1, np.int64)
    for f in range(nf):
        z0 = min(vertices[faces[f, 0], 2], vertices[faces[f, 1], 2], vertices[faces[f, 2], 2])
        z1 = max(vertices[faces[f, 0], 2], vertices[faces[f, 1], 2], vertices[faces[f, 2], 2])
        lo = max(int(math.floor((z0 - origin_z) / cell_size)) - 1, 0)
        hi = min(int(math.ceil((z1 - origin_z) / cell_size)) + 1, nz - 1)
        k_lo[f] = lo
        k_hi[f] = hi
        for k in range(lo, hi + 1):
            counts[k + 1] += 1
    for k in range(nz):
        counts[k + 1] += counts[k]
    members = np.empty(counts[nz], np.int64)
    fill = counts[:nz].copy()
    for f in range(nf):
        for k in range(k_lo[f], k_hi[f] + 1):
            members[fill[k]] = f
            fill[k] += 1
    return counts, members


@nb.njit(cache=True, nogil=True)
def _inside_grid_parity(vertices, faces, origin, cell_size, nx, ny, nz):
    start, members = _bin_faces_by_row(vertices, faces, origin[2], cell_size, nz)
    inside = np.zeros((nx, ny, nz), np.uint8)
    for row in range(ny * nz):
        j = row // nz
        k = row % nz
        qy = origin[1] + j * cell_size + _RAY_JITTER_Y * cell_size
        qz = origin[2] + k * cell_size + _RAY_JITTER_Z * cell_size
        hits = np.empty(start[k + 1] - start[k])
        nh = 0
        for m in range(start[k], start[k + 1]):
            f = members[m]
            i0 = faces[f, 0]
            i1 = faces[f, 1]
            i2 = faces[f, 2]
            if (qy < min(vertices[i0, 1], vertices[i1, 1], vertices[i2, 1])
                    or qy > max(vertices[i0, 1], vertices[i1, 1], vertices[i2, 1])
                    or qz < min(vertices[i0, 2], vertices[i1, 2], vertices[i2, 2])
                    or qz > max(vertices[i0, 2], vertices[i1, 2], vertices[i2, 2])):
                continue
            # projected area: faces parallel to the ray never count
            area = ((vertices[i1, 1] - vertices[i0, 1]) * (vertices[i2, 2] - vertices[i0, 2])
                    - (vertices[i1, 2] - vertices[i0, 2]) * (vertices[i2, 1] - vertices[i0, 1]))
            if area == 0.0:
                continue
            s0, e0 = _edge_sign(vertices, i1, i2, qy, qz)  # opposite vertex 0
            s1, e1 = _edge_sign(vertices, i2, i0, qy, qz)  # opposite vertex 1
            s2, e2 = _edge_sign(vertices, i0, i1, qy, qz)  # opposite vertex 2
            if s0 != s1 or s1 != s2:
                continue
            total = e0 + e1 + e2
            if total == 0.0:
                x = vertices[i0, 0]
            else:
                x = (e0 * vertices[i0, 0] + e1 * vertices[i1, 0] + e2 * vertices[i2, 0]) / total
            hits[nh] = x
            nh += 1
        if nh == 0:
            continue
        crossings = _sorted(hits, nh)
        c = 0
        for i in range(nx):
            x = origin[0] + i * cell_size
            while c < nh and crossings[c] < x:
                c += 1
            if c % 2 == 1:
                inside[i, j, k] = 1
    return inside


def mesh_inside_grid(vertices, faces, origin, cell_size, dims):
    """uint8 (nx, ny, nz): 1 where grid node origin + (i, j, k) * cell_size lies inside the closed mesh.

    Ray parity along each x row of the grid (a ray at the row's (y, z) shifted by about 1e-6 cell);
    robust for watertight meshes; a node within about 1e-6 cell of the surface may fall either way."""
    nx, ny, nz = (int(d) for d in dims)
    return _inside_grid_parity(np.ascontiguousarray(vertices, dtype=np.float64),
                               np.ascontiguousarray(faces, dtype=np.int64),
                               np.ascontiguousarray(origin, dtype=np.float64),
                               float(cell_size), nx, ny, nz)


@nb.njit(parallel=True, cache=True)
def _inside_grid_winding(vertices, faces, origin, cell_size, nx, ny, nz):
    points = np.empty((nx * ny * nz, 3))
    for i in nb.prange(nx):
        for j in range(ny):
            for k in range(nz):
                n = (i * ny + j) * nz + k
                points[n, 0] = origin[0] + i * cell_size
                points[n, 1] = origin[1] + j * cell_size
                points[n, 2] = origin[2] + k * cell_size
    w = winding_number(vertices, faces, points)
    inside = np.empty(nx * ny * nz, np.uint8)
    for n in nb.prange(nx * ny * nz):
        inside[n] = 1 if abs(w[n]) > 0.5 else 0
    return inside.reshape((nx, ny, nz))


@nb.njit(parallel=True, cache=True, nogil=True)
def _unsigned_distance_band(vertices, faces, origin, cell_size, nx, ny, nz, band):
    """Exact distance for nodes within `band` of the mesh, `band` for every other node."""
    nf = faces.shape[0]
    box = np.empty((nf, 6), np.int64)  # i0, i1, j0, j1, k0, k1 of the face's bounding box + band
    for f in nb.prange(nf):
        for axis, size in ((0, nx), (1, ny), (2, nz)):
            lo = min(vertices[faces[f, 0], axis], vertices[faces[f, 1], axis], vertices[faces[f, 2], axis])
            hi = max(vertices[faces[f, 0], axis], vertices[faces[f, 1], axis], vertices[faces[f, 2], axis])
            box[f, 2 * axis] = max(int(math.floor((lo - band - origin[axis]) / cell_size)), 0)
            box[f, 2 * axis + 1] = min(int(math.ceil((hi + band - origin[axis]) / cell_size)), size - 1)
    d2 = np.full((nx, ny, nz), band * band)
    for i in nb.prange(nx):  # one x slab per task: no two tasks write the same node
        x = origin[0] + i * cell_size
        for f in range(nf):
            if i < box[f, 0] or i > box[f, 1]:
                continue
            triangle = mesh_triangle(vertices, faces, f)
            for j in range(box[f, 2], box[f, 3] + 1):
                y = origin[1] + j * cell_size
                for k in range(box[f, 4], box[f, 5] + 1):
                    z = origin[2] + k * cell_size
                    d = point_triangle_distance_squared((x, y, z), triangle)
                    if d < d2[i, j, k]:
                        d2[i, j, k] = d
    return np.sqrt(d2)


def mesh_signed_distance_grid(vertices, faces, origin, cell_size, dims, band=None, sign="parity"):
    """Signed distance (m) from every grid node to a closed triangle mesh: NEGATIVE inside, positive outside.

    Node (i, j, k) sits at origin + (i, j, k) * cell_size; `dims` = (nx, ny, nz). The magnitude is exact
    where it is below `band` (m, default 3 cells) and equals `band` elsewhere. `sign` = "parity" (ray
    parity along grid rows, fast) or "winding" (generalised winding number per node, O(nodes x faces))."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    origin = np.ascontiguousarray(origin, dtype=np.float64)
    nx, ny, nz = (int(d) for d in dims)
    cell_size = float(cell_size)
    band = 3.0 * cell_size if band is None else float(band)
    distance = _unsigned_distance_band(vertices, faces, origin, cell_size, nx, ny, nz, band)
    if sign == "parity":
        inside = _inside_grid_parity(vertices, faces, origin, cell_size, nx, ny, nz)
    elif sign == "winding":
        inside = _inside_grid_winding(vertices, faces, origin, cell_size, nx, ny, nz)
    else:
        raise ValueError(f"sign must be 'parity' or 'winding', got {sign!r}")
    distance[inside == 1] *= -1.0
    return distance


def mesh_signed_distance(vertices, faces, points):
    """Exact signed distance of arbitrary points (N, 3) to a closed mesh, NEGATIVE inside (brute force)."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    points = np.ascontiguousarray(np.atleast_2d(points), dtype=np.float64)
    distance = mesh_unsigned_distance(vertices, faces, points)
    distance[np.abs(winding_number(vertices, faces, points)) > 0.5] *= -1.0
    return distance


@nb.njit(cache=True, nogil=True)
def flood_fill(passable, seeds):
    """uint8 mask of the nodes reachable from `seeds` through `passable` nodes (6-connected).

    Both arguments are uint8 (nx, ny, nz); a seed that is not passable starts nothing."""
    nx, ny, nz = passable.shape
    reached = np.zeros((nx, ny, nz), np.uint8)
    queue = np.empty(nx * ny * nz, np.int64)
    head = 0
    tail = 0
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if seeds[i, j, k] and passable[i, j, k]:
                    reached[i, j, k] = 1
                    queue[tail] = (i * ny + j) * nz + k
                    tail += 1
    while head < tail:
        n = queue[head]
        head += 1
        k = n % nz
        j = (n // nz) % ny
        i = n // (ny * nz)
        for step in range(6):
            a = i
            b = j
            c = k
            if step == 0:
                a -= 1
            elif step == 1:
                a += 1
            elif step == 2:
                b -= 1
            elif step == 3:
                b += 1
            elif step == 4:
                c -= 1
            else:
                c += 1
            if a < 0 or b < 0 or c < 0 or a >= nx or b >= ny or c >= nz:
                continue
            if reached[a, b, c] or not passable[a, b, c]:
                continue
            reached[a, b, c] = 1
            queue[tail] = (a * ny + b) * nz + c
            tail += 1
    return reached


def open_vessel_interior(phi, rim_k):
    """The interior mask of an open vessel, from phi (positive on the fluid side) and the rim row index.

    Nodes at or below row `rim_k` that are fluid-side (phi > 0) and reachable from the grid's side and
    bottom faces by a 6-connected path of such nodes are exterior; the other fluid-side nodes at or
    below the rim are the cavity. Above the rim, a fluid-side node is inside iff the node straight below
    it in row `rim_k` is cavity (the column above the vessel's opening)."""
    nx, ny, nz = phi.shape
    rim_k = int(min(max(rim_k, 0), nz - 1))
    fluid = phi > 0.0
    passable = fluid.copy()
    passable[:, :, rim_k + 1:] = False
    seeds = np.zeros(phi.shape, np.uint8)
    seeds[0, :, :] = seeds[-1, :, :] = 1
    seeds[:, 0, :] = seeds[:, -1, :] = 1
    seeds[:, :, 0] = 1
    exterior = flood_fill(passable.view(np.uint8), seeds)
    inside = (passable & (exterior == 0)).astype(np.uint8)
    if rim_k + 1 < nz:
        column = inside[:, :, rim_k:rim_k + 1].astype(bool)
        inside[:, :, rim_k + 1:] = (fluid[:, :, rim_k + 1:] & column).astype(np.uint8)
    return inside


# The distance field's arrays as compiled code reads them (`DistanceField.arrays`): phi (m), the
# inside mask, the position of node (0, 0, 0) (m) and the node spacing (m).
FieldArrays = namedtuple("FieldArrays", ("phi", "inside", "origin", "cell_size"))
# The container's opening as compiled code reads it (`DistanceField.opening`): the rim height (m),
# whether the container is open there, and the field's node spacing (m).
Opening = namedtuple("Opening", ("rim_height", "is_open", "cell_size"))


class DistanceField:
    """The container's signed distance field on a grid; plain arrays only.

    phi (nx, ny, nz) float64, m: distance to the nearest wall surface, POSITIVE on the fluid side and
    NEGATIVE in wall material; exact where |phi| < band, clamped to +-band elsewhere.
    inside (nx, ny, nz) uint8: 1 where a node counts as inside the container (fluid side and in the
    vessel's cavity or in the column above its opening).
    origin (3,) float64, m: position of node (0, 0, 0); node (i, j, k) is at origin + (i, j, k) * cell_size.
    cell_size float, m. band float, m. Nothing is modelled off the grid.
    rim_height float, m: the top of the container's walls (default: the grid's top row). The
    container is `closed` unless nodes above its rim are inside (the column over an open vessel's
    opening): liquid can leave an open one through its opening (spill), a closed one not at all.

    Both arrays are stored x fastest (Fortran order), as the neighbour grid numbers its cells, so
    that particles sorted by cell sample nearby nodes from the same cache lines in the wall rule
    (`boundary.collide`; figures: docs/speed_notes.md, "The distance field is stored x fastest")."""

    def __init__(self, phi, inside, origin, cell_size, band, rim_height=None):
        self.phi = np.asfortranarray(phi, dtype=np.float64)
        self.inside = np.asfortranarray(inside, dtype=np.uint8)
        self.origin = np.ascontiguousarray(origin, dtype=np.float64).reshape(3)
        self.cell_size = float(cell_size)
        self.band = float(band)
        if self.phi.ndim != 3 or self.inside.shape != self.phi.shape:
            raise ValueError("phi and inside must be 3D arrays of the same shape")
        top = float(self.origin[2] + (self.phi.shape[2] - 1) * self.cell_size)
        self.rim_height = top if rim_height is None else float(rim_height)
        # rows a quarter cell or more above the rim: the rim row itself may hold wall-top nodes
        first_above = int(math.ceil((self.rim_height - self.origin[2]) / self.cell_size + 0.25 - 1e-9))
        self.closed = not bool(self.inside[:, :, max(first_above, 0):].any())

    @property
    def opening(self):
        """The container's `Opening`, the bundle the compiled wall rule takes."""
        return Opening(self.rim_height, not self.closed, self.cell_size)

    @property
    def dims(self):
        """(nx, ny, nz): node counts along x, y, z."""
        return tuple(int(n) for n in self.phi.shape)

    @property
    def arrays(self):
        """The field as a `FieldArrays`, the bundle the compiled wall rule takes."""
        return FieldArrays(self.phi, self.inside, self.origin, self.cell_size)

    @property
    def upper(self):
        """Position of the last node, origin + (dims - 1) * cell_size (m)."""
        return self.origin + (np.asarray(self.dims) - 1) * self.cell_size

    def __repr__(self):
        nx, ny, nz = self.dims
        return (f"DistanceField({nx}x{ny}x{nz} nodes, cell {self.cell_size:g} m, "
                f"origin {self.origin.tolist()}, band {self.band:g} m, "
                f"{'closed' if self.closed else 'open'}, rim {self.rim_height:g} m)")


def container_grid(bounds_min, bounds_max, cell_size, margin_cells=2, headroom=0.0):
    """Origin and dims of the grid covering [bounds_min, bounds_max] grown by `margin_cells` cells on
    every side and by `headroom` (m) above."""
    lo = np.asarray(bounds_min, dtype=np.float64) - margin_cells * cell_size
    hi = np.asarray(bounds_max, dtype=np.float64) + margin_cells * cell_size
    hi[2] += headroom
    dims = tuple(int(n) for n in np.ceil((hi - lo) / cell_size - 1e-9).astype(np.int64) + 1)
    return lo, dims


def container_distance_field(vertices, faces, cell_size, fluid_side="outside", headroom=0.0,
                             margin_cells=2, band=None):
    """The `DistanceField` of a container given as a closed mesh.

    fluid_side "outside": the mesh is the vessel's material (phi = +signed distance), the interior is the
    open vessel's cavity and the column above it (`open_vessel_interior`, rim = top of the mesh bounds).
    fluid_side "inside": the mesh encloses the fluid (phi = -signed distance), interior = phi > 0."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    cell_size = float(cell_size)
    band = 3.0 * cell_size if band is None else float(band)
    origin, dims = container_grid(vertices.min(axis=0), vertices.max(axis=0), cell_size,
                                  margin_cells, headroom)
    signed = mesh_signed_distance_grid(vertices, faces, origin, cell_size, dims, band)
    if fluid_side == "outside":
        phi = signed
        # the rim row: the last row a quarter cell or more below the top of the walls, so that the
        # nodes of that row inside the wall tops are robustly negative
        rim_z = vertices[:, 2].max()
        rim_k = int(math.floor((rim_z - 0.25 * cell_size - origin[2]) / cell_size))
        inside = open_vessel_interior(phi, rim_k)
    elif fluid_side == "inside":
        phi = -signed
        inside = (phi > 0.0).astype(np.uint8)
    else:
        raise ValueError(f"fluid_side must be 'outside' or 'inside', got {fluid_side!r}")
    return DistanceField(phi, inside, origin, cell_size, band, rim_height=float(vertices[:, 2].max()))


@nb.njit(cache=True)
def _surface_feet(vertices, faces, points, max_distance, tolerance, offset, out, count_only):
    """Feet of the perpendiculars from each point to every face closer than `max_distance` (the
    closest point of the face, kept only where p - q is along the face normal within `tolerance`, so
    that a face seen past its edge adds nothing), moved `offset` (m) on beyond the face. Returns the
    number of feet; fills `out` (K, 3)."""
    k = 0
    r2max = max_distance * max_distance
    for p in range(points.shape[0]):
        px = points[p, 0]
        py = points[p, 1]
        pz = points[p, 2]
        for f in range(faces.shape[0]):
            triangle = mesh_triangle(vertices, faces, f)
            ax, ay, az = triangle.a
            bx, by, bz = triangle.b
            cx, cy, cz = triangle.c
            qx, qy, qz = closest_point_on_triangle((px, py, pz), triangle)
            dx = px - qx
            dy = py - qy
            dz = pz - qz
            d2 = dx * dx + dy * dy + dz * dz
            if d2 >= r2max:
                continue
            # face normal
            nx = (by - ay) * (cz - az) - (bz - az) * (cy - ay)
            ny = (bz - az) * (cx - ax) - (bx - ax) * (cz - az)
            nz = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
            if norm <= 0.0:
                continue
            along = (dx * nx + dy * ny + dz * nz) / norm
            across2 = d2 - along * along
            if across2 > tolerance * tolerance:
                continue
            if not count_only:
                beyond = offset / math.sqrt(d2) if d2 > 0.0 else 0.0
                out[k, 0] = qx - beyond * dx
                out[k, 1] = qy - beyond * dy
                out[k, 2] = qz - beyond * dz
            k += 1
    return k


def surface_feet(vertices, faces, points, max_distance, tolerance, offset=0.0):
    """(K, 3): the perpendicular feet on the mesh of every point (N, 3) on each face within
    `max_distance` (m) of it, each moved `offset` (m) on along the perpendicular, beyond the face;
    a point near a concave edge has a foot on each of its faces."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    points = np.ascontiguousarray(np.atleast_2d(points), dtype=np.float64)
    scratch = np.empty((0, 3))
    count = _surface_feet(vertices, faces, points, max_distance, tolerance, offset, scratch, True)
    out = np.empty((count, 3))
    _surface_feet(vertices, faces, points, max_distance, tolerance, offset, out, False)
    return out
