"""Divergence-free SPH (Bender & Koschier 2015, "Divergence-free smoothed particle hydrodynamics",
SCA; 2017, TVCG 23(3)): per step one neighbour search, then a divergence-free solve on the velocities
of the last step, the non-pressure forces (the viscosity from that solve's last rate pass, on the
velocities it leaves), a velocity-CFL step, a constant-density solve on the
predicted velocities and the position update. Both solves are Jacobi iterations on per-particle
stiffnesses kappa with the factor alpha_i computed once per step, warm-started from the last step,
stopped at the scene's tolerances. Walls: boundary particles (Akinci et al. 2012).
"""
from dataclasses import dataclass

import numpy as np

from .. import kernels, passes
from ..frame import add_frame_accelerations, frame_vectors
from ..grid import NeighbourSearch
from ..surface_tension import SurfaceTension
from ..timestep import drift, kick, max_norm, max_norm_shifted, max_predicted_speed
from . import AccurateSolverParameters

# The warm start applies this share of the last step's stiffness, as SPlisHSPlasH does: the solves only
# ever add compression-relieving stiffness, so nothing would take back the excess of a full warm start.
WARM_START_SHARE = 0.5
# Both solves warm-start only the particles that move less than WARM_START_MAX_MOVE x h in the step
# (|v_i| dt, at the velocities the solve starts from): the last step's stiffness is a guess of this
# step's only where a particle's neighbourhood has barely changed; it trades the iterations a warm
# start saves against the kicks it gives fast particles (figures: docs/solver_design.md,
# "WARM_START_MAX_MOVE").
WARM_START_MAX_MOVE = 0.05
# When the constant-density solve fails (`DFSPH.density_solve`), the next steps are cut to STEP_CUT of
# the step and grow back by STEP_RECOVERY per good step, so that an uncorrected compression does not
# shoot a jet (docs/solver_design.md, "STEP_CUT, STEP_RECOVERY").
STEP_CUT = 0.5
STEP_RECOVERY = 1.2
# A solve whose average error exceeds DIVERGED x its starting error, or grows for GROWING iterations in
# a row, has diverged; after a fallback the next FALLBACK_STEPS steps use wall factor 1. GROWING trades
# catching a divergence early against taking the clamped Jacobi's early rise for one
# (docs/solver_design.md, "DIVERGED, GROWING, FALLBACK_STEPS").
DIVERGED = 4.0
GROWING = 40
FALLBACK_STEPS = 50
# ... and the wall factor then returns from 1 to 2 over RAMP_STEPS steps: snapping back at once kicks
# the fluid that settled against the softer walls (docs/solver_design.md, "RAMP_STEPS").
RAMP_STEPS = 20
# The spectral-radius estimate rho of the constant-density solve's Chebyshev acceleration
# (`passes.dfsph_jacobi`; 0: plain Jacobi): a larger rho saves iterations until its overshoot, which
# the solve cannot take back, grows (docs/solver_design.md, "CHEBYSHEV_RHO").
CHEBYSHEV_RHO = 0.8
# SPlisHSPlasH skips the divergence solve for particles with fewer than 20 neighbours in 3D (the
# free surface, where the velocity field is legitimately divergent); that count is for h = 2 spacings
FREE_SURFACE_NEIGHBOURS = 20
# Both solves' Jacobi updates are relaxed by omega (`default_relaxation`) so that omega lambda_max of
# D^-1 A on the rest lattice (`kernels.lattice_jacobi_eigenvalue`) stays at most its value for the
# cubic spline at h = 2 spacings, where the plain update (omega = 1) works: an overshooting update
# leaves under-density that the clamped solve never takes back (docs/solver_design.md,
# "default_relaxation"; docs/sloshing_study.md).
# The pair gradients V grad W_ij that the density pass stores and every iteration reads, float32
# (and the pair scales w_ij of the viscosity): faster, and the solve's tolerance (0.05-0.1% of the
# density) is far above float32's 6e-8; g_ji = -g_ij stays exact (rounding is symmetric), so the
# pressure forces still conserve momentum (docs/solver_design.md, "PAIR_GRADIENT_DTYPE").
PAIR_GRADIENT_DTYPE = np.float32
# `DFSPH._jacobi`'s viscous coefficients for a solve that computes no viscosity (the types of
# `passes.viscous_coefficients`)
_NO_VISCOSITY = passes.ViscousCoefficients(*(np.float32(0.0),) * 5)
JACOBI_REFERENCE_KERNEL = "cubic_spline"
JACOBI_REFERENCE_SUPPORT = 2.0  # spacings


