"""Validation cases of surface tension (issue 30), registered in `cases.CASES`, so `run_case`,
`bench accuracy` and `bench report` run them as the others. Both start from a cube of water
`CUBE_SIDE` wide (`resolution` particles per side) in zero gravity, in a closed box whose walls it
never reaches, with the scene key surface_tension of `model` (default akinci2013) and sigma =
`WATER_SIGMA`:

- `cube_to_sphere`: the cube, free, relaxes towards a sphere. Shape measure: the mean distance
  from the centre of mass of the outermost `OUTER_SHARE` of the particles over R_s = R - s/2 (the
  outer particles' radius in a sphere of the same volume, R from N m / rho_0; s the spacing), minus
  1: `corner_excess`, well above 0 for the cube, about 0 for a sphere. Error: its value at the end;
  metrics also give it over time and the radius-of-gyration ratio R_g / (sqrt(3/5) R).
- `laplace_droplet`: that cube and one 1.5 times as wide at the same spacing, their velocities
  relaxed while they settle into drops, then free: the pressure inside (r < R / 2) against
  Laplace's dp = 2 sigma / R, through the effective sigma of the two (`run_laplace_droplet`).

Figures and commands: docs/surface_tension.md.
"""
import numpy as np

from ..simulation import Simulation
from . import cases
from .cases import Run, _result, _solver_overrides

WATER_SIGMA = 0.0728  # N/m, water at 20 C
CUBE_SIDE = 0.008  # m
BOX_SIDE = 0.03  # m, the closed container around it
OUTER_SHARE = 0.05
# c0 (m/s) far above the capillary speeds sqrt(sigma / (rho_0 R)); dfsph's and pbf's artificial
# viscosity takes it too (alpha c0), so it sets their damping
SOUND_SPEED = 2.0
# wcsph's c0 (m/s): its density must stay near rho_0 under the cohesion's bulk pressure, the pair
# force's virial (16/3)(J_3 / J) sigma / h (docs/surface_tension.md), so rho_0 c0^2 / 7 well above it
WCSPH_SOUND_SPEED = 5.0
MULLER2003_STEP = 1e-4  # s, the seed model's fixed step in these cases


def _drop_overrides(solver, resolution, model, overrides):
    spacing = CUBE_SIDE / resolution
    half = 0.5 * CUBE_SIDE
    centre = 0.5 * BOX_SIDE
    extra = {
        "particle_spacing": spacing, "gravity": [0.0, 0.0, 0.0],
        "container.size": [BOX_SIDE, BOX_SIDE, BOX_SIDE], "container.closed": True,
        "container.wall_thickness": 2 * spacing,
        "fluid[0].box.min": [-half, -half, centre - half],
        "fluid[0].box.max": [half, half, centre + half],
        "surface_tension": {"model": model, "coefficient": WATER_SIGMA},
        "speed_of_sound": WCSPH_SOUND_SPEED if solver == "wcsph" else SOUND_SPEED,
    }
    if solver == "muller2003":
        # a free drop's outer particles lack neighbours: the seed's p = C (rho - rho_0) would pull
        # them in far harder than the tension does
        extra.update({"time_step": MULLER2003_STEP, "clamp_negative_pressure": True})
    return _solver_overrides(solver, {**extra, **(overrides or {})})


def _radii(state):
    x = state.position
    centre = x.mean(axis=1, keepdims=True)
    return np.sqrt(((x - centre) ** 2).sum(axis=0))


def drop_radius(sim):
    """R (m) of the sphere of the particles' rest volume N m / rho_0."""
    config = sim.scene.config
    volume = sim.particle_count * config["particle_mass"] / config["rest_density"]
    return (3.0 * volume / (4.0 * np.pi)) ** (1.0 / 3.0)


def corner_excess(radii, radius, spacing):
    """The outermost OUTER_SHARE's mean radius over R - s/2, minus 1 (see the module's text)."""
    outer = np.sort(radii)[-max(4, int(OUTER_SHARE * radii.size)):]
    return float(outer.mean() / (radius - 0.5 * spacing) - 1.0)


