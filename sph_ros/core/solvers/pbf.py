"""Position-based fluids (Macklin & Müller 2013, "Position Based Fluids", ACM TOG 32(4), SIGGRAPH):
per step, predict x* = x + dt (v + dt g) (alg. 1, lines 1-4), find neighbours once, then a few
Jacobi iterations of the density constraint C_i = rho_i / rho_0 - 1 on the positions (eqs. 1-12,
with the tensile correction of eq. 13), the velocity from the positions' change (line 21), XSPH
viscosity (eq. 17) and, optionally, vorticity confinement (eqs. 15-16). Walls: boundary particles
that add rho_0 V_b W_ib to the density, as in dfsph (Akinci et al. 2012), and push with the fluid
particle's own multiplier, as SPlisHSPlasH's PBF does: dfsph's mirrored wall (twice that push)
makes the floor layer jitter at this solver's steps (docs/live_solver_study.md).

The iterations are warm-started as dfsph's solves are (Bender & Koschier 2017; Ihmsen et al. 2014):
the first applies a share of the multipliers that the last step summed, so that a resting column's
weight, carried by the same multipliers every step, does not have to be rebuilt from zero by a few
iterations that reach only a few particle layers.

The cloud's `pressure` is the pressure whose SPH gradient moves the particles as the step's
multipliers did: Delta x_i = V sum_j (lambda_i + lambda_j) grad W_ij is -dt^2 / rho_0 times the SPH
pressure gradient of p = -rho_0 lambda / dt^2; as in dfsph the SPH gradient on the rest lattice is
G0 times the true one, so p_i = -G0 rho_0 (sum of lambda_i over the step) / dt^2 (Pa, >= 0). Next
to a wall, whose particles push with lambda_i alone, a resting layer needs about twice the
multiplier of the bulk's pressure there, so that layer reads up to twice its hydrostatic pressure.
"""
from dataclasses import dataclass

import numpy as np

from .. import kernels, position_passes
from ..frame import add_frame_accelerations
from ..grid import NeighbourSearch
from ..passes import fluid_constants, neighbour_arguments
from ..surface_tension import SurfaceTension
from ..diagnostics import compression
from ..timestep import drift, kick, max_norm
from . import SolverParameters


@dataclass(frozen=True, kw_only=True)
class PBFParameters(SolverParameters):
    """Settings of the pbf solver, SI units unless said: the common ones and the constraint's."""

    min_iterations: int  # Jacobi iterations of the density constraint per step, at least
    max_iterations: int  # and at most
    density_tolerance: float  # stop when the average compression max(rho / rho_0 - 1, 0) is below
    relaxation: float  # epsilon of eq. 11 as a fraction of a bulk particle's sum |grad C|^2
    tensile_k: float  # k of eq. 13 as a fraction of a bulk particle's 1 / sum |grad C|^2
    tensile_n: int
    tensile_dq: float  # dq of eq. 13 as a fraction of h
    xsph: float  # c of eq. 17
    vorticity: float  # eps of eq. 16, m/s per 1/s (0: off)
    warm_start: float  # share of the last step's summed multipliers the first iteration applies
    gradient_norm: float = 1.0  # G0 (kernels.lattice_gradient_norm), for the pressure output


def bulk_constraint_gradient(kernel, support, spacing):
    """sum_k |grad_k C_i|^2 (1/m^2) of a particle inside the rest lattice of `spacing` (m): there
    grad_i C_i = 0 and grad_j C_i = -V grad W_ij (V = spacing^3); the scale of epsilon and s_corr."""
    reach = int(np.ceil(support / spacing))
    steps = np.arange(-reach, reach + 1) * spacing
    x, y, z = np.meshgrid(steps, steps, steps, indexing="ij")
    r = np.sqrt(x * x + y * y + z * z).ravel()
    r = r[(r > 0.0) & (r < support)]
    _, cg = kernels.kernel_coefficients(kernel, support)
    f = np.array([kernels.kernel_gradient_over_r(kernel, value, support, cg) for value in r])
    return float(np.sum((spacing ** 3 * f * r) ** 2))


