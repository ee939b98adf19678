"""Validation cases of the robot in the loop (issue 29): the liquid's wrench on its container and
the container frame's own motion, against analytic and published values. Registered in
`cases.CASES`, so `run_case`, `bench accuracy` and `bench report` run them as the others.

- `settled_load`: a tank settled under gravity tilted by `tilt_deg`; the mean wrench
  (`Simulation.container_load`) against the weight M g_b and the torque M c x g_b of the tilted
  liquid's centre of mass c (analytic, the free surface normal to g_b).
- `spun_cylinder`: a cylinder cup turned about its axis (`FrameMotion`); the free surface against
  z(r) = z0 + w^2 r^2 / (2 g), and flat with the scene's rotating_frame off.
- `swayed_tank`: a rectangular tank swayed x = A sin(Omega t) near its first mode; the horizontal
  force against linear potential theory (rigid mass plus the odd sloshing modes).
- `faltinsen_surge`: Faltinsen et al. (2000)'s surged tank, driven by sampled poses through
  `motion.PoseTracker`; the elevation 0.05 m from the left wall against the experiment (config/reference/faltinsen_2000_surge_h0.6_T1.3_elevation.csv).

Figures and commands: docs/robot_loop_validation.md.
"""
import math

import numpy as np

from ..core.frame import FrameMotion, mean_wrench
from ..simulation import Simulation
from . import cases
from .cases import (G, Run, _result, _solver_overrides, damped_mode_search,
                    linear_sloshing_frequency, read_reference, smooth_ramp)


def _box_geometry(length, width, depth, height, spacing, support=None):
    """Overrides of a box tank (inner length x width x height) filled `depth` deep, walls at least
    the kernel support thick (as the sloshing case's)."""
    support = 2 * spacing if support is None else support
    return {
        "particle_spacing": spacing,
        "container.size": [length, width, height],
        "container.wall_thickness": spacing * max(2, math.ceil(support / spacing - 1e-9)),
        "fluid[0].box.min": [-0.5 * length, -0.5 * width, 0.0],
        "fluid[0].box.max": [0.5 * length, 0.5 * width, depth],
    }


def _damped_gravity_run(sim, duration, gravity, observe, damp_until, damping, frame=None):
    """`Run` with velocities relaxed while t < damp_until and an optional frame-motion schedule
    `frame(t)` -> FrameMotion set before every step."""
    def schedule(t):
        if frame is not None:
            sim.frame_motion = frame(t)
        return gravity(t)

    return Run(sim, duration, gravity=schedule, observe=observe,
               damping=(damp_until, damping) if damping else None).go()


# ---- 1. a settled tank's wrench under tilted gravity -------------------------------------------

LOAD_LENGTH, LOAD_WIDTH, LOAD_DEPTH = 0.2, 0.04, 0.1  # m: the sloshing scene's tank


def tilted_liquid_centre(length, depth, tilt):
    """Centre (x, z) of a liquid `depth` deep at rest in a box `length` long whose gravity is tilted
    by `tilt` (rad) towards +x, the free surface z = depth + x tan(tilt) normal to it (as long as it
    meets neither floor nor rim): x_c = L^2 tan / (12 h), z_c = h / 2 + L^2 tan^2 / (24 h)."""
    t = math.tan(tilt)
    return (length ** 2 * t / (12.0 * depth),
            0.5 * depth + length ** 2 * t * t / (24.0 * depth))


