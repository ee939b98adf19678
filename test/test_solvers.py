"""The accurate solvers' parts: kernels, particle mass and wall particles at rest, Akinci volumes,
momentum conservation of the pair terms, a converged DFSPH density solve, the adaptive step and the
scene keys that select them."""
import math

import numpy as np
import pytest

from conftest import jittered_cloud
from sph_ros.core import kernels, passes, terms
from sph_ros.core.boundary import akinci_volumes, collide
from sph_ros.core.grid import CellSorter, NeighbourGrid, NeighbourList
from sph_ros.core.state import ParticleState
from sph_ros.core.solvers.dfsph import default_relaxation
from sph_ros.core.timestep import TimeStepControl, mean
from sph_ros.scene import SceneError, build_scene, load_scene
from sph_ros.bench.speed import DEEP_TANK_FLUID
from sph_ros.simulation import Simulation, SimulationUnstable

H = 0.02


def radial_integral(f, h):
    nodes, weights = np.polynomial.legendre.leggauss(200)
    r = 0.5 * h * (nodes + 1.0)
    return float(0.5 * h * np.sum(weights * 4.0 * math.pi * r * r * np.array([f(x) for x in r])))


@pytest.mark.parametrize("kind", [kernels.CUBIC_SPLINE, kernels.WENDLAND_C2])
def test_kernel_is_normalised_and_its_gradient_is_the_derivative(kind):
    cw, cg = kernels.kernel_coefficients(kind, H)
    assert radial_integral(lambda r: kernels.kernel_value(kind, r * r, H, cw), H) == pytest.approx(1.0, abs=1e-6)
    assert kernels.kernel_value(kind, (1.0001 * H) ** 2, H, cw) == 0.0
    for fraction in (0.1, 0.3, 0.5, 0.7, 0.95):
        r, step = fraction * H, 1e-7 * H
        derivative = (kernels.kernel_value(kind, (r + step) ** 2, H, cw)
                      - kernels.kernel_value(kind, (r - step) ** 2, H, cw)) / (2 * step)
        assert kernels.kernel_gradient_over_r(kind, r, H, cg) * r == pytest.approx(derivative, rel=1e-5)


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
    """Refined to 6.25 mm with 5 mm field cells, the tank's trilinear distance field underestimates
    the distance at its concave bottom edges: the walls use the fill's exact test there, so no wall
    particle lands on a fluid particle (280 had, along the bottom edges: 50% over-dense), the floor
    layer covers the 64 x 32 floor and the walls' 66 x 34, and the resting lattice has the rest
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
    same positions, velocities and outside flags, bit for bit, as with no cell marked, and it does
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
        p, v, outside = position.copy(), velocity.copy(), np.zeros(state.count, dtype=np.bool_)
        collide(p, v, field.phi, field.inside, field.origin, field.cell_size, 0.3, 0.1, outside,
                grid.origin, 1.0 / grid.cell_size, grid.dims, interior)
        results.append((p, v, outside))
    (p, v, outside), (p0, v0, outside0) = results
    np.testing.assert_array_equal(p, p0)
    np.testing.assert_array_equal(v, v0)
    np.testing.assert_array_equal(outside, outside0)
    assert np.any(p0 != position) and outside0.sum() >= 5  # the rule did act on some
    cells = np.floor((position - grid.origin[:, None]) / grid.cell_size).astype(np.int64)
    on_grid = np.all((cells >= 0) & (cells < grid.dims[:, None]), axis=0)
    linear = cells[0] + grid.dims[0] * (cells[1] + grid.dims[1] * cells[2])
    skipped = on_grid & (boundary.interior[np.where(on_grid, linear, 0)] == 1)
    assert skipped.mean() > 0.3
    np.testing.assert_array_equal(p0[:, skipped], position[:, skipped])
    # and it does not sample them: with a field that calls every sampled point exterior, exactly
    # the particles in marked cells come out not outside
    outside = np.zeros(state.count, dtype=np.bool_)
    collide(position.copy(), velocity.copy(), np.ones_like(field.phi), np.zeros_like(field.inside),
            field.origin, field.cell_size, 0.3, 0.1, outside, grid.origin, 1.0 / grid.cell_size,
            grid.dims, boundary.interior)
    np.testing.assert_array_equal(outside, ~skipped)


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_akinci_layer_lies_behind_the_wall_face_and_the_tank_runs(solver):
    """boundary: akinci samples one layer half a spacing behind each wall face, so the resting
    fluid beside a wall is 6.4% over-dense with the cubic spline at h = 2 spacings (on the face
    itself it was 54%, and the tank blew up in its second step), and the default tank runs."""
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


def test_passes_compiled_per_kernel_evaluate_that_kernel():
    """`kernels.per_kernel`: each kernel's density summation, called in turn in one process (so that
    a compiled or cached pass shared between kernels would show), gives the centre of a rest lattice
    the density of that kernel's own lattice sum, m sum_j W_j; the three sums differ by 1-3%."""
    spacing, h, mass = 0.01, 0.02, 1e-3
    axis = np.arange(-3, 4) * spacing
    position = np.ascontiguousarray(np.stack(np.meshgrid(axis, axis, axis, indexing="ij")).reshape(3, -1))
    n = position.shape[1]
    centre = int(np.argmin((position ** 2).sum(axis=0)))
    grid = NeighbourGrid.covering(position.min(1) - h, position.max(1) + h, h)
    sorter = CellSorter(grid, n)
    sorter.sort(position)
    position = np.ascontiguousarray(position[:, sorter.order])
    centre = int(np.nonzero(sorter.order == centre)[0][0])
    found = NeighbourList().find_mutual(position, sorter.sorted_cell, grid.dims, sorter.cell_start, h)
    empty = np.zeros((3, 0)), np.zeros(0), np.zeros((0, 1), dtype=np.int32), np.zeros(0, dtype=np.int32)
    densities = {}
    for kind in (kernels.CUBIC_SPLINE, kernels.WENDLAND_C2, kernels.MULLER2003, kernels.CUBIC_SPLINE):
        density = np.zeros(n)
        passes.density_summation(kind, position, found.index, found.count, *empty, False, mass, 1000.0,
                                 h, density)
        expected = mass * kernels.lattice_sum(kind, h, spacing)
        assert density[centre] == pytest.approx(expected, rel=1e-9), kind
        densities[kind] = density[centre]
    values = sorted(densities.values())
    assert values[1] > 1.005 * values[0] and values[2] > 1.005 * values[1]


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
    lists = found.index, found.count
    empty = np.zeros((3, 0)), np.zeros(0), np.zeros((0, 1), dtype=np.int32), np.zeros(0, dtype=np.int32)
    passes.density_summation(kind, position, *lists, *empty, False, mass, rho0, h, density)
    reduced = np.zeros(n)
    passes.tait_pressure(density, rho0, 1000.0 * 20.0**2 / 7.0, pressure, reduced)
    assert pressure.max() > 0 and np.count_nonzero(pressure) < n  # clamped somewhere, not everywhere
    assert np.allclose(reduced, pressure / density**2, rtol=1e-12, atol=0.0)
    passes.wcsph_accelerations(kind, position, velocity, density, reduced, *lists, *empty, False, mass,
                               rho0, h, 1e-3, 0.1, 20.0, True, 0.98, acceleration)
    force = mass * acceleration
    assert np.all(np.abs(force.sum(axis=1)) < 1e-12 * np.abs(force).sum(axis=1))