class PBF:
    """Steps a `ParticleState` with position-based fluids against a boundary (core/boundary.py)."""

    name = "pbf"
    # what a step leaves for the next besides the particle arrays: the guard keeps and restores it
    STEP_STATE = ("last_dt", "tension_peak")

    def __init__(self, parameters, boundary):
        self.parameters = parameters
        self.boundary = boundary
        self.neighbours = NeighbourSearch(parameters.support,
                                          parameters.neighbour_skin * parameters.support, boundary)
        spacing = (parameters.particle_mass / parameters.rest_density) ** (1.0 / 3.0)
        self.bulk_gradient = bulk_constraint_gradient(parameters.kernel, parameters.support, spacing)
        self.tension = SurfaceTension.of(parameters)  # None: the scene has no surface tension
        self.reset()

    def reset(self):
        """Forget the run so far (a new state follows): the next step starts as the first did."""
        self._arrays = None
        self.last_dt = None
        # m/s^2, the last step's largest surface tension acceleration; before the first step,
        # unknown, so that step is the smallest
        self.tension_peak = np.inf if self.tension is not None else 0.0
        self.density_iterations = 0
        self.solver_error = 0.0

    def particles_removed(self):
        """The state lost particles: the arrays are reallocated on the next step (the carried
        multipliers were thinned with the state)."""
        self._arrays = None

    def _allocate(self, state):
        n = state.count
        self._arrays = True
        self.multiplier = np.zeros(n)
        self.correction = np.zeros((3, n))
        self.total_correction = np.zeros((3, n))
        self.smoothed = np.zeros((3, n))
        self.vorticity = np.zeros((3, n))
        self._no_acceleration = np.zeros((3, n))
        self._frame_acceleration = np.zeros((3, n))
        state.carry("pbf_multiplier")  # the multipliers summed over the last step, m^2

    def time_step(self, state):
        """The last step's dt (s); before the first step, the largest step."""
        if self.last_dt is None:
            return self.parameters.time_step.step(max_norm(state.velocity), 0.0)
        return self.last_dt

    def statistics(self):
        """The last step's iterations and its final average compression."""
        return {"density_iterations": self.density_iterations, "solver_density_error": self.solver_error}

    def constraint_settings(self):
        """`position_passes.ConstraintSettings` in SI units (the fractions scaled by the bulk sum)."""
        p = self.parameters
        return position_passes.ConstraintSettings(p.relaxation * self.bulk_gradient,
                                                  p.tensile_k / self.bulk_gradient, p.tensile_n,
                                                  p.tensile_dq * p.support)

    def step(self, state, body_acceleration, frame_motion=None, frame_impulse=None):
        """Advance `state` by one step under the body force per mass `body_acceleration` (3,) m/s^2
        at the container origin and the fictitious forces of `frame_motion` (`core.frame`; None:
        the frame does not turn), whose impulse sums go to `frame_impulse` (6,) if given."""
        p = self.parameters
        if self._arrays is None or self.multiplier.shape[0] != state.count:
            self._allocate(state)
        dt = self.choose_time_step(state, body_acceleration)
        self.predict(state, body_acceleration, dt, frame_motion, frame_impulse)
        self.neighbours.update(state)
        if p.pressure_enabled:
            self.solve_density(state)
        else:
            self.total_correction[:] = 0.0
        position_passes.velocities_from_corrections(state.velocity, self.total_correction, 1.0 / dt)
        self.boundary.guard(state)
        self.smooth_velocities(state, dt)
        if self.tension is not None:
            self.surface_tension_kick(state, dt)
        # the multipliers' sum is a displacement per step; as pressure it is per dt^2
        np.multiply(state.pbf_multiplier, -p.gradient_norm * p.rest_density / (dt * dt),
                    out=state.pressure)
        self.last_dt = dt
        return dt

    # ---- the passes -------------------------------------------------------------------------------
    def choose_time_step(self, state, body_acceleration):
        """Velocity CFL and the force condition on the body force plus the last step's largest
        surface tension acceleration (the adaptive step's rules)."""
        return self.parameters.time_step.step(
            max_norm(state.velocity), float(np.linalg.norm(body_acceleration)) + self.tension_peak)

    def predict(self, state, body_acceleration, dt, frame_motion=None, frame_impulse=None):
        """v* = v + dt (g + a_frame), x* = x + dt v* (alg. 1, lines 2-3)."""
        acceleration = self._no_acceleration
        if frame_motion is not None and frame_motion.turning:
            acceleration = self._frame_acceleration
            acceleration[:] = 0.0
            add_frame_accelerations(frame_motion, state, acceleration, dt, frame_impulse)
        kick(state.velocity, acceleration, body_acceleration, dt)
        drift(state.position, state.velocity, dt)

    def solve_density(self, state):
        """The warm start, then Jacobi iterations of the density constraint: at least
        min_iterations, and more, up to max_iterations, while the average compression exceeds the
        tolerance. Each iteration evaluates the density and multipliers at the current positions and
        corrects the positions; an evaluation that finds the tolerance met ends the solve without a
        correction, so state.density is the last one evaluated (one correction behind when the
        iterations run out). The summed corrections go to `total_correction`, the summed multipliers
        to state.pbf_multiplier."""
        p = self.parameters
        lists, walls = neighbour_arguments(self.neighbours, self.boundary)
        constants = fluid_constants(p)
        settings = self.constraint_settings()
        self.total_correction[:] = 0.0
        summed = state.pbf_multiplier
        if p.warm_start > 0.0:
            np.multiply(summed, p.warm_start, out=self.multiplier)
            summed[:] = self.multiplier
            self._correct(state, lists, walls, constants, settings)
        else:
            summed[:] = 0.0
        self.density_iterations = 0
        while self.density_iterations < p.max_iterations:
            position_passes.density_multipliers(p.kernel, state.position, lists, walls, constants,
                                                settings, state.density, self.multiplier, summed)
            self.solver_error = compression(state.density, p.rest_density)[0]
            if self.density_iterations >= p.min_iterations and \
                    self.solver_error <= p.density_tolerance:
                summed -= self.multiplier  # evaluated, not applied
                break
            self._correct(state, lists, walls, constants, settings)
            self.density_iterations += 1

    def _correct(self, state, lists, walls, constants, settings):
        position_passes.position_corrections(self.parameters.kernel, state.position, lists, walls,
                                             constants, settings, self.multiplier, self.correction)
        position_passes.apply_corrections(state.position, self.correction, self.total_correction)

    def surface_tension_kick(self, state, dt):
        """v += dt a_tension at the step's corrected positions and last density, as the vorticity
        confinement is applied: after the position solve, on the lists found at x*."""
        lists, walls = neighbour_arguments(self.neighbours, self.boundary)
        acceleration = self._frame_acceleration
        acceleration[:] = 0.0
        self.tension.add(state.position, state.density, lists, walls, acceleration)
        state.velocity += dt * acceleration
        self.tension_peak = max_norm(acceleration)

    def smooth_velocities(self, state, dt):
        """XSPH viscosity and, with `vorticity` > 0, vorticity confinement (eqs. 15-17)."""
        p = self.parameters
        if p.xsph <= 0.0 and p.vorticity <= 0.0:
            return
        lists, _ = neighbour_arguments(self.neighbours, self.boundary)
        constants = fluid_constants(p)
        position_passes.xsph_and_vorticity(p.kernel, state.position, state.velocity, state.density,
                                           lists, constants, p.xsph, self.smoothed, self.vorticity)
        state.velocity, self.smoothed = self.smoothed, state.velocity
        if p.vorticity > 0.0:
            position_passes.vorticity_confinement(p.kernel, state.position, state.density,
                                                  self.vorticity, lists, constants,
                                                  dt * p.vorticity, state.velocity)