def run_cube_to_sphere(solver, resolution=8, overrides=None, model="akinci2013", duration=0.2):
    """The free cube for `duration` s (several capillary times sqrt(rho_0 R^3 / sigma)); see the
    module's text."""
    overrides = _drop_overrides(solver, resolution, model, overrides)
    sim = Simulation.from_scene("sloshing", overrides)
    spacing = sim.scene.config["particle_spacing"]
    radius = drop_radius(sim)
    start = corner_excess(_radii(sim.raw_state), radius, spacing)
    history = []

    def observe(s):
        if s.step_count % 10 == 0:
            history.append((s.time, corner_excess(_radii(s.raw_state), radius, spacing)))

    run = Run(sim, duration, observe=observe).go()
    radii = _radii(sim.raw_state)
    end = corner_excess(radii, radius, spacing)
    times = np.array([t for t, _ in history])
    excess = np.array([e for _, e in history])
    below = times[excess < 0.5 * start]
    metrics = {
        "corner_excess_start": start, "corner_excess_end": end,
        "corner_excess_min": float(excess.min()) if excess.size else end,
        "half_time": float(below[0]) if below.size else float("nan"),
        "gyration_ratio": float(np.sqrt((radii ** 2).mean()) / (np.sqrt(0.6) * radius)),
        "radius": radius,
    }
    for fraction in (0.25, 0.5, 0.75):
        near = np.argmin(abs(times - fraction * duration)) if times.size else None
        metrics[f"corner_excess_{fraction:g}"] = float(excess[near]) if near is not None else end
    return _result("cube_to_sphere", sim, run, spacing, metrics, abs(end), "corner_excess", overrides)


def inner_pressure(sim, radius):
    """The mean pressure (Pa) of the particles within radius / 2 of the centre of mass."""
    state = sim.raw_state
    return float(state.pressure[_radii(state) < 0.5 * radius].mean())


def settled_drop(solver, resolution, overrides, model, side, settle, window, damping):
    """(inner pressure averaged over `window` s, R, the run, its sim, its overrides) of a cube
    `side` m wide at spacing CUBE_SIDE / resolution, settled over `settle` s with velocities
    relaxing at time constant `damping` s, then free."""
    spacing = CUBE_SIDE / resolution
    drop = dict(overrides or {})
    half = 0.5 * side
    centre = 0.5 * BOX_SIDE
    drop.setdefault("fluid[0].box.min", [-half, -half, centre - half])
    drop.setdefault("fluid[0].box.max", [half, half, centre + half])
    drop = _drop_overrides(solver, resolution, model, drop)
    drop["particle_spacing"] = spacing
    sim = Simulation.from_scene("sloshing", drop)
    radius = drop_radius(sim)
    samples = []

    def observe(s):
        if s.time >= settle and s.step_count % 2 == 0:
            samples.append(inner_pressure(s, radius))

    run = Run(sim, settle + window, observe=observe, damping=(settle, damping)).go()
    return float(np.mean(samples)), radius, run, sim, drop


def run_laplace_droplet(solver, resolution=8, overrides=None, model="akinci2013", settle=0.25,
                        window=0.1, damping=0.01, ratio=1.5):
    """Two drops at one spacing, cubes of `resolution` and `ratio` x `resolution` particles a side,
    each settled over `settle` s (velocities relaxing with time constant `damping` s), then free for
    `window` s, over which the inner pressure (r < R / 2) is averaged. The SPH tension models also
    press on a flat surface (their one-sided sums at the surface do not cancel), which adds a
    pressure p_0 that does not depend on R: p = p_0 + 2 sigma_eff / R, so the two drops give
    sigma_eff = (p_1 - p_2) / (2 (1 / R_1 - 1 / R_2)). Error: |sigma_eff / sigma - 1|; metrics also
    give the small drop's raw p_1 against 2 sigma / R_1 and the offset p_0."""
    big = int(round(ratio * resolution))
    side = CUBE_SIDE * big / resolution
    small_p, small_r, run, sim, used = settled_drop(solver, resolution, overrides, model, CUBE_SIDE,
                                                    settle, window, damping)
    big_p, big_r, big_run, big_sim, _ = settled_drop(solver, resolution, overrides, model, side,
                                                      settle, window, damping)
    sigma_eff = (small_p - big_p) / (2.0 * (1.0 / small_r - 1.0 / big_r))
    laplace = 2.0 * WATER_SIGMA / small_r
    metrics = {
        "sigma_effective": sigma_eff, "sigma_error": abs(sigma_eff / WATER_SIGMA - 1.0),
        "pressure_small": small_p, "pressure_large": big_p, "radius_small": small_r,
        "radius_large": big_r, "laplace_small": laplace,
        "raw_laplace_error": abs(small_p / laplace - 1.0),
        "offset_pressure": small_p - 2.0 * sigma_eff / small_r,
        "corner_excess_small": corner_excess(_radii(sim.raw_state), small_r,
                                             sim.scene.config["particle_spacing"]),
        "speed_max_small": float(np.sqrt((sim.raw_state.velocity ** 2).sum(axis=0)).max()),
        "wall_s_large": big_run.wall_s, "particles_large": big_sim.particle_count,
    }
    return _result("laplace_droplet", sim, run, CUBE_SIDE / resolution, metrics,
                   metrics["sigma_error"], "sigma_error", used)


TENSION_CASES = {"cube_to_sphere": run_cube_to_sphere, "laplace_droplet": run_laplace_droplet}
cases.CASES.update(TENSION_CASES)
