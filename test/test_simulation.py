"""The Python API: solvers built from the scene, time-step control, diagnostics, reset, blow-ups
and spilled particles."""
import inspect
import math

import numpy as np
import pytest

from sph_ros.bench.speed import DEEP_TANK_FLUID
from sph_ros.core import passes
from sph_ros.core.grid import NeighbourGrid
from sph_ros.core.state import ParticleState
from sph_ros.core.timestep import TimeStepControl
from sph_ros.scene import SceneError, build_scene, load_scene
from sph_ros.simulation import Simulation, SimulationUnstable


def test_adaptive_time_step_conditions():
    """The adaptive step is the smallest of the CFL, force and viscous conditions within its
    bounds; a fixed step stays fixed."""
    control = TimeStepControl(adaptive=True, fixed=0.001, cfl_factor=0.2, minimum=1e-6, maximum=0.005,
                              support=0.02, speed_of_sound=14.0, kinematic_viscosity=1e-3)
    assert control.step(1.0, 0.0) == pytest.approx(0.2 * 0.02 / 15.0)  # CFL
    force = TimeStepControl(True, 0.001, 0.2, 1e-6, 0.005, 0.02, 0.0, 0.0, force_factor=0.25)
    assert force.step(0.0, 1e4) == pytest.approx(0.25 * math.sqrt(0.02 / 1e4))  # force
    viscous = TimeStepControl(True, 0.001, 0.2, 1e-6, 0.005, 0.02, 0.0, 0.1)
    assert viscous.step(0.0, 0.0) == pytest.approx(0.125 * 0.02**2 / 0.1)  # viscous
    assert TimeStepControl(True, 0.001, 0.2, 1e-6, 0.005, 0.02, 0.0, 0.0).step(0.0, 0.0) == 0.005
    wall = TimeStepControl(True, 0.001, 0.2, 1e-6, 0.005, 0.02, 0.0, 0.0, max_displacement=0.002)
    assert wall.step(2.0, 0.0) == pytest.approx(0.002 / 2.0)  # the wall: under CFL's 0.2 h / v
    assert TimeStepControl(False, 0.001, 0.2, 1e-6, 0.005, 0.02, 14.0, 0.0).step(5.0, 1e6) == 0.001


def test_scene_keys_of_the_solvers():
    """Each solver gets its kernel, walls and step defaults from the scene, and combinations it
    cannot run are refused."""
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
    """dfsph computes no viscous term in a scene without viscosity, computes it in the
    divergence-free solve in a scene with one, and runs its viscous pass only without that solve."""
    calls, solves = [], []
    original, jacobi = passes.viscous_accelerations_from_gradients, passes.dfsph_jacobi
    signature = inspect.signature(jacobi.py_func)

    def solve(*arguments):
        named = signature.bind(*arguments).arguments
        solves.append((named["system"].divergence, named["viscous_enabled"]))
        return jacobi(*arguments)
    monkeypatch.setattr(passes, "viscous_accelerations_from_gradients",
                        lambda *a: calls.append(1) or original(*a))
    monkeypatch.setattr(passes, "dfsph_jacobi", solve)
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


def test_every_solver_is_built_from_its_registry_entry():
    """Each scene `solver` has one `simulation.SOLVERS` entry, whose constructor makes that solver's
    parameter class, a `SolverParameters`, with h from the scene's effective_radius."""
    from sph_ros import simulation
    from sph_ros.core.solvers import SolverParameters
    from sph_ros.scene import schema

    assert set(simulation.SOLVERS) == set(schema.SOLVERS)
    for name, kind in simulation.SOLVERS.items():
        sim = Simulation.from_scene("tank", {"solver": name, "particle_spacing": 0.02})
        parameters = sim.solver.parameters
        assert type(sim.solver) is kind.solver and type(parameters) is kind.parameters
        assert isinstance(parameters, SolverParameters)
        assert parameters.support == sim.scene.config["effective_radius"]
        assert isinstance(parameters.time_step, TimeStepControl)
    with pytest.raises(ValueError, match="unknown solver"):
        simulation.solver_parameters({"solver": "sph2099"})


def test_diagnostics_report_the_adaptive_step_and_iterations():
    """Diagnostics report the adaptive step taken, dfsph's iterations and its converged error."""
    sim = Simulation.from_scene("dam_break", {"solver": "dfsph"})
    dts = [sim.step() for _ in range(3)]
    d = sim.diagnostics
    assert d["dt"] == dts[-1] and sim.time == pytest.approx(sum(dts))
    assert d["density_iterations"] >= 2 and d["divergence_iterations"] >= 2
    assert d["solver_density_error"] <= sim.scene.config["dfsph"]["density_tolerance"]
    # the velocity CFL: the step grows no larger than 0.2 h / v_max (and the force condition)
    h = sim.scene.config["effective_radius"]
    assert dts[-1] <= 0.1 * math.sqrt(h / 9.81) + 1e-12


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


def test_a_blown_up_run_stops_with_the_reason():
    """A run that blows up (the 15 cm tank at 10 ms steps, force_factor 1 and a 0.5% density
    tolerance) stops at the step that leaves a particle faster than speed_of_sound with a
    SimulationUnstable naming the speed, the bound and the keys to change."""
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


def test_a_step_crosses_at_most_a_share_of_the_thinnest_wall():
    """The wall condition comes from the scene's container: the open tank's 1 cm walls, the glass's
    thinner of wall and base, none for a closed box or a mesh that encloses the fluid."""
    from sph_ros.simulation import WALL_STEP_SHARE

    def limit(scene, overrides=None):
        return Simulation.from_scene(scene, overrides).solver.parameters.time_step.max_displacement

    assert limit("tank") == pytest.approx(WALL_STEP_SHARE * 0.01)
    assert limit("glass") == pytest.approx(WALL_STEP_SHARE * 0.004)
    assert limit("glass", {"container.wall_thickness": 0.02}) == pytest.approx(WALL_STEP_SHARE * 0.01)
    assert limit("sealed_tank") == 0.0 and limit("bottle") == 0.0


def test_fluid_that_leaves_the_container_is_removed_and_counted():
    """The tank (2 cm spacing, walls half a spacing thick) shaken sideways near its first mode spills
    over the rim: the particles that leave it are removed and counted as spilled, none as leaked
    (no step crosses half a wall), none is left outside, and the run goes on."""
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02})
    start = sim.particle_count
    checks = 0
    while sim.time < 2.0:
        sim.gravity = (6.0 * math.sin(2.0 * math.pi * 1.26 * sim.time), 0.0, -9.81)
        sim.step()
        if sim.step_count % 20 == 0:
            d = sim.diagnostics
            assert d["outside_count"] == 0 and d["leaked_count"] == 0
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

