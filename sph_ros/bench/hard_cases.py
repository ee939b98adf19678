"""Hard cases for the stability study (issue 26): each drives a guarded `Simulation` through a
schedule of body force and step settings and returns what happened. ROS-free: the IMU cases build
duck-typed `sensor_msgs/Imu` messages and turn them into a body force with the node's own
`sph_ros.nodes.inputs.parse_imu`, so they exercise the conversion the node applies.

    result = run_hard_case("flip_3g", "tank", "dfsph", spacing=0.02)
    result["outcome"], result["rollbacks"], result["leaked"], result["max_speed"]

Outcomes: "ok" (no rollback), "rolled back" (survived with rollbacks), "paused" (the guard gave up),
"crashed" (any exception, caught and reported), "resolved"/"refused" (scene-load cases: loaded with
a warning, or refused with the SceneError's reason), "skipped" (the case does not apply to the
scene; `reason` says why).

Body forces are per unit mass in the container frame (m/s^2); times are simulated seconds.
"""
import dataclasses
import logging
import math
import os
import time
import warnings
from types import SimpleNamespace

import numpy as np

from ..core.diagnostics import compression, density_error
from ..core.timestep import max_norm
from ..nodes.inputs import InputRejected, check_body_force, parse_imu, quaternion_from_rpy
from ..simulation import Simulation, SimulationUnstable
from .cases import linear_sloshing_frequency

G = 9.81
WORLD_GRAVITY = np.array([0.0, 0.0, -G])
# sim_node's default `max_acceleration` (m/s^2), read from its parameter table when ROS is there.
FALLBACK_MAX_ACCELERATION = 100.0
# First root of J1' (the first antisymmetric sloshing mode of an upright cylinder: k = j'_11 / R).
BESSEL_J1_PRIME_ROOT = 1.8411837813
# The long_tilt case's steps in the bench matrix (issue 26's long run; `--long-steps` for fewer).
LONG_STEPS = 100_000
# Steps between two density-error samples (a cheap compiled pass, but not free).
DENSITY_EVERY = 5


def node_max_acceleration():
    """The node parameter `max_acceleration`'s default (m/s^2): the largest body force the node
    accepts, so the largest shock a user can send."""
    try:
        from ..nodes.parameters import NODE_PARAMETERS
    except ImportError:  # no ROS message packages: the bench still runs
        return FALLBACK_MAX_ACCELERATION
    for spec in NODE_PARAMETERS:
        if spec.name == "max_acceleration":
            return float(spec.default)
    return FALLBACK_MAX_ACCELERATION


# ---- IMU messages as the node receives them --------------------------------------------------------

def imu_message(orientation_rpy, specific_force, frame_id=""):
    """A duck-typed `sensor_msgs/Imu`: orientation from (roll, pitch, yaw) rad, linear_acceleration
    the specific force (3,) m/s^2 in the sensor (container) frame."""
    x, y, z, w = quaternion_from_rpy(*orientation_rpy)
    fx, fy, fz = (float(c) for c in specific_force)
    return SimpleNamespace(
        header=SimpleNamespace(frame_id=frame_id),
        orientation=SimpleNamespace(x=x, y=y, z=z, w=w),
        orientation_covariance=[0.0] * 9,
        linear_acceleration=SimpleNamespace(x=fx, y=fy, z=fz))


def rotation_rpy(roll, pitch=0.0, yaw=0.0):
    """R = Rz(yaw) Ry(pitch) Rx(roll): container -> world (REP 103)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def imu_reading(roll, world_acceleration=(0.0, 0.0, 0.0), pitch=0.0):
    """What an IMU fixed to the container reads when the container is at roll/pitch (rad) and
    accelerates at `world_acceleration` (m/s^2): the message, with specific force R^T (a_w - g_w)."""
    rotation = rotation_rpy(roll, pitch)
    specific = rotation.T @ (np.asarray(world_acceleration, dtype=np.float64) - WORLD_GRAVITY)
    return imu_message((roll, pitch, 0.0), specific)


def node_body_force(msg, max_acceleration):
    """The body force the node applies for an IMU message (container frame, m/s^2), or
    InputRejected as the node's callback would log it."""
    force, _ = parse_imu(msg, "container", max_acceleration)
    return force


