"""Every shipped scene runs with every solver when only `solver` is changed: the per-solver keys
follow the solver (the scene's `solvers` sections, else the solver's defaults), so the run stays
finite, keeps every particle and comes to rest (or, for a dam break, flows no faster than gravity
allows). Small resolutions (a particle_spacing override), a fraction of a second, guard off."""
import math

import numpy as np
import pytest

from sph_ros.scene import list_presets, load_scene
from sph_ros.scene.schema import SOLVERS
from sph_ros.simulation import Simulation

# particle_spacing of each preset's small run (a few hundred to 1500 particles); None: its own
SPACING = {"tank": 0.02, "tank_accurate": 0.02, "sealed_tank": 0.02, "glass": 0.007, "l_tank": 0.0125, "bottle": 0.006,
           "dam_break": None, "hydrostatic": 0.01, "sloshing": 0.01, "splash_dam_break": 0.1,
           "spun_glass": 0.007}
# scenes whose fluid is released to flow (the others start at rest)
DAM_BREAKS = ("dam_break", "splash_dam_break")
DURATION = 0.3  # s


def test_every_preset_has_a_small_run():
    """Each shipped preset is in this matrix (a new preset is tested here too)."""
    assert set(list_presets()) == set(SPACING)


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("scene", sorted(SPACING))
def test_switching_the_solver_alone_runs_at_rest(scene, solver):
    """The preset with only `solver` (and the spacing) changed stays finite and loses no particle;
    at the end the bulk (99% of the particles) moves at under half the free-fall speed over the
    fluid's height (expected_max_speed, sqrt(2 g H)) and none faster than twice that (a dam break:
    1.5 and 2 times). wcsph and dfsph never exceed twice that speed; the seed's model (muller2003)
    starts with a jolt at the free surface, where its negative pressures pull the thinned corners
    in, and is held to its speed bound (speed_of_sound) alone."""
    overrides = {"solver": solver}
    if SPACING[scene] is not None:
        overrides["particle_spacing"] = SPACING[scene]
    sim = Simulation.from_scene(scene, overrides)
    config = sim.scene.config
    count = sim.particle_count
    assert 200 <= count <= 1600
    fastest = 0.0
    while sim.time < DURATION:
        sim.step()
        velocity = sim.raw_state.velocity
        fastest = max(fastest, float(np.sqrt(np.einsum("ij,ij->j", velocity, velocity)).max()))
    state = sim.state
    assert np.isfinite(state.position).all() and np.isfinite(state.velocity).all()
    assert sim.particle_count == count and sim.spilled_count == 0 and sim.leaked_count == 0
    speed = np.linalg.norm(state.velocity, axis=1)
    free_fall = config["expected_max_speed"]
    bulk = np.percentile(speed, 99)
    print(f"\n{scene} {solver}: {count} particles, {sim.step_count} steps; fastest {fastest:.3f} m/s, "
          f"at the end {speed.max():.3f} m/s, 99th percentile {bulk:.3f} (free fall {free_fall:.3g})")
    assert bulk < (1.5 if scene in DAM_BREAKS else 0.5) * free_fall
    assert speed.max() < 2.0 * free_fall
    assert fastest < (config["speed_of_sound"] if solver == "muller2003" else 2.0 * free_fall)


def test_the_shipped_tank_with_muller2003_alone_passes_its_old_blow_up():
    """The default tank with only solver: muller2003 (-p scene_overrides.solver:=muller2003) runs
    past the 24th step, where the top level's dfsph viscosity of 0 used to blow it up, and keeps
    every particle."""
    sim = Simulation.from_scene("tank", {"solver": "muller2003"})
    config = sim.scene.config
    assert config["viscosity"] > 0.0 and config["solvers"]["dfsph"]["viscosity"] == 0.0
    for _ in range(60):
        sim.step()
    speed = np.linalg.norm(sim.state.velocity, axis=1)
    assert sim.particle_count == 8000 and np.isfinite(speed).all()
    assert speed.max() < 0.5 * sim.scene.config["speed_of_sound"]


