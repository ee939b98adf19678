"""core/geometry.py: point-triangle distance, winding number, signed distance grids, interior masks.

References: trimesh's own closest-point code (`trimesh.triangles.closest_point`, Ericson's algorithm
in numpy) and `trimesh.proximity.signed_distance` (sign convention: POSITIVE inside). rtree is not
installed here, so for the latter the r-tree candidate search is replaced by "every face" and its
ray-casting fallback by a brute-force numpy ray parity (Möller-Trumbore), both exact.
"""

import numpy as np
import pytest
import trimesh
import trimesh.proximity

from sph_ros.core import geometry
from sph_ros.scene.containers import box_tank, drinking_glass


@pytest.fixture(scope="module")
def glass():
    return drinking_glass(0.035, 0.11, 0.004, 0.01, 48)


@pytest.fixture(scope="module")
def box():
    mesh = trimesh.creation.box(extents=[0.3, 0.2, 0.1])
    mesh.apply_translation([0.01, -0.02, 0.05])
    return mesh


def _arrays(mesh):
    return (np.ascontiguousarray(mesh.vertices, dtype=np.float64),
            np.ascontiguousarray(mesh.faces, dtype=np.int64))


def _random_points(mesh, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    pad = 0.2 * (hi - lo)
    far = rng.uniform(lo - pad, hi + pad, (n // 2, 3))
    # and points close to the surface, where signs and edge/vertex regions matter
    near = mesh.sample(n - n // 2, seed=seed) + rng.normal(0.0, 0.002, (n - n // 2, 3))
    return np.vstack([far, near])


def _trimesh_distance(mesh, points):
    """Exact unsigned distance from trimesh's vectorised Ericson closest point, over every face."""
    triangles = np.asarray(mesh.triangles)
    out = np.empty(len(points))
    for n, p in enumerate(points):
        closest = trimesh.triangles.closest_point(triangles, np.repeat(p[None], len(triangles), 0))
        out[n] = np.sqrt(((closest - p) ** 2).sum(axis=1).min())
    return out


class _ParityRays:
    """`mesh.ray` stand-in: contains_points by brute-force ray parity (Möller-Trumbore, numpy)."""

    def __init__(self, mesh):
        self.triangles = np.asarray(mesh.triangles)

    def contains_points(self, points):
        direction = np.array([0.5377, 0.8312, 0.1423])
        direction /= np.linalg.norm(direction)
        a, b, c = self.triangles[:, 0], self.triangles[:, 1], self.triangles[:, 2]
        e1, e2 = b - a, c - a
        h = np.cross(direction, e2)
        det = (e1 * h).sum(axis=1)
        out = np.zeros(len(points), dtype=bool)
        for n, p in enumerate(points):
            s = p - a
            u = (s * h).sum(axis=1) / det
            q = np.cross(s, e1)
            v = (q @ direction) / det
            t = (e2 * q).sum(axis=1) / det
            hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
            out[n] = hit.sum() % 2 == 1
        return out


def _trimesh_signed(mesh, points, monkeypatch):
    monkeypatch.setattr(trimesh.proximity, "nearby_faces",
                        lambda m, pts: [np.arange(len(m.faces))] * len(pts))
    mesh = mesh.copy()
    mesh.ray = _ParityRays(mesh)
    return trimesh.proximity.signed_distance(mesh, points)


@pytest.mark.parametrize("name", ["box", "glass"])
def test_signed_distance_matches_trimesh(name, request, monkeypatch):
    """The signed distance of points near and far equals trimesh's in magnitude and sign (NEGATIVE
    inside here)."""
    mesh = request.getfixturevalue(name)
    vertices, faces = _arrays(mesh)
    points = _random_points(mesh, 400, seed=1)
    mine = geometry.mesh_signed_distance(vertices, faces, points)
    # magnitude: exact, against trimesh's closest-point code over every face
    exact = _trimesh_distance(mesh, points)
    np.testing.assert_allclose(np.abs(mine), exact, rtol=1e-9, atol=0.0)
    # sign and value against trimesh.proximity.signed_distance (POSITIVE inside there); trimesh
    # picks between two near-equal candidate faces with a tolerance of 1e-8 on the SQUARED distance
    reference = _trimesh_signed(mesh, points, monkeypatch)
    clear = np.abs(reference) > 1e-7
    assert clear.sum() > 350
    assert np.all(np.sign(mine[clear]) == -np.sign(reference[clear]))
    assert np.all(np.abs(mine ** 2 - reference ** 2) <= 2e-8)
    assert (mine < 0).sum() > 20 and (mine > 0).sum() > 20  # both sides were tested


def test_winding_number_classifies_glass(glass):
    """The winding number is 1 in the glass's solid and 0 elsewhere, and flips sign with the faces'
    orientation."""
    vertices, faces = _arrays(glass)
    rng = np.random.default_rng(2)
    points = rng.uniform([-0.05, -0.05, -0.03], [0.05, 0.05, 0.13], (3000, 3))
    r = np.hypot(points[:, 0], points[:, 1])
    z = points[:, 2]
    # the solid: r < 0.039 and -0.01 < z < 0.11, less the cavity r < 0.035, z > 0 (48-gon corners on
    # these radii: the polygon lies within 1e-4 m of the circles; keep 1e-3 m away from every surface)
    in_solid = (r < 0.039) & (z > -0.01) & (z < 0.11) & ~((r < 0.035) & (z > 0.0))
    margin = np.minimum.reduce([np.abs(r - 0.039), np.abs(r - 0.035), np.abs(z + 0.01),
                                np.abs(z), np.abs(z - 0.11)])
    sure = margin > 1e-3
    w = geometry.winding_number(vertices, faces, points[sure])
    assert np.all(np.abs(w - in_solid[sure]) < 1e-9)
    # reversed faces: winding -1 inside
    w_rev = geometry.winding_number(vertices, faces[:, ::-1].copy(), points[sure][:50])
    np.testing.assert_allclose(w_rev, -w[:50], atol=1e-9)


def _grid_for(mesh, cell, headroom=0.0):
    lo, hi = mesh.bounds
    return geometry.container_grid(lo, hi, cell, 2, headroom)


@pytest.mark.parametrize("name", ["box", "glass"])
def test_grid_signed_distance_is_exact_in_band(name, request):
    """The grid's signed distance is exact within the band and the band's value beyond, with either
    sign method."""
    mesh = request.getfixturevalue(name)
    vertices, faces = _arrays(mesh)
    cell = 0.004
    band = 3 * cell
    origin, dims = _grid_for(mesh, cell)
    grid = geometry.mesh_signed_distance_grid(vertices, faces, origin, cell, dims, band=band)
    assert grid.shape == dims and grid.dtype == np.float64
    index = np.argwhere(np.ones(dims, dtype=bool))
    nodes = origin + index * cell
    exact = geometry.mesh_signed_distance(vertices, faces, nodes).reshape(dims)
    within = np.abs(exact) < band
    assert within.sum() > 1000
    np.testing.assert_allclose(grid[within], exact[within], rtol=0, atol=1e-12)
    assert np.all(np.abs(grid[~within]) == band)
    assert np.all(np.sign(grid[~within]) == np.sign(exact[~within]))
    # the two sign methods agree wherever the sign means anything
    winding = geometry.mesh_signed_distance_grid(vertices, faces, origin, cell, dims, band=band,
                                                 sign="winding")
    clear = np.abs(exact) > 1e-9
    assert np.array_equal(np.sign(winding[clear]), np.sign(grid[clear]))


def test_parity_grid_on_mesh_aligned_with_nodes():
    """Ray parity classifies every node of a box tank whose faces, edges and vertices lie on the
    grid's planes and rows."""
    mesh = box_tank([0.4, 0.2, 0.3], 0.01)
    vertices, faces = _arrays(mesh)
    cell = 0.005
    origin, dims = _grid_for(mesh, cell)
    inside = geometry.mesh_inside_grid(vertices, faces, origin, cell, dims)
    nodes = origin + np.argwhere(np.ones(dims, dtype=bool)) * cell
    exact = geometry.mesh_signed_distance(vertices, faces, nodes).reshape(dims)
    clear = np.abs(exact) > 1e-9
    assert np.array_equal(inside[clear] == 1, exact[clear] < 0)
    assert inside.sum() > 1000


def test_fine_signed_distance_grid_matches_the_exact_distance_in_its_band(glass):
    """The glass's signed distance grid at 2 mm cells (over 150k nodes): nodes
    within the band hold the exact signed distance, the others the band clamped with its sign."""
    vertices, faces = _arrays(glass)
    cell, band = 0.002, 0.01
    origin, dims = _grid_for(glass, cell, headroom=0.06)
    grid = geometry.mesh_signed_distance_grid(vertices, faces, origin, cell, dims, band=band)
    assert np.prod(dims) > 150_000
    rng = np.random.default_rng(7)
    picked = rng.integers(0, np.array(dims), size=(400, 3))
    exact = geometry.mesh_signed_distance(vertices, faces, origin + picked * cell)
    values = grid[tuple(picked.T)]
    near = np.abs(exact) < band - 1e-9
    assert near.sum() > 20 and (~near).sum() > 20
    np.testing.assert_allclose(values[near], exact[near], atol=1e-9)
    assert np.all(np.sign(values[~near]) == np.sign(exact[~near]))
    assert np.all(np.abs(values[~near]) >= band - 1e-9)


def test_flood_fill_six_connected():
    """The flood fill passes through faces of nodes only: a wall stops it, a hole lets it through."""
    passable = np.ones((5, 5, 5), np.uint8)
    passable[2, :, :] = 0  # a wall across x
    seeds = np.zeros_like(passable)
    seeds[0, 0, 0] = 1
    reached = geometry.flood_fill(passable, seeds)
    assert reached[:2].all() and not reached[2:].any()
    passable[2, 4, 4] = 1  # one hole in the wall
    reached = geometry.flood_fill(passable, seeds)
    assert reached[3:].all()
    passable[2, 4, 4] = 0
    passable[2, 3, 4] = 0
    # a diagonal gap is no 6-connected path
    passable[2] = 0
    assert not geometry.flood_fill(passable, seeds)[3:].any()


def test_glass_distance_field_interior(glass):
    """The glass's field marks its cavity and the column above the opening as inside, its material
    and surroundings not."""
    vertices, faces = _arrays(glass)
    field = geometry.container_distance_field(vertices, faces, 0.002, "outside", headroom=0.06)
    assert field.phi.flags.f_contiguous and field.phi.dtype == np.float64  # x fastest
    assert field.inside.dtype == np.uint8 and field.inside.shape == field.phi.shape
    assert field.inside.flags.f_contiguous
    assert field.dims == field.phi.shape
    np.testing.assert_allclose(field.upper, field.origin + (np.array(field.dims) - 1) * 0.002)
    assert np.all(field.upper >= glass.bounds[1] + [0.004, 0.004, 0.064] - 1e-12)

    def node(x, y, z):
        return tuple(np.round((np.array([x, y, z]) - field.origin) / field.cell_size).astype(int))

    assert field.inside[node(0.0, 0.0, 0.05)] == 1        # cavity
    assert field.inside[node(0.03, 0.0, 0.002)] == 1      # cavity, near the floor and the wall
    assert field.phi[node(0.037, 0.0, 0.05)] < 0          # wall material
    assert field.inside[node(0.037, 0.0, 0.05)] == 0
    assert field.phi[node(0.0, 0.0, -0.006)] < 0          # base
    assert field.phi[node(0.042, 0.0, 0.05)] > 0          # beside the glass: fluid side ...
    assert field.inside[node(0.042, 0.0, 0.05)] == 0      # ... but outside the container
    assert field.inside[node(0.0, 0.0, 0.14)] == 1        # above the opening
    assert field.inside[node(0.042, 0.0, 0.14)] == 0      # above, beside the glass
    assert field.inside[node(0.0, 0.0, -0.013)] == 0      # below the base
    # inside nodes are fluid side, and fill the cavity's volume
    assert np.all(field.phi[field.inside == 1] > 0)
    cavity = (field.inside[:, :, :] == 1) & (field.origin[2] + np.arange(field.dims[2]) * 0.002 < 0.11)
    volume = cavity.sum() * 0.002 ** 3
    assert abs(volume - np.pi * 0.035 ** 2 * 0.11) / (np.pi * 0.035 ** 2 * 0.11) < 0.05


def test_closed_mesh_fluid_inside(box):
    """For fluid inside a closed mesh, inside is exactly phi > 0, clamped to the band in the middle."""
    vertices, faces = _arrays(box)
    field = geometry.container_distance_field(vertices, faces, 0.005, "inside")
    assert np.array_equal(field.inside == 1, field.phi > 0)
    centre = tuple(np.round((box.centroid - field.origin) / 0.005).astype(int))
    assert field.phi[centre] == field.band == 3 * 0.005 and field.inside[centre] == 1  # clamped
    assert field.phi[0, 0, 0] < 0  # outside the mesh is wall