# ---- what a run observes ----------------------------------------------------------------------------

def _rss_mb():
    """Resident set size of this process (MB), from /proc (0 where there is none)."""
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return 0.0


class Observer:
    """Figures over a run: the largest speed after every accepted step, the largest density error
    (|rho - rho_0| / rho_0, which a lone splashed particle makes large) and compression
    (max(rho - rho_0, 0) / rho_0) every few steps, non-finite values, and (with `energy_every`) the kinetic energy and the
    memory in use."""

    def __init__(self, sim, energy_every=0):
        self.sim = sim
        self.rest = sim.scene.config["rest_density"]
        self.mass = sim.scene.config["particle_mass"]
        self.max_speed = 0.0
        self.max_density_error = 0.0
        self.max_compression = 0.0
        self.nonfinite = False
        self.energy_every = energy_every
        self.energy = []   # (time s, kinetic energy J)
        self.memory = []   # (step, RSS MB)
        self._steps = 0

    def after_step(self):
        state = self.sim.raw_state
        velocity = state.velocity
        speed = max_norm(velocity) if velocity.shape[1] else 0.0
        if not math.isfinite(speed) or not np.isfinite(state.position).all():
            self.nonfinite = True
        else:
            self.max_speed = max(self.max_speed, speed)
        self._steps += 1
        if self._steps % DENSITY_EVERY == 0 and state.density.shape[0]:
            _, worst = density_error(state.density, self.rest)
            self.max_density_error = max(self.max_density_error, float(worst))
            _, squeeze = compression(state.density, self.rest)
            self.max_compression = max(self.max_compression, float(squeeze))
        if self.energy_every and self._steps % self.energy_every == 0:
            speed2 = np.einsum("ij,ij->j", velocity, velocity)
            self.energy.append((self.sim.time, float(0.5 * self.mass * speed2.sum())))
            self.memory.append((self._steps, _rss_mb()))


# ---- the cases ------------------------------------------------------------------------------------

@dataclasses.dataclass
class Context:
    """What a case knows of the cell it runs in: the scene's resolved config, the built scene (its
    particles and container), and the largest accepted body force."""

    config: dict
    scene: object
    max_acceleration: float

    @property
    def shape(self):
        return self.config["container"]["shape"]

    @property
    def closed(self):
        return getattr(self.scene, "fluid_side", None) == "inside"

    def fill_depth(self, area):
        """Still depth (m) of the scene's fluid over a floor of `area` m^2 (its volume / area)."""
        volume = self.scene.particle_count * self.config["particle_mass"] / self.config["rest_density"]
        return volume / area


class HardCase:
    """One hard case: `applies(ctx)` (None, or why not), `overrides(config)` (extra scene keys),
    `duration` (s) and `drive(sim, t)` (sets the body force before the step at time t). `notes`
    collects what the case wants reported beside the figures."""

    name = ""
    description = ""
    duration = 1.0
    energy_every = 0

    def applies(self, ctx):
        return None

    def overrides(self, config):
        return {}

    def prepare(self, ctx):
        """Called once the cell's scene is built, before the run."""
        self.ctx = ctx
        self.notes = {}

    def drive(self, sim, t):
        raise NotImplementedError

    def figures(self, sim, observer):
        """The case's own figures beside the common ones."""
        return dict(self.notes)


class Flip(HardCase):
    """Gravity flipped in one step (z -> -z at `factor` g) after `rest` s, held `flipped` s, then
    back to 1 g down for `after` s."""

    def __init__(self, factor, rest=0.2, flipped=0.5, after=0.3):
        self.factor, self.rest, self.flipped, self.after = factor, rest, flipped, after
        self.name = f"flip_{factor:g}g"
        self.description = (f"gravity flipped to +{factor:g} g in one step at {rest:g} s, held "
                            f"{flipped:g} s, then 1 g down again")
        self.duration = rest + flipped + after

    def drive(self, sim, t):
        if self.rest <= t < self.rest + self.flipped:
            sim.gravity = (0.0, 0.0, self.factor * G)
        else:
            sim.gravity = tuple(WORLD_GRAVITY)


