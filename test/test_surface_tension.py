"""Surface tension (scene key surface_tension, issue 30): the key's validation, off costs nothing,
the Akinci et al. 2013 kernels and the tie of gamma to sigma against their formulas, and the
validation cases (a cube relaxing to a sphere, Laplace's law) at small resolution. Figures and
commands: docs/surface_tension.md."""
import math
from fractions import Fraction

import numpy as np
import pytest

from sph_ros.bench import tension_cases
from sph_ros.bench.cases import run_case
from sph_ros.core.grid import NeighbourList
from sph_ros.core.surface_tension import (SurfaceTension, akinci_adhesion, akinci_cohesion,
                                          akinci_gamma, cohesion_moment)
from sph_ros.core.timestep import TimeStepControl
from sph_ros.scene import SceneError, load_scene
from sph_ros.simulation import Simulation

WATER = {"model": "akinci2013", "coefficient": 0.0728}


def _refusal(overrides, scene="tank"):
    with pytest.raises(SceneError) as info:
        load_scene(scene, overrides)
    return info.value, str(info.value)


# ---- the scene key ------------------------------------------------------------------------------

@pytest.mark.parametrize("tension, key, words", [
    ({"model": "young_laplace", "coefficient": 0.07}, "surface_tension.model",
     ["muller2003", "akinci2013"]),
    ({"coefficient": 0.07}, "surface_tension.model", []),
    ({"model": "akinci2013", "coefficient": 0.0}, "surface_tension.coefficient", ["> 0", "N/m"]),
    ({"model": "akinci2013", "coefficient": -0.07}, "surface_tension.coefficient", ["> 0"]),
    ({"model": "akinci2013"}, "surface_tension.coefficient", []),
    ({"model": "akinci2013", "coefficient": 0.07, "threshold": 0.3}, "surface_tension.threshold",
     ["model muller2003 only"]),
    ({"model": "muller2003", "coefficient": 0.07, "adhesion": 1.0}, "surface_tension.adhesion",
     ["model akinci2013 only"]),
    ({"model": "akinci2013", "coefficient": 0.07, "adhesion": -1.0}, "surface_tension.adhesion",
     [">= 0"]),
    ({"model": "akinci2013", "coefficient": 0.07, "stickiness": 1.0}, "surface_tension.stickiness",
     ["unknown key", "adhesion"]),
])
def test_bad_surface_tension_keys_are_refused_naming_the_key(tension, key, words):
    error, message = _refusal({"surface_tension": tension})
    assert error.key == key, message
    for word in words:
        assert word in message, message


def test_adhesion_without_wall_particles_is_refused_naming_the_key_and_the_reason():
    error, message = _refusal({"solver": "wcsph", "boundary": "collision",
                               "surface_tension": {**WATER, "adhesion": 1.0}})
    assert error.key == "surface_tension.adhesion", message
    assert "wall particles" in message and "collision" in message
    # the seed's model has only the collision rule
    error, message = _refusal({"solver": "muller2003", "gas_constant": 50.0, "time_step": 1e-4,
                               "viscosity": 0.002, "surface_tension": {**WATER, "adhesion": 1.0}})
    assert error.key == "surface_tension.adhesion", message


@pytest.mark.parametrize("solver", ["wcsph", "dfsph", "pbf"])
def test_the_colour_field_is_refused_outside_the_seed_solver_with_the_reason(solver):
    error, message = _refusal({"solver": solver,
                               "surface_tension": {"model": "muller2003", "coefficient": 0.07}})
    assert error.key == "surface_tension.model", message
    assert "solver muller2003 only" in message and "akinci2013" in message
    assert "momentum" in message


def test_a_good_key_gets_its_defaults_and_reaches_the_core():
    config = load_scene("tank", {"surface_tension": {**WATER, "adhesion": 0.5}})
    assert config["surface_tension"] == {**WATER, "adhesion": 0.5, "threshold": 0.32}
    assert load_scene("tank")["surface_tension"] is None


def _drop(solver, tension=WATER, resolution=4):
    overrides = tension_cases._drop_overrides(solver, resolution, "akinci2013", {})
    if tension is None:
        del overrides["surface_tension"]
    else:
        overrides["surface_tension"] = tension
    return Simulation.from_scene("sloshing", overrides)


@pytest.mark.parametrize("solver", ["muller2003", "wcsph", "dfsph", "pbf"])
def test_off_means_the_solver_holds_no_tension_and_its_step_takes_no_capillary_limit(solver):
    off = _drop(solver, None)
    assert off.solver.tension is None
    assert off.solver.parameters.time_step.capillary == 0.0
    if solver == "muller2003":
        assert off.solver.full_rows is None  # no transposed rows either
    if solver == "pbf":
        assert off.solver.tension_peak == 0.0
    on = _drop(solver)
    assert isinstance(on.solver.tension, SurfaceTension)
    assert on.solver.parameters.time_step.capillary == pytest.approx(0.0728 / 1000.0)


