"""The seed's model: Müller, Charypar & Gross 2003, "Particle-Based Fluid Simulation for Interactive
Applications" (SCA), with symplectic Euler as in the seed.

Per step (`Muller2003.step`): sort by cell -> density and pressure -> accelerations -> integrate ->
walls. All arrays are (3, N) or (N,), SI units; kernels are nogil so ROS callbacks run meanwhile.
"""
import math
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from .. import kernels
from ..frame import add_frame_accelerations
from ..grid import NeighbourList, NeighbourSearch
from ..passes import FluidConstants, FluidLists, Walls
from ..surface_tension import SurfaceTension
from ..timestep import max_norm, max_norm_shifted
from . import SolverParameters


@dataclass(frozen=True, kw_only=True)
class Muller2003Parameters(SolverParameters):
    """Settings of the seed's model, SI units: the common ones (h the seed's R_eff; the adaptive
    step's c0 = sqrt(gas_constant)) and the equation of state's."""

    gas_constant: float  # C in p = C (rho - rho_0), m^2/s^2
    clamp_negative_pressure: bool = False
    pressure_gradient: str = "muller2003"  # "muller2003" (eq. 10) or "monaghan"


class ForwardLists(NamedTuple):
    """The forward neighbour list (grid.NeighbourList.find_forward): each pair once, in row i's
    index[i, :count[i]], with `chunks` its `pair_chunks`."""

    index: np.ndarray  # (N, width) int32
    count: np.ndarray  # (N,) int32
    chunks: int


class GasEquationOfState(NamedTuple):
    """p = C (rho - rho_0) (`gas_equation_of_state`): C in m^2/s^2, optionally clamped at p >= 0."""

    gas_constant: float
    clamp_negative: bool


class ForceTerms(NamedTuple):
    """The terms of `internal_accelerations`: the kinematic viscosity nu (m^2/s, 0: off), whether the
    pressure term is on, and whether it takes Monaghan's form (else eq. 10)."""

    viscosity: float
    pressure_enabled: bool
    monaghan_pressure: bool


@nb.njit(inline="always", cache=True)
def gas_equation_of_state(density, rest_density, gas_constant, clamp_negative):
    """p = C (rho - rho_0): Müller 2003 eq. (12); optionally p >= 0."""
    p = gas_constant * (density - rest_density)
    if clamp_negative and p < 0.0:
        return 0.0
    return p


# The passes read the forward list (grid.NeighbourList.find_forward: each pair once, in the row of its
# lower slot) and add each pair's term into both particles, rows of even chunks in parallel and then
# those of odd ones (grid.pair_chunks), which saves the transpose to full rows and half the pair
# work (figures: docs/solver_design.md, "muller2003: forward lists").


