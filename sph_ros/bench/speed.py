"""Speed of the whole solver step (neighbour search included), compile time apart."""
import time

from ..simulation import Simulation

# (label, scene, overrides): the default tank, then the tank refined to about 10k, 50k and 200k particles
def _refined_tank(spacing):
    """The tank at another particle spacing, its time step scaled with it (the CFL limit ~ h)."""
    return {"particle_spacing": spacing, "time_step": 0.001 * spacing / 0.01}


SPEED_CASES = [
    ("tank", "tank", {}),
    ("10k", "tank", _refined_tank(0.0106)),
    ("50k", "tank", _refined_tank(0.0062)),
    ("200k", "tank", _refined_tank(0.0039)),
]

# "Model only what a scene needs": the tank at 10k particles (laminar viscosity off unless said), one
# term on or off at a time (`bench speed --terms`); a term that is off is not computed.
_BASE = {"particle_spacing": 0.0106, "viscosity": 0.0}
TERM_CASES = [
    ("wcsph", "tank", {"solver": "wcsph", **_BASE}),
    ("wcsph -AV", "tank", {"solver": "wcsph", **_BASE, "artificial_viscosity": 0.0}),
    ("wcsph +nu", "tank", {"solver": "wcsph", **{**_BASE, "viscosity": 1e-3}}),
    ("wcsph +dSPH", "tank", {"solver": "wcsph", **_BASE, "density_diffusion": 0.1}),
    ("wcsph -walls", "tank", {"solver": "wcsph", **_BASE, "boundary": "collision"}),
    ("dfsph", "tank", {"solver": "dfsph", **_BASE}),
    ("dfsph -AV", "tank", {"solver": "dfsph", **_BASE, "artificial_viscosity": 0.0}),
    ("dfsph -div", "tank", {"solver": "dfsph", **_BASE, "dfsph.divergence_solver": False}),
]


def measure_speed(scene, overrides, min_seconds=3.0, min_steps=10):
    """Build `scene`, time its first step (JIT compile or cache load) apart, then step for at least
    `min_seconds` of wall time. Returns a dict of the issue-2 keys plus scene and timing details."""
    overrides = dict(overrides)
    overrides.setdefault("container.sdf_cell_size", 0.005)
    started = time.perf_counter()
    sim = Simulation.from_scene(scene, overrides)
    build_s = time.perf_counter() - started
    started = time.perf_counter()
    sim.step()
    compile_s = time.perf_counter() - started
    steps = 0
    sim_start = sim.time
    started = time.perf_counter()
    while steps < min_steps or time.perf_counter() - started < min_seconds:
        sim.step()
        steps += 1
    wall_s = time.perf_counter() - started
    return {
        "scene": scene,
        "particles": sim.particle_count,
        "solver": sim.solver.name,
        "particle_steps_per_s": sim.particle_count * steps / wall_s,
        "compile_s": compile_s,
        "build_s": build_s,
        "steps": steps,
        "wall_s": wall_s,
        "rtf": (sim.time - sim_start) / wall_s,
        "dt_s": (sim.time - sim_start) / steps,
        "density_error_avg": sim.diagnostics["density_error_avg"],
        "compression_avg": sim.diagnostics["compression_avg"],
    }