def test_the_capillary_condition_bounds_the_step():
    """dt <= sqrt(rho_0 h^3 / (2 pi sigma)) (Brackbill et al. 1992) when nothing else binds."""
    h, sigma, rho0 = 0.002, 0.0728, 1000.0
    control = TimeStepControl(adaptive=True, fixed=1.0, cfl_factor=0.4, minimum=1e-9, maximum=1.0,
                              support=h, speed_of_sound=0.0, kinematic_viscosity=0.0,
                              capillary=sigma / rho0)
    assert control.step(0.0, 0.0) == pytest.approx(math.sqrt(rho0 * h ** 3 / (2 * math.pi * sigma)))


def test_the_transposed_rows_hold_every_pair_both_ways():
    """muller2003's forward list, transposed (`NeighbourList.transpose_of`), lists i in j's row
    and j in i's for every pair of the forward list, as the tension terms need."""
    sim = _drop("muller2003")
    sim.step()
    solver = sim.solver
    forward = solver.neighbours.fluid
    full = solver.full_rows
    pairs = {(i, int(j)) for i in range(forward.count.size) for j in forward.index[i, :forward.count[i]]}
    rows = {(i, int(j)) for i in range(full.count.size) for j in full.index[i, :full.count[i]]}
    assert rows == pairs | {(j, i) for i, j in pairs}
    assert isinstance(full, NeighbourList)


# ---- the kernels and gamma --------------------------------------------------------------------

@pytest.mark.parametrize("t", [0.05, 0.2, 0.27, 0.4, 0.5, 0.6, 0.75, 0.9, 1.0, 1.3])
def test_the_cohesion_kernel_is_eq_2_of_akinci_2013(t):
    h = 0.02
    r = t * h
    if r > h:
        expected = 0.0
    elif 2 * r > h:
        expected = 32 / (math.pi * h ** 9) * (h - r) ** 3 * r ** 3
    else:
        expected = 32 / (math.pi * h ** 9) * (2 * (h - r) ** 3 * r ** 3 - h ** 6 / 64)
    assert akinci_cohesion(r, h) == pytest.approx(expected, rel=1e-12, abs=1e-9 / h ** 3)


def test_the_cohesion_kernel_repels_close_attracts_far_and_peaks_at_half_the_support():
    h = 0.01
    r = np.linspace(1e-6, h, 2001)
    values = np.array([akinci_cohesion(x, h) for x in r])
    assert values[0] == pytest.approx(-32 / (math.pi * h ** 3) / 64)
    assert r[np.argmax(values)] == pytest.approx(0.5 * h, abs=h / 1000)
    assert values.max() == pytest.approx(1.0 / (2.0 * math.pi * h ** 3))  # C(h/2) = 1 / (2 pi h^3)


@pytest.mark.parametrize("t", [0.3, 0.5, 0.55, 0.7, 0.75, 0.9, 1.0, 1.1])
def test_the_adhesion_kernel_is_eq_7_of_akinci_2013(t):
    h = 0.02
    r = t * h
    inside = -4 * r * r / h + 6 * r - 2 * h
    expected = 0.007 / h ** 3.25 * max(inside, 0.0) ** 0.25 if h / 2 < r <= h else 0.0
    assert akinci_adhesion(r, h) == pytest.approx(expected, rel=1e-12, abs=1e-12)
    if t == 0.75:  # the peak: (-4 (9/16) + 9/2 - 2)^(1/4) h^(1/4) = (1/4)^(1/4) h^(1/4)
        assert akinci_adhesion(r, h) == pytest.approx(0.007 / h ** 3 * 0.25 ** 0.25)


def _exact_moment():
    """J = int_0^1 c(t) t^4 dt of eq. 2's shape, in exact fractions: (1 - t)^3 t^7 over (1/2, 1],
    2 (1 - t)^3 t^7 - t^4 / 64 below."""
    def integral(coefficients, a, b):  # coefficients of t^k
        return sum(c * (b ** (k + 1) - a ** (k + 1)) / (k + 1) for k, c in enumerate(coefficients))
    # (1 - t)^3 t^7 = t^7 - 3 t^8 + 3 t^9 - t^10
    outer = [0] * 7 + [1, -3, 3, -1]
    half, one, zero = Fraction(1, 2), Fraction(1), Fraction(0)
    inner = [2 * c for c in outer]
    inner[4] -= Fraction(1, 64)
    return integral(outer, half, one) + integral(inner, zero, half)


def test_the_cohesion_moment_is_the_exact_integral():
    assert cohesion_moment() == pytest.approx(float(_exact_moment()), rel=1e-8)