class Shock(HardCase):
    """A lateral shock along container x for `length` s after `rest` s: the body force (a, 0, -g)
    of norm the node's max_acceleration, as large as the node accepts."""

    name = "shock"

    def __init__(self, rest=0.2, length=0.1, after=0.4, acceleration=None):
        self.rest, self.length, self.after, self.acceleration = rest, length, after, acceleration
        self.duration = rest + length + after
        self.description = f"lateral shock at max_acceleration for {length:g} s"

    def prepare(self, ctx):
        super().prepare(ctx)
        total = self.acceleration or ctx.max_acceleration
        lateral = math.sqrt(max(total * total - G * G, 0.0))
        self.force = check_body_force("gravity", np.array([lateral, 0.0, -G]), ctx.max_acceleration)
        self.notes["shock_m_s2"] = lateral

    def drive(self, sim, t):
        on = self.rest <= t < self.rest + self.length
        sim.gravity = self.force if on else WORLD_GRAVITY


class Roll(HardCase):
    """A full roll of the container about x in `period` s after `rest` s, given as what an IMU fixed
    to the container reads (orientation and specific force, converted by the node's parse_imu)."""

    name = "roll"

    def __init__(self, rest=0.2, period=1.0, after=0.3):
        self.rest, self.period, self.after = rest, period, after
        self.duration = rest + period + after
        self.description = f"full roll in {period:g} s as IMU orientation + specific force"

    def drive(self, sim, t):
        phase = min(max((t - self.rest) / self.period, 0.0), 1.0)
        msg = imu_reading(2.0 * math.pi * phase)
        sim.gravity = node_body_force(msg, self.ctx.max_acceleration)


class Weightless(HardCase):
    """No body force for `length` s after `rest` s, then 1 g again: an IMU in free fall (zero
    specific force, the container level), through the node's conversion."""

    name = "weightless"

    def __init__(self, rest=0.2, length=1.0, after=0.3):
        self.rest, self.length, self.after = rest, length, after
        self.duration = rest + length + after
        self.description = f"weightless for {length:g} s and back to 1 g"

    def prepare(self, ctx):
        super().prepare(ctx)
        self._max_acceleration = ctx.max_acceleration

    def drive(self, sim, t):
        off = self.rest <= t < self.rest + self.length
        specific_force = (0.0, 0.0, 0.0) if off else tuple(-c for c in WORLD_GRAVITY)
        sim.gravity = node_body_force(imu_message((0.0, 0.0, 0.0), specific_force),
                                      self._max_acceleration)


class Slosh(HardCase):
    """A shake along the container's x at its first linear sloshing frequency for `periods`
    periods: container displacement X sin(omega t), body force (X omega^2 sin(omega t), 0, -g).
    omega from linear potential theory: a box of length L, omega^2 = g k tanh(k h), k = pi / L; an
    upright cylinder of radius R, k = j'_11 / R; h the fluid's still depth."""

    name = "slosh"

    def __init__(self, periods=3.0, amplitude_ratio=0.02):
        self.periods = periods
        self.amplitude_ratio = amplitude_ratio  # X over the tank's length (or diameter)
        self.description = (f"shake at the first sloshing frequency, {periods:g} periods, amplitude "
                            f"{amplitude_ratio:g} x the length")
        self.duration = 1.0

    def applies(self, ctx):
        if ctx.shape not in ("box", "glass"):
            return (f"container shape '{ctx.shape}' has no analytic sloshing mode (the linear mode "
                    "is known for a box or an upright cylinder)")
        return None

    def prepare(self, ctx):
        super().prepare(ctx)
        container = ctx.config["container"]
        if ctx.shape == "box":
            length, width = container["size"][0], container["size"][1]
            depth = ctx.fill_depth(length * width)
            omega = linear_sloshing_frequency(length, depth)
        else:
            radius = container["inner_radius"]
            length = 2.0 * radius
            depth = ctx.fill_depth(math.pi * radius * radius)
            k = BESSEL_J1_PRIME_ROOT / radius
            omega = math.sqrt(G * k * math.tanh(k * depth))
        self.omega = omega
        self.amplitude = self.amplitude_ratio * length
        self.duration = self.periods * 2.0 * math.pi / omega
        self.notes.update(omega_rad_s=omega, fill_depth_m=depth, amplitude_m=self.amplitude)

    def drive(self, sim, t):
        lateral = self.amplitude * self.omega ** 2 * math.sin(self.omega * t)
        sim.gravity = (lateral, 0.0, -G)


