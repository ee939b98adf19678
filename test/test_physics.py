"""The seed's model on the shipped scenes: the tank settles to hydrostatic balance, a tilt moves the
fluid to the low side, the glass holds its fluid, and stepping is deterministic."""
import math

import numba
import numpy as np
import pytest

from sph_ros.bench.speed import DEEP_TANK_FLUID
from sph_ros.simulation import Simulation

G = 9.81


def interior_pressure_fit(state, half_x, half_y, z_low, z_high):
    """Least-squares p = a + b z over particles away from the side walls, free surface and floor."""
    p = state.position
    mask = (np.abs(p[:, 0]) < half_x) & (np.abs(p[:, 1]) < half_y) & (p[:, 2] > z_low) & (p[:, 2] < z_high)
    slope, intercept = np.polyfit(p[mask, 2], state.pressure[mask], 1)
    return intercept, slope


def free_surface_height(state, half_x, half_y, spacing):
    """Height of the resting free surface away from the walls: top particle layer + half a spacing."""
    p = state.position
    mask = (np.abs(p[:, 0]) < half_x) & (np.abs(p[:, 1]) < half_y)
    return np.percentile(p[mask, 2], 99.5) + 0.5 * spacing


def settle(overrides, settle_s=3.0, average_s=1.0, samples=20, scene="tank"):
    """The tank after `settle_s`, and its pressure profile (bottom value, slope) averaged over the next
    `average_s`: the weakly compressible fluid keeps acoustic oscillations of about 10% in p."""
    sim = Simulation.from_scene(scene, overrides)
    start = sim.state
    sim.advance(settle_s)
    config = sim.scene.config
    lx, ly = config["container"]["size"][:2]
    h = config["effective_radius"]
    bottoms, slopes = [], []
    for _ in range(samples):
        sim.advance(average_s / samples)
        state = sim.state
        depth = free_surface_height(state, lx / 2 - 2 * h, ly / 2 - 2 * h, config["particle_spacing"])
        bottom, slope = interior_pressure_fit(state, lx / 2 - 2 * h, ly / 2 - 2 * h, 2 * h, depth - 2 * h)
        bottoms.append(bottom)
        slopes.append(slope)
    return sim, start, float(np.mean(bottoms)), float(np.mean(slopes))


# The tank with the seed's model (muller2003, no wall particles), weakly compressible at C = 50
# m^2/s^2, Monaghan's pressure form so that the published pressure is hydrostatic; 15 cm of water
# (the default's 10 cm leave its pressure fit, 2 h from the floor and the surface, no particles)
SEED_MODEL_TANK = {"solver": "muller2003", "gas_constant": 50.0, "viscosity": 0.002,
                   "time_step": 0.001, "pressure_gradient": "monaghan",
                   "fluid": DEEP_TANK_FLUID}


@pytest.fixture(scope="module")
def settled_tank():
    """The default tank, exactly as shipped (dfsph), settled for 3 s and averaged over 1 s more."""
    return settle({})


@pytest.fixture(scope="module")
def settled_accurate_tank():
    """The accurate tank as shipped (dfsph at its tight tolerance), settled and averaged the same way."""
    return settle({}, scene="tank_accurate")


@pytest.fixture(scope="module")
def settled_monaghan_tank():
    """The tank with the seed's model and Monaghan's pressure form."""
    return settle(SEED_MODEL_TANK)


@pytest.fixture(scope="module")
def settled_seed_tank():
    """The same with the seed's own pressure force."""
    return settle({**SEED_MODEL_TANK, "pressure_gradient": "muller2003"})


def test_default_tank_has_at_least_8000_particles(settled_tank):
    """The default tank holds at least 8000 particles."""
    sim = settled_tank[0]
    assert sim.particle_count >= 8000


def test_default_tank_settles(settled_tank):
    """The default tank comes to rest with no particle outside, none non-finite and none lost."""
    sim, start, _, _ = settled_tank
    d = sim.diagnostics
    state = sim.state
    speed = np.linalg.norm(state.velocity, axis=1)
    config = sim.scene.config
    lx, ly = config["container"]["size"][:2]
    depth = sim.particle_count * config["particle_mass"] / (config["rest_density"] * lx * ly)
    # at rest: typical speed well below the gravity-wave speed sqrt(g H) = 1.0 m/s
    assert np.percentile(speed, 99) < 0.05 * math.sqrt(G * depth)
    assert d["outside_count"] == 0
    assert d["nonfinite_count"] == 0
    # mass: particle count times mass unchanged
    assert sim.particle_count == len(start.position)
    # 8 kg of water: the cubic spline's mass is rho_0 / lattice sum, 2.8e-5 above rho_0 s^3
    assert sim.particle_count * config["particle_mass"] == pytest.approx(8.0, rel=1e-4)


@pytest.mark.parametrize("tank, tolerance", [("settled_accurate_tank", 0.03),
                                              ("settled_tank", 0.12)])
def test_shipped_tank_bottom_pressure_is_hydrostatic(tank, tolerance, request):
    """The shipped tanks' (dfsph, wall particles) time-averaged bottom pressure is rho_0 g (H - s / 2)
    (the solve's p >= 0 vanishes at the top layer's centres, half a spacing s below the depth H)
    within `tolerance` and its slope -rho_0 g within twice that or 10%, and the average density error
    is within 1%: tight for the accurate tank, loose for the live one, whose loose tolerance leaves a
    varying part of the column's support to the divergence-free solve, whose stiffness the pressure
    does not include."""
    sim, _, bottom, slope = request.getfixturevalue(tank)
    config = sim.scene.config
    assert config["solver"] == "dfsph" and config["boundary"] == "particles"
    lx, ly = config["container"]["size"][:2]
    depth = sim.particle_count * config["particle_mass"] / (config["rest_density"] * lx * ly)
    zero_pressure_height = depth - config["particle_spacing"] / 2
    assert bottom == pytest.approx(config["rest_density"] * G * zero_pressure_height, rel=tolerance)
    assert -slope == pytest.approx(config["rest_density"] * G, rel=max(0.10, 2 * tolerance))
    assert sim.diagnostics["density_error_avg"] < 0.01


