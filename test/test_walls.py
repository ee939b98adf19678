"""Walls: wall particles at rest and beside the fluid, Akinci's layer and volumes, and where the
seed's wall rule acts."""
import math

import numpy as np
import pytest

from sph_ros.core import kernels
from sph_ros.core.boundary import KEPT, WallResponse, akinci_volumes, collide
from sph_ros.core.geometry import FieldArrays
from sph_ros.core.grid import CellSorter, NeighbourGrid
from sph_ros.scene import build_scene
from sph_ros.simulation import Simulation


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2", "muller2003"])
def test_resting_lattice_has_rest_density_everywhere_with_wall_particles(kernel):
    """The default mass (rest_density / lattice sum) and the lattice continued into the walls give
    every particle of a box filled at rest the rest density: bulk, walls, edges and corners."""
    sim = Simulation.from_scene("hydrostatic", {"solver": "wcsph", "particle_spacing": 0.01,
                                                "kernel": kernel})
    state = sim.raw_state
    sim.solver.neighbours.update(state)
    sim.solver.density(state)
    assert np.allclose(state.density[state.position[2] < 0.08], 1000.0, rtol=1e-9)
    # the seed's wall rule alone: the layers beside the walls are light (what boundary particles fix)
    bare = Simulation.from_scene("hydrostatic", {"solver": "wcsph", "particle_spacing": 0.01,
                                                 "kernel": kernel, "boundary": "collision"})
    bare.solver.neighbours.update(bare.raw_state)
    bare.solver.density(bare.raw_state)
    corner = (np.abs(bare.raw_state.position[0]) > 0.04) & (np.abs(bare.raw_state.position[1]) > 0.04) \
        & (bare.raw_state.position[2] < 0.01)
    assert bare.raw_state.density[corner].max() < 0.7 * 1000.0


def test_wall_particles_of_the_tank():
    """A box tank's wall particles: the fluid lattice mirrored through floor and walls (the tank's
    walls are one spacing thick, so one layer: the layer is cut half a spacing beyond a wall's outer
    face), none above the walls or in the cavity."""
    scene = build_scene("tank", {"solver": "wcsph"})
    b = scene.boundary_positions
    s = 0.01
    # one layer under the 40 x 20 floor and under the walls (42 x 22)
    floor = b[b[:, 2] < 0.0]
    assert set(np.round(floor[:, 2], 6)) == {-0.005}
    assert len(floor) == 42 * 22
    assert b[:, 2].max() < 0.3  # the walls' height
    assert np.all((np.abs(b[:, 0]) > 0.2) | (np.abs(b[:, 1]) > 0.1) | (b[:, 2] < 0.0))  # none in the cavity
    assert np.abs(b[:, 0]).max() == pytest.approx(0.2 + 0.5 * s)
    # on the lattice: the fluid's own offsets
    assert np.allclose((b[:, :2] + 0.005) / s, np.round((b[:, :2] + 0.005) / s))


def test_wall_particles_never_take_a_fluid_particles_place():
    """At 6.25 mm spacing with 5 mm field cells, where the tank's trilinear distance field
    underestimates the distance at its concave bottom edges, no wall particle lands on a fluid
    particle, the floor layer covers the walls' 66 x 34 sites and the resting lattice has the rest
    density everywhere."""
    s = 0.4 / 64
    sim = Simulation.from_scene("tank", {"solver": "wcsph", "particle_spacing": s,
                                         "container.sdf_cell_size": 0.005})
    walls = sim.solver.boundary.position
    fluid = sim.raw_state.position

    def sites(points):  # both lie on the lattice: its points numbered in half spacings
        k = np.round(points / (0.5 * s)).astype(np.int64)
        return (k[0] * 100_003 + k[1]) * 100_003 + k[2]
    assert np.intersect1d(sites(walls), sites(fluid)).size == 0
    assert (walls[2] < 0.0).sum() == 66 * 34
    sim.step()  # its density pass sees the resting lattice
    assert sim.raw_state.density.max() == pytest.approx(1000.0, rel=1e-9)