def run_settled_load(solver, resolution=10, overrides=None, tilt_deg=10.0, prepare=1.0, hold=0.3,
                     window=0.4, damping=0.03):
    """The tank `LOAD_LENGTH` x `LOAD_WIDTH`, `LOAD_DEPTH` deep (`resolution` particles per depth):
    gravity ramped in and turned by `tilt_deg` about y over `prepare` s (velocities relaxing with
    time constant `damping` s until `hold` s later, so the liquid settles), then free for `window`
    s, over which the mean wrench is read. Against: force M g_b (the liquid at rest presses on the
    container with its weight along the tilted gravity), torque about the container origin (the
    inner floor's centre) M c x g_b with c the centre of mass of the tilted liquid
    (`tilted_liquid_centre`). The torque's lever comes from both the upright column (z_c sin) and the
    liquid's shift towards the low wall (x_c cos): at 10 degrees the shift is 40% of it.

    Metrics: force_error |F - M g_b| / (M g), vertical_force_error |F . g_b / (M g^2) - 1| (the
    weight along gravity), torque_error |T - T_exact| / |T_exact|, balance_error |T - M c_sim x g_b|
    / |T_exact| (the wrench against the particles' own centre), centre_shift_error (x_c against the
    analytic), escaped particles."""
    length, width, depth = LOAD_LENGTH, LOAD_WIDTH, LOAD_DEPTH
    s = depth / resolution
    support = (overrides or {}).get("effective_radius")
    geometry = _box_geometry(length, width, depth, 2 * depth, s, support)
    overrides = _solver_overrides(solver, {**geometry, **(overrides or {})})
    if solver == "muller2003":
        overrides.setdefault("time_step", 0.05 * s)
    sim = Simulation.from_scene("sloshing", overrides)
    tilt = math.radians(tilt_deg)
    start = prepare + hold
    duration = start + window
    g_b = np.array([G * math.sin(tilt), 0.0, -G * math.cos(tilt)])
    samples = []

    def gravity(t):
        ramp = smooth_ramp(t, 0.3 * prepare)
        angle = tilt * smooth_ramp(t, prepare)
        return (G * ramp * math.sin(angle), 0.0, -G * ramp * math.cos(angle))

    def observe(sim_):
        if sim_.time >= start:
            samples.append((sim_.container_load(), sim_.liquid_state().center_of_mass))

    run = _damped_gravity_run(sim, duration, gravity, observe, start, damping)
    force, torque = mean_wrench(samples[0][0], samples[-1][0])
    liquid = sim.liquid_state()
    mass = liquid.mass
    still = liquid.volume / (length * width)  # the still depth of the particles' volume
    xc, zc = tilted_liquid_centre(length, still, tilt)
    exact_torque = mass * np.cross([xc, 0.0, zc], g_b)
    centre = np.mean([c for _, c in samples], axis=0)
    scale = np.linalg.norm(exact_torque)
    metrics = {
        "force_error": np.linalg.norm(force - mass * g_b) / (mass * G),
        "vertical_force_error": abs(force @ g_b / (mass * G * G) - 1.0),
        "torque_error": np.linalg.norm(torque - exact_torque) / scale,
        "balance_error": np.linalg.norm(torque - mass * np.cross(centre, g_b)) / scale,
        "centre_shift_error": abs(centre[0] / xc - 1.0),
        "torque_y": torque[1], "torque_y_exact": exact_torque[1], "force_x": force[0],
        "force_z": force[2], "weight": mass * G,
        "escaped": int(sim.diagnostics["outside_count"]) + sim.spilled_count + sim.leaked_count,
    }
    return _result("settled_load", sim, run, s, metrics, metrics["torque_error"], "torque_error",
                   overrides)


# ---- 2. a spun cylinder's paraboloid --------------------------------------------------------------

SPIN_RADIUS = 0.04  # m, the inner radius of config/scenes/spun_glass.yaml


def spin_schedule(omega, ramp):
    """FrameMotion(t): w(t) = omega (1 - cos(pi t / ramp)) / 2 about z up to `ramp` s, then omega;
    dw/dt its derivative (smooth at both ends)."""
    def frame(t):
        if t >= ramp:
            return FrameMotion(angular_velocity=(0.0, 0.0, omega))
        phase = math.pi * t / ramp
        return FrameMotion(angular_velocity=(0.0, 0.0, omega * 0.5 * (1.0 - math.cos(phase))),
                           angular_acceleration=(0.0, 0.0, omega * 0.5 * math.pi / ramp
                                                 * math.sin(phase)))
    return frame


def surface_points(position, cell):
    """(r, z) of the top particle of each vertical column of square cells `cell` m wide: the free
    surface's samples (a particle centre sits about half a spacing below the surface, the same for
    every column, so the shape's offset is fitted, not its height)."""
    x, y, z = position
    ix = np.floor(x / cell).astype(np.int64)
    iy = np.floor(y / cell).astype(np.int64)
    key = (ix - ix.min()) * (iy.max() - iy.min() + 1) + (iy - iy.min())
    order = np.lexsort((z, key))
    last = np.r_[key[order][1:] != key[order][:-1], True]
    top = order[last]
    return np.hypot(x[top], y[top]), z[top]


