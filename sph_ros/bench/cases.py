"""Validation cases: a scene, a schedule of gravity, what is observed while it runs, and the errors
against analytic or published values (../shared/reference, copied into config/reference).

    result = run_case("dam_break", "wcsph", resolution=16)
    result["error"], result["metrics"]["front_error_shifted"], result["wall_s"]

Every run times its first step apart (JIT compile or cache load) and reports `wall_s` (the wall time
of the other steps), `sim_s` (simulated seconds), `rtf` = sim_s / wall_s, the density error over the
run (average and maximum of |rho - rho_0| / rho_0 and of the compression max(rho - rho_0, 0) / rho_0,
sampled every few steps) and the case's own metrics. `error` is each case's headline metric:
hydrostatic: bottom-pressure error; dam_break: front error with the best time shift; sloshing:
first-mode frequency error.
"""
import csv
import math
import time
from pathlib import Path

import numpy as np

from ..core.diagnostics import compression, density_error
from ..simulation import Simulation

G = 9.81
SOLVERS = ("muller2003", "wcsph", "dfsph", "pbf")

# Settings of the seed's model where a validation scene leaves them out (as the shipped tank's).
MULLER2003_SETTINGS = {"gas_constant": 50.0, "viscosity": 0.002, "pressure_gradient": "monaghan"}


def reference_dir():
    """The folder of the published reference data (config/reference)."""
    from ..scene import config_dir

    return Path(config_dir()) / "reference"


def read_reference(name):
    """Columns of a reference CSV (lines starting with # are comments) as a dict of float arrays (a
    column that is not numeric stays a list of strings). A row with more fields than the header
    (an unquoted comma in its first, text, column) has its leading fields joined back into it."""
    with open(reference_dir() / name, newline="") as handle:
        lines = [line for line in handle if not line.startswith("#") and line.strip()]
    rows = list(csv.reader(lines))
    header, body = rows[0], rows[1:]
    fixed = []
    for row in body:
        extra = len(row) - len(header)
        fixed.append([",".join(row[:extra + 1])] + row[extra + 1:] if extra > 0 else row)
    columns = {}
    for index, key in enumerate(header):
        values = [row[index] for row in fixed]
        try:
            columns[key] = np.array([float(v) for v in values])
        except ValueError:
            columns[key] = values
    return columns


class Run:
    """Steps a simulation to `duration` simulated seconds under a gravity schedule, calling
    `observe(sim)` after every step, and records timing and the density error."""

    def __init__(self, sim, duration, gravity=None, observe=None, density_every=5, damping=None):
        self.sim = sim
        self.duration = duration
        self.gravity = gravity
        self.observe = observe
        self.damping = damping  # (until_s, time constant s): velocities relax to rest while t < until
        self.density_every = density_every
        self.density_samples = []

    def _sample_density(self):
        state = self.sim.raw_state
        rest = self.sim.scene.config["rest_density"]
        average, maximum = density_error(state.density, rest)
        squeeze, squeeze_max = compression(state.density, rest)
        self.density_samples.append((average, maximum, squeeze, squeeze_max))

    def _one_step(self):
        if self.gravity is not None:
            self.sim.gravity = self.gravity(self.sim.time)
        dt = self.sim.step()
        if self.damping is not None and self.sim.time < self.damping[0]:
            self.sim.raw_state.velocity *= math.exp(-dt / self.damping[1])
        if self.observe is not None:
            self.observe(self.sim)
        if self.sim.step_count % self.density_every == 0:
            self._sample_density()

    def go(self):
        started = time.perf_counter()
        self._one_step()
        self.compile_s = time.perf_counter() - started
        started = time.perf_counter()
        while self.sim.time < self.duration - 1e-12:
            self._one_step()
        self.wall_s = time.perf_counter() - started
        self.sim_s = self.sim.time
        return self

    def figures(self):
        samples = np.array(self.density_samples) if self.density_samples else np.zeros((1, 4))
        steps = self.sim.step_count
        return {
            "wall_s": self.wall_s, "sim_s": self.sim_s, "compile_s": self.compile_s, "steps": steps,
            "rtf": self.sim_s / self.wall_s if self.wall_s > 0 else float("inf"),
            "dt_mean": self.sim_s / steps,
            "density_error_avg": float(samples[:, 0].mean()),
            "density_error_max": float(samples[:, 1].max()),
            "compression_avg": float(samples[:, 2].mean()),
            "compression_max": float(samples[:, 3].max()),
        }