@pytest.mark.parametrize("scene", ["tank", "glass", "l_tank", "splash_dam_break"])
def test_the_wall_rule_skips_only_cells_where_it_cannot_act(scene):
    """`collide` skips particles in the neighbour-grid cells `interior_cells` marks: on particles
    scattered about a running scene (some into the walls, some off the field's grid) it gives the
    same positions, velocities and escape marks, bit for bit, as with no cell marked, and it does
    skip a good share of them."""
    sim = Simulation.from_scene(scene)
    for _ in range(20):
        sim.step()
    state, boundary = sim.raw_state, sim.solver.boundary
    field, grid = boundary.distance_field, boundary.grid
    rng = np.random.default_rng(7)
    position = state.position + rng.normal(scale=0.5 * grid.cell_size, size=state.position.shape)
    position[:, :5] += 10.0  # far off the field's grid
    velocity = rng.normal(size=state.velocity.shape)
    results = []
    for interior in (boundary.interior, np.zeros_like(boundary.interior)):
        p, v, outside = position.copy(), velocity.copy(), np.zeros(state.count, dtype=np.uint8)
        collide(p, v, field.arrays, WallResponse(0.3, 0.1), grid.geometry, interior, field.opening,
                outside, np.zeros(state.count))
        results.append((p, v, outside))
    (p, v, outside), (p0, v0, outside0) = results
    np.testing.assert_array_equal(p, p0)
    np.testing.assert_array_equal(v, v0)
    np.testing.assert_array_equal(outside, outside0)
    assert np.any(p0 != position) and (outside0 != KEPT).sum() >= 5  # the rule did act on some
    cells = np.floor((position - grid.origin[:, None]) / grid.cell_size).astype(np.int64)
    on_grid = np.all((cells >= 0) & (cells < grid.dims[:, None]), axis=0)
    linear = cells[0] + grid.dims[0] * (cells[1] + grid.dims[1] * cells[2])
    skipped = on_grid & (boundary.interior[np.where(on_grid, linear, 0)] == 1)
    assert skipped.mean() > 0.3
    np.testing.assert_array_equal(p0[:, skipped], position[:, skipped])
    # and it does not sample them: with a field that calls every sampled point exterior, exactly
    # the particles in marked cells come out kept
    outside = np.zeros(state.count, dtype=np.uint8)
    collide(position.copy(), velocity.copy(),
            FieldArrays(np.ones_like(field.phi), np.zeros_like(field.inside), field.origin,
                        field.cell_size), WallResponse(0.3, 0.1), grid.geometry, boundary.interior,
            field.opening, outside, np.zeros(state.count))
    np.testing.assert_array_equal(outside != KEPT, ~skipped)


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_akinci_layer_lies_behind_the_wall_face_and_the_tank_runs(solver):
    """boundary: akinci samples one layer half a spacing behind each wall face, which makes the
    resting fluid beside a wall 6.4% over-dense with the cubic spline at h = 2 spacings, and the
    default tank runs."""
    sim = Simulation.from_scene("tank", {"solver": solver, "boundary": "akinci"})
    b = sim.solver.boundary
    assert set(np.round(b.position[2][b.position[2] < 0.0], 6)) == {-0.005}
    assert np.abs(b.position[0]).max() == pytest.approx(0.205)
    sim.step()  # its density pass sees the resting lattice
    state = sim.raw_state
    beside = (np.abs(state.position[0]) > 0.19) & (np.abs(state.position[1]) < 0.08) \
        & (state.position[2] > 0.03) & (state.position[2] < 0.07)  # 2 h off the floor and surface
    assert beside.sum() > 100
    assert np.allclose(state.density[beside] / 1000.0, 1.064, atol=0.005)
    for _ in range(40):
        sim.step()
    assert sim.diagnostics["outside_count"] == 0


def test_akinci_volume_of_a_flat_layer():
    """V_b = 1 / sum_k W_bk (Akinci et al. 2012, eq. 4) on a square layer of pitch s: the analytic
    lattice sum for the cubic spline with h = 2s is 1/s^3 (1 + 4 x 1/4 + 4 x (2 (1 - 1/sqrt 2)^3)) / pi."""
    s, h = 0.01, 0.02
    ij = np.stack(np.meshgrid(np.arange(-10, 11), np.arange(-10, 11), indexing="ij"), -1).reshape(-1, 2)
    points = np.column_stack([ij * s, np.zeros(len(ij))])
    grid = NeighbourGrid.covering(points.min(0) - h, points.max(0) + h, h)
    sorter = CellSorter(grid, len(points))
    position = np.ascontiguousarray(points.T)
    sorter.sort(position)
    position = np.ascontiguousarray(position[:, sorter.order])
    volume = np.empty(len(points))
    akinci_volumes(position, sorter.sorted_cell, sorter.cell_start, grid.dims, kernels.CUBIC_SPLINE, h, volume)
    centre = np.argmin(np.abs(position[0]) + np.abs(position[1]))
    expected = s**3 * math.pi / (1.0 + 1.0 + 4.0 * 2.0 * (1.0 - 1.0 / math.sqrt(2.0)) ** 3)
    assert volume[centre] == pytest.approx(expected, rel=1e-9)

