"""The seed's model on the shipped scenes: the tank settles to hydrostatic balance, a tilt moves the
fluid to the low side, the glass holds its fluid, and stepping is deterministic."""
import math

import numba
import numpy as np
import pytest

from sph_ros.simulation import Simulation

G = 9.81


def interior_pressure_fit(state, half_x, half_y, z_low, z_high):
    """Least-squares p = a + b z over particles away from the side walls, free surface and floor."""
    p = state.position
    mask = (np.abs(p[:, 0]) < half_x) & (np.abs(p[:, 1]) < half_y) & (p[:, 2] > z_low) & (p[:, 2] < z_high)
    slope, intercept = np.polyfit(p[mask, 2], state.pressure[mask], 1)
    return intercept, slope


@pytest.fixture(scope="module")
def settled_tank():
    """The default tank, exactly as shipped, after 4 simulated seconds (about a minute of wall time)."""
    sim = Simulation.from_scene("tank")
    start = sim.state
    sim.advance(4.0)
    return sim, start


def test_default_tank_has_at_least_8000_particles(settled_tank):
    sim, _ = settled_tank
    assert sim.particle_count >= 8000


def test_default_tank_settles(settled_tank):
    sim, start = settled_tank
    d = sim.diagnostics
    state = sim.state
    speed = np.linalg.norm(state.velocity, axis=1)
    depth = 0.15
    # at rest: typical speed well below the gravity-wave speed sqrt(g H) = 1.2 m/s
    assert np.percentile(speed, 99) < 0.05 * math.sqrt(G * depth)
    assert d["outside_count"] == 0
    assert d["nonfinite_count"] == 0
    # mass: particle count times mass unchanged
    assert sim.particle_count * sim.scene.config["particle_mass"] == pytest.approx(
        len(start.position) * sim.scene.config["particle_mass"], rel=0, abs=0)


def free_surface_height(state, half_x, half_y, spacing):
    """Height of the resting free surface away from the walls: top particle layer + half a spacing."""
    p = state.position
    mask = (np.abs(p[:, 0]) < half_x) & (np.abs(p[:, 1]) < half_y)
    return np.percentile(p[mask, 2], 99.5) + 0.5 * spacing


def test_default_tank_bottom_pressure_is_hydrostatic(settled_tank):
    """Bottom pressure (the interior pressure profile's fit, at z = 0) within 10% of rho_0 g H, H the
    settled free-surface height; and dp/dz within 10% of -rho_0 g.

    The seed's pressure force (p_i + p_j)/(2 rho_i rho_j) grad W is grad p / (2 rho) in the bulk, so in
    the seed's model the EOS pressure of a resting column is twice the hydrostatic value: the shipped
    tank therefore uses `pressure_gradient: monaghan` (grad p / rho)."""
    sim, _ = settled_tank
    config = sim.scene.config
    assert config["pressure_gradient"] == "monaghan"
    lx, ly = config["container"]["size"][:2]
    h = config["effective_radius"]
    state = sim.state
    depth = free_surface_height(state, lx / 2 - 2 * h, ly / 2 - 2 * h, config["particle_spacing"])
    assert 0.10 < depth < 0.16  # filled to 0.15 m; the seed's model settles a little lower
    bottom, slope = interior_pressure_fit(state, lx / 2 - 2 * h, ly / 2 - 2 * h, 2 * h, depth - 2 * h)
    assert bottom == pytest.approx(config["rest_density"] * G * depth, rel=0.10)
    assert -slope == pytest.approx(config["rest_density"] * G, rel=0.10)


def test_seed_pressure_form_doubles_the_hydrostatic_gradient():
    """The seed's own form, kept reproducible: a resting column has d p/dz = -2 rho g (to 10%; the
    bulk needs the default resolution, at 1.5 cm spacing the fit over two layers gives 1.74)."""
    sim = Simulation.from_scene("tank", {"pressure_gradient": "muller2003"})
    sim.advance(3.0)
    config = sim.scene.config
    lx, ly = config["container"]["size"][:2]
    depth = sim.particle_count * config["particle_mass"] / (config["rest_density"] * lx * ly)
    h = config["effective_radius"]
    _, slope = interior_pressure_fit(sim.state, lx / 2 - 2 * h, ly / 2 - 2 * h, 2 * h, depth - 2 * h)
    assert -slope == pytest.approx(2 * config["rest_density"] * G, rel=0.10)


def wall_heights(position, lx, band):
    """Fluid height (top 2% of z) near the low (+x) and high (-x) walls."""
    low = position[position[:, 0] > lx / 2 - band, 2]
    high = position[position[:, 0] < -lx / 2 + band, 2]
    return np.percentile(low, 98), np.percentile(high, 98)


def test_tilted_gravity_moves_fluid_to_low_side():
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.015, "time_step": 0.0008})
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


def run_steps(threads, steps=60):
    previous = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        sim = Simulation.from_scene("tank", {"particle_spacing": 0.015})
        for _ in range(steps):
            sim.step()
        return sim.state
    finally:
        numba.set_num_threads(previous)


def test_stepping_is_deterministic_for_any_thread_count():
    """Each particle's sums run in a fixed order (cell-sorted, serial counting sort), so the same start
    gives identical arrays, also between 1 and all threads."""
    first = run_steps(numba.config.NUMBA_NUM_THREADS)
    second = run_steps(numba.config.NUMBA_NUM_THREADS)
    single = run_steps(1)
    for name in ("position", "velocity", "density", "pressure"):
        assert np.array_equal(getattr(first, name), getattr(second, name)), name
        assert np.array_equal(getattr(first, name), getattr(single, name)), name