def _result(case, sim, run, spacing, metrics, error, error_metric, overrides):
    config = sim.scene.config
    out = {
        "case": case, "solver": sim.solver.name, "kernel": config["kernel"],
        "boundary": config["boundary"], "particles": sim.particle_count, "spacing": spacing,
        "dt_mode": ("adaptive cfl %g" % config["cfl_factor"]) if config["adaptive_time_step"]
        else ("fixed %g" % config["time_step"]),
        "error": float(error), "error_metric": error_metric,
        "overrides": {k: v for k, v in overrides.items()},
    }
    out.update(run.figures())
    out["metrics"] = {k: float(v) for k, v in metrics.items()}
    return out


# Water's kinematic viscosity (m^2/s): the accurate solvers run the cases with it (the presets'
# viscosities are the seed model's, for stability); their artificial viscosity stays as the scene says.
WATER_VISCOSITY = 1.0e-6


def _solver_overrides(solver, extra):
    overrides = {"solver": solver}
    if solver == "muller2003":
        overrides.update(MULLER2003_SETTINGS)
    elif solver != "pbf":  # pbf's viscosity is its XSPH term (scene key pbf.xsph)
        overrides["viscosity"] = WATER_VISCOSITY
    overrides.update(extra or {})
    return overrides


def smooth_ramp(t, duration):
    """0 -> 1 over `duration` with zero slope at both ends (1 - cos)/2."""
    if t >= duration:
        return 1.0
    return 0.5 * (1.0 - math.cos(math.pi * t / duration))


# ---- 1. hydrostatic tank ------------------------------------------------------------------------

HYDROSTATIC_DEPTH = 0.1  # m, the fill of config/scenes/hydrostatic.yaml
HYDROSTATIC_WIDTH = 0.1  # m


def run_hydrostatic(solver, resolution=20, overrides=None, duration=0.8, ramp=0.3, damping=0.02):
    """Water `HYDROSTATIC_DEPTH` deep at rest, `resolution` particles per depth; gravity ramped in
    over `ramp` s (Adami et al. 2012) while velocities relax with time constant `damping` s (the
    usual settling of an initial condition), then held free for the rest of `duration`: the
    spurious motion at the end is the scheme's own. Read over the last quarter of the run:
    the interior pressure profile's fit p = a + b z against rho_0 g (H - z) (bottom error |a/(rho_0 g H)
    - 1|, slope error), the L2 error of all particles' pressure against rho_0 g (H - z) over rho_0 g H,
    the settled depth, and the spurious speed max |v| / sqrt(g H) at the end."""
    depth = HYDROSTATIC_DEPTH
    spacing = depth / resolution
    overrides = _solver_overrides(solver, {"particle_spacing": spacing, **(overrides or {})})
    if solver == "muller2003":
        overrides.setdefault("time_step", 0.05 * spacing)
    sim = Simulation.from_scene("hydrostatic", overrides)
    config = sim.scene.config
    rho0 = config["rest_density"]
    h = config["effective_radius"]
    samples = []

    def observe(s):
        if s.time >= 0.75 * duration:
            samples.append(_hydrostatic_profile(s, depth, h, rho0))

    run = Run(sim, duration, gravity=lambda t: (0.0, 0.0, -G * smooth_ramp(t, ramp)),
              observe=observe, density_every=5,
              damping=(ramp, damping) if damping else None).go()
    profile = np.array(samples).mean(axis=0)
    bottom, slope, l2, surface = profile
    speed = np.sqrt(np.einsum("ij,ij->j", sim.raw_state.velocity, sim.raw_state.velocity)).max()
    metrics = {
        "bottom_pressure_error": abs(bottom / (rho0 * G * depth) - 1.0),
        "pressure_slope_error": abs(-slope / (rho0 * G) - 1.0),
        "profile_l2_error": l2,
        "surface_height_error": abs(surface / depth - 1.0),
        "spurious_speed": speed / math.sqrt(G * depth),
    }
    return _result("hydrostatic", sim, run, spacing, metrics, metrics["bottom_pressure_error"],
                   "bottom_pressure_error", overrides)