def ring_profile(r, z, edges):
    """(mean height, mean r^2) of the surface samples (r, z) in each ring edges[k] <= r <
    edges[k+1], NaN where a ring has none: each sample keeps its own radius, since a column's top
    particle sits towards the column's higher side."""
    k = np.digitize(r, edges) - 1
    inside = (k >= 0) & (k < len(edges) - 1)
    rings = len(edges) - 1
    counts = np.bincount(k[inside], minlength=rings).astype(np.float64)
    heights = np.bincount(k[inside], weights=z[inside], minlength=rings)
    squares = np.bincount(k[inside], weights=r[inside] ** 2, minlength=rings)
    with np.errstate(invalid="ignore", divide="ignore"):
        return heights / counts, squares / counts


def paraboloid_misfit(heights, mean_r2, edges, curvature, rings=None):
    """(area-weighted RMS over the rings of h_k - (z0 + curvature <r^2>_k), z0, best-fit curvature
    of h = a + b <r^2>): the free surface against the paraboloid, its level z0 fitted (the
    area-weighted mean); `rings` (bool per ring, default all) picks the rings, and rings without
    samples are left out."""
    area = np.diff(edges ** 2)
    use = np.isfinite(heights)
    if rings is not None:
        use &= rings
    offset = heights[use] - curvature * mean_r2[use]
    weight = area[use] / area[use].sum()
    z0 = float(weight @ offset)
    fit = np.polyfit(mean_r2[use], heights[use], 1, w=np.sqrt(weight))[0]
    return math.sqrt(float(weight @ (offset - z0) ** 2)), z0, float(fit)


def run_spun_cylinder(solver, resolution=10, overrides=None, rise=0.025, ramp=0.6, hold=0.3,
                      free=0.5, window=0.3, damping=0.05, frame_off=True):
    """The cup of config/scenes/spun_glass.yaml (inner radius `SPIN_RADIUS`, `resolution`
    particles per radius, 7 cm of water) is turned about its axis, w ramped smoothly from 0 to w0
    over `ramp` s with dw/dt set (`spin_schedule`); w0 is chosen so that the paraboloid rises `rise`
    m from the axis to the wall, w0^2 R^2 / (2 g). The walls are free slip for every solver here, so
    no viscous (Ekman) spin-up can happen: the liquid's velocity relative to the container relaxes
    with time constant `damping` s until `hold` s after the ramp, the stand-in for the wall's
    friction, and then the liquid runs free for `free` s; it stays in solid-body rotation only if the
    centrifugal and Coriolis terms balance the pressure. The last `window` s are read.

    The surface: the top particle of each column of cells 2 spacings wide (`surface_points`) against
    z0 + w0^2 r^2 / (2 g) at its own radius, z0 fitted per sample (`paraboloid_misfit`); error = the
    RMS misfit over the window's samples / rise. Also the best-fit rise b R^2 (`rise_fit`) and the
    liquid's RMS speed relative to the container over w0 R. `frame_off`: the same schedule on a scene
    with rotating_frame false, whose surface must stay flat: `frame_off_rms`, the RMS of its top
    particles about their mean over the same rise, and its best-fit rise."""
    radius = SPIN_RADIUS
    s = radius / resolution
    omega = math.sqrt(2.0 * G * rise) / radius
    curvature = omega ** 2 / (2.0 * G)
    extra = {"particle_spacing": s, **(overrides or {})}
    overrides = _solver_overrides(solver, extra)
    if solver == "muller2003":
        overrides.setdefault("time_step", 0.05 * s)
    start = ramp + hold + free - window
    duration = ramp + hold + free
    edges = np.linspace(0.0, radius, resolution + 1)  # rings one spacing wide
    support = float(Simulation.from_scene("spun_glass", overrides).scene.config["effective_radius"])
    interior = edges[1:] <= radius - support + 1e-12

    def one(options):
        sim = Simulation.from_scene("spun_glass", options)
        radii, heights, swirl = [], [], []

        def observe(sim_):
            if sim_.time >= start:
                state = sim_.raw_state
                r, z = surface_points(state.position, 2.0 * s)
                radii.append(r)
                heights.append(z)
                swirl.append(np.einsum("ij,ij->", state.velocity, state.velocity) / state.count)

        run = _damped_gravity_run(sim, duration, lambda t: (0.0, 0.0, -G), observe, ramp + hold,
                                  damping, frame=spin_schedule(omega, ramp))
        profile = ring_profile(np.concatenate(radii), np.concatenate(heights), edges)
        return sim, run, profile, math.sqrt(np.mean(swirl))

    sim, run, (profile, mean_r2), swirl = one(overrides)
    error, z0, fit = paraboloid_misfit(profile, mean_r2, edges, curvature)
    inner_error, _, _ = paraboloid_misfit(profile, mean_r2, edges, curvature, interior)
    metrics = {
        "surface_rms_error": error / rise, "interior_rms_error": inner_error / rise,
        "omega": omega, "rise": rise, "rise_fit": fit * radius ** 2,
        "rise_fit_error": fit / curvature - 1.0,
        "wall_ring_misfit_mm": 1e3 * (profile[-1] - z0 - curvature * mean_r2[-1]),
        "relative_speed_rms": swirl / (omega * radius),
        "escaped": int(sim.diagnostics["outside_count"]) + sim.spilled_count + sim.leaked_count,
    }
    for k, height in enumerate(profile):
        metrics[f"ring_{k}_mm"] = 1e3 * height
    if frame_off:
        _, off_run, (off_profile, off_r2), _ = one({**overrides, "rotating_frame": False})
        off_error, _, off_fit = paraboloid_misfit(off_profile, off_r2, edges, 0.0)
        metrics["frame_off_rms"] = off_error / rise
        metrics["frame_off_rise_fit"] = off_fit * radius ** 2
        metrics["frame_off_wall_s"] = off_run.wall_s
    return _result("spun_cylinder", sim, run, s, metrics, metrics["surface_rms_error"],
                   "surface_rms_error", overrides)