class BigStep(HardCase):
    """The scene's step times `factor` (time_step and time_step_max), at rest for `rest` s and then
    under a `tilt_deg` tilt of gravity for `after` s."""

    name = "step_x10"

    def __init__(self, factor=10.0, rest=0.2, after=0.5, tilt_deg=20.0):
        self.factor, self.rest, self.after, self.tilt = factor, rest, after, math.radians(tilt_deg)
        self.duration = rest + after
        self.description = f"time_step and time_step_max x{factor:g}, then a {tilt_deg:g} deg tilt"

    def overrides(self, config):
        keys = {"time_step_max": config["time_step_max"] * self.factor}
        if config.get("time_step") is not None:
            keys["time_step"] = config["time_step"] * self.factor
        return keys

    def prepare(self, ctx):
        super().prepare(ctx)
        self.notes["time_step_asked_s"] = (ctx.config["time_step"] if not ctx.config["adaptive_time_step"]
                                           else ctx.config["time_step_max"])

    def drive(self, sim, t):
        angle = self.tilt if t >= self.rest else 0.0
        sim.gravity = (0.0, G * math.sin(angle), -G * math.cos(angle))


@dataclasses.dataclass(frozen=True)
class StreamSettings:
    """The IMU stream: `rate` Hz nominal; arrival jitter (s, normal, clipped at 0); each message
    dropped with `drop_probability`; `gaps` outages of `gap_s` s; `bursts` windows of `burst_s` s
    whose messages arrive together at the window's end; a fraction `invalid_fraction` of messages
    with a non-finite or too long specific force (the node rejects them). The motion: a roll of
    `roll_deg` at `roll_hz` and a world-y shake of `shake_m_s2` at `shake_hz`, plus sensor noise."""

    rate: float = 1000.0
    jitter_s: float = 0.0003
    drop_probability: float = 0.05
    gaps: int = 3
    gap_s: float = 0.05
    bursts: int = 5
    burst_s: float = 0.02
    invalid_fraction: float = 0.01
    noise_m_s2: float = 0.1
    roll_deg: float = 20.0
    roll_hz: float = 1.5
    shake_m_s2: float = 3.0
    shake_hz: float = 3.0
    seed: int = 26