def test_dfsph_density_solve_converges_on_a_falling_column():
    """A column given the velocity of a 2 ms fall onto the floor: the Jacobi iteration of the
    constant-density solve drives the average predicted compression from 0.04% (0.4% in the bottom
    layer) to below 1e-7 (its tolerance here)."""
    sim = Simulation.from_scene("hydrostatic", {"solver": "dfsph", "particle_spacing": 0.01})
    solver, state = sim.solver, sim.raw_state
    solver._allocate(state)
    solver.neighbours.update(state)
    solver.density_and_factor(state)
    state.velocity[2, :] = -2 * 9.81 * 0.002
    solver.parameters = type(solver.parameters)(**{**solver.parameters.__dict__, "warm_start": False,
                                                   "density_tolerance": 1e-7, "max_iterations": 1000})
    found = solver.neighbours
    passes.dfsph_density_rate(state.velocity, found.fluid.index, found.fluid.count,
                              solver.pair_gradient, solver.wall_gradient,
                              solver.boundary.contributes, solver.rate)
    passes.dfsph_density_stiffness(state.density, solver.rate, solver.factor, 1000.0, 0.002,
                                   solver.stiffness, solver.error)
    before = mean(solver.error)
    solver.density_solve(state, 0.002)
    assert before > 3e-4
    assert solver.density_error <= 1e-7
    assert solver.density_iterations < 1000
    # the pressure that holds the column: positive at the floor, about rho g h of the fall's impulse
    assert state.pressure[state.position[2] < 0.01].mean() > 0