def default_relaxation(kernel, support_ratio):
    """omega = min(1, lambda_ref / lambda_max) for the kernel id `kernel` at h = `support_ratio`
    spacings (see JACOBI_REFERENCE_KERNEL): 1 at the default support, 0.64 for the cubic spline at
    2.5 spacings, 0.45 for Wendland C2 at 3."""
    reference = kernels.lattice_jacobi_eigenvalue(kernels.KERNELS[JACOBI_REFERENCE_KERNEL],
                                                  JACOBI_REFERENCE_SUPPORT)
    # rounded, so that ratios differing only by float rounding (0.025 / 0.01) share the cache entry
    largest = kernels.lattice_jacobi_eigenvalue(kernel, round(float(support_ratio), 9))
    return min(1.0, reference / largest)


@dataclass(frozen=True, kw_only=True)
class DFSPHParameters(AccurateSolverParameters):
    """Settings of the dfsph solver, SI units: the common ones and the two solves'; tolerances
    relative to rho_0 (the speed of sound only scales the artificial viscosity)."""

    density_tolerance: float  # average (rho* - rho_0) / rho_0
    divergence_tolerance: float  # average dt D rho / Dt / rho_0
    min_iterations: int  # of the constant-density solve
    max_iterations: int
    divergence_solver: bool = True
    warm_start: bool = True
    min_divergence_iterations: int = 2
    relaxation: float = 1.0  # omega of both solves' Jacobi updates (`default_relaxation`)


