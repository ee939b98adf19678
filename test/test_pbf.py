"""The pbf solver (Macklin & Müller 2013): its density constraint's multipliers and position
corrections against their definitions, momentum conservation, the tensile correction, the warm
start, and the pressure it reports for a resting column."""
import numpy as np
import pytest

from sph_ros.core import kernels, position_passes
from sph_ros.core.passes import Walls, fluid_constants, neighbour_arguments
from sph_ros.core.solvers.pbf import bulk_constraint_gradient
from sph_ros.simulation import Simulation

COARSE_TANK = {"solver": "pbf", "particle_spacing": 0.02}


def _tilted_state(overrides=None):
    """(solver, state) of the coarse pbf tank 20 steps under a tilted gravity, with neighbour lists
    valid for its positions."""
    sim = Simulation.from_scene("tank", {**COARSE_TANK, **(overrides or {})})
    sim.gravity = (4.0, 1.0, -9.0)
    for _ in range(20):
        sim.step()
    solver, state = sim.solver, sim.raw_state
    solver.neighbours.update(state)
    return solver, state


def _without_walls(walls):
    return Walls(walls.position, walls.volume, walls.index, walls.count, False)


def test_multipliers_are_the_constraint_over_its_gradient_norm():
    """lambda_i = -max(C_i, 0) / (|grad_i C_i|^2 + sum_j |grad_j C_i|^2 + eps) (eqs. 9-11), summed
    by brute force over every fluid and wall particle within h, for the most compressed particles."""
    solver, state = _tilted_state()
    p = solver.parameters
    lists, walls = neighbour_arguments(solver.neighbours, solver.boundary)
    settings = solver.constraint_settings()
    density, multiplier, total = (np.zeros(state.count) for _ in range(3))
    position_passes.density_multipliers(p.kernel, state.position, lists, walls, fluid_constants(p),
                                        settings, density, multiplier, total)
    np.testing.assert_array_equal(total, multiplier)  # the sum starts from zero
    h, volume = p.support, p.particle_mass / p.rest_density
    cw, cg = kernels.kernel_coefficients(p.kernel, h)
    checked = 0
    for i in np.argsort(density)[-5:]:
        fluid = state.position - state.position[:, i:i + 1]
        r_fluid = np.sqrt((fluid ** 2).sum(axis=0))
        near = (r_fluid < h) & (r_fluid > 0)
        wall = solver.boundary.position - state.position[:, i:i + 1]
        r_wall = np.sqrt((wall ** 2).sum(axis=0))
        near_wall = r_wall < h
        rho = p.particle_mass * (kernels.kernel_value(p.kernel, 0.0, h, cw) + sum(
            kernels.kernel_value(p.kernel, r * r, h, cw) for r in r_fluid[near]))
        rho += p.rest_density * sum(solver.boundary.volume[b] * kernels.kernel_value(
            p.kernel, r_wall[b] ** 2, h, cw) for b in np.flatnonzero(near_wall))
        # grad W_ij = F(r) (x_i - x_j): x_i - x_j = -fluid
        pair = np.array([volume * kernels.kernel_gradient_over_r(p.kernel, r, h, cg) for r in
                         r_fluid[near]]) * -fluid[:, near]
        wall_pair = np.array([solver.boundary.volume[b] * kernels.kernel_gradient_over_r(
            p.kernel, r_wall[b], h, cg) for b in np.flatnonzero(near_wall)]) * -wall[:, near_wall]
        own = pair.sum(axis=1) + wall_pair.sum(axis=1)
        expected = -max(rho / p.rest_density - 1.0, 0.0) / (
            own @ own + (pair ** 2).sum() + settings.relaxation)
        assert density[i] == pytest.approx(rho, rel=1e-9)
        assert multiplier[i] == pytest.approx(expected, rel=1e-6, abs=1e-15)
        checked += multiplier[i] < 0.0
    assert checked >= 3  # most of the particles looked at were compressed


def test_fluid_corrections_conserve_momentum():
    """Without the walls, the pair terms (lambda_i + lambda_j + s_corr) grad W_ij are antisymmetric,
    so the corrections sum to zero: the constraint moves no centre of mass (eq. 12)."""
    solver, state = _tilted_state({"pbf.tensile_k": 0.1})
    p = solver.parameters
    lists, walls = neighbour_arguments(solver.neighbours, solver.boundary)
    walls = _without_walls(walls)
    settings = solver.constraint_settings()
    density, multiplier, total = (np.zeros(state.count) for _ in range(3))
    position_passes.density_multipliers(p.kernel, state.position, lists, walls, fluid_constants(p),
                                        settings, density, multiplier, total)
    assert (multiplier < 0).sum() > 10
    correction = np.zeros_like(state.position)
    position_passes.position_corrections(p.kernel, state.position, lists, walls, fluid_constants(p),
                                         settings, multiplier, correction)
    largest = np.abs(correction).max()
    assert largest > 0.0
    np.testing.assert_allclose(correction.sum(axis=1), 0.0, atol=1e-12 * state.count * largest)


def test_a_compressed_pair_is_pushed_apart_and_the_tensile_term_repels_at_rest():
    """Two particles closer than the lattice: with negative multipliers each moves away from the
    other; with zero multipliers only the tensile correction acts, also apart (eq. 13)."""
    p = Simulation.from_scene("tank", COARSE_TANK).solver.parameters
    h = p.support
    position = np.array([[0.0, 0.3 * h], [0.0, 0.0], [0.0, 0.0]])
    index = np.array([[1], [0]], dtype=np.int32)
    count = np.array([1, 1], dtype=np.int32)
    walls = Walls(np.zeros((3, 0)), np.zeros(0), np.zeros((2, 1), dtype=np.int32),
                  np.zeros(2, dtype=np.int32), False)
    for multipliers, k in ((np.array([-1e-5, -1e-5]), 0.0), (np.zeros(2), 1e-5)):
        settings = position_passes.ConstraintSettings(1.0, k, 4, 0.2 * h)
        correction = np.zeros((3, 2))
        position_passes.position_corrections(p.kernel, position, (index, count), walls,
                                             fluid_constants(p), settings, multipliers, correction)
        assert correction[0, 0] < 0.0 < correction[0, 1]
        assert correction[0, 0] == pytest.approx(-correction[0, 1])