def _hydrostatic_profile(sim, depth, h, rho0):
    state = sim.raw_state
    x, y, z = state.position
    pressure = state.pressure
    half = 0.5 * HYDROSTATIC_WIDTH - h
    interior = (np.abs(x) < half) & (np.abs(y) < half) & (z > h) & (z < depth - h)
    slope, bottom = np.polyfit(z[interior], pressure[interior], 1)
    exact = rho0 * G * (depth - z)
    l2 = math.sqrt(np.mean((pressure - exact) ** 2)) / (rho0 * G * depth)
    spacing = sim.scene.config["particle_spacing"]
    columns = (np.abs(x) < half) & (np.abs(y) < half)
    surface = np.percentile(z[columns], 99.0) + 0.5 * spacing
    return bottom, slope, l2, surface


# ---- 2. dam break (Martin & Moyce 1952, square column) -------------------------------------------

COLUMN = 0.05715  # a = 2.25 in, m


def dam_break_overrides(resolution):
    """The dam_break preset at `resolution` particles per column side a: a tank 6a long, 4 spacings
    wide (the column spans it: effectively 2D, free-slip walls), the column against the x = -3a wall."""
    a = COLUMN
    s = a / resolution
    width = 4 * s
    return {
        "particle_spacing": s,
        "container.size": [6 * a, width, 2 * a],
        "container.wall_thickness": 2 * s,
        "fluid[0].box.min": [-3 * a, -0.5 * width, 0.0],
        "fluid[0].box.max": [-2 * a, 0.5 * width, a],
        "time_step": 0.0002 * 16 / resolution,
    }


def run_dam_break(solver, resolution=16, overrides=None, t_end=3.3):
    """Front Z = x/a and residual height H = h/a at the back wall against Martin & Moyce, T = t
    sqrt(g/a) up to `t_end`. Errors: mean |Z - Z_exp| / Z_exp over the points with 0 < T <= 3, as
    simulated and with the one time shift (|shift| <= 0.5) that fits best; the same for the height."""
    a = COLUMN
    overrides = _solver_overrides(solver, {**dam_break_overrides(resolution), **(overrides or {})})
    sim = Simulation.from_scene("dam_break", overrides)
    s = sim.scene.config["particle_spacing"]
    wall = -3 * a
    scale = math.sqrt(G / a)
    history = []

    def observe(sim_):
        x = sim_.raw_state.position[0]
        z = sim_.raw_state.position[2]
        back = x < wall + s
        height = (z[back].max() + 0.5 * s) / a if back.any() else 0.0
        history.append((sim_.time * scale, (x.max() + 0.5 * s - wall) / a, height))

    observe(sim)
    run = Run(sim, t_end / scale, observe=observe).go()
    T, Z, H = np.array(history).T
    front = read_reference("martin_moyce_1952_n2_1_square.csv")
    height = read_reference("martin_moyce_1952_n2_1_square_height.csv")
    metrics = {}
    metrics["front_error"], _ = front_error(T, Z, front["T"], front["Z"], shift=False)
    metrics["front_error_shifted"], metrics["front_shift"] = front_error(T, Z, front["T"], front["Z"])
    metrics["height_error"], _ = front_error(T, H, height["tau"], height["H"], shift=False)
    metrics["front_Z_at_T3"] = float(np.interp(3.0, T, Z))
    return _result("dam_break", sim, run, s, metrics, metrics["front_error_shifted"],
                   "front_error_shifted", overrides)


def front_error(T, Z, T_exp, Z_exp, shift=True, max_shift=0.5, t_max=3.0):
    """(mean |Z(T_k + tau) - Z_k| / Z_k over the points 0 < T_k <= t_max, tau): tau = 0, or the
    shift in [-max_shift, max_shift] (steps of 0.001) that minimises the error. Before the run's
    start Z is taken as Z(0)."""
    use = (T_exp > 0.0) & (T_exp <= t_max)
    tk, zk = T_exp[use], Z_exp[use]

    def error(tau):
        return float(np.mean(np.abs(np.interp(tk + tau, T, Z) - zk) / zk))

    if not shift:
        return error(0.0), 0.0
    taus = np.arange(-max_shift, max_shift + 1e-9, 0.001)
    errors = [error(tau) if tk[-1] + tau <= T[-1] + 1e-9 else np.inf for tau in taus]
    best = int(np.argmin(errors))
    return errors[best], float(taus[best])


# ---- 3. sloshing ---------------------------------------------------------------------------------