def test_gamma_gives_a_flat_interface_the_tension_sigma():
    """The work of separating two half-spaces of the cohesion pair force f = gamma m^2 C(r), done
    as nested integrals (2 sigma = -U(0), U(0) = n^2 int_0^h zeta Phi(zeta) dzeta, Phi(zeta) =
    2 pi int_zeta^h phi(r) r dr, phi(r) = -int_r^h f): sigma comes back from akinci_gamma's gamma."""
    sigma, rho0, h = 0.0728, 1000.0, 0.002
    mass = rho0 * (0.5 * h) ** 3
    gamma = akinci_gamma(sigma, rho0, h)
    r = np.linspace(0.0, h, 40001)
    force = gamma * mass ** 2 * np.array([akinci_cohesion(x, h) for x in r])

    def tail(y):  # int_x^h y, for every x of the grid
        steps = 0.5 * (y[1:] + y[:-1]) * np.diff(r)
        return np.concatenate([np.cumsum(steps[::-1])[::-1], [0.0]])

    potential = -tail(force)
    plane = 2.0 * math.pi * tail(potential * r)
    number_density = rho0 / mass
    energy = number_density ** 2 * np.trapezoid(r * plane, r)
    assert -0.5 * energy == pytest.approx(sigma, rel=1e-5)


# ---- the validation cases ---------------------------------------------------------------------

@pytest.mark.parametrize("solver, bound", [("dfsph", 0.03), ("pbf", 0.03), ("wcsph", 0.05),
                                           ("muller2003", 0.03)])
def test_a_cube_of_water_relaxes_to_a_sphere(solver, bound):
    """Akinci's model at 8 particles a side: the cube's corners (their excess over the sphere of
    its volume) come in to within `bound` of the sphere in 0.2 s, having started far out."""
    result = run_case("cube_to_sphere", solver, resolution=8)
    metrics = result["metrics"]
    assert metrics["corner_excess_start"] > 0.25
    assert metrics["corner_excess_end"] == pytest.approx(0.0, abs=bound)
    assert metrics["half_time"] < 0.05
    assert metrics["gyration_ratio"] == pytest.approx(1.0, abs=0.06)


def test_the_seed_models_colour_field_rounds_the_cube_in_its_own_solver():
    result = run_case("cube_to_sphere", "muller2003", resolution=8, model="muller2003")
    metrics = result["metrics"]
    assert metrics["corner_excess_end"] < 0.5 * metrics["corner_excess_start"]


def test_laplace_pressure_of_a_settled_drop():
    """The inner pressure of two drops at one spacing against p = p_0 + 2 sigma / R: the smaller
    drop's is the higher, and the sigma of their difference is within the band of
    docs/surface_tension.md's table at 8 particles a side (dfsph): above sigma (the curvature term
    adds to the cohesion's), below 3.5 sigma. A wrong sign or a gamma off by 2 leaves the band."""
    result = run_case("laplace_droplet", "dfsph", resolution=8)
    metrics = result["metrics"]
    assert metrics["pressure_small"] > metrics["pressure_large"] > 0.0
    assert 1.2 < metrics["sigma_effective"] / tension_cases.WATER_SIGMA < 3.5


def test_a_pair_and_a_wall_particle_feel_eqs_1_and_6():
    """akinci2013_forces on two fluid particles 0.6 h apart at rest density (K_ij = 1), curvature
    off, and a wall particle 0.7 h from the first: a_0 = -gamma m C(r) x_01 / r (eq. 1, per unit
    mass) - beta rho_0 V_b A(r_b) x_0b / r_b (eq. 6); the second feels the opposite cohesion."""
    from sph_ros.core.passes import FluidConstants, FluidLists, Walls
    from sph_ros.core.surface_tension import AkinciSettings, akinci2013_forces

    h, rho0 = 0.002, 1000.0
    mass = rho0 * (0.5 * h) ** 3
    gamma, beta, volume = akinci_gamma(0.0728, rho0, h), 0.8 * akinci_gamma(0.0728, rho0, h), 1e-9
    position = np.array([[0.0, 0.6 * h], [0.0, 0.0], [0.0, 0.0]])
    wall = np.array([[0.0], [0.0], [-0.7 * h]])
    lists = FluidLists(np.array([[1], [0]], dtype=np.int32), np.array([1, 1], dtype=np.int32))
    walls = Walls(wall, np.array([volume]), np.array([[0], [0]], dtype=np.int32),
                  np.array([1, 0], dtype=np.int32), True)
    acceleration = np.zeros((3, 2))
    akinci2013_forces(position, np.full(2, rho0), np.zeros((3, 2)), lists, walls,
                      FluidConstants(mass, rho0, h), AkinciSettings(gamma * mass, 0.0, beta * rho0),
                      acceleration)
    cohesion = gamma * mass * akinci_cohesion(0.6 * h, h)  # towards the other particle: +x for 0
    adhesion = beta * rho0 * volume * akinci_adhesion(0.7 * h, h)  # towards the wall: -z for 0
    assert acceleration[:, 0] == pytest.approx([cohesion, 0.0, -adhesion], rel=1e-12)
    assert acceleration[:, 1] == pytest.approx([-cohesion, 0.0, 0.0], rel=1e-12)