def test_dfsph_warm_start_only_where_the_particle_moves_little_in_the_step():
    """Both solves' warm start (dfsph.WARM_START_MAX_MOVE): with speeds spread over the column and
    every particle carrying the last step's stiffness 1, the particles that move less than
    WARM_START_MAX_MOVE h in the step keep WARM_START_SHARE of it and the others start from 0; the
    solver passes that limit as a speed, WARM_START_MAX_MOVE h / dt."""
    from sph_ros.core.solvers import dfsph
    sim = Simulation.from_scene("hydrostatic", {"solver": "dfsph", "particle_spacing": 0.01})
    solver, state = sim.solver, sim.raw_state
    solver._allocate(state)
    solver.neighbours.update(state)
    solver.density_and_factor(state)
    found, p = solver.neighbours, solver.parameters
    dt = 0.0025
    limit = dfsph.WARM_START_MAX_MOVE * p.support / dt
    rng = np.random.default_rng(4)
    velocity = rng.normal(size=state.velocity.shape)
    velocity *= rng.uniform(0.0, 2.0 * limit, size=state.count) / np.linalg.norm(velocity, axis=0)
    slow = np.linalg.norm(velocity, axis=0) < limit
    assert 0.3 * state.count < slow.sum() < 0.7 * state.count
    captured = {}
    original = passes.dfsph_jacobi

    def spy(*arguments):
        captured.update(share=arguments[21], limit=arguments[22])
        return original(*arguments)
    passes.dfsph_jacobi = spy
    try:
        solver._jacobi(state, dt, 2.0, True, 1e-4, 0, dfsph.WARM_START_SHARE, np.inf, 1)
    finally:
        passes.dfsph_jacobi = original
    assert captured == {"share": dfsph.WARM_START_SHARE, "limit": pytest.approx(limit)}
    for divergence in (True, False):
        total = np.ones(state.count)
        passes.dfsph_jacobi(
            divergence, velocity.copy(), state.density, solver.factor, solver.neighbour_count,
            solver.min_neighbours, total, solver.stiffness, solver.rate, solver.error,
            found.fluid.index, found.fluid.count, solver.pair_gradient, solver.wall_gradient,
            solver.boundary.contributes, 2.0, p.rest_density, dt, 1e-4, 0, 0,
            dfsph.WARM_START_SHARE, limit, np.inf, 1, 0.0, np.zeros(state.count),
            (solver.pair_scale, dfsph._NO_VISCOSITY, state.acceleration), False)
        np.testing.assert_array_equal(total, np.where(slow, dfsph.WARM_START_SHARE, 0.0))