SLOSH_LENGTH = 0.2  # m, tank length L of config/scenes/sloshing.yaml
SLOSH_DEPTH = 0.1  # m, still depth h (h / L = 0.5, as the reference's unit tank)
# m, the tank's width W (free-slip y-walls): the same tank at every resolution, 4 spacings at 10 layers.
# (At 4 spacings and 20 layers, every particle within a kernel support of a y-wall, dfsph's
# mirrored-wall Jacobi solve diverged on a mode of the two inner rows; at 8 spacings it converges.)
SLOSH_WIDTH = 0.04


def linear_sloshing_frequency(length, depth, mode=1, g=G):
    """omega_n = sqrt(g k tanh(k h)), k = n pi / L (rad/s): linear potential theory."""
    k = mode * math.pi / length
    return math.sqrt(g * k * math.tanh(k * depth))


def run_sloshing(solver, resolution=20, overrides=None, tilt_deg=4.0, prepare=1.0, periods=4.0,
                 width=SLOSH_WIDTH):
    """The tank `SLOSH_LENGTH` long with still depth `SLOSH_DEPTH`, `resolution` particles per depth,
    is tilted by `tilt_deg` (gravity turned smoothly over `prepare` s, so the surface follows
    quasi-statically) and released (gravity vertical at once). The first mode's free-surface
    elevation at the x = -L/2 wall, a_1(t) = 2 / (L W) sum_i V cos(k (x_i + L/2)) (the projection of
    the fluid's volume on the mode shape cos(k (x + L/2)), k = pi / L: continuous in the particle
    positions, blind to the other modes), is fitted over `periods` periods with a damped cosine: its
    frequency against omega^2 = g k tanh(k h) and its damping ratio. The elevation of a strip L/10
    wide at that wall is reported too (`wall_strip_amplitude`).

    The frequency compared is the observed (damped) one, omega_d = omega sqrt(1 - zeta^2) of the fit
    (`omega_sim`; the fit's undamped omega is `omega_undamped`): a viscous standing wave oscillates at
    the inviscid frequency to first order in nu and only decays, at 2 nu k^2 (Lamb, Hydrodynamics,
    1932, Sec. 348; Dias, Dyachenko & Zakharov 2008, arXiv:0704.3352: omega = +-omega_0 - 2 i nu
    k^2), so the undamped omega of the oscillator model would read zeta^2 / 2 high.
    `escaped` counts the particles outside the tank's cavity at the end (the diagnostics'
    outside_count) and `wall_fallbacks` the dfsph steps whose mirrored-wall solve diverged
    (`DFSPH.density_solve`): either makes a run suspect.
    `width` (m) sets the tank's width (the y-walls, free slip); the walls are at least as thick as
    the kernel support (an `effective_radius` override widens them)."""
    length, depth = SLOSH_LENGTH, SLOSH_DEPTH
    s = depth / resolution
    support = (overrides or {}).get("effective_radius", 2 * s)
    geometry = {
        "particle_spacing": s,
        "container.size": [length, width, 2 * depth],
        "container.wall_thickness": s * max(2, math.ceil(support / s - 1e-9)),  # >= the support
        "fluid[0].box.min": [-0.5 * length, -0.5 * width, 0.0],
        "fluid[0].box.max": [0.5 * length, 0.5 * width, depth],
    }
    overrides = _solver_overrides(solver, {**geometry, **(overrides or {})})
    if solver == "muller2003":
        overrides.setdefault("time_step", 0.05 * s)
    sim = Simulation.from_scene("sloshing", overrides)
    config = sim.scene.config
    particle_volume = config["particle_mass"] / config["rest_density"]
    still = particle_volume * sim.particle_count / (length * width)
    k = math.pi / length
    strip = 0.1 * length
    omega = linear_sloshing_frequency(length, depth)
    tilt = math.radians(tilt_deg)
    release = prepare
    duration = release + periods * 2.0 * math.pi / omega
    series = []

    def gravity(t):
        if t >= release:
            return (0.0, 0.0, -G)
        ramp = smooth_ramp(t, 0.3 * prepare)
        angle = tilt * smooth_ramp(t, prepare)
        return (G * ramp * math.sin(angle), 0.0, -G * ramp * math.cos(angle))

    def observe(sim_):
        if sim_.time < release:
            return
        x = sim_.raw_state.position[0]
        mode = 2.0 * particle_volume * np.cos(k * (x + 0.5 * length)).sum() / (length * width)
        count = np.count_nonzero(x < -0.5 * length + strip)
        series.append((sim_.time - release, mode, count * particle_volume / (strip * width) - still))

    run = Run(sim, duration, gravity=gravity, observe=observe).go()
    t, mode, wall = np.array(series).T
    fit = fit_damped_cosine(t, mode, omega)
    damped = fit["omega"] * math.sqrt(max(1.0 - fit["damping"] ** 2, 0.0))
    metrics = {
        "frequency_error": abs(damped / omega - 1.0),
        "frequency_error_signed": damped / omega - 1.0,
        "omega_sim": damped, "omega_undamped": fit["omega"], "omega_linear": omega,
        "damping_ratio": fit["damping"], "amplitude": fit["amplitude"],
        "expected_amplitude": 0.5 * length * math.tan(tilt) * 8.0 / math.pi ** 2,
        "fit_residual": fit["residual"],
        "wall_strip_amplitude": float(0.5 * (wall.max() - wall.min())),
        "escaped": int(sim.diagnostics["outside_count"]),
        "wall_fallbacks": int(getattr(sim.solver, "fallbacks", 0)),
    }
    return _result("sloshing", sim, run, s, metrics, metrics["frequency_error"], "frequency_error",
                   overrides)


