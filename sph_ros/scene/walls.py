"""Boundary particles of the container (scene key `boundary`), sampled from the fluid's own lattice
(anchor + spacing * (index + 1/2)) continued over the whole distance field.

`particles` (the default of wcsph and dfsph): the lattice continued into the walls. A lattice point
is a wall particle when it cannot hold fluid (it lies in wall material or closer than spacing/2 to a
wall, or off the cavity) but lies within the kernel support h of a point that can. On a wall in line
with the lattice this is the fluid lattice mirrored through the wall, edges and corners included, so
a fluid particle at rest beside it has exactly the density of one in the bulk; each wall particle
stands for one particle volume. A wall thinner than h gets layers up to half a spacing beyond its
outer face only (points further out, in the open air, are never wall particles: they would grow
walls above the rim); with h = 2 spacings the missing layer adds nothing to a fluid at rest.

`akinci` (Akinci et al. 2012): one layer along the wall surface: every lattice point in the container
within one spacing of a wall is dropped perpendicularly onto each wall face within that distance
(exact mesh geometry, `core.geometry.surface_feet`) and on, half a spacing behind the face (where the
first layer of `particles` lies), with the volumes 1 / sum W of Akinci's eq. 4 (computed by the
solver, `core.boundary.AkinciBoundary`). One layer stands in for the wall's share of the kernel, so
the fluid layer beside the wall is over-dense at rest (`particles`: exact); figures in
docs/scene_design.md, "boundary: akinci".
"""
import numpy as np

from ..core.geometry import surface_feet
from .fill import _block_chunks, holds_fluid, sample_inside, sample_phi, wall_clearance

# feet closer than this fraction of the spacing are one particle (akinci)
MERGE_FRACTION = 0.01
# akinci: the layer lies this fraction of the spacing behind the wall face (a lattice point's own
# distance from it), so that the first fluid layer sits one spacing from it; on the face itself the
# fluid beside it is far over-dense (docs/scene_design.md, "boundary: akinci")
AKINCI_DEPTH = 0.5


def sample_walls(field, container, lattice, support, method="particles"):
    """(M, 3) boundary particle positions (m) for the `DistanceField` `field` of the container
    `container` = (vertices, faces, fluid_side), on the pitch and anchor of the fluid `lattice`;
    `support` = the kernel support h (m); `method` 'particles' or 'akinci' (see the module)."""
    if method == "akinci":
        return _surface_layer(field, container, lattice)
    return _lattice_walls(field, container, lattice, support)


def _lattice_points(field, lattice):
    lo, hi = lattice.block(field.origin, field.upper)
    shape = tuple(int(n) for n in hi - lo)
    index = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)
    return lattice.points(index + lo), shape


def _lattice_walls(field, container, lattice, support):
    spacing = lattice.spacing
    points, shape = _lattice_points(field, lattice)
    if len(points) == 0:
        return np.empty((0, 3))
    phi = sample_phi(field, points)
    # the fill's own test (exact distances where the trilinear field is unsure): with the trilinear
    # test alone, a lattice point the fill had given fluid could also become a wall particle where
    # the field underestimates the distance (concave edges), over-dense there (docs/scene_design.md,
    # "Wall particles: the fill's own test")
    fluid = holds_fluid(field, container, points, spacing)
    # off the field's grid (phi = -inf) is no wall particle: the field's faces bound only the headroom
    wall = ~fluid & (phi < wall_clearance(spacing)) & np.isfinite(phi)
    fluid = fluid.reshape(shape)
    # dilate the fluid-capable points by the kernel support (lattice offsets closer than h)
    reach = int(np.floor(support / spacing))
    near = np.zeros(shape, dtype=bool)
    for di in range(-reach, reach + 1):
        for dj in range(-reach, reach + 1):
            for dk in range(-reach, reach + 1):
                if spacing * spacing * (di * di + dj * dj + dk * dk) >= support * support:
                    continue
                near[_shifted(shape, di, dj, dk)] |= fluid[_shifted(shape, -di, -dj, -dk)]
    keep = wall & near.reshape(-1)
    return np.ascontiguousarray(points[keep], dtype=np.float64)


def _shifted(shape, di, dj, dk):
    """Slices of an array of `shape` shifted by (di, dj, dk): target[s(d)] = source[s(-d)]."""
    return tuple(slice(max(d, 0), n + min(d, 0)) for d, n in zip((di, dj, dk), shape))


def _surface_layer(field, container, lattice):
    vertices, faces, _ = container
    spacing = lattice.spacing
    lo, hi = lattice.block(field.origin, field.upper)
    slack = np.sqrt(3.0) * field.cell_size  # trilinear phi is this close to the exact distance
    feet = []
    for index in _block_chunks(lo, hi):
        points = lattice.points(index)
        phi = sample_phi(field, points)
        near = (phi > -slack) & (phi < spacing + slack)
        if not near.any():
            continue
        points = points[near]
        points = points[sample_inside(field, points)]
        if len(points) == 0:
            continue
        found = surface_feet(vertices, faces, points, spacing * (1.0 - 1e-9), 1e-6 * spacing,
                             AKINCI_DEPTH * spacing)
        if len(found):
            feet.append(found)
    if not feet:
        return np.empty((0, 3))
    feet = np.concatenate(feet)
    key = np.round(feet / (MERGE_FRACTION * spacing)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    feet = feet[np.sort(first)]
    return np.ascontiguousarray(feet, dtype=np.float64)
