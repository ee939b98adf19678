"""Speed of the whole solver step (neighbour search included), compile time apart."""
import resource
import time

import numpy as np

from ..simulation import Simulation

_TANK_FIELD = {"container.sdf_cell_size": 0.005}
# A 15 cm deep fill of the tank (0.4 x 0.2 x 0.15 m of water) with dfsph's default 0.1% tolerance:
# the refined tanks and the terms' tank use it, so that their figures compare with each other (and
# with those in docs/speed_notes.md).
DEEP_TANK_FLUID = [{"box": {"min": [-0.2, -0.1, 0.0], "max": [0.2, 0.1, 0.15]}}]
_DEEP_WATER = {"fluid": DEEP_TANK_FLUID, "dfsph.density_tolerance": 0.001, **_TANK_FIELD}


# (label, scene, overrides): the default (live) tank, the accurate one and the tank on pbf, then the
# tank refined from 12k to 1M particles (spacings that divide its 0.4 x 0.2 x 0.15 m of water,
# `_DEEP_WATER`, so the wall particles continue the lattice), the 50k tank with each solver, and
# SPlisHSPlasH's dam break (`--peer` times SPlisHSPlasH itself)
def _refined_tank(cells_along_x, solver="muller2003"):
    """The tank with `cells_along_x` particles across its 0.4 m, its fixed time step (muller2003) or
    its largest step (dfsph) scaled with the spacing (the CFL limit ~ h), since a refined tank
    at the coarse tank's largest step blows up (docs/node_design.md, "Refined tanks")."""
    spacing = 0.4 / cells_along_x
    overrides = {"solver": solver, "particle_spacing": spacing, **_DEEP_WATER}
    if solver == "muller2003":  # the tank's seed-model settings (config/scenes/tank.yaml)
        overrides.update(time_step=0.001 * spacing / 0.01, viscosity=0.002)
    if solver == "dfsph":
        overrides.update(time_step_max=0.005 * spacing / 0.01)
    return overrides


SPEED_CASES = [
    ("tank", "tank", _TANK_FIELD),
    ("tank accurate", "tank_accurate", _TANK_FIELD),
    ("tank pbf", "tank", {**_TANK_FIELD, "solver": "pbf"}),
    ("12k", "tank", _refined_tank(40)),
    ("50k", "tank", _refined_tank(64)),
    ("50k wcsph", "tank", _refined_tank(64, "wcsph")),
    ("50k dfsph", "tank", _refined_tank(64, "dfsph")),
    ("166k", "tank", _refined_tank(96)),
    ("1M", "tank", _refined_tank(176)),
    ("splash", "splash_dam_break", {}),
]

# "Model only what a scene needs": the tank (12k particles) (laminar viscosity off unless said), one
# term on or off at a time (`bench speed --terms`); a term that is off is skipped or has a zero factor.
_BASE = {"particle_spacing": 0.01, "viscosity": 0.0, **_DEEP_WATER}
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


def measure_speed(scene, overrides, min_seconds=3.0, min_steps=10, profile=False, sim_seconds=None):
    """Build `scene`, time its first step (JIT compile or cache load) apart, then step for at least
    `min_seconds` of wall time (with `sim_seconds`: until that much simulated time instead).
    Returns a dict of the issue-2 keys plus scene, rtf, the density error averaged over the run
    (sampled every 10 steps, outside the timing), dfsph's iterations per step, the process's peak
    memory so far, and with `profile` the per-pass breakdown (bench/profile.py)."""
    overrides = dict(overrides)
    started = time.perf_counter()
    sim = Simulation.from_scene(scene, overrides)
    build_s = time.perf_counter() - started
    started = time.perf_counter()
    sim.step()
    compile_s = time.perf_counter() - started
    steps = 0
    sim_start = sim.time
    wall_s = 0.0
    errors = []
    compressions = []
    iterations = [0, 0]
    solver = sim.solver

    def more():
        if sim_seconds is not None:
            return sim.time - sim_start < sim_seconds
        return steps < min_steps or wall_s < min_seconds

    while more():
        started = time.perf_counter()
        sim.step()
        wall_s += time.perf_counter() - started
        steps += 1
        iterations[0] += getattr(solver, "density_iterations", 0)
        iterations[1] += getattr(solver, "divergence_iterations", 0)
        if steps % 10 == 0:
            diagnostics = sim.diagnostics
            errors.append(diagnostics["density_error_avg"])
            compressions.append(diagnostics["compression_avg"])
    simulated = sim.time - sim_start
    result = {
        "scene": scene,
        "particles": sim.particle_count,
        "solver": solver.name,
        "particle_steps_per_s": sim.particle_count * steps / wall_s,
        "compile_s": compile_s,
        "build_s": build_s,
        "steps": steps,
        "wall_s": wall_s,
        "sim_s": simulated,
        "rtf": simulated / wall_s,
        "dt_s": simulated / steps,
        "density_error_avg": float(np.mean(errors)) if errors else sim.diagnostics["density_error_avg"],
        "compression_avg": float(np.mean(compressions)) if compressions else
        sim.diagnostics["compression_avg"],
        "peak_memory_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
    if solver.name in ("dfsph", "pbf"):
        result["density_iterations"] = iterations[0] / steps
    if solver.name == "dfsph":
        result["divergence_iterations"] = iterations[1] / steps
    if profile:
        from .profile import profile_steps

        result["profile_ms"] = profile_steps(sim, max(min_steps, min(steps, 200)))
    return result


def peer_splash(seconds=1.0, peers=None, venv=None):
    """SPlisHSPlasH's DamBreakModel timed by the shared peer script (../shared/peers), run twice
    (the first run builds its volume map) in a venv made by its setup_splash.sh: the second run's
    JSON (particles, steps, wall_s, sim_s, rtf). Raises RuntimeError naming what is missing."""
    import json
    import os
    import subprocess
    from pathlib import Path

    from .. import OPENMP_DEFAULTS

    peers = Path(peers or os.environ.get("SPH_PEERS",
                                         Path(__file__).resolve().parents[2].parent / "shared" / "peers"))
    script = peers / "splash_dambreak.py"
    if not script.is_file():
        raise RuntimeError(f"peer script {script} not found (set SPH_PEERS to ../shared/peers)")
    setup = subprocess.run(["bash", str(peers / "setup_splash.sh")], capture_output=True, text=True,
                           env={**os.environ, **({"SPLASH_VENV": venv} if venv else {})})
    if setup.returncode != 0:
        raise RuntimeError(f"{peers / 'setup_splash.sh'} failed: {setup.stderr.strip()[-500:]}")
    python = Path(setup.stdout.strip().splitlines()[-1]) / "bin" / "python"
    # the peer's OpenMP waits as it would on its own, not as `sph_ros` set ours
    environment = {k: v for k, v in os.environ.items() if k not in OPENMP_DEFAULTS}
    result = None
    for _ in range(2):
        run = subprocess.run([str(python), str(script), str(seconds)], capture_output=True, text=True,
                             env=environment)
        if run.returncode != 0:
            raise RuntimeError(f"{script} failed: {run.stderr.strip()[-500:]}")
        lines = [line for line in run.stdout.splitlines() if line.startswith("{")]
        if not lines:
            raise RuntimeError(f"{script} printed no JSON line: {run.stdout.strip()[-300:]}")
        result = json.loads(lines[-1])
    return result