def damped_mode_search(solve, ws, zetas, rounds, skip=lambda w: False):
    """Minimise `solve(w, zeta)` -> (residual, coefficients) over a mode's frequency w and damping
    ratio zeta: the grid `ws` x `zetas` (leaving out the w for which `skip(w)`), then a pattern
    search about its best whose steps halve when no neighbour improves, for `rounds` rounds.
    Returns (residual, coefficients, w, zeta) of the best."""
    best = None
    for w in ws:
        if skip(w):
            continue
        for zeta in zetas:
            r, c = solve(w, zeta)
            if best is None or r < best[0]:
                best = (r, c, w, zeta)
    _, _, w, zeta = best
    dw, dz = ws[1] - ws[0], zetas[1] - zetas[0]
    for _ in range(rounds):
        improved = False
        for cw, cz in ((w + dw, zeta), (w - dw, zeta), (w, zeta + dz), (w, max(zeta - dz, 0.0))):
            if skip(cw):
                continue
            r, c = solve(cw, cz)
            if r < best[0]:
                best = (r, c, cw, cz)
                w, zeta = cw, cz
                improved = True
        if not improved:
            dw *= 0.5
            dz *= 0.5
    return best


def fit_damped_cosine(t, y, omega_guess):
    """Least-squares fit y ~ c + exp(-zeta w t) (A cos(w_d t) + B sin(w_d t)), w_d = w sqrt(1 -
    zeta^2): a grid over (w, zeta) with the linear parameters solved exactly, then refined. Returns
    omega (the undamped w, rad/s), damping (zeta), amplitude (sqrt(A^2 + B^2)), residual (RMS over
    the amplitude)."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)

    def solve(w, zeta):
        wd = w * math.sqrt(max(1.0 - zeta * zeta, 1e-12))
        decay = np.exp(-zeta * w * t)
        basis = np.stack([np.ones_like(t), decay * np.cos(wd * t), decay * np.sin(wd * t)], axis=1)
        coefficients, *_ = np.linalg.lstsq(basis, y, rcond=None)
        residual = float(np.sum((basis @ coefficients - y) ** 2))
        return residual, coefficients

    best = damped_mode_search(solve, omega_guess * np.linspace(0.6, 1.4, 161),
                              np.linspace(0.0, 0.3, 31), rounds=40)
    r, c, w, zeta = best
    amplitude = math.hypot(c[1], c[2])
    return {"omega": w, "damping": zeta, "amplitude": amplitude,
            "residual": math.sqrt(r / len(t)) / max(amplitude, 1e-12)}


CASES = {"hydrostatic": run_hydrostatic, "dam_break": run_dam_break, "sloshing": run_sloshing}


def run_case(case, solver, resolution=None, overrides=None, **options):
    """Run validation case `case` ('hydrostatic', 'dam_break', 'sloshing') with `solver` at
    `resolution` (particles per depth / column side; the case's default if None)."""
    function = CASES[case]
    if resolution is not None:
        options["resolution"] = resolution
    return function(solver, overrides=overrides, **options)

# The robot-in-the-loop cases (issue 29) live in their own module, which uses this one's helpers and
# adds its cases to CASES when it is imported (either module may be imported first).
from . import robot_cases  # noqa: E402,F401
from . import tension_cases  # noqa: E402,F401  (issue 30's surface tension cases)