def test_seed_model_tank_bottom_pressure_is_hydrostatic(settled_monaghan_tank):
    """The seed's model with Monaghan's pressure form carries the fluid's weight on the floor within
    10% and has a pressure slope within 20% of -rho_0 g."""
    sim, _, bottom, slope = settled_monaghan_tank
    config = sim.scene.config
    assert config["pressure_gradient"] == "monaghan"
    lx, ly = config["container"]["size"][:2]
    depth = sim.particle_count * config["particle_mass"] / (config["rest_density"] * lx * ly)
    assert bottom == pytest.approx(config["rest_density"] * G * depth, rel=0.10)
    assert -slope == pytest.approx(config["rest_density"] * G, rel=0.20)


def test_seed_pressure_form_doubles_the_resting_pressure(settled_monaghan_tank, settled_seed_tank):
    """The seed's (p_i + p_j)/(2 rho_i rho_j) grad W is grad p / (2 rho) in the bulk: with it the
    resting column's pressure and its gradient are twice those of Monaghan's form (to 5%)."""
    _, _, bottom, slope = settled_monaghan_tank
    _, _, seed_bottom, seed_slope = settled_seed_tank
    assert seed_slope / slope == pytest.approx(2.0, rel=0.05)
    assert seed_bottom / bottom == pytest.approx(2.0, rel=0.05)


def wall_heights(position, lx, band):
    """Fluid height (top 2% of z) near the low (+x) and high (-x) walls."""
    low = position[position[:, 0] > lx / 2 - band, 2]
    high = position[position[:, 0] < -lx / 2 + band, 2]
    return np.percentile(low, 98), np.percentile(high, 98)


def test_tilted_gravity_moves_fluid_to_low_side():
    """Under a 20 degree tilt the liquid moves downhill and its surface leans against the low
    wall."""
    sim = Simulation.from_scene("tank", {**SEED_MODEL_TANK, "particle_spacing": 0.015,
                                         "time_step": 0.0008})
    sim.advance(1.0)
    before = sim.state.position
    tilt = math.radians(20.0)
    sim.gravity = (G * math.sin(tilt), 0.0, -G * math.cos(tilt))  # +x is downhill
    sim.advance(2.5)
    after = sim.state.position
    lx = sim.scene.config["container"]["size"][0]
    shift = after[:, 0].mean() - before[:, 0].mean()
    assert shift > 0.02  # linear theory for a 20 degree tilt of this tank: about 0.05 m
    low, high = wall_heights(after, lx, 0.03)
    assert low - high > 0.5 * lx * math.tan(tilt)  # a level surface would give 0, a tilted one lx tan(20)=0.15 m
    assert sim.diagnostics["outside_count"] == 0


def test_glass_holds_its_fluid_under_a_tilt():
    """The glass tilted by 15 degrees keeps every particle inside its wall, base and rim,
    leaning to the low side."""
    sim = Simulation.from_scene("glass")
    container = sim.scene.config["container"]
    tilt = math.radians(15.0)
    sim.gravity = (G * math.sin(tilt), 0.0, -G * math.cos(tilt))
    sim.advance(0.6)
    p = sim.state.position
    radius = np.hypot(p[:, 0], p[:, 1])
    tolerance = 0.25 * sim.scene.config["particle_spacing"]
    assert radius.max() <= container["inner_radius"] + tolerance  # none in the wall or outside it
    assert p[:, 2].min() >= -tolerance  # none in the base
    assert p[:, 2].max() < container["inner_height"]  # none over the rim
    assert sim.diagnostics["outside_count"] == 0
    # and it leant to the low side: a level surface tilted by 15 degrees in a cylinder of radius R filled
    # to depth D moves the centre of mass by R^2 tan(15 deg) / (4 D) (1.1 mm here)
    depth = 2.0 / 3.0 * container["inner_height"]
    assert p[:, 0].mean() > 0.5 * container["inner_radius"] ** 2 * math.tan(tilt) / (4 * depth)


def run_steps(threads, overrides, steps=60):
    previous = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        sim = Simulation.from_scene("tank", {"particle_spacing": 0.02, **overrides})
        for _ in range(steps):
            sim.step()
        return sim.state
    finally:
        numba.set_num_threads(previous)


@pytest.mark.parametrize("overrides", [{}, SEED_MODEL_TANK], ids=["dfsph", "muller2003"])
def test_stepping_is_deterministic_for_any_thread_count(overrides):
    """The same start gives identical arrays with 1 thread and with all, since each particle's sums
    run in a fixed order (cell-sorted, serial counting sort; the seed model's pair chunks depend on
    the list alone)."""
    first = run_steps(numba.config.NUMBA_NUM_THREADS, overrides)
    second = run_steps(numba.config.NUMBA_NUM_THREADS, overrides)
    single = run_steps(1, overrides)
    for name in ("position", "velocity", "density", "pressure"):
        assert np.array_equal(getattr(first, name), getattr(second, name)), name
        assert np.array_equal(getattr(first, name), getattr(single, name)), name