def test_chebyshev_acceleration_halves_the_density_solve_of_a_resting_column():
    """The constant-density solve of one step of the resting 20-layer column, as the solver meets it
    (warm-started, at the step's velocities), with plain Jacobi and with Chebyshev acceleration
    (dfsph.CHEBYSHEV_RHO, 0.8): both reach the tolerance, the accelerated one in at most 70% of the
    iterations, and it pushes no harder (the predicted expansion, which the solve cannot take back,
    within 5% of plain Jacobi's). Measured: 25 against 15 iterations."""
    from sph_ros.core.solvers import dfsph

    sim = Simulation.from_scene("hydrostatic", {"solver": "dfsph", "particle_spacing": 0.005})
    for _ in range(60):
        sim.step()
    solver, state = sim.solver, sim.raw_state
    captured = {}
    original = solver._jacobi

    def spy(state_, dt, wall_factor, divergence, *rest):
        if not divergence:
            captured.update(velocity=state_.velocity.copy(), total=state_.kappa_density.copy(),
                            dt=dt, wall_factor=wall_factor)
        return original(state_, dt, wall_factor, divergence, *rest)
    solver._jacobi = spy
    sim.step()
    found, p = solver.neighbours, solver.parameters
    outcomes = {}
    for rho in (0.0, dfsph.CHEBYSHEV_RHO):
        velocity, total = captured["velocity"].copy(), captured["total"].copy()
        iterations, error = passes.dfsph_jacobi(
            False, velocity, state.density, solver.factor, solver.neighbour_count,
            solver.min_neighbours, total, solver.stiffness, solver.rate, solver.error,
            found.fluid.index, found.fluid.count, solver.pair_gradient, solver.wall_gradient,
            solver.boundary.contributes, captured["wall_factor"], p.rest_density, captured["dt"],
            p.density_tolerance, p.min_iterations, p.max_iterations, dfsph.WARM_START_SHARE,
            np.inf, 1e9, 10**9, rho, np.zeros(state.count),
            (solver.pair_scale, dfsph._NO_VISCOSITY, state.acceleration), False)
        rate = np.zeros(state.count)
        passes.dfsph_density_rate(velocity, found.fluid.index, found.fluid.count,
                                  solver.pair_gradient, solver.wall_gradient,
                                  solver.boundary.contributes, rate)
        predicted = state.density / p.rest_density + captured["dt"] * rate - 1.0
        outcomes[rho] = (iterations, error, np.maximum(-predicted, 0.0).mean())
        print(f"rho {rho}: {iterations} iterations, error {error:.2e}, expansion {outcomes[rho][2]:.3e}")
    (plain, plain_error, plain_expansion), (fast, fast_error, fast_expansion) = outcomes.values()
    assert plain_error <= p.density_tolerance and fast_error <= p.density_tolerance
    assert plain >= 10 and fast <= 0.7 * plain
    assert fast_expansion <= 1.05 * plain_expansion

def test_lattice_gradient_norm():
    """G0 of the cubic spline at h = 2 spacings (the default) is 1.0201; at 2.2 spacings it is within
    0.2% of 1, and the lattice's linear field's SPH gradient agrees with G0 in every direction."""
    assert kernels.lattice_gradient_norm(kernels.CUBIC_SPLINE, 0.02, 0.01) == pytest.approx(1.0201, abs=1e-4)
    assert kernels.lattice_gradient_norm(kernels.CUBIC_SPLINE, 0.022, 0.01) == pytest.approx(1.0, abs=2e-3)
    assert kernels.lattice_gradient_norm(kernels.WENDLAND_C2, 0.02, 0.01) == pytest.approx(0.9501, abs=1e-4)


def test_adaptive_time_step_conditions():
    control = TimeStepControl(adaptive=True, fixed=0.001, cfl_factor=0.2, minimum=1e-6, maximum=0.005,
                              support=0.02, speed_of_sound=14.0, kinematic_viscosity=1e-3)
    assert control.step(1.0, 0.0) == pytest.approx(0.2 * 0.02 / 15.0)  # CFL
    force = TimeStepControl(True, 0.001, 0.2, 1e-6, 0.005, 0.02, 0.0, 0.0, force_factor=0.25)
    assert force.step(0.0, 1e4) == pytest.approx(0.25 * math.sqrt(0.02 / 1e4))  # force
    viscous = TimeStepControl(True, 0.001, 0.2, 1e-6, 0.005, 0.02, 0.0, 0.1)
    assert viscous.step(0.0, 0.0) == pytest.approx(0.125 * 0.02**2 / 0.1)  # viscous
    assert TimeStepControl(True, 0.001, 0.2, 1e-6, 0.005, 0.02, 0.0, 0.0).step(0.0, 0.0) == 0.005
    assert TimeStepControl(False, 0.001, 0.2, 1e-6, 0.005, 0.02, 14.0, 0.0).step(5.0, 1e6) == 0.001


