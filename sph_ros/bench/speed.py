"""Speed of the whole solver step (neighbour search included), compile time apart."""
import time

from ..simulation import Simulation

# (label, scene, overrides): the default tank, then the tank refined to about 10k, 50k and 200k particles
SPEED_CASES = [
    ("tank", "tank", {}),
    ("10k", "tank", {"particle_spacing": 0.0106}),
    ("50k", "tank", {"particle_spacing": 0.0062}),
    ("200k", "tank", {"particle_spacing": 0.0039}),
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
        "rtf": (steps * sim.time_step) / wall_s,
    }