class ImuStream(HardCase):
    """A 1 kHz IMU stream with jitter, dropouts, bursts and invalid messages (seeded). Before each
    solver step, every message that has arrived is parsed in arrival order as the node's callback
    does; the latest valid one wins (its body force is applied to the step)."""

    name = "imu_stream"

    def __init__(self, duration=1.5, settings=StreamSettings()):
        self.duration = duration
        self.settings = settings
        self.description = (f"{settings.rate:g} Hz IMU with jitter, dropouts, bursts, seed "
                            f"{settings.seed}")

    def prepare(self, ctx):
        super().prepare(ctx)
        s = self.settings
        rng = np.random.default_rng(s.seed)
        stamps = np.arange(0.0, self.duration, 1.0 / s.rate)
        arrival = stamps + np.abs(rng.normal(0.0, s.jitter_s, stamps.size))
        keep = rng.random(stamps.size) >= s.drop_probability
        for start in rng.uniform(0.0, self.duration, s.gaps):
            keep &= ~((stamps >= start) & (stamps < start + s.gap_s))
        for start in rng.uniform(0.0, self.duration, s.bursts):
            held = (stamps >= start) & (stamps < start + s.burst_s)
            arrival[held] = np.maximum(arrival[held], start + s.burst_s)
        invalid = rng.random(stamps.size) < s.invalid_fraction
        noise = rng.normal(0.0, s.noise_m_s2, (stamps.size, 3))
        messages = []
        for k in np.flatnonzero(keep):
            t = stamps[k]
            roll = math.radians(s.roll_deg) * math.sin(2.0 * math.pi * s.roll_hz * t)
            shake = (0.0, s.shake_m_s2 * math.sin(2.0 * math.pi * s.shake_hz * t), 0.0)
            msg = imu_reading(roll, shake)
            a = msg.linear_acceleration
            a.x, a.y, a.z = a.x + noise[k, 0], a.y + noise[k, 1], a.z + noise[k, 2]
            if invalid[k]:
                if k % 2:
                    a.x = math.nan
                else:
                    a.z = 2.0 * ctx.max_acceleration
            messages.append((arrival[k], msg))
        messages.sort(key=lambda item: item[0])
        self.messages = messages
        self.next = 0
        self.counts = {"sent": int(stamps.size), "dropped": int(stamps.size - keep.sum()),
                       "delivered": 0, "rejected": 0, "superseded": 0, "applied": 0}
        self.force = WORLD_GRAVITY.copy()

    def drive(self, sim, t):
        latest = None
        while self.next < len(self.messages) and self.messages[self.next][0] <= t:
            msg = self.messages[self.next][1]
            self.next += 1
            self.counts["delivered"] += 1
            try:
                force = node_body_force(msg, self.ctx.max_acceleration)
            except InputRejected:
                self.counts["rejected"] += 1
                continue
            if latest is not None:
                self.counts["superseded"] += 1
            latest = force
        if latest is not None:
            self.counts["applied"] += 1
            self.force = latest
        sim.gravity = self.force

    def figures(self, sim, observer):
        return {**self.notes, **{f"messages_{k}": v for k, v in self.counts.items()}}