def test_scene_keys_of_the_solvers():
    config = load_scene("tank", {"solver": "dfsph"})
    assert (config["kernel"], config["boundary"], config["adaptive_time_step"]) == ("cubic_spline", "particles", True)
    assert config["particle_mass"] == pytest.approx(1000.0 * 0.01**3 / 0.9999724660910423, rel=1e-12)
    assert load_scene("tank")["boundary"] == "particles"  # the shipped tank: dfsph
    seed = {"solver": "muller2003"}
    assert load_scene("tank", seed)["boundary"] == "collision"  # the seed's model as it is
    with pytest.raises(SceneError, match="boundary"):
        load_scene("tank", {**seed, "boundary": "particles"})
    # dfsph's pressure solve needs the walls in it
    with pytest.raises(SceneError, match="boundary.*dfsph needs wall particles"):
        load_scene("tank", {"boundary": "collision"})
    assert load_scene("tank", {"boundary": "collision", "solver": "wcsph"})["boundary"] == "collision"
    with pytest.raises(SceneError, match="density_diffusion"):
        load_scene("tank", {"solver": "dfsph", "density_diffusion": 0.1})
    with pytest.raises(SceneError, match="time_step"):
        load_scene("hydrostatic", {"adaptive_time_step": False})
    scene = build_scene("hydrostatic", {"particle_spacing": 0.01})
    assert scene.config["speed_of_sound"] == pytest.approx(10 * math.sqrt(2 * 9.81 * 0.1))


def test_disabled_terms_are_not_computed(monkeypatch):
    """dfsph: with artificial viscosity 0 and no viscosity no viscous term is computed, neither by
    the viscous pass nor in the divergence-free solve (wcsph sums its viscous terms in the pressure
    pass, with zero factors when off); with a viscosity the divergence-free solve computes it (its
    viscous flag, the last argument of `passes.dfsph_jacobi`) and the viscous pass runs only
    without that solve."""
    calls, solves = [], []
    original, jacobi = passes.viscous_accelerations_from_gradients, passes.dfsph_jacobi
    monkeypatch.setattr(passes, "viscous_accelerations_from_gradients",
                        lambda *a: calls.append(1) or original(*a))
    monkeypatch.setattr(passes, "dfsph_jacobi",
                        lambda *a: solves.append((a[0], a[-1])) or jacobi(*a))
    base = {"particle_spacing": 0.02, "solver": "dfsph"}
    off = Simulation.from_scene("hydrostatic", {**base, "artificial_viscosity": 0.0})
    off.step()
    assert calls == [] and solves == [(True, False), (False, False)]
    del solves[:]
    on = Simulation.from_scene("hydrostatic", base)
    on.step()
    assert calls == [] and solves == [(True, True), (False, False)]
    del solves[:]
    without = Simulation.from_scene("hydrostatic", {**base, "dfsph.divergence_solver": False})
    without.step()
    assert calls == [1] and solves == [(False, False)]


def _tilted_dfsph_state(scene, spacing):
    """(solver, state, parameters, neighbours) of dfsph `scene` 30 steps under a tilted gravity, its
    lists and pair gradients made for the current positions."""
    sim = Simulation.from_scene(scene, {"particle_spacing": spacing})
    sim.gravity = (4.0, 1.0, -9.0)
    for _ in range(30):
        sim.step()
    solver, state = sim.solver, sim.raw_state
    found = solver.neighbours.update(state)
    solver.density_and_factor(state)
    return solver, state, solver.parameters, found


