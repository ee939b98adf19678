"""The dfsph solver: its two pressure solves, warm start, Chebyshev acceleration, the viscosity
from stored pair gradients, and its Jacobi relaxation."""
import math

import numpy as np
import pytest

from pass_arguments import fluid_lists, viscous_pair_by_terms
from sph_ros.core import kernels, passes
from sph_ros.core.solvers.dfsph import default_relaxation
from sph_ros.core.timestep import mean
from sph_ros.scene import load_scene
from sph_ros.simulation import Simulation


def _pairs(solver):
    return passes.PairData(solver.pair_gradient, solver.pair_scale, solver.wall_gradient)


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


def test_dfsph_density_solve_converges_on_a_falling_column():
    """Given the velocity of a 2 ms fall onto the floor, a column's constant-density solve drives
    the average predicted compression from above 3e-4 to below its tolerance of 1e-7."""
    sim = Simulation.from_scene("hydrostatic", {"solver": "dfsph", "particle_spacing": 0.01})
    solver, state = sim.solver, sim.raw_state
    solver._allocate(state)
    solver.neighbours.update(state)
    solver.density_and_factor(state)
    state.velocity[2, :] = -2 * 9.81 * 0.002
    solver.parameters = type(solver.parameters)(**{**solver.parameters.__dict__, "warm_start": False,
                                                   "density_tolerance": 1e-7, "max_iterations": 1000})
    found = solver.neighbours
    passes.dfsph_density_rate(state.velocity, fluid_lists(found.fluid), _pairs(solver),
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
    """Both solves keep WARM_START_SHARE of the last step's stiffness at the particles that move less
    than WARM_START_MAX_MOVE h in the step, and start from zero at the others."""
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
    for divergence in (True, False):
        settings = solver.jacobi_settings(dt, divergence)
        assert settings.warm_share == dfsph.WARM_START_SHARE
        assert settings.warm_speed_limit == pytest.approx(limit)
        assert solver.jacobi_settings(dt, divergence, warm=False).warm_share == 0.0
        # no iteration: the stiffness applied is the warm start's alone
        settings = settings._replace(tolerance=np.inf, min_iterations=0, max_iterations=0)
        total = np.ones(state.count)
        passes.dfsph_jacobi(velocity.copy(), state.density, solver.jacobi_arrays(total),
                            fluid_lists(found.fluid), _pairs(solver),
                            solver.jacobi_system(dt, divergence, 2.0), settings,
                            (dfsph._NO_VISCOSITY, state.acceleration), False)
        np.testing.assert_array_equal(total, np.where(slow, dfsph.WARM_START_SHARE, 0.0))


def test_chebyshev_acceleration_halves_the_density_solve_of_a_resting_column():
    """With Chebyshev acceleration (dfsph.CHEBYSHEV_RHO) the constant-density solve of one step of
    the resting 20-layer column, warm-started as the solver meets it, reaches its tolerance in at
    most 70% of plain Jacobi's iterations with a predicted expansion within 5% of plain Jacobi's."""
    from sph_ros.core.solvers import dfsph

    sim = Simulation.from_scene("hydrostatic", {"solver": "dfsph", "particle_spacing": 0.005})
    for _ in range(60):
        sim.step()
    solver, state = sim.solver, sim.raw_state
    captured = {}
    original = solver._jacobi

    def spy(state_, system, settings, viscous=False):
        if not system.divergence:
            captured.update(velocity=state_.velocity.copy(), total=state_.kappa_density.copy(),
                            system=system, settings=settings)
        return original(state_, system, settings, viscous)
    solver._jacobi = spy
    sim.step()
    found, p = solver.neighbours, solver.parameters
    system = captured["system"]
    assert captured["settings"].chebyshev == dfsph.CHEBYSHEV_RHO
    outcomes = {}
    for rho in (0.0, dfsph.CHEBYSHEV_RHO):
        velocity, total = captured["velocity"].copy(), captured["total"].copy()
        settings = captured["settings"]._replace(
            warm_share=dfsph.WARM_START_SHARE, warm_speed_limit=np.inf, diverged_ratio=1e9,
            growing_limit=10**9, chebyshev=rho)
        iterations, error = passes.dfsph_jacobi(
            velocity, state.density, solver.jacobi_arrays(total), fluid_lists(found.fluid),
            _pairs(solver), system, settings, (dfsph._NO_VISCOSITY, state.acceleration), False)
        rate = np.zeros(state.count)
        passes.dfsph_density_rate(velocity, fluid_lists(found.fluid), _pairs(solver),
                                  solver.boundary.contributes, rate)
        predicted = state.density / p.rest_density + system.dt * rate - 1.0
        outcomes[rho] = (iterations, error, np.maximum(-predicted, 0.0).mean())
        print(f"rho {rho}: {iterations} iterations, error {error:.2e}, expansion {outcomes[rho][2]:.3e}")
    (plain, plain_error, plain_expansion), (fast, fast_error, fast_expansion) = outcomes.values()
    assert plain_error <= p.density_tolerance and fast_error <= p.density_tolerance
    assert plain >= 10 and fast <= 0.7 * plain
    assert fast_expansion <= 1.05 * plain_expansion


def test_divergence_solve_computes_the_viscous_accelerations_of_its_final_velocities():
    """`passes.dfsph_jacobi` with the viscous flag leaves the viscous pass's accelerations of its
    final velocities, whether its last rate pass computes them or it stops early and runs the pass
    after its loop, and the fused rate pass gives the rate pass's rates."""
    from sph_ros.core.solvers import dfsph

    solver, state, p, found = _tilted_dfsph_state("tank", 0.02)
    coefficients = solver._viscous_coefficients()
    lists, pairs = fluid_lists(found.fluid), _pairs(solver)
    system = solver.jacobi_system(0.005, True, 2.0)
    for min_iterations, diverged_ratio in ((3, np.inf), (5, 0.0)):
        velocity, total = state.velocity.copy(), state.kappa_divergence.copy()
        acceleration = np.full_like(state.acceleration, np.nan)
        settings = passes.JacobiSettings(
            tolerance=1.0, min_iterations=min_iterations, max_iterations=20,
            warm_share=dfsph.WARM_START_SHARE, warm_speed_limit=1e9, diverged_ratio=diverged_ratio,
            growing_limit=21, chebyshev=0.0)
        iterations, _ = passes.dfsph_jacobi(velocity, state.density, solver.jacobi_arrays(total),
                                            lists, pairs, system, settings,
                                            (coefficients, acceleration), True)
        assert iterations == (min_iterations if diverged_ratio else 1)
        expected = np.zeros_like(acceleration)
        passes.viscous_accelerations_from_gradients(velocity, state.density, lists, pairs,
                                                    coefficients, expected)
        assert np.abs(expected).max() > 0.01
        np.testing.assert_allclose(acceleration, expected, rtol=0, atol=1e-6 * np.abs(expected).max())
    rate, fused_rate = np.zeros(state.count), np.zeros(state.count)
    passes.dfsph_density_rate(state.velocity, lists, pairs, solver.boundary.contributes, rate)
    passes.dfsph_density_rate_and_viscous(state.velocity, state.density, lists, pairs,
                                          solver.boundary.contributes, coefficients, fused_rate,
                                          acceleration)
    np.testing.assert_allclose(fused_rate, rate, rtol=1e-12, atol=1e-12 * np.abs(rate).max())


def test_dfsph_viscosity_from_the_stored_pair_gradients_equals_the_kernel_evaluated_again():
    """dfsph's viscous pass, which reads its density pass's pair gradients and scales, gives the
    accelerations of the kernel gradient evaluated per pair in float64 to within 1e-6 of the
    largest, on a moving splash (laminar viscosity) and the tank (artificial viscosity)."""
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
                    viscous_pair_by_terms(dv, r, rho[i], rho[j], p.particle_mass,
                                           p.kinematic_viscosity, p.artificial_viscosity,
                                           p.speed_of_sound, 0.5 * p.support)
                expected[:, i] += s * r
        passes.viscous_accelerations_from_gradients(
            state.velocity, state.density, fluid_lists(found.fluid), _pairs(solver),
            solver._viscous_coefficients(), reused)
        scale = np.abs(expected).max()
        assert scale > 0.01, scene
        np.testing.assert_allclose(reused, expected, rtol=0, atol=1e-6 * scale)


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

