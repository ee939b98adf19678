"""The Python API: a scene, a solver and a particle state, stepped in simulated time.

    sim = Simulation.from_scene("tank")      # preset name or YAML path
    sim.gravity = (0.0, 3.36, -9.22)         # body force per mass in the container frame, m/s^2
    sim.frame_motion = FrameMotion(angular_velocity=(0, 0, 3.0))   # the container turns, rad/s
    sim.advance(2.0)                         # simulated seconds
    sim.container_load(), sim.liquid_state() # the liquid's push on the container; its mass, ...
    sim.state.position, sim.diagnostics
    sim = Simulation.from_scene("tank", guard=True)   # roll blow-ups back instead of raising

Not thread-safe by itself: a caller that steps in one thread and reads in another holds a lock.
"""
import math
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .core.boundary import KEPT, LEAKED, SPILLED, AkinciBoundary, CollisionBoundary, LatticeBoundary
from .core.diagnostics import state_diagnostics
from .core.frame import STILL, FrameMotion, LoadLedger
from .core.grid import NeighbourGrid
from .core.probes import ProbeSet
from .core.guard import (Guard, Snapshot, guard_settings, nonfinite_count, restore_solver_step_state,
                         scaled_parameters, solver_step_state)
from .core.kernels import KERNELS, lattice_gradient_norm
from .core.solvers import SolverParameters
from .core.solvers.dfsph import DFSPH, DFSPHParameters
from .core.solvers.muller2003 import Muller2003, Muller2003Parameters
from .core.solvers.pbf import PBF, PBFParameters
from .core.solvers.wcsph import WCSPH, WCSPHParameters
from .core.state import ParticleState
from .core.surface_tension import SurfaceTensionParameters
from .core.timestep import TimeStepControl, max_norm


def solver_grid(config, distance_field):
    """The neighbour grid over the container's distance field: cells as wide as the neighbour lists'
    reach, h + skin, so that every neighbour is in the 27 cells around a particle."""
    lower = distance_field.origin
    upper = distance_field.origin + (np.array(distance_field.phi.shape) - 1) * distance_field.cell_size
    return NeighbourGrid.covering(lower, upper,
                                  config["effective_radius"] * (1.0 + config["neighbour_skin"]))


# The share of the container's thinnest wall a particle may cross in one step: below the half at
# which the walls' nearest-face rule would put it outside, with room for the step's own acceleration.
WALL_STEP_SHARE = 0.4


def thinnest_wall(container):
    """The thinnest wall (m) with an outside a particle could be put on, of the scene's `container`
    mapping; 0 when there is none (a closed box's walls are solid all round; a mesh that encloses
    the fluid, or gives no wall_thickness, is left to the guard)."""
    shape = container["shape"]
    if shape == "box":
        return 0.0 if container["closed"] else container["wall_thickness"]
    if shape == "glass":
        return min(container["wall_thickness"], container["base_thickness"])
    if container.get("fluid_side") == "outside" and container.get("wall_thickness"):
        return container["wall_thickness"]
    return 0.0


def time_step_control(config, speed_of_sound, viscosity):
    """The scene's adaptive-step settings (core/timestep.py). The viscous condition counts the
    artificial viscosity as its equivalent nu = alpha c0 h_s / 10 (Monaghan 2005; h_s = h / 2); the
    wall condition keeps a step's displacement within WALL_STEP_SHARE of the thinnest wall."""
    viscosity += config["artificial_viscosity"] * config["speed_of_sound"] * config["effective_radius"] / 20.0
    tension = config.get("surface_tension")
    return TimeStepControl(
        adaptive=bool(config["adaptive_time_step"]),
        fixed=config["time_step"] if config["time_step"] is not None else config["time_step_max"],
        cfl_factor=config["cfl_factor"], minimum=config["time_step_min"],
        maximum=config["time_step_max"], support=config["effective_radius"],
        speed_of_sound=speed_of_sound, kinematic_viscosity=viscosity,
        force_factor=config["force_factor"],
        max_displacement=WALL_STEP_SHARE * thinnest_wall(config["container"]),
        capillary=tension["coefficient"] / config["rest_density"] if tension else 0.0)