def test_divergence_solve_computes_the_viscous_accelerations_of_its_final_velocities():
    """`passes.dfsph_jacobi` with the viscous flag: the accelerations it leaves are the viscous
    pass's on the velocities it leaves, when its last rate pass computes them (it stops at its
    minimum iterations) and when it stops before it may (diverged: then the pass runs after the
    loop); the rate pass with the viscous terms gives the rate pass's rates."""
    from sph_ros.core.solvers import dfsph

    solver, state, p, found = _tilted_dfsph_state("tank", 0.02)
    coefficients = solver._viscous_coefficients()
    lists = (found.fluid.index, found.fluid.count, solver.pair_gradient)
    for min_iterations, diverged_ratio in ((3, np.inf), (5, 0.0)):
        velocity, total = state.velocity.copy(), state.kappa_divergence.copy()
        acceleration = np.full_like(state.acceleration, np.nan)
        iterations, _ = passes.dfsph_jacobi(
            True, velocity, state.density, solver.factor, solver.neighbour_count,
            solver.min_neighbours, total, solver.stiffness, solver.rate, solver.error, *lists,
            solver.wall_gradient, solver.boundary.contributes, 2.0, p.rest_density, 0.005, 1.0,
            min_iterations, 20, dfsph.WARM_START_SHARE, 1e9, diverged_ratio, 21, 0.0,
            np.zeros(state.count), (solver.pair_scale, coefficients, acceleration), True)
        assert iterations == (min_iterations if diverged_ratio else 1)
        expected = np.zeros_like(acceleration)
        passes.viscous_accelerations_from_gradients(velocity, state.density, *lists,
                                                    solver.pair_scale, coefficients, expected)
        assert np.abs(expected).max() > 0.01
        np.testing.assert_allclose(acceleration, expected, rtol=0, atol=1e-6 * np.abs(expected).max())
    rate, fused_rate = np.zeros(state.count), np.zeros(state.count)
    passes.dfsph_density_rate(state.velocity, *lists, solver.wall_gradient,
                              solver.boundary.contributes, rate)
    passes.dfsph_density_rate_and_viscous(state.velocity, state.density, *lists, solver.pair_scale,
                                          solver.wall_gradient, solver.boundary.contributes,
                                          coefficients, fused_rate, acceleration)
    np.testing.assert_allclose(fused_rate, rate, rtol=1e-12, atol=1e-12 * np.abs(rate).max())


def _viscous_pair_by_terms(dv, r, rho_i, rho_j, mass, nu, alpha, c0, hs):
    """s_ij of the viscous accelerations a_i += s_ij grad W_ij, term by term as the papers write
    them (core/terms.py): m (1/rho_i + 1/rho_j) / 2 x the laminar term - m Pi_ij."""
    r2 = float(r @ r)
    s = 0.0
    if nu > 0.0:
        s += mass * 0.5 * (1.0 / rho_i + 1.0 / rho_j) * terms.laminar_viscosity(*dv, *r, r2, nu, hs)
    if alpha > 0.0:
        s -= mass * terms.monaghan_artificial_viscosity(*dv, *r, r2, 0.5 * (rho_i + rho_j), alpha,
                                                        c0, hs)
    return s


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
        expected = _viscous_pair_by_terms(dv, r, rho_i, rho_j, mass, nu, alpha, c0, hs)
        got = passes.viscous_pair(float(dv @ r), float(r @ r), rho_i, rho_j, mass, nu, alpha, c0, hs)
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-300)


def test_dfsph_viscosity_from_the_stored_pair_gradients_equals_the_kernel_evaluated_again():
    """dfsph's viscous pass reads the pair gradients V grad W_ij and scales w_ij of its density pass
    instead of evaluating the kernel again and reading the positions: on a moving splash (laminar
    viscosity) and the tank (artificial viscosity) the accelerations equal those with the kernel
    gradient evaluated per pair (here, in Python, float64) to the rounding of the pass's float32
    (within 1e-6 of the largest)."""
    for scene in ("splash_dam_break", "tank"):
        solver, state, p, found = _tilted_dfsph_state(scene, 0.1 if scene == "splash_dam_break"
                                                      else 0.02)
        assert p.kinematic_viscosity > 0.0 or p.artificial_viscosity > 0.0
        expected, reused = np.zeros_like(state.acceleration), np.ones_like(state.acceleration)
        x, v, rho = state.position, state.velocity, state.density
        _, cg = kernels.kernel_coefficients(p.kernel, p.support)
        for i in range(state.count):
            for j in found.fluid.index[i, :found.fluid.count[i]]:
                r = x[:, i] - x[:, j]
                r2 = float(r @ r)
                dv = v[:, i] - v[:, j]
                s = kernels.kernel_gradient_over_r(p.kernel, math.sqrt(r2), p.support, cg) * \
                    _viscous_pair_by_terms(dv, r, rho[i], rho[j], p.particle_mass,
                                           p.kinematic_viscosity, p.artificial_viscosity,
                                           p.speed_of_sound, 0.5 * p.support)
                expected[:, i] += s * r
        passes.viscous_accelerations_from_gradients(
            state.velocity, state.density, found.fluid.index, found.fluid.count,
            solver.pair_gradient, solver.pair_scale, solver._viscous_coefficients(), reused)
        scale = np.abs(expected).max()
        assert scale > 0.01, scene
        np.testing.assert_allclose(reused, expected, rtol=0, atol=1e-6 * scale)