# ---- 3. a tank swayed near its first mode -------------------------------------------------------

def sway_force_factor(length, depth, omega, modes=50, g=G):
    """F / (M A Omega^2) of linear potential theory for a 2D rectangular tank (length L, still depth
    h, liquid mass M) swayed x = A sin(Omega t), steady state: the liquid's horizontal force on the
    tank is F(t) = M A Omega^2 sin(Omega t) [1 + sum_{n odd} 8 tanh(k_n h) Omega^2 / (k_n^3 L^2 h
    (omega_n^2 - Omega^2))], k_n = n pi / L, omega_n^2 = g k_n tanh(k_n h): the rigid liquid's
    inertia plus each antisymmetric mode's (derivation: docs/robot_loop_validation.md, case 3;
    the classical result of Graham & Rodriguez 1952 and Abramson, NASA SP-106, 1966, ch. 6)."""
    factor = 1.0
    for n in range(1, 2 * modes, 2):
        k = n * math.pi / length
        wn2 = linear_sloshing_frequency(length, depth, n, g) ** 2
        factor += 8.0 * math.tanh(k * depth) * omega ** 2 / (k ** 3 * length ** 2 * depth
                                                              * (wn2 - omega ** 2))
    return factor


def fit_forced_impulse(t, impulse, omega, free_guess):
    """Least-squares fit of an impulse history J(t) (N s) by c0 + c1 t + (a cos + b sin)(Omega t)
    + exp(-zeta w t) (c cos + d sin)(w_d t): the forced force at Omega plus the free mode the start
    excites (w searched over 0.8..1.2 free_guess, zeta over 0..0.3). Returns the steady force's
    sin and cos coefficients (N: F = F_s sin(Omega t) + F_c cos(Omega t)), the mean force c1, the
    free mode's w and zeta, and the fit's RMS residual over the forced amplitude of J."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(impulse, dtype=np.float64)
    every = max(1, len(t) // 600)  # the impulse is smooth: 600 samples fit as well as all
    t, y = t[::every], y[::every]

    def solve(w, zeta):
        wd = w * math.sqrt(max(1.0 - zeta * zeta, 1e-12))
        decay = np.exp(-zeta * w * (t - t[0]))
        basis = np.stack([np.ones_like(t), t, np.cos(omega * t), np.sin(omega * t),
                          decay * np.cos(wd * t), decay * np.sin(wd * t)], axis=1)
        c, *_ = np.linalg.lstsq(basis, y, rcond=None)
        return float(np.sum((basis @ c - y) ** 2)), c

    residual, c, w, zeta = damped_mode_search(
        solve, free_guess * np.linspace(0.8, 1.2, 41), np.linspace(0.0, 0.3, 16), rounds=30,
        skip=lambda w: abs(w - omega) < 0.02 * omega)  # the free mode and the forcing would be one
    # J = a cos + b sin -> F = dJ/dt = -a Omega sin + b Omega cos
    f_sin, f_cos = -c[2] * omega, c[3] * omega
    return {"f_sin": f_sin, "f_cos": f_cos, "mean_force": c[1], "free_omega": w, "free_zeta": zeta,
            "residual": math.sqrt(residual / len(t)) / max(math.hypot(c[2], c[3]), 1e-30)}


SWAY_LENGTH, SWAY_WIDTH, SWAY_DEPTH = 0.2, 0.04, 0.1  # m: the sloshing scene's tank
# Monaghan's alpha of the sway (wcsph, dfsph; pbf has none): the solvers' default 0.1 damps the
# wave to a damping ratio of about 0.07 (water's is below 0.01 here), which takes a sixth off the
# sloshing part of the force near the mode; 0.02 leaves about 0.05 (docs/robot_loop_validation.md).
SWAY_ARTIFICIAL_VISCOSITY = 0.02


def run_swayed_tank(solver, resolution=10, overrides=None, ratio=0.8, amplitude=0.002, periods=8.0,
                    settle=0.5, skip=1.0):
    """The tank `SWAY_LENGTH` x `SWAY_WIDTH`, `SWAY_DEPTH` deep (`resolution` particles per depth)
    settles under gravity for `settle` s (ramped in, velocities relaxed), then is swayed x(t) = A
    sin(Omega t) along its length, Omega = `ratio` x the first linear mode, A = `amplitude` m
    (body force -x''(t) along x; the mode's wave is then about 3% of the depth: linear). The
    impulse of the liquid on the tank (`container_load`) over `periods` periods after the first
    `skip` is fitted (`fit_forced_impulse`), and its steady force at Omega compared with
    `sway_force_factor`: amplitude_error |F| / F_exact - 1 (signed), phase_error_deg (theory: in
    phase with sin), complex_error |F_fit - F_exact| / F_exact, and slosh_part_error (the part
    beyond the rigid mass against theory's)."""
    length, width, depth = SWAY_LENGTH, SWAY_WIDTH, SWAY_DEPTH
    s = depth / resolution
    support = (overrides or {}).get("effective_radius")
    geometry = _box_geometry(length, width, depth, 2 * depth, s, support)
    if solver in ("wcsph", "dfsph"):
        geometry["artificial_viscosity"] = SWAY_ARTIFICIAL_VISCOSITY
    overrides = _solver_overrides(solver, {**geometry, **(overrides or {})})
    if solver == "muller2003":
        overrides.setdefault("time_step", 0.05 * s)
    sim = Simulation.from_scene("sloshing", overrides)
    omega1 = linear_sloshing_frequency(length, depth)
    omega = ratio * omega1
    duration = settle + periods * 2.0 * math.pi / omega
    series = []

    def gravity(t):
        if t < settle:
            return (0.0, 0.0, -G * smooth_ramp(t, 0.6 * settle))
        return (amplitude * omega ** 2 * math.sin(omega * (t - settle)), 0.0, -G)

    def observe(sim_):
        if sim_.time >= settle:
            series.append((sim_.time - settle, sim_.container_load().impulse[0]))

    run = _damped_gravity_run(sim, duration, gravity, observe, 0.8 * settle, 0.03)
    t, impulse = np.array(series).T
    use = t >= skip * 2.0 * math.pi / omega
    fit = fit_forced_impulse(t[use], impulse[use], omega, omega1)
    liquid = sim.liquid_state()
    still = liquid.volume / (length * width)
    factor = sway_force_factor(length, still, omega)
    exact = liquid.mass * amplitude * omega ** 2 * factor
    rigid = liquid.mass * amplitude * omega ** 2
    fitted = complex(fit["f_sin"], fit["f_cos"])
    metrics = {
        "amplitude_error": abs(fitted) / exact - 1.0,
        "phase_error_deg": math.degrees(math.atan2(fit["f_cos"], fit["f_sin"])),
        "complex_error": abs(fitted - exact) / exact,
        "slosh_part_error": (fit["f_sin"] - rigid) / (exact - rigid) - 1.0,
        "force_amplitude": abs(fitted), "force_exact": exact, "force_rigid": rigid,
        "theory_factor": factor, "omega": omega, "omega_linear": omega1,
        "free_omega": fit["free_omega"], "free_zeta": fit["free_zeta"],
        "mean_force": fit["mean_force"], "fit_residual": fit["residual"],
        "escaped": int(sim.diagnostics["outside_count"]) + sim.spilled_count + sim.leaked_count,
    }
    return _result("swayed_tank", sim, run, s, metrics, abs(metrics["amplitude_error"]),
                   "amplitude_error", overrides)


# ---- 4. Faltinsen et al. (2000): a surged tank's wave near the wall ------------------------------

SURGE_LENGTH, SURGE_DEPTH, SURGE_HEIGHT = 1.73, 0.6, 1.15  # m
SURGE_AMPLITUDE, SURGE_PERIOD = 0.032, 1.3  # m, s
SURGE_PROBE = 0.05  # m from the left wall (x = -L/2)
SURGE_REFERENCE = "faltinsen_2000_surge_h0.6_T1.3_elevation.csv"


def surge_acceleration(t):
    """The tank's acceleration (m/s^2) along x of x(t) = A (cos(2 pi t / T) - 1), t >= 0 (the
    reference header: accelerated from rest as PySPH does)."""
    w = 2.0 * math.pi / SURGE_PERIOD
    return -SURGE_AMPLITUDE * w * w * math.cos(w * t)


def surge_position(t):
    """x(t) = A (cos(2 pi t / T) - 1) (m), t >= 0."""
    return SURGE_AMPLITUDE * (math.cos(2.0 * math.pi * t / SURGE_PERIOD) - 1.0)


class PoseDrive:
    """The body force and turning from the container's world poses sampled every `period` s, as
    sim_node's container_pose input takes them (`motion.PoseTracker`, fit `window` s): the latest
    estimate holds until the next sample, as it does between the node's messages. `pose(t)` gives
    the origin's world position (3,) m and the orientation R (3x3) at `t` s into the motion."""

    def __init__(self, pose, start, period=0.01, window=0.03, g=G):
        from ..motion import PoseTracker

        self.tracker = PoseTracker(window=window, gravity=np.array([0.0, 0.0, -g]))
        self.pose = pose
        self.start = start
        self.period = period
        self.samples = 0
        self.motion = None

    def __call__(self, t):
        """ContainerMotion at simulated time t (s; the motion starts at `start`), None before."""
        while self.start + self.samples * self.period <= t + 1e-12:
            stamp = self.samples * self.period
            self.motion = self.tracker.update(int(round(stamp * 1e9)), *self.pose(stamp))
            self.samples += 1
        return self.motion


def strip_elevation(position, volume, x0, half, width):
    """Column height (m) of the particles with |x - x0| < half: their volume over the strip's area
    2 half x width (a quasi-2D tank's column at x0)."""
    count = np.count_nonzero(np.abs(position[0] - x0) < half)
    return count * volume / (2.0 * half * width)


def run_faltinsen_surge(solver, resolution=15, overrides=None, t_end=None, settle=1.5, drive="pose",
                        pose_rate=100.0, pose_window=0.03):
    """Faltinsen et al. (2000), Fig. 7 (digitised by PySPH's authors): a tank 1.73 m long and 1.15 m
    tall with 0.6 m of water (the sloshing preset resized), quasi-2D (4 spacings wide,
    free-slip side walls), `resolution` particles per depth. Gravity is ramped in over `settle` s
    (velocities relaxed), then the tank surges x(t) = 0.032 (cos(2 pi t / 1.3) - 1) m from rest.
    `drive` "pose": the container's world position sampled at `pose_rate` Hz through
    `motion.PoseTracker` (a quadratic over `pose_window` s; it lags the acceleration by about half
    the window); "analytic": the body force -x''(t) itself (`surge_acceleration`). The elevation
    0.05 m from the left wall is the scene's elevation probe `wave` on that line
    (`Simulation.probe_values`) minus its reading at the surge's start. The column height of a
    strip 2 spacings wide centred there (`strip_elevation`), the same way, is compared too
    (`strip_rms_error`: it counts the sheet that runs up the wall, which the probe's kernel-weighted
    column does not). error: RMS of (simulated - experimental elevation) over the reference
    points up to `t_end` (default the whole record, 9.9 s), over the wave height H = max - min of
    the experiment's elevation there; also the errors of the first crest and trough (over H)."""
    length, depth = SURGE_LENGTH, SURGE_DEPTH
    s = depth / resolution
    width = 4 * s
    support = (overrides or {}).get("effective_radius")
    geometry = _box_geometry(length, width, depth, SURGE_HEIGHT, s, support)
    geometry["probes"] = [{"name": "wave", "elevation": [-0.5 * length + SURGE_PROBE, 0.0]}]
    overrides = _solver_overrides(solver, {**geometry, **(overrides or {})})
    if solver == "muller2003":
        overrides.setdefault("time_step", 0.05 * s)
    reference = read_reference(SURGE_REFERENCE)
    t_ref, eta_ref = reference["t_s"], reference["eta_m"]
    t_end = float(t_ref[-1]) if t_end is None else float(t_end)
    # the sloshing preset's quasi-2D box, resized: the seed's model (a preset must run every solver)
    # cannot hold a 0.6 m column at these spacings, so this tank is not a preset of its own
    sim = Simulation.from_scene("sloshing", overrides)
    volume = sim.scene.config["particle_mass"] / sim.scene.config["rest_density"]
    x0 = -0.5 * length + SURGE_PROBE
    series = []
    still = []
    poses = (PoseDrive(lambda t: ((surge_position(t), 0.0, 0.0), np.eye(3)), settle,
                       1.0 / pose_rate, pose_window) if drive == "pose" else None)

    def gravity(t):
        if t < settle:
            return (0.0, 0.0, -G * smooth_ramp(t, 0.6 * settle))
        if poses is not None:
            motion = poses(t)
            sim.frame_motion = motion.frame_motion
            return motion.body_force
        return (-surge_acceleration(t - settle), 0.0, -G)

    def observe(sim_):
        heights = (strip_elevation(sim_.raw_state.position, volume, x0, s, width),
                   sim_.probe_values()["wave"])
        if sim_.time < settle:
            still[:] = heights
        else:
            series.append((sim_.time - settle, heights[0] - still[0], heights[1] - still[1]))

    run = _damped_gravity_run(sim, settle + t_end, gravity, observe, 0.8 * settle, 0.03)
    t, strip, eta = np.array(series).T
    use = t_ref <= t_end
    tk, ek = t_ref[use], eta_ref[use]
    simulated = np.interp(tk, t, eta)
    height = float(ek.max() - ek.min())
    first = tk <= 1.5  # the first crest (t = 1.16 s)
    trough = (tk > 1.5) & (tk <= 2.1)  # the first trough (t = 1.93 s)
    metrics = {
        "elevation_rms_error": math.sqrt(np.mean((simulated - ek) ** 2)) / height,
        "strip_rms_error": math.sqrt(np.mean((np.interp(tk, t, strip) - ek) ** 2)) / height,
        "wave_height": height, "t_end": t_end, "still_level": still[1], "strip_still_level": still[0],
        "first_crest_error": (simulated[first].max() - ek[first].max()) / height,
        "first_trough_error": (simulated[trough].min() - ek[trough].min()) / height,
        "max_elevation_sim": float(eta[t <= t_end].max()), "max_elevation_exp": float(ek.max()),
        "pose_driven": float(poses is not None),
        "escaped": int(sim.diagnostics["outside_count"]) + sim.spilled_count + sim.leaked_count,
    }
    return _result("faltinsen_surge", sim, run, s, metrics, metrics["elevation_rms_error"],
                   "elevation_rms_error", overrides)


ROBOT_CASES = {"settled_load": run_settled_load, "spun_cylinder": run_spun_cylinder,
               "swayed_tank": run_swayed_tank, "faltinsen_surge": run_faltinsen_surge}
cases.CASES.update(ROBOT_CASES)
