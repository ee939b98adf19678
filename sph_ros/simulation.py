"""The Python API: a scene, a solver and a particle state, stepped in simulated time.

    sim = Simulation.from_scene("tank")      # preset name or YAML path
    sim.gravity = (0.0, 3.36, -9.22)         # body force per mass in the container frame, m/s^2
    sim.advance(2.0)                         # simulated seconds
    sim.state.position, sim.diagnostics

Not thread-safe by itself: a caller that steps in one thread and reads in another holds a lock.
"""
from types import SimpleNamespace

import numpy as np

from .core.diagnostics import state_diagnostics
from .core.grid import NeighbourGrid
from .core.solvers.muller2003 import Muller2003, Muller2003Parameters
from .core.state import ParticleState


def make_solver(config, distance_field):
    """The solver a resolved scene config asks for (scene key `solver`)."""
    terms = config["terms"]
    if config["solver"] == "muller2003":
        parameters = Muller2003Parameters(
            rest_density=config["rest_density"],
            gas_constant=config["gas_constant"],
            viscosity=config["viscosity"],
            effective_radius=config["effective_radius"],
            particle_mass=config["particle_mass"],
            time_step=config["time_step"],
            restitution=config["restitution"],
            friction=config["friction"],
            clamp_negative_pressure=config["clamp_negative_pressure"],
            pressure_gradient=config.get("pressure_gradient", "muller2003"),
            pressure_enabled=terms["pressure"],
            viscosity_enabled=terms["viscosity"],
        )
        return Muller2003(parameters, distance_field)
    raise ValueError(f"scene key 'solver': unknown solver {config['solver']!r}")


class Simulation:
    """A running fluid: `step()`, `advance(seconds)`, `gravity`, `state`, `diagnostics`, `reset()`."""

    def __init__(self, scene):
        self.scene = scene
        config = scene.config
        self.solver = make_solver(config, scene.distance_field)
        field = scene.distance_field
        lower = field.origin
        upper = field.origin + (np.array(field.phi.shape) - 1) * field.cell_size
        self.grid = NeighbourGrid.covering(lower, upper, config["effective_radius"])
        self._gravity_enabled = bool(config["terms"]["gravity"])
        self.reset()

    @classmethod
    def from_scene(cls, source="tank", overrides=None):
        """Build the scene `source` (preset name or YAML path) with dotted-key `overrides`."""
        from .scene import build_scene

        return cls(build_scene(source, overrides))

    def reset(self):
        """Back to the scene's initial particles, gravity and time 0."""
        positions = np.asarray(self.scene.positions, dtype=np.float64)
        self._state = ParticleState(positions, np.zeros_like(positions), self.grid)
        self.gravity = self.scene.config["gravity"]
        self.time = 0.0
        self.step_count = 0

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
    def time_step(self):
        """The dt the next step will use (s)."""
        return self.solver.time_step(self._state)

    @property
    def particle_count(self):
        return self._state.count

    def step(self):
        """One solver step; returns its dt (s)."""
        dt = self.solver.step(self._state, self._body_acceleration)
        self.time += dt
        self.step_count += 1
        return dt

    def advance(self, seconds):
        """Step until simulated time has advanced by `seconds` (the last step is not shortened).
        Returns the number of steps taken."""
        end = self.time + float(seconds)
        steps = 0
        while self.time < end - 1e-12:
            self.step()
            steps += 1
        return steps

    @property
    def state(self):
        """position (N,3) m, velocity (N,3) m/s, density (N,) kg/m^3, pressure (N,) Pa, in particle-id
        order (copies)."""
        return SimpleNamespace(**self._state.in_id_order())

    @property
    def raw_state(self):
        """The solver's own `ParticleState` (cell-sorted, (3, N) arrays); read-only by convention."""
        return self._state

    @property
    def diagnostics(self):
        """time (s), steps, dt (s), particles, density_error_avg/max (relative), kinetic_energy (J),
        outside_count, nonfinite_count."""
        config = self.scene.config
        figures = state_diagnostics(self._state, config["particle_mass"], config["rest_density"],
                                    self.scene.distance_field)
        return {"time": self.time, "steps": self.step_count, "dt": self.time_step,
                "particles": self.particle_count, **figures}