def test_bulk_gradient_is_the_lattice_sum():
    """The scale of epsilon and s_corr, sum_j |V grad W_ij|^2 inside the rest lattice, computed
    again from the lattice's shells."""
    spacing, h = 0.01, 0.02
    kind = kernels.KERNELS["cubic_spline"]
    _, cg = kernels.kernel_coefficients(kind, h)
    total = 0.0
    for i in range(-2, 3):
        for j in range(-2, 3):
            for k in range(-2, 3):
                r = spacing * np.sqrt(i * i + j * j + k * k)
                if 0 < r < h:
                    total += (spacing ** 3 * kernels.kernel_gradient_over_r(kind, r, h, cg) * r) ** 2
    assert bulk_constraint_gradient(kind, h, spacing) == pytest.approx(total, rel=1e-12)


def _settled_tank(overrides):
    sim = Simulation.from_scene("tank", {**COARSE_TANK, **overrides})
    sim.advance(1.5)
    return sim


def test_the_warm_start_lowers_the_resting_compression():
    """Starting each step from half the last step's multipliers carries the column's weight
    between steps: the resting tank is less compressed than with the paper's cold start."""
    warm = _settled_tank({})
    cold = _settled_tank({"pbf.warm_start": 0.0})
    assert warm.diagnostics["compression_avg"] < 0.8 * cold.diagnostics["compression_avg"]
    assert warm.diagnostics["compression_avg"] < 0.01


def test_resting_pressure_is_hydrostatic_inside():
    """The pressure taken from the summed multipliers, p = -G0 rho_0 sum(lambda) / dt^2, averaged
    over half a second, follows rho_0 g (H - z) in the interior of a settled column (away from the
    walls, which push with the particle's own multiplier), and is never negative."""
    sim = Simulation.from_scene("hydrostatic", {"solver": "pbf", "particle_spacing": 0.01})
    sim.advance(1.5)
    h = sim.scene.config["effective_radius"]
    slopes, bottoms = [], []
    for _ in range(10):
        sim.advance(0.05)
        state = sim.state
        x, y, z = state.position.T
        top = np.percentile(z, 99) + 0.5 * sim.scene.config["particle_spacing"]
        half = 0.5 * (x.max() - x.min()) - h
        interior = (np.abs(x) < half) & (np.abs(y) < half) & (z > h) & (z < top - h)
        slope, bottom = np.polyfit(z[interior], state.pressure[interior], 1)
        slopes.append(slope)
        bottoms.append(bottom / top)
        assert (state.pressure >= 0.0).all()
    assert -np.mean(slopes) == pytest.approx(1000.0 * 9.81, rel=0.1)
    assert np.mean(bottoms) == pytest.approx(1000.0 * 9.81, rel=0.1)  # p(0) = rho_0 g H


def _swirl_energy(vorticity):
    """The kinetic energy (J) left after 0.3 s of the coarse pbf tank set spinning about its
    vertical axis at 2 rad/s."""
    sim = Simulation.from_scene("tank", {**COARSE_TANK, "pbf.vorticity": vorticity})
    state = sim.raw_state
    state.velocity[0] = -2.0 * state.position[1]
    state.velocity[1] = 2.0 * state.position[0]
    sim.advance(0.3)
    return sim.diagnostics["kinetic_energy"]


def test_vorticity_is_the_curl_of_a_rigid_rotation():
    """eq. 15's omega of v = Omega x r (Omega = 2 rad/s about z) is curl v = 2 Omega inside the
    fluid, and XSPH leaves a rigid rotation's interior unchanged to first order."""
    sim = Simulation.from_scene("tank", COARSE_TANK)
    sim.step()
    solver, state = sim.solver, sim.raw_state
    state.velocity[0] = -2.0 * state.position[1]
    state.velocity[1] = 2.0 * state.position[0]
    state.velocity[2] = 0.0
    solver.neighbours.update(state)
    lists, _ = neighbour_arguments(solver.neighbours, solver.boundary)
    smoothed, vorticity = np.zeros_like(state.velocity), np.zeros_like(state.velocity)
    position_passes.xsph_and_vorticity(solver.parameters.kernel, state.position, state.velocity,
                                       state.density, lists, fluid_constants(solver.parameters),
                                       0.01, smoothed, vorticity)
    x, y, z = state.position
    h = solver.parameters.support
    inner = (np.abs(x) < 0.2 - h) & (np.abs(y) < 0.1 - h) & (z > h) & (z < 0.1 - h)  # full supports
    assert inner.sum() > 20
    assert np.median(vorticity[2, inner]) == pytest.approx(4.0, rel=0.05)
    assert np.abs(vorticity[:2, inner]).max() < 0.05
    np.testing.assert_allclose(smoothed[:, inner], state.velocity[:, inner], atol=1e-3)


def test_vorticity_confinement_gives_back_swirl():
    """Vorticity confinement (eqs. 15-16) gives back rotation that the position solve and XSPH
    damp: a spinning tank keeps more kinetic energy with it, the more the larger epsilon."""
    without, weak, strong = (_swirl_energy(epsilon) for epsilon in (0.0, 0.2, 0.5))
    assert without < weak < strong
    assert weak > 1.1 * without