@nb.njit(inline="always", cache=True)
def _poly6_rows(position, index, count, first, stop, h2, coefficient, total):
    """total[i] and total[j] += W_poly6(x_i - x_j) for the pairs of rows first..stop-1."""
    for i in range(first, stop):
        xi = position[0, i]
        yi = position[1, i]
        zi = position[2, i]
        own = 0.0
        for k in range(count[i]):
            j = index[i, k]
            rx = xi - position[0, j]
            ry = yi - position[1, j]
            rz = zi - position[2, j]
            w = kernels.poly6(rx * rx + ry * ry + rz * rz, h2, coefficient)
            own += w
            total[j] += w
        total[i] += own


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def density_and_pressure(position, lists, fluid_constants, equation_of_state, density, pressure):
    """rho_i = sum_j m_j W_poly6(x_i - x_j, h) (Müller 2003 eq. 3) over the `ForwardLists`, plus the
    particle itself; then the `GasEquationOfState` (eq. 12)."""
    index, count, chunks = lists
    mass, rest_density, h = fluid_constants
    gas_constant, clamp_negative = equation_of_state
    coefficient = kernels.poly6_coefficient(h)
    h2 = h * h
    n = position.shape[1]
    own = kernels.poly6(0.0, h2, coefficient)
    for i in nb.prange(n):
        density[i] = own
    for parity in range(2):
        for half in nb.prange((chunks + 1 - parity) // 2):
            t = 2 * half + parity
            _poly6_rows(position, index, count, t * n // chunks, (t + 1) * n // chunks, h2,
                        coefficient, density)
    for i in nb.prange(n):
        rho = mass * density[i]
        density[i] = rho
        pressure[i] = gas_equation_of_state(rho, rest_density, gas_constant, clamp_negative)


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def internal_accelerations(position, velocity, density, pressure, lists, fluid_constants, terms,
                           acceleration, scratch):
    """Pressure and viscous acceleration per particle (force per mass, m/s^2), over the
    `ForwardLists` (`scratch` at least (chunks, 3, row width), `pair_scratch`), with the
    `ForceTerms` `terms`: each pair's a_ij is added to particle i and subtracted from j (equal
    masses).

    Pressure, Müller 2003 eq. (10) divided by rho_i:  -sum_j m_j (p_i + p_j)/(2 rho_i rho_j) grad W_spiky.
    In the bulk sum_j m_j/rho_j grad W = 0, so this is grad p / (2 rho): a resting column holds
    p = 2 rho g (H - z). With `monaghan_pressure` the form is Monaghan's (1992)
    -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) grad W, which is grad p / rho (hydrostatic p = rho g (H - z)).
    Both are antisymmetric in i, j and conserve momentum.
    Viscosity, eq. (14) divided by rho_i with mu = rho_0 nu:
        rho_0 nu sum_j m_j (v_j - v_i)/(rho_i rho_j) lap W_visc,
    which equals the seed's nu sum_j m_j (v_j - v_i)/rho_j lap W at rho_i = rho_0 and, being symmetric
    in i and j, conserves momentum exactly."""
    index, count, chunks = lists
    mass, rest_density, h = fluid_constants
    viscosity, pressure_enabled, monaghan_pressure = terms
    gradient_coefficient = kernels.spiky_gradient_coefficient(h)
    laplacian_coefficient = kernels.viscosity_laplacian_coefficient(h)
    # the switches become factors and a select, so that the pair loop has no branch
    mu = rest_density * viscosity
    pressure_factor = -mass if pressure_enabled else 0.0
    n = position.shape[1]
    for i in nb.prange(n):
        acceleration[0, i] = 0.0
        acceleration[1, i] = 0.0
        acceleration[2, i] = 0.0
    for parity in range(2):
        for half in nb.prange((chunks + 1 - parity) // 2):
            t = 2 * half + parity
            for i in range(t * n // chunks, (t + 1) * n // chunks):
                xi = position[0, i]
                yi = position[1, i]
                zi = position[2, i]
                vxi = velocity[0, i]
                vyi = velocity[1, i]
                vzi = velocity[2, i]
                inverse_rho_i = 1.0 / density[i]
                pi = pressure[i]
                reduced_i = pi * inverse_rho_i * inverse_rho_i
                # the pairs' a_ij into scratch first, in a loop the compiler vectorises (it cannot
                # with the stores to j in it), then added to i and j
                for k in range(count[i]):
                    j = index[i, k]
                    rx = xi - position[0, j]
                    ry = yi - position[1, j]
                    rz = zi - position[2, j]
                    r = math.sqrt(rx * rx + ry * ry + rz * rz)
                    inverse_rho_j = 1.0 / density[j]
                    pj = pressure[j]
                    pair = reduced_i + pj * inverse_rho_j * inverse_rho_j if monaghan_pressure else \
                        (pi + pj) * 0.5 * inverse_rho_i * inverse_rho_j
                    s = pressure_factor * pair * kernels.spiky_gradient_over_r(
                        r, kernels.reciprocal(r), h, gradient_coefficient)
                    v = mu * mass * inverse_rho_i * inverse_rho_j * kernels.viscosity_laplacian(
                        r, h, laplacian_coefficient)
                    scratch[t, 0, k] = s * rx + v * (velocity[0, j] - vxi)
                    scratch[t, 1, k] = s * ry + v * (velocity[1, j] - vyi)
                    scratch[t, 2, k] = s * rz + v * (velocity[2, j] - vzi)
                ax = 0.0
                ay = 0.0
                az = 0.0
                for k in range(count[i]):
                    j = index[i, k]
                    ax += scratch[t, 0, k]
                    ay += scratch[t, 1, k]
                    az += scratch[t, 2, k]
                    acceleration[0, j] -= scratch[t, 0, k]
                    acceleration[1, j] -= scratch[t, 1, k]
                    acceleration[2, j] -= scratch[t, 2, k]
                acceleration[0, i] += ax
                acceleration[1, i] += ay
                acceleration[2, i] += az


def pair_scratch(found, scratch=None):
    """`scratch` if it holds (found.chunks, 3, found.width) for `internal_accelerations`, else a new
    array of that shape."""
    shape = (found.chunks, 3, found.width)
    if scratch is None or any(have < need for have, need in zip(scratch.shape, shape)):
        return np.empty(shape)
    return scratch


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def symplectic_euler(position, velocity, acceleration, body_acceleration, dt):
    """The seed's integrator: v += (a + g) dt; x += v dt (velocity first)."""
    gx, gy, gz = body_acceleration[0], body_acceleration[1], body_acceleration[2]
    for i in nb.prange(position.shape[1]):
        velocity[0, i] += (acceleration[0, i] + gx) * dt
        velocity[1, i] += (acceleration[1, i] + gy) * dt
        velocity[2, i] += (acceleration[2, i] + gz) * dt
        position[0, i] += velocity[0, i] * dt
        position[1, i] += velocity[1, i] * dt
        position[2, i] += velocity[2, i] * dt


class Muller2003:
    """Steps a `ParticleState` with the seed's model against a container's distance field."""

    name = "muller2003"
    # what a step leaves for the next besides the particle arrays: the guard keeps and restores it
    STEP_STATE = ("last_dt",)

    def __init__(self, parameters, boundary):
        self.parameters = parameters
        self.boundary = boundary  # the seed's wall rule (`CollisionBoundary`)
        self.neighbours = NeighbourSearch(parameters.support,
                                          parameters.neighbour_skin * parameters.support,
                                          mutual=False)
        self.tension = SurfaceTension.of(parameters)  # None: the scene has no surface tension
        # the fluid rows in both directions, which the tension terms sum over (only with tension)
        self.full_rows = NeighbourList() if self.tension is not None else None
        self._rows_build = -1

    last_dt = None
    _scratch = None

    def reset(self):
        """Forget the run so far (a new state follows): the next step starts as the first did."""
        self.last_dt = None

    def particles_removed(self):
        """The state lost particles (`ParticleState.remove`): nothing to do, the seed's model keeps
        no per-particle arrays of its own."""

    def time_step(self, state):
        """The fixed step of the seed (s), or the last adaptive step (before the first, the step of
        the state's speeds)."""
        control = self.parameters.time_step
        if not control.adaptive:
            return control.fixed
        if self.last_dt is None:
            return control.step(max_norm(state.velocity), 0.0)
        return self.last_dt

    def statistics(self):
        return {}

    def step(self, state, body_acceleration, frame_motion=None, frame_impulse=None):
        """Advance `state` by one step under the body force per mass `body_acceleration` (3,) m/s^2
        at the container origin and the fictitious forces of `frame_motion` (`core.frame`; None:
        the frame does not turn), whose impulse sums go to `frame_impulse` (6,) if given."""
        p = self.parameters
        found = self.neighbours.update(state).fluid
        self._scratch = pair_scratch(found, self._scratch)
        lists = ForwardLists(found.index, found.count, found.chunks)
        fluid_constants = FluidConstants(p.particle_mass, p.rest_density, p.support)
        density_and_pressure(state.position, lists, fluid_constants,
                             GasEquationOfState(p.gas_constant, p.clamp_negative_pressure),
                             state.density, state.pressure)
        internal_accelerations(state.position, state.velocity, state.density, state.pressure, lists,
                               fluid_constants,
                               ForceTerms(p.kinematic_viscosity, p.pressure_enabled,
                                          p.pressure_gradient == "monaghan"),
                               state.acceleration, self._scratch)
        if self.tension is not None:
            self.add_surface_tension(state, found)
        control = p.time_step
        if not control.adaptive:
            dt = control.fixed
        else:
            dt = control.step(max_norm(state.velocity),
                              max_norm_shifted(state.acceleration, body_acceleration))
            self.last_dt = dt
        add_frame_accelerations(frame_motion, state, state.acceleration, dt, frame_impulse)
        symplectic_euler(state.position, state.velocity, state.acceleration, body_acceleration, dt)
        self.boundary.guard(state)
        return dt

    def add_surface_tension(self, state, found):
        """The scene's surface tension into state.acceleration, over full rows transposed from
        this build's forward list (the tension terms are per particle, not per pair); no walls."""
        if self._rows_build != self.neighbours.builds:
            sorter = state.sorter
            self.full_rows.transpose_of(found, sorter.sorted_cell, sorter.cell_start, sorter.grid.dims)
            self._rows_build = self.neighbours.builds
        no_walls = Walls(self.boundary.position, self.boundary.volume, self.full_rows.index[:0],
                         self.full_rows.count[:0], False)
        self.tension.add(state.position, state.density,
                         FluidLists(self.full_rows.index, self.full_rows.count), no_walls,
                         state.acceleration)
