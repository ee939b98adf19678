"""The seed's model (muller2003): its pair passes over the forward list conserve momentum and
equal the sums over all pairs."""
import numpy as np
import pytest

from conftest import jittered_cloud
from sph_ros.core.grid import NeighbourList
from sph_ros.core.passes import FluidConstants
from sph_ros.core.solvers.muller2003 import (ForceTerms, ForwardLists, GasEquationOfState,
                                             density_and_pressure, internal_accelerations,
                                             pair_scratch)


@pytest.mark.parametrize("monaghan", [False, True])
def test_pressure_and_viscosity_forces_sum_to_zero(monaghan):
    """The seed model's pressure and viscous forces, without walls, sum to zero to round-off."""
    n, spacing = 3000, 0.01
    position, velocity, sorter, grid, h = jittered_cloud(n=n, spacing=spacing, cell_factor=1.2)
    mass, rest_density = 1000 * spacing**3, 1000.0
    density, pressure, acceleration = np.zeros(n), np.zeros(n), np.zeros((3, n))
    # lists reaching beyond h (a Verlet skin), which the passes must cut at h
    found = NeighbourList().find_forward(position, sorter.sorted_cell, grid.dims, sorter.cell_start,
                                         1.2 * h)
    lists = ForwardLists(found.index, found.count, found.chunks)
    fluid = FluidConstants(mass, rest_density, h)
    density_and_pressure(position, lists, fluid, GasEquationOfState(50.0, False), density, pressure)
    assert pressure.min() < 0 < pressure.max()  # both signs occur, so nothing cancels trivially
    internal_accelerations(position, velocity, density, pressure, lists, fluid,
                           ForceTerms(0.002, True, monaghan), acceleration, pair_scratch(found))
    force = mass * acceleration
    total = force.sum(axis=1)
    scale = np.abs(force).sum(axis=1)
    assert np.all(scale > 0)
    assert np.all(np.abs(total) < 1e-12 * scale)


@pytest.mark.parametrize("monaghan", [False, True])
def test_pair_passes_over_the_forward_list_equal_the_sums_over_all_pairs(monaghan):
    """The seed model's chunked passes over the forward list (grid.pair_chunks) give the densities
    and accelerations of Müller 2003 eqs. (3), (10) or Monaghan's form, and (14) summed directly."""
    spacing = 0.01
    position, velocity, sorter, grid, h = jittered_cloud(side=16, spacing=spacing, jitter=0.15, seed=11)
    n = position.shape[1]
    mass, rest_density, gas_constant, viscosity = 1000 * spacing**3, 1000.0, 50.0, 0.002
    found = NeighbourList().find_forward(position, sorter.sorted_cell, grid.dims, sorter.cell_start, h)
    assert found.chunks >= 4  # several chunks, so that pairs cross from one chunk into the next
    density, pressure, acceleration = np.zeros(n), np.zeros(n), np.zeros((3, n))
    lists = ForwardLists(found.index, found.count, found.chunks)
    fluid = FluidConstants(mass, rest_density, h)
    density_and_pressure(position, lists, fluid, GasEquationOfState(gas_constant, False), density,
                         pressure)
    internal_accelerations(position, velocity, density, pressure, lists, fluid,
                           ForceTerms(viscosity, True, monaghan), acceleration,
                           pair_scratch(found))

    x = position.T
    difference = x[:, None, :] - x[None, :, :]
    r = np.sqrt(np.einsum("ijk,ijk->ij", difference, difference))
    close = r < h
    poly6 = 315.0 / (64.0 * np.pi * h**9) * np.where(close, h * h - r * r, 0.0) ** 3
    expected_density = mass * poly6.sum(axis=1)
    np.testing.assert_allclose(density, expected_density, rtol=1e-12)
    expected_pressure = gas_constant * (expected_density - rest_density)
    rho_i, rho_j = expected_density[:, None], expected_density[None, :]
    p_i, p_j = expected_pressure[:, None], expected_pressure[None, :]
    pair = p_i / rho_i**2 + p_j / rho_j**2 if monaghan else (p_i + p_j) / (2 * rho_i * rho_j)
    off = close & (r > 0)
    spiky_over_r = np.where(off, -45.0 / (np.pi * h**6) * (h - r) ** 2 / np.where(off, r, 1.0), 0.0)
    laplacian = np.where(close, 45.0 / (np.pi * h**6) * (h - r), 0.0)
    pressure_part = -mass * np.einsum("ij,ijk->ik", pair * spiky_over_r, difference)
    v = velocity.T
    viscous_weight = rest_density * viscosity * mass * laplacian / (rho_i * rho_j)
    viscous_part = np.einsum("ij,ijk->ik", viscous_weight, v[None, :, :] - v[:, None, :])
    expected = (pressure_part + viscous_part).T
    scale = np.abs(expected).max()
    assert np.abs(acceleration - expected).max() < 1e-10 * scale