class DFSPH:
    """Steps a `ParticleState` with DFSPH against a boundary (core/boundary.py)."""

    name = "dfsph"
    # what a step leaves for the next besides the particle arrays: the guard keeps and restores it
    STEP_STATE = ("last_dt", "step_cap", "_akinci_steps")

    def __init__(self, parameters, boundary):
        self.parameters = parameters
        self.boundary = boundary
        self.neighbours = NeighbourSearch(parameters.support,
                                          parameters.neighbour_skin * parameters.support, boundary)
        spacing = (parameters.particle_mass / parameters.rest_density) ** (1.0 / 3.0)
        self.min_neighbours = int(round(FREE_SURFACE_NEIGHBOURS * (parameters.support / (2.0 * spacing)) ** 3))
        self.pair_gradient = None
        self.pair_scale = None  # w_ij = -F_ij D_ij per pair (`passes.dfsph_density_and_factor`)
        self.wall_gradient = None  # G_b = sum_b V_b grad W_ib per particle, (3, N), 1/m
        self._shift = np.zeros(3)
        self.tension = SurfaceTension.of(parameters)  # None: the scene has no surface tension
        self.reset()

    def reset(self):
        """Forget the run so far (a new state follows): the next step starts as the first did."""
        self._arrays = None
        self.last_dt = None
        self.step_cap = np.inf
        self._akinci_steps = 0
        self.fallbacks = 0
        self.density_iterations = self.divergence_iterations = 0
        self.density_error = self.divergence_error = 0.0

    def particles_removed(self):
        """The state lost particles (`ParticleState.remove`): the solves' arrays are reallocated on the
        next step; the stiffness kept for the warm start was thinned with the state."""
        self._arrays = None

    def _allocate(self, state):
        n = state.count
        self._arrays = True
        self.factor = np.zeros(n)
        self.neighbour_count = np.zeros(n, dtype=np.int64)
        self.rate = np.zeros(n)
        self.stiffness = np.zeros(n)
        self.error = np.zeros(n)
        self._last_applied = np.zeros(n)  # scratch of the Chebyshev term (`passes.dfsph_jacobi`)
        self._velocity_before = np.zeros((3, n))
        state.carry("kappa_density")  # accumulated stiffness of the constant-density solve, m^2/s^2
        state.carry("kappa_divergence")  # of the divergence-free solve

    def time_step(self, state):
        """The last step's dt (s); before the first step, the largest step."""
        if self.last_dt is None:
            return self.parameters.time_step.step(max_norm(state.velocity), 0.0)
        return self.last_dt

    def statistics(self):
        """Iterations and final average errors of the last step's two solves."""
        return {"density_iterations": self.density_iterations,
                "divergence_iterations": self.divergence_iterations,
                "solver_density_error": self.density_error,
                "solver_divergence_error": self.divergence_error,
                "solver_fallbacks": self.fallbacks}

    def step(self, state, body_acceleration, frame_motion=None, frame_impulse=None):
        """Advance `state` by one step under the body force per mass `body_acceleration` (3,) m/s^2
        at the container origin and the fictitious forces of `frame_motion` (`core.frame`; None:
        the frame does not turn), whose impulse sums go to `frame_impulse` (6,) if given."""
        p = self.parameters
        if self._arrays is None:
            self._allocate(state)
        dt = self.time_step(state)
        self.neighbours.update(state)
        self.density_and_factor(state)
        viscous_done = False
        if p.divergence_solver and p.pressure_enabled:
            viscous_done = self.divergence_solve(state, dt)
        self.nonpressure_accelerations(state, body_acceleration, viscous_done, frame_motion)
        dt = self.choose_time_step(state, body_acceleration, dt)
        add_frame_accelerations(frame_motion, state, state.acceleration, dt, frame_impulse)
        kick(state.velocity, state.acceleration, body_acceleration, dt)
        if p.pressure_enabled:
            self.density_solve(state, dt)
        drift(state.position, state.velocity, dt)
        self.boundary.guard(state)
        self.last_dt = dt
        return dt

    # ---- the passes -------------------------------------------------------------------------------
    def _pairs(self):
        """This step's `passes.PairData`: the pair gradients and scales, and G_b."""
        return passes.PairData(self.pair_gradient, self.pair_scale, self.wall_gradient)

    def _reserve_gradients(self):
        """The pair gradients, (3, N, width) of `PAIR_GRADIENT_DTYPE` matching the fluid lists' rows,
        and the pair scales w_ij, (N, width) of the same type (both reallocated only when the rows
        grow), and the walls' sums G_b, (3, N) float64."""
        rows = self.neighbours.fluid.index
        for name, shape, dtype in (("pair_gradient", (3,) + rows.shape, PAIR_GRADIENT_DTYPE),
                                   ("pair_scale", rows.shape, PAIR_GRADIENT_DTYPE),
                                   ("wall_gradient", (3, rows.shape[0]), np.float64)):
            if getattr(self, name, None) is None or getattr(self, name).shape != shape:
                setattr(self, name, np.zeros(shape, dtype=dtype))

    @property
    def wall_factor(self):
        """The wall term's factor c: 2 for a mirroring boundary (kappa_b = kappa_i, in the solve; its
        hydrostatic part is added explicitly by `passes.dfsph_wall_hydrostatic`), 1 for Akinci's, and
        1 for FALLBACK_STEPS steps after a diverged solve, then back to 2 in RAMP_STEPS even steps.
        The mirrored factor 2 in the solve, rather than 1 with the mirror part lagged by a step, keeps
        a dam break's front with the experiment (docs/solver_design.md, "DFSPH.wall_factor")."""
        if not getattr(self.boundary, "mirror", False):
            return 1.0
        if self._akinci_steps > RAMP_STEPS:
            return 1.0
        return 2.0 - self._akinci_steps / RAMP_STEPS

    def density_and_factor(self, state):
        self._factor(state, self.wall_factor)

    @property
    def viscous(self):
        """Whether the scene has a laminar or an artificial viscosity."""
        p = self.parameters
        return p.kinematic_viscosity > 0.0 or p.artificial_viscosity > 0.0

    def _viscous_coefficients(self):
        p = self.parameters
        return passes.viscous_coefficients(p.rest_density / p.particle_mass, p.particle_mass,
                                           p.support, p.kinematic_viscosity,
                                           p.artificial_viscosity, p.speed_of_sound)

    def nonpressure_accelerations(self, state, body_acceleration, viscous_done=False,
                                  frame_motion=None):
        """Viscosities (if enabled; `viscous_done`: already in state.acceleration, from the
        divergence-free solve), the surface tension (if enabled) and the walls' hydrostatic mirror
        pressure (boundary particles), under the body force and `frame_motion`'s Euler and
        centrifugal terms."""
        p, b = self.parameters, self.boundary
        lists, walls = passes.neighbour_arguments(self.neighbours, self.boundary)
        if self.viscous and not viscous_done:
            passes.viscous_accelerations_from_gradients(
                state.velocity, state.density, lists, self._pairs(), self._viscous_coefficients(),
                state.acceleration)
        elif not self.viscous:
            state.acceleration[:] = 0.0
        if self.tension is not None:
            self.tension.add(state.position, state.density, lists, walls, state.acceleration)
        if b.contributes and getattr(b, "mirror", False) and p.pressure_enabled:
            passes.dfsph_wall_hydrostatic(p.kernel, state.position, state.density,
                                          state.kappa_density, 0.0, walls,
                                          (body_acceleration, *frame_vectors(frame_motion)),
                                          p.rest_density, p.support, state.acceleration)

    def choose_time_step(self, state, body_acceleration, dt):
        """Velocity CFL on the speed after this step's non-pressure forces, the force condition on
        max |a + g| and the viscous limit."""
        speed = max_predicted_speed(state.velocity, state.acceleration, body_acceleration, dt)
        self._shift[:] = body_acceleration
        control = self.parameters.time_step
        dt = control.step(speed, max_norm_shifted(state.acceleration, self._shift))
        return max(min(dt, self.step_cap), control.minimum) if control.adaptive else dt

    def density_solve(self, state, dt):
        """Constant-density solve: iterate until the average predicted compression is at most the
        tolerance (and at least min_iterations times); state.pressure = G0 kappa rho^2 / rho_0.

        With mirrored walls (factor 2) the Jacobi iteration can diverge in a deep column; a solve that
        diverges (its error grows past DIVERGED x the starting error, or for GROWING iterations in a
        row) or ends unconverged is redone from the step's velocities with Akinci's factor 1, which
        converges (`fallbacks` counts them), since an unconverged result can blow a run up; the next
        FALLBACK_STEPS steps use factor 1 throughout, and an unconverged step cuts the next
        (docs/solver_design.md, "DFSPH.density_solve")."""
        p = self.parameters
        mirrored = self.wall_factor != 1.0
        if mirrored:
            self._velocity_before[:] = state.velocity
        converged = self._density_iterations(state, dt, self.wall_factor)
        if not converged and mirrored:
            state.velocity[:] = self._velocity_before
            self.fallbacks += 1
            self._akinci_steps = FALLBACK_STEPS + RAMP_STEPS + 1
            self._factor(state, 1.0)
            converged = self._density_iterations(state, dt, 1.0, warm=False)
        self._akinci_steps = max(self._akinci_steps - 1, 0)
        if not converged:
            self.step_cap = STEP_CUT * dt
        elif self.step_cap < np.inf:
            self.step_cap *= STEP_RECOVERY
        # the solves' stiffness is the pressure that an SPH gradient G0 times too strong balances,
        # so p = G0 kappa rho^2 / rho_0 (the motion does not change: the density constraint sets it)
        passes.stiffness_pressure(state.kappa_density, state.density, p.rest_density / p.gradient_norm,
                                  state.pressure)

    def _factor(self, state, wall_factor):
        p = self.parameters
        self._reserve_gradients()
        lists, walls = passes.neighbour_arguments(self.neighbours, self.boundary)
        passes.dfsph_density_and_factor(p.kernel, state.position, lists, walls,
                                        passes.fluid_constants(p), wall_factor, p.relaxation,
                                        state.density, self.factor, self.neighbour_count,
                                        self._pairs())

    def _density_iterations(self, state, dt, wall_factor, warm=True):
        """The Jacobi iterations of the constant-density solve; True if they met the tolerance."""
        self.density_iterations, self.density_error = self._jacobi(
            state, self.jacobi_system(dt, False, wall_factor), self.jacobi_settings(dt, False, warm))
        return self.density_error <= self.parameters.density_tolerance

    def jacobi_system(self, dt, divergence, wall_factor):
        """The `passes.JacobiSystem` of this step's divergence-free (`divergence`) or
        constant-density solve with the wall factor `wall_factor` and step `dt` (s)."""
        return passes.JacobiSystem(divergence, dt, self.parameters.rest_density,
                                   self.boundary.contributes, wall_factor, self.min_neighbours)

    def jacobi_settings(self, dt, divergence, warm=True):
        """The `passes.JacobiSettings` of this step's divergence-free (`divergence`) or
        constant-density solve: the scene's tolerance and iterations, the warm start (unless
        `warm` is False) of WARM_START_SHARE at the particles that move less than
        WARM_START_MAX_MOVE h in the step `dt` (s); the constant-density solve stops when it
        diverges (DIVERGED, GROWING) and is Chebyshev-accelerated (CHEBYSHEV_RHO)."""
        p = self.parameters
        share = WARM_START_SHARE if p.warm_start and warm else 0.0
        speed_limit = WARM_START_MAX_MOVE * p.support / dt
        if divergence:
            return passes.JacobiSettings(p.divergence_tolerance, p.min_divergence_iterations,
                                         p.max_iterations, share, speed_limit, np.inf,
                                         p.max_iterations + 1, 0.0)
        return passes.JacobiSettings(p.density_tolerance, p.min_iterations, p.max_iterations, share,
                                     speed_limit, DIVERGED, GROWING, CHEBYSHEV_RHO)

    def jacobi_arrays(self, total):
        """The solves' `passes.JacobiArrays`, with `total` the applied stiffness (N,) it carries."""
        return passes.JacobiArrays(self.factor, self.neighbour_count, self.stiffness, self.rate,
                                   self.error, self._last_applied, total)

    def _jacobi(self, state, system, settings, viscous=False):
        """One solve (`passes.dfsph_jacobi`) on this step's lists and gradients, with `viscous` the
        viscous accelerations of its final velocities into state.acceleration:
        (iterations, final error)."""
        total = state.kappa_divergence if system.divergence else state.kappa_density
        coefficients = self._viscous_coefficients() if viscous else _NO_VISCOSITY
        lists, _ = passes.neighbour_arguments(self.neighbours, self.boundary)
        return passes.dfsph_jacobi(state.velocity, state.density, self.jacobi_arrays(total), lists,
                                   self._pairs(), system, settings,
                                   (coefficients, state.acceleration), viscous)

    def divergence_solve(self, state, dt):
        """Divergence-free solve on the current velocities: iterate until dt x the average
        compression rate is at most the tolerance. The viscous accelerations of the velocities it
        leaves (the non-pressure forces') come from its last rate pass
        (`passes.dfsph_density_rate_and_viscous`); returns whether they did."""
        self.divergence_iterations, self.divergence_error = self._jacobi(
            state, self.jacobi_system(dt, True, self.wall_factor), self.jacobi_settings(dt, True),
            self.viscous)
        return self.viscous