def surface_tension_parameters(config):
    """The core's `SurfaceTensionParameters` of scene key surface_tension, None when off."""
    tension = config.get("surface_tension")
    if tension is None:
        return None
    return SurfaceTensionParameters(model=tension["model"], coefficient=tension["coefficient"],
                                    adhesion=tension["adhesion"], threshold=tension["threshold"])


def gradient_norm(config):
    """G0 of the scene's kernel on its rest lattice (core/kernels.lattice_gradient_norm)."""
    return lattice_gradient_norm(KERNELS[config["kernel"]], config["effective_radius"],
                                 config["particle_spacing"])


def make_boundary(config, distance_field, grid, boundary_positions=None):
    """The wall model of scene key `boundary` (core/boundary.py)."""
    positions = np.empty((0, 3)) if boundary_positions is None else boundary_positions
    walls = (distance_field, grid, config["restitution"], config["friction"], positions,
             KERNELS[config["kernel"]], config["effective_radius"])
    if config["boundary"] == "particles":
        return LatticeBoundary(*walls, config["particle_mass"] / config["rest_density"])
    if config["boundary"] == "akinci":
        return AkinciBoundary(*walls)
    return CollisionBoundary(distance_field, grid, config["restitution"], config["friction"])


def common_parameters(config, speed_of_sound):
    """The `SolverParameters` fields of a resolved scene config, as keywords; `speed_of_sound` is
    the c0 of the adaptive step's CFL condition (0 for dfsph, which is incompressible)."""
    terms = config["terms"]
    viscosity = config["viscosity"] if terms["viscosity"] else 0.0
    return dict(rest_density=config["rest_density"], particle_mass=config["particle_mass"],
                support=config["effective_radius"], kernel=KERNELS[config["kernel"]],
                time_step=time_step_control(config, speed_of_sound, viscosity),
                kinematic_viscosity=viscosity, pressure_enabled=terms["pressure"],
                neighbour_skin=config["neighbour_skin"],
                surface_tension=surface_tension_parameters(config))


def accurate_parameters(config, speed_of_sound):
    """`common_parameters` and the `AccurateSolverParameters` fields (wcsph, dfsph)."""
    return dict(common_parameters(config, speed_of_sound), speed_of_sound=config["speed_of_sound"],
                artificial_viscosity=config["artificial_viscosity"],
                gradient_norm=gradient_norm(config))


def muller2003_parameters(config):
    """The seed model's parameters; its adaptive step's c0 is sqrt(gas_constant)."""
    return Muller2003Parameters(
        **common_parameters(config, math.sqrt(config["gas_constant"])),
        gas_constant=config["gas_constant"],
        clamp_negative_pressure=config["clamp_negative_pressure"],
        pressure_gradient=config.get("pressure_gradient", "muller2003"))


def wcsph_parameters(config):
    return WCSPHParameters(**accurate_parameters(config, config["speed_of_sound"]),
                           density_diffusion=config["density_diffusion"])


def dfsph_parameters(config):
    settings = config["dfsph"]
    return DFSPHParameters(
        **accurate_parameters(config, 0.0),
        density_tolerance=settings["density_tolerance"],
        divergence_tolerance=settings["divergence_tolerance"],
        min_iterations=settings["min_iterations"], max_iterations=settings["max_iterations"],
        min_divergence_iterations=settings["min_divergence_iterations"],
        divergence_solver=settings["divergence_solver"], warm_start=settings["warm_start"],
        relaxation=settings["relaxation"])


def pbf_parameters(config):
    settings = config["pbf"]
    return PBFParameters(
        **common_parameters(config, 0.0), gradient_norm=gradient_norm(config),
        **{name: settings[name] for name in (
            "min_iterations", "max_iterations", "density_tolerance", "relaxation", "tensile_k",
            "tensile_n", "tensile_dq", "xsph", "vorticity", "warm_start")})


