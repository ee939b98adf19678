"""Internal forces conserve momentum: with no gravity and no walls their sum is zero to round-off."""
import numpy as np
import pytest

from sph_ros.core.grid import CellSorter, NeighbourGrid, NeighbourList
from sph_ros.core.solvers.muller2003 import density_and_pressure, internal_accelerations


@pytest.mark.parametrize("monaghan", [False, True])
def test_pressure_and_viscosity_forces_sum_to_zero(monaghan):
    rng = np.random.default_rng(3)
    n, spacing = 3000, 0.01
    h, mass, rest_density = 2 * spacing, 1000 * spacing**3, 1000.0
    lattice = np.stack(np.meshgrid(*[np.arange(15) * spacing] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    points = lattice + rng.normal(0, 0.2 * spacing, size=lattice.shape)
    grid = NeighbourGrid.covering(points.min(0), points.max(0), 1.2 * h)
    sorter = CellSorter(grid, n)
    position = np.ascontiguousarray(points.T)
    sorter.sort(position)
    position = np.ascontiguousarray(position[:, sorter.order])
    velocity = np.ascontiguousarray(rng.normal(0, 0.5, size=(3, n)))
    density, pressure, acceleration = np.zeros(n), np.zeros(n), np.zeros((3, n))
    # lists reaching beyond h (a Verlet skin), which the passes must cut at h
    found = NeighbourList().find_mutual(position, sorter.sorted_cell, grid.dims, sorter.cell_start,
                                        1.2 * h)
    density_and_pressure(position, found.index, found.count, mass, h, rest_density, 50.0, False,
                         density, pressure)
    assert pressure.min() < 0 < pressure.max()  # both signs occur, so nothing cancels trivially
    internal_accelerations(position, velocity, density, pressure, found.index, found.count, mass, h,
                           0.002, rest_density, True, True, monaghan, acceleration)
    force = mass * acceleration
    total = force.sum(axis=1)
    scale = np.abs(force).sum(axis=1)
    assert np.all(scale > 0)
    assert np.all(np.abs(total) < 1e-12 * scale)