class LongTilt(HardCase):
    """`steps` solver steps under a slow roll of `roll_deg` with period `period` s: particle count
    (mass), kinetic energy and memory (RSS) over the run."""

    name = "long_tilt"

    def __init__(self, steps=100_000, roll_deg=15.0, period=20.0, samples=200):
        self.steps, self.roll, self.period = steps, math.radians(roll_deg), period
        self.energy_every = max(1, steps // samples)
        self.duration = math.inf
        self.description = f"{steps} steps under a {roll_deg:g} deg roll of period {period:g} s"

    def applies(self, ctx):
        if ctx.config["name"] != "tank":
            return "the long run is the tank's (issue 26: 100k steps of the tank under a slow tilt)"
        return None

    def prepare(self, ctx):
        super().prepare(ctx)
        self.start_count = ctx.scene.particle_count
        self.start_rss = _rss_mb()

    def done(self, sim):
        return sim.step_count >= self.steps

    def drive(self, sim, t):
        angle = self.roll * math.sin(2.0 * math.pi * t / self.period)
        sim.gravity = (0.0, G * math.sin(angle), -G * math.cos(angle))

    def figures(self, sim, observer):
        energy = np.array([e for _, e in observer.energy]) if observer.energy else np.zeros(1)
        half = max(1, energy.size // 2)
        memory = [m for _, m in observer.memory]
        warm = memory[len(memory) // 10] if memory else self.start_rss
        config = sim.scene.config
        depth = self.ctx.fill_depth(config["container"]["size"][0] * config["container"]["size"][1])
        total_mass = self.start_count * config["particle_mass"]
        return {**self.notes, "steps": sim.step_count, "sim_s": sim.time,
                "count_start": self.start_count, "count_end": sim.particle_count,
                "kinetic_energy_max_j": float(energy.max()),
                "kinetic_energy_first_half_max_j": float(energy[:half].max()),
                "kinetic_energy_second_half_max_j": float(energy[half:].max() if energy.size > 1
                                                          else energy.max()),
                "potential_energy_scale_j": total_mass * G * depth,
                "rss_start_mb": self.start_rss, "rss_warm_mb": warm,
                "rss_end_mb": memory[-1] if memory else _rss_mb(),
                "rss_growth_mb": (memory[-1] - warm) if memory else 0.0}


class LoadCase(HardCase):
    """A scene-load case: the scene's fluid regions changed (`regions(ctx)`), built with the
    warnings caught; "resolved" with the warning text or "refused" with the SceneError's reason.
    A resolved scene then rests for `duration` s."""

    load = True

    def __init__(self, duration=0.2):
        self.duration = duration

    def regions(self, config, scene):
        raise NotImplementedError

    def drive(self, sim, t):
        sim.gravity = WORLD_GRAVITY


def _shifted(region, dz):
    """A fluid region (resolved config) moved up by dz (m)."""
    (kind, params), = region.items()
    params = dict(params)
    if kind == "box":
        params["min"] = [params["min"][0], params["min"][1], params["min"][2] + dz]
        params["max"] = [params["max"][0], params["max"][1], params["max"][2] + dz]
    elif kind == "cylinder":
        params["z_min"] += dz
        params["z_max"] += dz
    else:
        t = list(params.get("translation", [0.0, 0.0, 0.0]))
        params["translation"] = [t[0], t[1], t[2] + dz]
    return {kind: params}


class Overlap(LoadCase):
    """The scene's first fluid region and a copy of it moved up by half its height: two regions
    that overlap."""

    name = "overlap"
    description = "two overlapping fluid regions"

    def regions(self, config, scene):
        top = float(scene.positions[:, 2].max())
        bottom = float(scene.positions[:, 2].min())
        return [config["fluid"][0], _shifted(config["fluid"][0], 0.5 * (top - bottom))]


class TouchingWall(LoadCase):
    """A box region two spacings past the container's outer bounds at the sides and below, up to
    the fluid's top: it crosses every side wall and the floor."""

    name = "touching_wall"
    description = "a fluid region crossing the walls"

    def regions(self, config, scene):
        past = 2.0 * config["particle_spacing"]
        lower = scene.container_vertices.min(axis=0) - past
        upper = scene.container_vertices.max(axis=0) + past
        top = float(scene.positions[:, 2].max()) + 0.5 * config["particle_spacing"]
        return [{"box": {"min": [float(lower[0]), float(lower[1]), float(lower[2])],
                         "max": [float(upper[0]), float(upper[1]), top]}}]


def make_cases(long_steps=LONG_STEPS):
    """The hard cases of the study, by name, at their bench durations."""
    cases = [Flip(1.0), Flip(3.0), Shock(), Roll(), Weightless(), Slosh(), BigStep(), ImuStream(),
             Overlap(), TouchingWall(), LongTilt(long_steps)]
    return {case.name: case for case in cases}


CASE_NAMES = tuple(make_cases())


# ---- one cell ---------------------------------------------------------------------------------------

def _caught_warnings(build):
    """build() with Python warnings and sph_ros log records at WARNING or above caught: (its
    result, the texts)."""
    texts = []

    class Collect(logging.Handler):
        def emit(self, record):
            texts.append(record.getMessage())

    handler = Collect(level=logging.WARNING)
    logger = logging.getLogger("sph_ros")
    logger.addHandler(handler)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = build()
    finally:
        logger.removeHandler(handler)
    texts.extend(str(w.message) for w in caught)
    texts.extend(str(w) for w in getattr(result, "warnings", ()) or ())
    return result, list(dict.fromkeys(texts))


def _result(scene, solver, case, **fields):
    out = {"scene": scene, "solver": solver, "case": case, "outcome": "crashed", "rollbacks": 0,
           "leaked": 0, "spilled": 0, "max_speed": 0.0, "max_density_error": 0.0, "wall_s": 0.0,
           "particles": 0, "reason": "", "figures": {}}
    out.update(fields)
    return out


def run_hard_case(case, scene, solver, spacing=None, guard=True, overrides=None,
                  long_steps=LONG_STEPS):
    """Run one cell: hard case `case` (a name of `make_cases` or a HardCase) on preset `scene` with
    `solver` at `particle_spacing` `spacing` (m; the scene's own if None), guard as
    `Simulation`'s. Never raises for what happens in the run: a crash is an outcome."""
    from ..scene import SceneError, build_scene

    if isinstance(case, str):
        case = make_cases(long_steps)[case]
    started = time.perf_counter()
    base = {"solver": solver, **(overrides or {})}
    if spacing is not None:
        base["particle_spacing"] = spacing
    try:
        built = build_scene(scene, base)
        ctx = Context(config=built.config, scene=built, max_acceleration=node_max_acceleration())
        why_not = case.applies(ctx)
        if why_not:
            return _result(scene, solver, case.name, outcome="skipped", reason=why_not)
        warning_text = ""
        if getattr(case, "load", False):
            changed = {**base, "fluid": case.regions(built.config, built)}
            try:
                built, texts = _caught_warnings(lambda: build_scene(scene, changed))
            except SceneError as error:
                return _result(scene, solver, case.name, outcome="refused", reason=str(error),
                               wall_s=time.perf_counter() - started)
            warning_text = "; ".join(texts) if texts else "(loaded without a warning)"
            ctx = Context(config=built.config, scene=built, max_acceleration=ctx.max_acceleration)
        extra = case.overrides(built.config)
        if extra:
            built = build_scene(scene, {**base, **extra})
            ctx = Context(config=built.config, scene=built, max_acceleration=ctx.max_acceleration)
        case.prepare(ctx)
        sim = Simulation(built, guard=guard)
    except Exception as error:  # a cell that cannot even start is reported, the matrix goes on
        return _result(scene, solver, case.name, reason=f"{type(error).__name__}: {error}",
                       wall_s=time.perf_counter() - started)
    observer = Observer(sim, case.energy_every)
    outcome, reason = "ok", ""
    done = getattr(case, "done", None)
    try:
        while (sim.time < case.duration - 1e-12) if done is None else not done(sim):
            case.drive(sim, sim.time)
            sim.step()
            observer.after_step()
            if observer.nonfinite and not guard:
                break
    except SimulationUnstable as error:
        paused = bool(getattr(sim, "paused", False))
        outcome = "paused" if paused else "crashed"
        reason = getattr(sim, "pause_reason", "") if paused else f"{type(error).__name__}: {error}"
    except Exception as error:
        outcome, reason = "crashed", f"{type(error).__name__}: {error}"
    diagnostics = sim.diagnostics
    rollbacks = int(diagnostics.get("rollbacks", 0))
    if outcome == "ok" and rollbacks:
        outcome = "rolled back"
    if observer.nonfinite and outcome in ("ok", "rolled back"):
        outcome, reason = "crashed", "a non-finite position or velocity was accepted"
    if getattr(case, "load", False) and outcome in ("ok", "rolled back"):
        reason = warning_text + (f" (then {outcome} at rest)" if outcome != "ok" else "")
        outcome = "resolved"
    figures = case.figures(sim, observer)
    figures.update(sim_s=sim.time, steps=sim.step_count,
                   last_rollback_cause=diagnostics.get("last_rollback_cause", ""),
                   closed=ctx.closed, particles_start=built.particle_count,
                   max_compression=observer.max_compression)
    return _result(scene, solver, case.name, outcome=outcome, reason=reason, rollbacks=rollbacks,
                   leaked=int(diagnostics.get("leaked_count", 0)),
                   spilled=int(diagnostics.get("spilled_count", 0)),
                   max_speed=observer.max_speed, max_density_error=observer.max_density_error,
                   wall_s=time.perf_counter() - started, particles=sim.particle_count,
                   figures=figures)