@dataclass(frozen=True)
class SolverKind:
    """One entry of SOLVERS: the solver class, its parameter class, and the function that builds
    those parameters from a resolved scene config."""

    solver: type
    parameters: type
    make_parameters: Callable[[dict], SolverParameters]


# scene key `solver` -> its classes and the one place its parameters are made from a scene config
SOLVERS = {
    "muller2003": SolverKind(Muller2003, Muller2003Parameters, muller2003_parameters),
    "wcsph": SolverKind(WCSPH, WCSPHParameters, wcsph_parameters),
    "dfsph": SolverKind(DFSPH, DFSPHParameters, dfsph_parameters),
    "pbf": SolverKind(PBF, PBFParameters, pbf_parameters),
}


def solver_parameters(config):
    """The parameters of the solver a resolved scene config asks for (scene key `solver`)."""
    kind = SOLVERS.get(config["solver"])
    if kind is None:
        raise ValueError(f"scene key 'solver': unknown solver {config['solver']!r}")
    return kind.make_parameters(config)


def make_solver(config, distance_field, boundary_positions=None, grid=None):
    """The solver a resolved scene config asks for (scene key `solver`); `boundary_positions` (M, 3)
    are the scene's wall particles (scene key boundary: particles)."""
    parameters = solver_parameters(config)
    grid = solver_grid(config, distance_field) if grid is None else grid
    boundary = make_boundary(config, distance_field, grid, boundary_positions)
    return SOLVERS[config["solver"]].solver(parameters, boundary)


def interior_volume(distance_field):
    """The container's interior volume up to its rim (m^3): the distance field's inside nodes at or
    below the rim, a cell each."""
    field = distance_field
    heights = field.origin[2] + np.arange(field.phi.shape[2]) * field.cell_size
    below_rim = heights <= field.rim_height + 1e-9
    inside = (field.inside[:, :, below_rim] != 0) & (field.phi[:, :, below_rim] > 0.0)
    return float(np.count_nonzero(inside)) * field.cell_size ** 3


class SimulationUnstable(RuntimeError):
    """The run has blown up: a particle faster than the scene's speed_of_sound, or a non-finite
    velocity. The state is left as it was; `Simulation.reset()` starts over."""


class SimulationPaused(SimulationUnstable):
    """The guard has paused the run after repeated failures (`Simulation.pause_reason`): the state is
    the last good one, and `step()` raises this until `Simulation.reset()`."""