def test_the_tank_takes_the_seed_models_settings_from_its_section():
    """Switching the tank to muller2003 takes solvers.muller2003's settings and the schema's
    muller2003 defaults, not the top level's dfsph settings, which the resolved scene keeps under
    solvers.dfsph."""
    seed = load_scene("tank", {"solver": "muller2003"})
    section = load_scene("tank")["solvers"]["muller2003"]
    assert {key: seed[key] for key in section} == section
    assert seed["force_factor"] == 0.25 and seed["kernel"] == "muller2003"
    assert seed["dfsph"]["density_tolerance"] == 0.001  # the default: the tank's 0.004 is dfsph's
    # the resolved scene keeps dfsph's settings for a run of dfsph, and loads back to the same
    assert seed["solvers"]["dfsph"]["dfsph"] == {"density_tolerance": 0.004, "min_iterations": 1,
                                                  "min_divergence_iterations": 1}
    assert "muller2003" not in seed["solvers"]
    assert load_scene(seed) == seed


def test_an_override_wins_over_the_section():
    """An override of a per-solver key applies to the run whatever the sections say."""
    config = load_scene("tank", {"solver": "muller2003", "viscosity": 0.003, "time_step": 0.0005})
    assert config["viscosity"] == 0.003 and config["time_step"] == 0.0005
    config = load_scene("tank", {"solver": "wcsph", "force_factor": 0.2,
                                 "dfsph.density_tolerance": 0.003})
    assert config["force_factor"] == 0.2 and config["dfsph"]["density_tolerance"] == 0.003


def test_a_scene_without_settings_for_the_solver_is_refused_naming_them():
    """A scene written for dfsph with no muller2003 section, switched to muller2003, is refused
    with one message that names every key muller2003 needs and where to give them."""
    raw = load_scene("tank")
    raw["solvers"] = {}
    with pytest.raises(ValueError) as info:
        load_scene(raw, {"solver": "muller2003"})
    message = str(info.value)
    assert "key 'viscosity': missing; solver muller2003 needs it (and gas_constant, time_step)" in message
    assert "under solvers.muller2003" in message and "own solver dfsph" in message


@pytest.mark.parametrize("section, words", [
    ({"muller2003": {"rest_density": 900.0}}, "key 'solvers.muller2003.rest_density': is not a "
                                              "per-solver setting: give it at the top level"),
    ({"muller2003": {"viscosty": 0.002}}, "did you mean 'viscosity'?"),
    ({"pcisph": {"viscosity": 0.002}}, "key 'solvers.pcisph': unknown key"),
    ({"wcsph": {"cfl_factor": 2.0}}, "key 'solvers.wcsph.cfl_factor': must be in (0, 1]"),
    ({"dfsph": {"dfsph": {"density_tolerance": "tight"}}},
     "key 'solvers.dfsph.dfsph.density_tolerance': must be a number"),
    ({"dfsph": [1, 2]}, "key 'solvers.dfsph': must be a mapping"),
])
def test_bad_sections_are_refused_naming_the_key(section, words):
    """A section's keys are checked whichever solver runs: each bad one names its dotted key."""
    raw = load_scene("tank")
    raw["solvers"] = section
    with pytest.raises(ValueError) as info:
        load_scene(raw)
    assert words in str(info.value)


def test_a_section_value_that_breaks_a_rule_is_named_as_written(tmp_path):
    """An error about a value taken from a section names the section's key and its line."""
    text = "\n".join([
        "container: {shape: box, size: [0.2, 0.1, 0.1], wall_thickness: 0.01}",
        "fluid: [{box: {min: [-0.1, -0.05, 0.0], max: [0.1, 0.05, 0.05]}}]",
        "particle_spacing: 0.01",
        "solver: dfsph",
        "solvers:",
        "  wcsph:",
        "    time_step_min: 0.01",
        "    time_step_max: 0.001",
    ])
    path = tmp_path / "s.yaml"
    path.write_text(text + "\n")
    load_scene(str(path))  # dfsph runs: the wcsph section is checked but not applied
    with pytest.raises(ValueError) as info:
        load_scene(str(path), {"solver": "wcsph"})
    assert "key 'solvers.wcsph.time_step_min': must not exceed time_step_max" in str(info.value)
    assert info.value.line == 7
    assert math.isclose(load_scene(str(path))["time_step_max"], 0.005)
