"""Weakly compressible SPH (Becker & Teschner 2007, "Weakly compressible SPH for free surface flows",
SCA): density by summation (with the wall particles of Akinci et al. 2012), the Tait equation of
state with c0 from the scene, Monaghan's symmetric pressure force and artificial viscosity, optional
laminar viscosity and delta-SPH density diffusion, symplectic Euler with an adaptive step.

With `density_diffusion` > 0 the density is instead integrated by the continuity equation plus the
diffusive term of Molteni & Colagrossi 2009 (the usual delta-SPH form of dam-break codes).
"""
from dataclasses import dataclass

import numpy as np

from .. import kernels, passes, terms
from ..surface_tension import SurfaceTension
from ..frame import add_frame_accelerations
from ..grid import NeighbourSearch
from ..timestep import drift, kick, max_norm, max_norm_shifted
from . import AccurateSolverParameters


@dataclass(frozen=True, kw_only=True)
class WCSPHParameters(AccurateSolverParameters):
    """Settings of the wcsph solver, SI units: the common ones and the density diffusion."""

    density_diffusion: float = 0.0  # delta-SPH delta (0: summation density)


class WCSPH:
    """Steps a `ParticleState` with weakly compressible SPH against a boundary (core/boundary.py)."""

    name = "wcsph"
    # what a step leaves for the next besides the particle arrays: the guard keeps and restores it
    STEP_STATE = ("last_dt",)

    def __init__(self, parameters, boundary):
        self.parameters = parameters
        self.boundary = boundary
        self.neighbours = NeighbourSearch(parameters.support,
                                          parameters.neighbour_skin * parameters.support, boundary)
        self.stiffness = terms.tait_stiffness(parameters.rest_density, parameters.speed_of_sound)
        self._shift = np.zeros(3)
        self._reduced = None  # p / rho^2 of the step (`passes.tait_pressure`)
        self.tension = SurfaceTension.of(parameters)  # None: the scene has no surface tension
        self.reset()

    def reset(self):
        """Forget the run so far (a new state follows): the next step starts as the first did."""
        self.last_dt = None
        self._rate = None

    def particles_removed(self):
        """The state lost particles (`ParticleState.remove`): the continuity rate is reallocated on the
        next step (the carried continuity density was thinned with the state)."""
        self._rate = None

    def time_step(self, state):
        """The last step's dt (s); before the first step, the CFL step of the state at rest."""
        if self.last_dt is None:
            return self.parameters.time_step.step(max_norm(state.velocity), 0.0)
        return self.last_dt

    def statistics(self):
        return {}

    def step(self, state, body_acceleration, frame_motion=None, frame_impulse=None):
        """Advance `state` by one adaptive step under the body force per mass `body_acceleration`
        (3,) m/s^2 at the container origin and `frame_motion`'s fictitious forces (as `DFSPH.step`)."""
        p = self.parameters
        self.neighbours.update(state)
        self.density(state)
        if self._reduced is None or self._reduced.shape != state.pressure.shape:
            self._reduced = np.zeros_like(state.pressure)
        passes.tait_pressure(state.density, p.rest_density, self.stiffness, state.pressure,
                             self._reduced)
        self.accelerations(state)
        if self.tension is not None:
            self.tension.add(state.position, state.density,
                             *passes.neighbour_arguments(self.neighbours, self.boundary),
                             state.acceleration)
        dt = self.choose_time_step(state, body_acceleration)
        if p.density_diffusion > 0.0:
            state.continuity_density += dt * self._rate
        add_frame_accelerations(frame_motion, state, state.acceleration, dt, frame_impulse)
        kick(state.velocity, state.acceleration, body_acceleration, dt)
        drift(state.position, state.velocity, dt)
        self.boundary.guard(state)
        self.last_dt = dt
        return dt

    # ---- the passes -------------------------------------------------------------------------------
    def density(self, state):
        """Summation density (Akinci walls included), or, with delta-SPH, the continuity rate."""
        p = self.parameters
        lists, walls = passes.neighbour_arguments(self.neighbours, self.boundary)
        if p.density_diffusion > 0.0:
            if self._rate is None:
                self._rate = np.zeros(state.count)
                state.carry("continuity_density", p.rest_density)
            state.density[:] = state.continuity_density
            passes.continuity_density_rate(
                p.kernel, state.position, state.velocity, state.density, lists, walls,
                passes.fluid_constants(p), p.density_diffusion, p.speed_of_sound, self._rate)
            return
        passes.density_summation(p.kernel, state.position, lists, walls, passes.fluid_constants(p),
                                 state.density)

    def accelerations(self, state):
        """Viscous (if enabled) and pressure accelerations into state.acceleration, in one pass."""
        p = self.parameters
        viscous = passes.ViscousCoefficients(p.particle_mass, 0.5 * p.support, p.kinematic_viscosity,
                                             p.artificial_viscosity, p.speed_of_sound)
        lists, walls = passes.neighbour_arguments(self.neighbours, self.boundary)
        passes.wcsph_accelerations(
            p.kernel, state.position, state.velocity, state.density, self._reduced, lists, walls,
            passes.fluid_constants(p), viscous, 1.0 / p.gradient_norm if p.pressure_enabled else 0.0,
            state.acceleration)

    def choose_time_step(self, state, body_acceleration):
        """CFL on c0 + v_max, the force condition on max |a + g| and the viscous condition."""
        self._shift[:] = body_acceleration
        return self.parameters.time_step.step(max_norm(state.velocity),
                                              max_norm_shifted(state.acceleration, self._shift))


def kernel_id(name):
    return kernels.KERNELS[name]