class Simulation:
    """A running fluid: `step()`, `advance(seconds)`, `gravity`, `state`, `diagnostics`, `reset()`.

    `guard`: False or None (a blow-up raises `SimulationUnstable`), True (the guard with the default
    `core.guard.GuardSettings`) or a `GuardSettings`: the guard keeps recent good states and rolls a
    failed step back (a non-finite value, a particle through a wall, or one faster than the scene's
    speed_of_sound) to retry it with a smaller step (`step`, `take_guard_events`)."""

    def __init__(self, scene, guard=False):
        self.scene = scene
        config = scene.config
        self.grid = solver_grid(config, scene.distance_field)
        self.solver = make_solver(config, scene.distance_field,
                                  getattr(scene, "boundary_positions", None), self.grid)
        self._gravity_enabled = bool(config["terms"]["gravity"])
        self._rotating_frame = bool(config["rotating_frame"])
        self._ledger = LoadLedger(config["particle_mass"])
        self._frame_impulse = np.zeros(6)
        self._interior_volume = None
        self._probes = ProbeSet(config["probes"], scene.distance_field, config["effective_radius"],
                                config["particle_mass"], config["rest_density"],
                                config["particle_spacing"])
        settings = guard_settings(guard)
        self._guard = Guard(settings) if settings is not None else None
        self._base_parameters = self.solver.parameters
        self.reset()

    @classmethod
    def from_scene(cls, source="tank", overrides=None, guard=False):
        """Build the scene `source` (preset name or YAML path) with dotted-key `overrides`; `guard`
        as for `Simulation`."""
        from .scene import build_scene

        return cls(build_scene(source, overrides), guard=guard)

    def reset(self):
        """Back to the scene's initial particles, gravity and time 0; the guard's kept states, step
        scale, rollback count and pause are cleared."""
        positions = np.asarray(self.scene.positions, dtype=np.float64)
        self._state = ParticleState(positions, np.zeros_like(positions), self.grid)
        self.spilled_count = 0
        self.leaked_count = 0
        self.solver.reset()
        self.gravity = self.scene.config["gravity"]
        self.frame_motion = STILL
        self._ledger.reset(self._state)
        self.time = 0.0
        self.step_count = 0
        if self._guard is not None:
            if self._guard.scale != 1.0:
                self.solver.parameters = self._base_parameters
            self._guard.reset()
            self._guard.keep(self._snapshot())

    @property
    def guard(self):
        """The guard's `GuardSettings`, or None when it is off."""
        return None if self._guard is None else self._guard.settings

    @property
    def paused(self):
        """Whether the guard has paused the run (`step` then raises `SimulationPaused`)."""
        return self._guard is not None and self._guard.paused

    @property
    def pause_reason(self):
        """Why the guard paused the run, a sentence ("" when running)."""
        return "" if self._guard is None else self._guard.pause_reason

    def take_guard_events(self):
        """The guard's `GuardEvent`s (one per rollback) since the last call; [] with the guard off."""
        return [] if self._guard is None else self._guard.take_events()

    @property
    def gravity(self):
        """Body force per mass on the fluid in the container frame (3,), m/s^2."""
        return self._gravity.copy()

    @gravity.setter
    def gravity(self, value):
        vector = np.asarray(value, dtype=np.float64)
        if vector.shape != (3,) or not np.all(np.isfinite(vector)):
            raise ValueError(f"gravity must be 3 finite numbers (m/s^2), got {value!r}")
        self._gravity = vector.copy()
        self._body_acceleration = vector.copy() if self._gravity_enabled else np.zeros(3)

    @property
    def frame_motion(self):
        """The container's turning (`core.frame.FrameMotion`, container frame); `gravity` is then the
        body force at the container origin. Ignored when the scene's rotating_frame is false."""
        return self._frame_motion

    @frame_motion.setter
    def frame_motion(self, value):
        if not isinstance(value, FrameMotion):
            raise TypeError(f"frame_motion must be a core.frame.FrameMotion, got {value!r}")
        self._frame_motion = value
        self._applied_frame = value if self._rotating_frame and value.turning else None

    def container_load(self):
        """The liquid's push on the container since time 0 (`core.frame.ContainerLoad`: impulse N s,
        angular impulse N m s about the container origin, container frame); the mean wrench between
        two is `core.frame.mean_wrench(earlier, later)`."""
        return self._ledger.load(self._state, self.time)

    def liquid_state(self):
        """The liquid in the container: `mass` (kg), `center_of_mass` (3,) m (container frame; NaN
        when empty), `spilled_mass` (kg, left through the opening since the start), `volume` (m^3, at
        rest density) and `fill_fraction` (that volume over the container's interior volume)."""
        config = self.scene.config
        m = config["particle_mass"]
        n = self._state.count
        sums = self._ledger.moments(self._state)
        centre = sums[6:9] / n if n else np.full(3, np.nan)
        if self._interior_volume is None:
            self._interior_volume = interior_volume(self.scene.distance_field)
        volume = n * m / config["rest_density"]
        return SimpleNamespace(mass=n * m, center_of_mass=centre.copy(),
                               spilled_mass=self.spilled_count * m, volume=volume,
                               fill_fraction=volume / self._interior_volume)

    @property
    def probes(self):
        """The scene's probes (`core.probes.Probe`: name, kind 'pressure' or 'elevation', point,
        unit), in the order of scene key `probes`."""
        return list(self._probes.probes)

    def probe_values(self):
        """{probe name: value}: pressure probes in Pa, elevation probes as the free surface's height
        z (m, container frame) on their line (`core.probes`)."""
        state = self._state
        return self._probes.values(state.position, state.pressure)

    @property
    def time_step(self):
        """The dt the next step will use (s)."""
        return self.solver.time_step(self._state)

    @property
    def particle_count(self):
        return self._state.count

    def step(self):
        """One solver step; returns its dt (s), or 0.0 when the guard rolled the step back.

        Particles that end the step off the container's interior leave the run: through an open
        container's opening (off the interior at or above its rim, or above the distance field's
        grid, or anywhere once they have been over the rim, e.g. down the wall's outer face) they
        are counted in `spilled_count`, through a wall in `leaked_count` (a defect). A
        particle still in wall material stays: the wall rule's projection can leave one there at a
        corner, where the trilinear field is inexact, and the next step's rule takes it out
        (docs/solver_design.md, "Simulation.step: spilled particles").

        A step that leaves a non-finite position or velocity, or a particle faster than the scene's
        speed_of_sound (10 x its expected maximum speed by default), has blown up: its CFL step would
        shrink towards zero instead of ending (docs/solver_design.md, "Simulation.step: the speed
        limit"). Without the guard this raises `SimulationUnstable`. With it, such a step and one
        that leaks are rolled back to the last good state (time goes back to its time) and retried
        with a smaller step (`take_guard_events`); after repeated failures the run pauses and this
        raises `SimulationPaused` until `reset()` (docs/stability_design.md)."""
        if self.paused:
            raise SimulationPaused(self.pause_reason)
        start = self._ledger.step_start(self._state)
        frame_impulse = self._frame_impulse
        frame_impulse[:] = 0.0
        dt = self.solver.step(self._state, self._body_acceleration, self._applied_frame,
                              frame_impulse)
        self._ledger.account_step(start, self._body_acceleration, frame_impulse, dt)
        self.time += dt
        self.step_count += 1
        state = self._state
        bad = nonfinite_count(state.position, state.velocity)
        escaped = self.solver.boundary.escaped
        leaked = int(np.count_nonzero(escaped == LEAKED)) if not bad else 0
        if self._guard is not None and (bad or leaked):
            if bad:
                return self._roll_back("nonfinite", f"{bad} particles have a non-finite position "
                                       f"or velocity after a step of {dt:.3g} s")
            return self._roll_back("leak", self._leak_detail(escaped, leaked, dt))
        if not bad:
            self._remove_escaped(escaped)
        velocity = self._state.velocity
        speed = max_norm(velocity) if not bad else math.nan
        limit = self.scene.config["speed_of_sound"]
        if not speed <= limit:
            if self._guard is not None:
                return self._roll_back("speed", f"a particle moves at {speed:.3g} m/s after a step "
                                       f"of {dt:.3g} s, above speed_of_sound {limit:.3g} m/s")
            raise SimulationUnstable(
                f"the simulation became unstable at t = {self.time:.4g} s (step {self.step_count}): "
                f"a particle moves at {speed:.3g} m/s, above speed_of_sound {limit:.3g} m/s (the "
                f"scene's bound on fluid speeds); try smaller steps (time_step; time_step_max or "
                f"cfl_factor when adaptive), a tighter dfsph.density_tolerance, more viscosity, or a "
                f"larger speed_of_sound if the flow is that fast")
        if self._guard is not None:
            self._guarded_good_step()
        return dt

    def _remove_escaped(self, escaped):
        gone = escaped != KEPT
        if gone.any():
            spilled = int(np.count_nonzero(escaped == SPILLED))
            self.spilled_count += spilled
            self.leaked_count += int(np.count_nonzero(gone)) - spilled
            self._ledger.particles_removed(self._state, gone)
            self._state.remove(gone)
            self.solver.particles_removed()

    def _leak_detail(self, escaped, leaked, dt):
        first = int(np.argmax(escaped == LEAKED))
        x, y, z = self._state.position[:, first]
        return (f"{leaked} particles went through a wall in a step of {dt:.3g} s (one at "
                f"({x:.3f}, {y:.3f}, {z:.3f}) m)")

    # ---- the guard ------------------------------------------------------------------------------
    def _snapshot(self):
        return Snapshot(self._state.arrays(), self.time, self.step_count,
                        {"spilled_count": self.spilled_count, "leaked_count": self.leaked_count,
                         "load": self._ledger.values()},
                        solver_step_state(self.solver))

    def _guarded_good_step(self):
        due, grew = self._guard.good_step()
        if grew:
            self._apply_scale()
        if due:
            self._guard.keep(self._snapshot())

    def _apply_scale(self):
        self.solver.parameters = scaled_parameters(self._base_parameters, self._guard.scale)

    def _roll_back(self, cause, detail):
        """Restore the guard's last good state after a failed step and retry smaller; returns 0.0,
        or raises `SimulationPaused` when the guard pauses the run."""
        guard = self._guard
        if guard.scale == 1.0:
            self._base_parameters = self.solver.parameters
        snapshot = guard.failure(self.time, self.step_count, cause, detail)
        self._state = ParticleState.from_arrays(snapshot.arrays, self.grid)
        self.time = snapshot.time
        self.step_count = snapshot.step_count
        self.spilled_count = snapshot.counters["spilled_count"]
        self.leaked_count = snapshot.counters["leaked_count"]
        self._ledger.restore(snapshot.counters["load"])
        restore_solver_step_state(self.solver, snapshot.solver_state)
        # a new state object: the neighbour lists are rebuilt and the solver's arrays reallocated
        self.solver.particles_removed()
        self._apply_scale()
        if guard.paused:
            raise SimulationPaused(guard.pause_reason)
        return 0.0

    def advance(self, seconds):
        """Step until simulated time has advanced by `seconds` (the last step is not shortened).
        Returns the number of steps taken (rolled-back ones included)."""
        end = self.time + float(seconds)
        steps = 0
        while self.time < end - 1e-12:
            self.step()
            steps += 1
        return steps

    @property
    def state(self):
        """position (N,3) m, velocity (N,3) m/s, density (N,) kg/m^3, pressure (N,) Pa, in particle-id
        order (copies), and particle_id (N,) int64, ascending: each particle's index in the scene's
        initial particles (ids of removed particles are missing)."""
        arrays = self._state.in_id_order()
        arrays["particle_id"] = np.sort(self._state.particle_id)
        return SimpleNamespace(**arrays)

    @property
    def raw_state(self):
        """The solver's own `ParticleState` (cell-sorted, (3, N) arrays); read-only by convention."""
        return self._state

    @property
    def diagnostics(self):
        """time (s), steps, dt (s: the last step's, or the next fixed one), particles,
        density_error_avg/max (relative), kinetic_energy (J), outside_count, nonfinite_count,
        spilled_count (particles that left through an open container's opening since the start),
        leaked_count (particles removed through a wall: a defect), the guard's rollbacks (since
        the start), last_rollback_cause ("" if none), time_step_scale (1.0 normally) and paused
        (all 0, "", 1.0 and False with the guard off), and the solver's own figures (dfsph:
        density_iterations, divergence_iterations, solver_density_error,
        solver_divergence_error of the last step)."""
        config = self.scene.config
        figures = state_diagnostics(self._state, config["particle_mass"], config["rest_density"],
                                    self.scene.distance_field)
        guard = self._guard
        return {"time": self.time, "steps": self.step_count, "dt": self.time_step,
                "particles": self.particle_count, "spilled_count": self.spilled_count,
                "leaked_count": self.leaked_count,
                "rollbacks": 0 if guard is None else guard.rollbacks,
                "last_rollback_cause": "" if guard is None else guard.last_cause,
                "time_step_scale": 1.0 if guard is None else guard.scale,
                "paused": self.paused, **figures, **self.solver.statistics()}