def test_diagnostics_report_the_adaptive_step_and_iterations():
    sim = Simulation.from_scene("dam_break", {"solver": "dfsph"})
    dts = [sim.step() for _ in range(3)]
    d = sim.diagnostics
    assert d["dt"] == dts[-1] and sim.time == pytest.approx(sum(dts))
    assert d["density_iterations"] >= 2 and d["divergence_iterations"] >= 2
    assert d["solver_density_error"] <= sim.scene.config["dfsph"]["density_tolerance"]
    # the velocity CFL: the step grows no larger than 0.2 h / v_max (and the force condition)
    h = sim.scene.config["effective_radius"]
    assert dts[-1] <= 0.1 * math.sqrt(h / 9.81) + 1e-12


def test_wcsph_with_density_diffusion_holds_a_resting_tank():
    """delta-SPH (continuity density with Molteni & Colagrossi's diffusion, delta = 0.1) holds a
    tank (5 layers) at rest while gravity is ramped in, and, unlike summation density, has no light
    free surface: the average |rho - rho_0| / rho_0 measured 0.4% against 1.3%."""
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


@pytest.mark.parametrize("overrides", [{"solver": "muller2003"}, {"solver": "wcsph"},
                                       {"solver": "wcsph", "density_diffusion": 0.1},
                                       {"solver": "dfsph"}])
def test_a_reset_starts_the_run_again_exactly(overrides):
    """After steps and a reset (what sim_node does at start-up and on ~/reset) the run repeats a
    fresh simulation's bit for bit: no solver state survives the reset."""
    used = Simulation.from_scene("dam_break", overrides)
    used.gravity = (3.0, 0.0, -9.0)
    for _ in range(15):
        used.step()
    used.reset()
    fresh = Simulation.from_scene("dam_break", overrides)
    steps = [(used.step(), fresh.step()) for _ in range(15)]
    assert all(a == b for a, b in steps)
    assert np.array_equal(used.state.position, fresh.state.position)
    assert np.array_equal(used.state.velocity, fresh.state.velocity)


def test_divergence_solve_has_its_own_minimum():
    """dfsph.min_divergence_iterations bounds the divergence-free solve alone (SPlisHSPlasH runs at
    least 1 there and min_iterations in the constant-density solve)."""
    sim = Simulation.from_scene("dam_break", {"solver": "dfsph", "dfsph.min_iterations": 3,
                                              "dfsph.min_divergence_iterations": 1,
                                              "dfsph.divergence_tolerance": 1.0})
    for _ in range(3):
        sim.step()
    assert sim.diagnostics["divergence_iterations"] == 1
    assert sim.diagnostics["density_iterations"] >= 3


def test_a_blown_up_run_stops_with_the_reason():
    """The tank with 15 cm of water (the default's 10 cm stay calm), steps up to 10 ms under the force
    condition at its largest (force_factor 1, sqrt(h / g) = 45 ms) and a 0.5% density tolerance
    blows up within a few steps (measured: 0.6 -> 24 m/s from the fourth step to the sixth); the
    step that leaves a particle faster than speed_of_sound raises SimulationUnstable naming the
    speed, the bound and the keys to change, instead of running on at ever smaller steps."""
    sim = Simulation.from_scene("tank", {"time_step_max": 0.01, "force_factor": 1.0,
                                         "dfsph.density_tolerance": 0.005,
                                         "fluid": DEEP_TANK_FLUID})
    limit = sim.scene.config["speed_of_sound"]
    with pytest.raises(SimulationUnstable, match="speed_of_sound") as raised:
        for _ in range(50):
            sim.step()
    assert f"{limit:.3g} m/s" in str(raised.value) and "time_step_max" in str(raised.value)
    assert sim.step_count < 20
    sim.reset()  # and it can start over
    sim.step()
    assert np.isfinite(sim.raw_state.velocity).all()


