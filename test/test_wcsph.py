"""The wcsph solver: momentum-conserving pair forces, the one-denominator viscous pair, and
delta-SPH holding a resting tank."""
import math

import numpy as np
import pytest

from conftest import jittered_cloud
from pass_arguments import NO_WALLS, fluid_lists, viscous_pair_by_terms
from sph_ros.core import kernels, passes
from sph_ros.core.grid import CellSorter, NeighbourGrid, NeighbourList
from sph_ros.simulation import Simulation


@pytest.mark.parametrize("kind", [kernels.CUBIC_SPLINE, kernels.WENDLAND_C2])
def test_wcsph_forces_conserve_momentum(kind):
    """Pressure (Monaghan's symmetric form), laminar and artificial viscosity: with no walls the
    internal forces sum to zero to round-off."""
    position, velocity, sorter, grid, h = jittered_cloud(n=3000)
    n = position.shape[1]
    mass, rho0 = 1000 * 0.01**3, 1000.0
    density, pressure, acceleration = np.zeros(n), np.zeros(n), np.zeros((3, n))
    # lists reaching beyond h (a Verlet skin), which the passes must cut at h
    grid = NeighbourGrid.covering(position.min(1), position.max(1), 1.2 * h)
    sorter = CellSorter(grid, n)
    sorter.sort(position)
    position = np.ascontiguousarray(position[:, sorter.order])
    velocity = np.ascontiguousarray(velocity[:, sorter.order])
    found = NeighbourList().find_mutual(position, sorter.sorted_cell, grid.dims, sorter.cell_start,
                                        1.2 * h)
    lists, fluid = fluid_lists(found), passes.FluidConstants(mass, rho0, h)
    passes.density_summation(kind, position, lists, NO_WALLS, fluid, density)
    reduced = np.zeros(n)
    passes.tait_pressure(density, rho0, 1000.0 * 20.0**2 / 7.0, pressure, reduced)
    assert pressure.max() > 0 and np.count_nonzero(pressure) < n  # clamped somewhere, not everywhere
    assert np.allclose(reduced, pressure / density**2, rtol=1e-12, atol=0.0)
    viscous = passes.ViscousCoefficients(mass, 0.5 * h, 1e-3, 0.1, 20.0)
    passes.wcsph_accelerations(kind, position, velocity, density, reduced, lists, NO_WALLS, fluid,
                               viscous, 0.98, acceleration)
    force = mass * acceleration
    assert np.all(np.abs(force.sum(axis=1)) < 1e-12 * np.abs(force).sum(axis=1))


@pytest.mark.parametrize("nu, alpha", [(1e-6, 0.0), (0.0, 0.1), (1e-3, 0.05), (0.0, 0.0)])
def test_viscous_pair_over_one_denominator_equals_the_terms(nu, alpha):
    """`passes.viscous_pair` brings the laminar and the artificial viscosity over one denominator:
    approaching and receding pairs, near and far, equal the papers' terms to rounding."""
    generator = np.random.default_rng(4)
    mass, c0, hs = 1e-3, 20.0, 0.01
    for _ in range(200):
        dv = generator.normal(0.0, 0.5, 3)
        r = generator.normal(0.0, 0.01, 3)
        rho_i, rho_j = generator.uniform(950.0, 1050.0, 2)
        expected = viscous_pair_by_terms(dv, r, rho_i, rho_j, mass, nu, alpha, c0, hs)
        got = passes.viscous_pair(float(dv @ r), float(r @ r), rho_i, rho_j, mass, nu, alpha, c0, hs)
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-300)


def test_wcsph_with_density_diffusion_holds_a_resting_tank():
    """delta-SPH (continuity density with Molteni & Colagrossi's diffusion, delta = 0.1) holds a
    5-layer tank at rest while gravity is ramped in and, unlike summation density, keeps the average
    density error below 0.6%."""
    errors = {}
    for delta in (0.0, 0.1):
        sim = Simulation.from_scene("hydrostatic", {"particle_spacing": 0.02, "density_diffusion": delta})
        while sim.time < 0.4:
            sim.gravity = (0.0, 0.0, -9.81 * min(sim.time / 0.1, 1.0))
            sim.step()
        d = sim.diagnostics
        assert d["nonfinite_count"] == 0 and d["outside_count"] == 0
        assert 0.0 < d["compression_avg"] < 0.01
        assert np.abs(sim.raw_state.velocity).max() < 0.2 * math.sqrt(9.81 * 0.1)
        errors[delta] = d["density_error_avg"]
    assert errors[0.1] < 0.006 < 0.01 < errors[0.0]