def test_dfsph_relaxation_defaults_to_one_at_two_spacings_and_keeps_wider_supports_as_stable():
    """omega lambda_max = 2.82 (the cubic spline at 2 spacings, where omega = 1) for every kernel and
    support; a scene's own dfsph.relaxation wins."""
    reference = kernels.lattice_jacobi_eigenvalue(kernels.CUBIC_SPLINE, 2.0)
    assert reference == pytest.approx(2.82, abs=0.01)
    assert default_relaxation(kernels.CUBIC_SPLINE, 2.0) == 1.0
    assert default_relaxation(kernels.WENDLAND_C2, 2.0) == 1.0  # its lambda_max is 2.61
    for kind, ratio in ((kernels.CUBIC_SPLINE, 2.5), (kernels.WENDLAND_C2, 3.0)):
        omega = default_relaxation(kind, ratio)
        assert omega < 0.7
        assert omega * kernels.lattice_jacobi_eigenvalue(kind, ratio) == pytest.approx(reference)
    assert load_scene("tank")["dfsph"]["relaxation"] == 1.0
    assert load_scene("tank", {"effective_radius": 0.025})["dfsph"]["relaxation"] == \
        pytest.approx(default_relaxation(kernels.CUBIC_SPLINE, 2.5))
    wide = {"effective_radius": 0.025, "dfsph.relaxation": 0.9}
    assert load_scene("tank", wide)["dfsph"]["relaxation"] == 0.9
    assert Simulation.from_scene("tank", wide).solver.parameters.relaxation == 0.9


def test_particle_state_removes_particles_and_keeps_the_rest():
    """`ParticleState.remove` drops the masked particles from every array, the carried ones too,
    and keeps the others' values and ids; `in_id_order` then lists the survivors by id."""
    grid = NeighbourGrid(np.zeros(3), 0.1, np.array([4, 4, 4]))
    rng = np.random.default_rng(3)
    position = rng.uniform(0.0, 0.4, (10, 3))
    state = ParticleState(position, -position, grid)
    state.sort_by_cell()
    state.density[:] = 1000.0 + state.particle_id
    kept = state.carry("kappa", 0.0)
    kept[:] = state.particle_id * 2.0
    gone = np.isin(state.particle_id, [1, 4, 7])
    state.remove(gone)
    assert state.count == 7 and sorted(state.particle_id) == [0, 2, 3, 5, 6, 8, 9]
    assert np.allclose(state.position.T, position[state.particle_id])
    assert np.allclose(state.velocity.T, -position[state.particle_id])
    assert np.allclose(state.density, 1000.0 + state.particle_id)
    assert np.allclose(state.kappa, 2.0 * state.particle_id)
    assert state.carry("kappa") is state.kappa  # carried again: its values stay
    state.sort_by_cell()
    assert np.allclose(state.kappa, 2.0 * state.particle_id)
    state.density[:] = 1000.0 + state.particle_id   # (the sort leaves them to the next step)
    state.pressure[:] = 3.0 * state.particle_id
    ordered = state.in_id_order()
    survivors = [0, 2, 3, 5, 6, 8, 9]
    assert np.array_equal(ordered["position"], position[survivors])
    assert np.array_equal(ordered["velocity"], -position[survivors])
    assert np.array_equal(ordered["density"], 1000.0 + np.array(survivors))
    assert np.array_equal(ordered["pressure"], 3.0 * np.array(survivors))


def test_fluid_that_leaves_the_container_is_removed_and_counted():
    """The tank (2 cm spacing) shaken sideways near its first mode spills over the rim: the
    particles that leave it are removed and counted, none is left outside, and the run goes on."""
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02})
    start = sim.particle_count
    checks = 0
    while sim.time < 2.0:
        sim.gravity = (6.0 * math.sin(2.0 * math.pi * 1.26 * sim.time), 0.0, -9.81)
        sim.step()
        if sim.step_count % 20 == 0:
            d = sim.diagnostics
            assert d["outside_count"] == 0
            assert d["particles"] + d["spilled_count"] == start
            assert sim.raw_state.kappa_density.shape == (sim.particle_count,)
            checks += 1
    assert checks > 10
    assert sim.spilled_count > 50
    ids = sim.raw_state.particle_id
    assert len(np.unique(ids)) == sim.particle_count and ids.max() < start
    assert sim.state.position.shape == (sim.particle_count, 3)
    sim.reset()
    assert sim.particle_count == start and sim.diagnostics["spilled_count"] == 0
