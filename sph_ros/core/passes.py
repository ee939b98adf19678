"""Neighbour passes of the accurate solvers (wcsph, dfsph): each loops over the particles in
parallel, visits particle i's fluid neighbours (`FluidLists`: index[i, :count[i]]) and, where the
walls are `enabled`, its wall neighbours (`Walls`) from the step's neighbour lists
(grid.NeighbourSearch: every pair closer than h, perhaps a few beyond), and sums one or more terms
of `terms.py`. The kernels vanish beyond h, so the loops need no r < h test: without that branch,
and with branch-free kernels, the compiler vectorises them (gathering the neighbours' fields;
figures: docs/solver_design.md, "Branch-free pair loops"). A pass that evaluates a kernel is
compiled once per kernel (`kernels.per_kernel`) and called with the kernel id first.

Arguments travel in named tuples, which Numba compiles as tuples: `FluidLists`, `Walls`,
`FluidConstants`, `ViscousCoefficients`, dfsph's `PairData`, and its solve's `JacobiArrays`,
`JacobiSystem` and `JacobiSettings`. The passes unpack them into locals before their parallel
loops, so that the loops compile as they would on plain arguments.

Arrays: fluid position/velocity/acceleration (3, N), scalars (N,); wall position (3, M), volume
V_b (M,); lists index (N, width) int32 with count (N,). All fluid particles have the same mass m, so
the fluid volume is V = m / rho_0. Each particle's sums run in a fixed order, so results do not depend
on thread counts.
"""
import math
from typing import NamedTuple

import numba as nb
import numpy as np

from . import kernels, terms
from .timestep import mean

_PARALLEL = dict(parallel=True, fastmath=True, cache=True, nogil=True)
_ZERO_32, _ONE_32, _TWO_32, _FIVE_32 = (np.float32(value) for value in (0.0, 1.0, 2.0, 5.0))
_TINY_32 = np.float32(1e-30)


class FluidLists(NamedTuple):
    """Each fluid particle's fluid neighbours: index[i, :count[i]] (grid.NeighbourList)."""

    index: np.ndarray  # (N, width) int32
    count: np.ndarray  # (N,) int32


class Walls(NamedTuple):
    """The wall particles (Akinci et al. 2012) and each fluid particle's wall neighbours
    index[i, :count[i]]; `enabled` False: the passes add no wall terms (`boundary.contributes`)."""

    position: np.ndarray  # (3, M), m
    volume: np.ndarray  # (M,) V_b, m^3
    index: np.ndarray  # (N, width) int32
    count: np.ndarray  # (N,) int32
    enabled: bool


class FluidConstants(NamedTuple):
    """What every pass knows of the fluid: particle mass m (kg), rest density rho_0 (kg/m^3) and
    kernel support h (m)."""

    mass: float
    rest_density: float
    support: float


def neighbour_arguments(neighbours, boundary):
    """The passes' neighbour bundles of a solver's step: (`FluidLists`, `Walls`) from its
    `grid.NeighbourSearch` and its boundary (core/boundary.py)."""
    return (FluidLists(neighbours.fluid.index, neighbours.fluid.count),
            Walls(boundary.position, boundary.volume, neighbours.wall.index, neighbours.wall.count,
                  boundary.contributes))


def fluid_constants(parameters):
    """`FluidConstants` of a solver's parameters (core/solvers: `SolverParameters`)."""
    return FluidConstants(parameters.particle_mass, parameters.rest_density, parameters.support)


class ViscousCoefficients(NamedTuple):
    """The constants of `viscous_pair` (float32 for dfsph's passes, `viscous_coefficients`): the pair
    terms' mass (m, or m / V = rho_0 where the pair gradients carry V), h_s = h / 2 (m), the laminar
    viscosity nu (m^2/s), Monaghan's alpha and c0 (m/s)."""

    mass: float
    smoothing_length: float
    kinematic_viscosity: float
    alpha: float
    speed_of_sound: float


class PairData(NamedTuple):
    """What dfsph's density pass stores for the pressure solve, whose positions do not change
    (`dfsph_density_and_factor`): g_ij = V grad W_ij per pair (3, N, width) and the pair scale
    w_ij (N, width), both `dfsph.PAIR_GRADIENT_DTYPE`, and G_b = sum_b V_b grad W_ib (3, N), 1/m."""

    gradient: np.ndarray
    scale: np.ndarray
    wall_gradient: np.ndarray


class JacobiArrays(NamedTuple):
    """One DFSPH solve's per-particle arrays (N,): the factor alpha_i and neighbour count of the
    density pass, the iteration's stiffness kappa (m^2/s^2), rate, error and the Chebyshev term's
    last applied stiffness (scratch), and `total`, the stiffness applied (the warm start's, kept
    between steps)."""

    factor: np.ndarray
    neighbours: np.ndarray
    stiffness: np.ndarray
    rate: np.ndarray
    error: np.ndarray
    last_applied: np.ndarray
    total: np.ndarray


class JacobiSystem(NamedTuple):
    """What one DFSPH solve works on: the divergence-free (`divergence`) or the constant-density
    constraint, the step dt (s), rho_0 (kg/m^3), whether the walls count (`walls`) and their factor c
    (2 mirrored, 1 Akinci's), and the neighbour count below which a particle is free surface."""

    divergence: bool
    dt: float
    rest_density: float
    walls: bool
    wall_factor: float
    min_neighbours: int


class JacobiSettings(NamedTuple):
    """When a DFSPH solve stops and how it starts (`dfsph_jacobi`): the error tolerance, the least
    and most iterations, the warm start's share of the last stiffness and the speed (m/s) above
    which a particle starts from zero, the divergence tests (ratio to the first error, iterations
    growing in a row) and the Chebyshev spectral-radius estimate (0: plain Jacobi)."""

    tolerance: float
    min_iterations: int
    max_iterations: int
    warm_share: float
    warm_speed_limit: float
    diverged_ratio: float
    growing_limit: int
    chebyshev: float


@kernels.per_kernel
def density_summation(kind):
    """rho_i = sum_j m W_ij + sum_b rho_0 V_b W_ib: the SPH density summation with the boundary
    particles' contribution Psi_b = rho_0 V_b (Akinci et al. 2012, eqs. 5-6); self included."""
    @nb.njit(**_PARALLEL)
    def density_summation(position, lists, walls, fluid_constants, density):
        index, count = lists
        b_position, b_volume, b_index, b_count, use_boundary = walls
        mass, rest_density, h = fluid_constants
        cw, _ = kernels.kernel_coefficients(kind, h)
        own = kernels.kernel_value(kind, 0.0, h, cw)
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            fluid = own
            wall = 0.0
            for n in range(count[i]):
                j = index[i, n]
                rx = xi - position[0, j]
                ry = yi - position[1, j]
                rz = zi - position[2, j]
                fluid += kernels.kernel_value(kind, rx * rx + ry * ry + rz * rz, h, cw)
            if use_boundary:
                for n in range(b_count[i]):
                    b = b_index[i, n]
                    rx = xi - b_position[0, b]
                    ry = yi - b_position[1, b]
                    rz = zi - b_position[2, b]
                    wall += b_volume[b] * kernels.kernel_value(kind, rx * rx + ry * ry + rz * rz, h, cw)
            density[i] = mass * fluid + rest_density * wall
    return density_summation


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def tait_pressure(density, rest_density, stiffness, pressure, reduced):
    """p_i from the Tait equation of state (`terms.tait_equation_of_state`) for every particle, and
    p_i / rho_i^2 (m^5/(kg s^2)) into `reduced`, which the pressure force's pairs read."""
    for i in nb.prange(density.shape[0]):
        p = terms.tait_equation_of_state(density[i], rest_density, stiffness)
        pressure[i] = p
        reduced[i] = p / (density[i] * density[i])


@nb.njit(inline="always", cache=True)
def viscous_pair_numerator(v_dot_x, rho_i, rho_j, mass, kinematic_viscosity, alpha, speed_of_sound, hs):
    """The numerator of `viscous_pair` = this / (D rho_i rho_j (rho_i + rho_j)). Linear in v_dot_x
    but for the sign that min(v_dot_x, 0) takes, so a positive factor of v_dot_x can move to the
    denominator (`viscous_accelerations_from_gradients`). Its constants are float32 and exact, so
    float32 arguments keep it in float32."""
    both = rho_i + rho_j
    return mass * (_FIVE_32 * kinematic_viscosity * v_dot_x * both * both
                   + _TWO_32 * alpha * speed_of_sound * hs * min(v_dot_x, _ZERO_32) * rho_i * rho_j)


@nb.njit(inline="always", cache=True)
def viscous_pair(v_dot_x, r2, rho_i, rho_j, mass, kinematic_viscosity, alpha, speed_of_sound, hs):
    """s_ij with a_i += s_ij grad W_ij, from v_ij . x_ij (m^2/s): the laminar viscosity (Monaghan
    2005, `terms.laminar_viscosity`) with the symmetric m (1/rho_i + 1/rho_j) / 2, plus the
    artificial viscosity (Monaghan 1992), -m `terms.monaghan_artificial_viscosity`:
        m 5 nu v.x (rho_i + rho_j) / (D rho_i rho_j) + m 2 alpha c0 h_s min(v.x, 0) / (D (rho_i + rho_j)),
    D = r^2 + 0.01 h_s^2, over one common denominator: one division per pair, and no branch (a term
    that is off has a zero coefficient), so that the pair loops vectorise (figures:
    docs/solver_design.md, "viscous_pair")."""
    return viscous_pair_numerator(v_dot_x, rho_i, rho_j, mass, kinematic_viscosity, alpha,
                                  speed_of_sound, hs) / (
        (r2 + terms.SOFTENING * hs * hs) * rho_i * rho_j * (rho_i + rho_j))


@nb.njit(inline="always", cache=True)
def viscous_pair_from_gradient(v_dot_g, rho_i, rho_j, pair_scale, mass, kinematic_viscosity, alpha,
                               speed_of_sound, hs):
    """`viscous_pair` from v_ij . g_ij and w_ij (`viscous_accelerations_from_gradients`), float32."""
    return viscous_pair_numerator(-v_dot_g, rho_i, rho_j, mass, kinematic_viscosity, alpha,
                                  speed_of_sound, hs) / (pair_scale * rho_i * rho_j * (rho_i + rho_j))


def viscous_coefficients(inverse_volume, mass, h, kinematic_viscosity, alpha, speed_of_sound):
    """The float32 `ViscousCoefficients` (m / V, h_s, nu, alpha, c0) of
    `viscous_accelerations_from_gradients` and `dfsph_density_rate_and_viscous`
    (`inverse_volume` = 1 / V, 1/m^3; h the support, m)."""
    return ViscousCoefficients(*(np.float32(value) for value in (
        inverse_volume * mass, 0.5 * h, kinematic_viscosity, alpha, speed_of_sound)))


@nb.njit(**_PARALLEL)
def viscous_accelerations_from_gradients(velocity, density, lists, pairs, coefficients,
                                         acceleration):
    """acceleration_i = sum_j viscous_pair_ij grad W_ij, the viscous accelerations from the fluid
    neighbours (walls are free slip), from the step's pair gradients g_ij = V grad W_ij = F_ij x_ij
    and pair_scale w_ij = -F_ij D_ij > 0 (both dfsph's, from `dfsph_density_and_factor`):
    v_ij . x_ij / D_ij = -(v_ij . g_ij) / w_ij, so the pass reads no positions and does not evaluate
    the kernel, and w_ij > 0 lets the division join the densities' (`viscous_pair_numerator` is
    linear in v.x / D but for the sign of min(v.x, 0)). In float32, as the gradients, with
    `coefficients` from `viscous_coefficients`. Overwrites `acceleration`. dfsph calls it only where
    its divergence-free solve does not compute the same (`dfsph_density_rate_and_viscous`)."""
    index, count = lists
    gradient, pair_scale = pairs.gradient, pairs.scale
    mass_32, hs, nu_32, alpha_32, c_32 = coefficients
    for i in nb.prange(velocity.shape[1]):
        vxi = velocity[0, i]
        vyi = velocity[1, i]
        vzi = velocity[2, i]
        rho_i = np.float32(density[i])
        ax = _ZERO_32
        ay = _ZERO_32
        az = _ZERO_32
        for n in range(count[i]):
            j = index[i, n]
            gx = gradient[0, i, n]
            gy = gradient[1, i, n]
            gz = gradient[2, i, n]
            s = viscous_pair_from_gradient(
                np.float32(vxi - velocity[0, j]) * gx + np.float32(vyi - velocity[1, j]) * gy
                + np.float32(vzi - velocity[2, j]) * gz, rho_i, np.float32(density[j]),
                pair_scale[i, n], mass_32, nu_32, alpha_32, c_32, hs)
            ax += s * gx
            ay += s * gy
            az += s * gz
        acceleration[0, i] = ax
        acceleration[1, i] = ay
        acceleration[2, i] = az


@kernels.per_kernel
def wcsph_accelerations(kind):
    """acceleration_i = the viscous accelerations (`viscous_pair`) + correction x the pressure
    acceleration -sum_j m (p_i / rho_i^2 + p_j / rho_j^2) grad W_ij (Monaghan 1992, the symmetric
    form: grad p / rho, momentum-conserving; `reduced` = p / rho^2 from `tait_pressure`)
    - sum_b rho_0 V_b p_i / rho_i^2 grad W_ib (the wall pushes back with the fluid particle's own
    pressure: Akinci et al. 2012, eq. 10; a mirrored wall pressure did not settle, see
    docs/solver_design.md, "wcsph_accelerations"), in one pass over the neighbours. `viscous`: the
    float64 `ViscousCoefficients` (mass m); `pressure_scale` = 1 / G0 (kernels.lattice_gradient_norm),
    or 0 with the pressure term off. Overwrites `acceleration`."""
    @nb.njit(**_PARALLEL)
    def wcsph_accelerations(position, velocity, density, reduced, lists, walls, fluid_constants,
                            viscous, pressure_scale, acceleration):
        index, count = lists
        b_position, b_volume, b_index, b_count, use_boundary = walls
        mass, rest_density, h = fluid_constants
        _, hs, kinematic_viscosity, alpha, speed_of_sound = viscous
        _, cg = kernels.kernel_coefficients(kind, h)
        pressure_enabled = pressure_scale != 0.0
        pressure_factor = pressure_scale
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            vxi = velocity[0, i]
            vyi = velocity[1, i]
            vzi = velocity[2, i]
            rho_i = density[i]
            pi = reduced[i]
            ax = 0.0
            ay = 0.0
            az = 0.0
            px = 0.0
            py = 0.0
            pz = 0.0
            for n in range(count[i]):
                j = index[i, n]
                rx = xi - position[0, j]
                ry = yi - position[1, j]
                rz = zi - position[2, j]
                r2 = rx * rx + ry * ry + rz * rz
                f = kernels.kernel_gradient_over_r(kind, math.sqrt(r2), h, cg)
                v_dot_x = ((vxi - velocity[0, j]) * rx + (vyi - velocity[1, j]) * ry
                           + (vzi - velocity[2, j]) * rz)
                s = f * viscous_pair(v_dot_x, r2, rho_i, density[j], mass, kinematic_viscosity, alpha,
                                     speed_of_sound, hs)
                ax += s * rx
                ay += s * ry
                az += s * rz
                s = -mass * (pi + reduced[j]) * f
                px += s * rx
                py += s * ry
                pz += s * rz
            if use_boundary and pressure_enabled:
                for n in range(b_count[i]):
                    b = b_index[i, n]
                    rx = xi - b_position[0, b]
                    ry = yi - b_position[1, b]
                    rz = zi - b_position[2, b]
                    r2 = rx * rx + ry * ry + rz * rz
                    s = -rest_density * b_volume[b] * pi * kernels.kernel_gradient_over_r(
                        kind, math.sqrt(r2), h, cg)
                    px += s * rx
                    py += s * ry
                    pz += s * rz
            acceleration[0, i] = ax + pressure_factor * px
            acceleration[1, i] = ay + pressure_factor * py
            acceleration[2, i] = az + pressure_factor * pz
    return wcsph_accelerations


# ---- DFSPH (Bender & Koschier 2015, 2017), in density ratios rho_i / rho_0 ---------------------------
# Pressure accelerations of stiffness kappa (m^2/s^2): a_i = -sum_j V (kappa_i + kappa_j) grad W_ij
# - c sum_b V_b kappa_i grad W_ib, i.e. Monaghan's form with kappa = rho_0 p / rho^2; the wall factor
# c is 2 for mirrored wall pressure (kappa_b = kappa_i) and 1 for Akinci et al. 2012.


@kernels.per_kernel
def dfsph_density_and_factor(kind):
    """rho_i (as `density_summation`), the DFSPH factor times the Jacobi relaxation omega,
    alpha_i = omega / ((G_f + G_b) . (G_f + c G_b) + sum_j |V grad W_ij|^2), G_f = sum_j V grad W_ij,
    G_b = sum_b V_b grad W_ib (m^2; Bender & Koschier 2017, Sec. 3, in volumes; c the wall factor),
    the neighbour count (fluid and wall), and the `PairData` `pairs`: each pair's
    V grad W_ij = F_ij x_ij into pairs.gradient[:, i, n] (list entry n; 0 beyond h),
    w_ij = -F_ij (r^2 + 0.01 h_s^2) > 0 into pairs.scale[i, n] (the kernels decrease, so F_ij <= 0;
    at least _TINY_32, where F_ij = 0; `viscous_accelerations_from_gradients`) and G_b into
    pairs.wall_gradient[:, i]: the pressure solve's iterations reuse them, since positions do not
    change within it (1/m; the walls, at rest, enter the iterations only through G_b).

    The fluid pairs are evaluated in float32 (x_i - x_j, W, grad W and the row's sums; the walls and
    the density's sum of fluid, self and walls in float64): the gradients are stored in float32
    anyway (`dfsph.PAIR_GRADIENT_DTYPE`), and the float32 sums are good to about 1e-6 of rho_0,
    far below the solves' tolerances (5e-4 to 2e-3), and the pair loop takes no float64 square root
    and division per pair (figures: docs/solver_design.md, "dfsph_density_and_factor")."""
    @nb.njit(**_PARALLEL)
    def dfsph_density_and_factor(position, lists, walls, fluid_constants, wall_factor, relaxation,
                                 density, factor, neighbours, pairs):
        index, count = lists
        b_position, b_volume, b_index, b_count, use_boundary = walls
        mass, rest_density, h = fluid_constants
        gradient, pair_scale, wall_gradient = pairs
        cw, cg = kernels.kernel_coefficients(kind, h)
        h2 = h * h
        volume = mass / rest_density
        own = kernels.kernel_value(kind, 0.0, h, cw)
        h_32, cw_32, cg_32 = np.float32(h), np.float32(cw), np.float32(cg)
        h2_32, volume_32 = np.float32(h2), np.float32(volume)
        softening_32 = np.float32(terms.SOFTENING * (0.5 * h) ** 2)
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            fluid = _ZERO_32
            wall = 0.0
            gx = _ZERO_32
            gy = _ZERO_32
            gz = _ZERO_32
            bx = 0.0
            by = 0.0
            bz = 0.0
            squares = _ZERO_32
            inside = _ZERO_32
            for n in range(count[i]):
                j = index[i, n]
                rx = np.float32(xi - position[0, j])
                ry = np.float32(yi - position[1, j])
                rz = np.float32(zi - position[2, j])
                r2 = rx * rx + ry * ry + rz * rz
                w, f = kernels.kernel_value_and_gradient_over_r(kind, r2, h_32, cw_32, cg_32)
                fluid += w
                inside += _ONE_32 if r2 < h2_32 else _ZERO_32
                s = volume_32 * f
                gradient[0, i, n] = s * rx
                gradient[1, i, n] = s * ry
                gradient[2, i, n] = s * rz
                pair_scale[i, n] = max(-s * (r2 + softening_32), _TINY_32)
                gx += s * rx
                gy += s * ry
                gz += s * rz
                squares += s * s * r2
            found = int(inside)
            if use_boundary:
                for n in range(b_count[i]):
                    b = b_index[i, n]
                    rx = xi - b_position[0, b]
                    ry = yi - b_position[1, b]
                    rz = zi - b_position[2, b]
                    r2 = rx * rx + ry * ry + rz * rz
                    found += r2 < h2
                    wall += b_volume[b] * kernels.kernel_value(kind, r2, h, cw)
                    s = b_volume[b] * kernels.kernel_gradient_over_r(kind, math.sqrt(r2), h, cg)
                    bx += s * rx
                    by += s * ry
                    bz += s * rz
            density[i] = mass * (own + fluid) + rest_density * wall
            wall_gradient[0, i] = bx
            wall_gradient[1, i] = by
            wall_gradient[2, i] = bz
            denominator = ((gx + bx) * (gx + wall_factor * bx) + (gy + by) * (gy + wall_factor * by)
                           + (gz + bz) * (gz + wall_factor * bz) + squares)
            factor[i] = relaxation / denominator if denominator > 1e-9 else 0.0
            neighbours[i] = found
    return dfsph_density_and_factor


@nb.njit(**_PARALLEL)
def dfsph_density_rate(velocity, lists, pairs, use_boundary, rate):
    """D(rho_i / rho_0)/Dt = sum_j v_ij . V grad W_ij + v_i . G_b (1/s): the continuity equation in
    density ratios, walls at rest, with the step's pair gradients and G_b = sum_b V_b grad W_ib
    (`dfsph_density_and_factor`)."""
    index, count = lists
    gradient, wall_gradient = pairs.gradient, pairs.wall_gradient
    for i in nb.prange(velocity.shape[1]):
        vxi = velocity[0, i]
        vyi = velocity[1, i]
        vzi = velocity[2, i]
        total = 0.0
        for n in range(count[i]):
            j = index[i, n]
            total += ((vxi - velocity[0, j]) * gradient[0, i, n] + (vyi - velocity[1, j]) * gradient[1, i, n]
                      + (vzi - velocity[2, j]) * gradient[2, i, n])
        if use_boundary:
            total += vxi * wall_gradient[0, i] + vyi * wall_gradient[1, i] + vzi * wall_gradient[2, i]
        rate[i] = total


@nb.njit(**_PARALLEL)
def dfsph_density_rate_and_viscous(velocity, density, lists, pairs, use_boundary, coefficients,
                                   rate, acceleration):
    """`dfsph_density_rate` and `viscous_accelerations_from_gradients` in one pass over the pairs,
    which both read v_j and g_ij: the divergence-free solve's rate passes that may be its last
    (`dfsph_jacobi`), whose velocities the viscous terms need (one pass costs less than the two:
    docs/solver_design.md, "dfsph_density_rate_and_viscous")."""
    index, count = lists
    gradient, pair_scale, wall_gradient = pairs
    mass_32, hs, nu_32, alpha_32, c_32 = coefficients
    for i in nb.prange(velocity.shape[1]):
        vxi = velocity[0, i]
        vyi = velocity[1, i]
        vzi = velocity[2, i]
        rho_i = np.float32(density[i])
        total = 0.0
        ax = _ZERO_32
        ay = _ZERO_32
        az = _ZERO_32
        for n in range(count[i]):
            j = index[i, n]
            gx = gradient[0, i, n]
            gy = gradient[1, i, n]
            gz = gradient[2, i, n]
            dvx = vxi - velocity[0, j]
            dvy = vyi - velocity[1, j]
            dvz = vzi - velocity[2, j]
            total += dvx * gx + dvy * gy + dvz * gz
            s = viscous_pair_from_gradient(
                np.float32(dvx) * gx + np.float32(dvy) * gy + np.float32(dvz) * gz, rho_i,
                np.float32(density[j]), pair_scale[i, n], mass_32, nu_32, alpha_32, c_32, hs)
            ax += s * gx
            ay += s * gy
            az += s * gz
        if use_boundary:
            total += vxi * wall_gradient[0, i] + vyi * wall_gradient[1, i] + vzi * wall_gradient[2, i]
        rate[i] = total
        acceleration[0, i] = ax
        acceleration[1, i] = ay
        acceleration[2, i] = az


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def dfsph_density_stiffness(density, rate, factor, rest_density, dt, stiffness, error):
    """Constant-density solve, one Jacobi update: the predicted compression
    s_i = max(rho_i / rho_0 + dt D(rho_i/rho_0)/Dt - 1, 0) and kappa_i = s_i alpha_i / dt^2
    (Bender & Koschier 2017, Alg. 3). Writes kappa to `stiffness`, s to `error`."""
    inverse = 1.0 / (dt * dt)
    for i in nb.prange(density.shape[0]):
        s = density[i] / rest_density + dt * rate[i] - 1.0
        if s < 0.0:
            s = 0.0
        error[i] = s
        stiffness[i] = s * factor[i] * inverse


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def dfsph_divergence_stiffness(rate, factor, neighbours, min_neighbours, dt, stiffness, error):
    """Divergence-free solve, one Jacobi update: the compression rate d_i = max(D(rho_i/rho_0)/Dt, 0)
    (0 for particles with fewer than `min_neighbours`, the free surface) and kappa_i = d_i alpha_i / dt
    (Bender & Koschier 2017, Alg. 2). Writes kappa to `stiffness`, d to `error`."""
    inverse = 1.0 / dt
    for i in nb.prange(rate.shape[0]):
        d = rate[i]
        if d < 0.0 or neighbours[i] < min_neighbours:
            d = 0.0
        error[i] = d
        stiffness[i] = d * factor[i] * inverse


@nb.njit(**_PARALLEL)
def dfsph_apply_stiffness(velocity, stiffness, total, lists, pairs, use_boundary, wall_factor, dt):
    """v_i -= dt (sum_j (kappa_i + kappa_j) V grad W_ij + c kappa_i G_b): the pressure acceleration
    of stiffness `stiffness` over one step, with the step's pair gradients and G_b;
    `total` += stiffness (kept for the warm start and the pressure)."""
    index, count = lists
    gradient, wall_gradient = pairs.gradient, pairs.wall_gradient
    for i in nb.prange(velocity.shape[1]):
        ki = stiffness[i]
        ax = 0.0
        ay = 0.0
        az = 0.0
        for n in range(count[i]):
            k = ki + stiffness[index[i, n]]
            ax += k * gradient[0, i, n]
            ay += k * gradient[1, i, n]
            az += k * gradient[2, i, n]
        if use_boundary:
            k = wall_factor * ki
            ax += k * wall_gradient[0, i]
            ay += k * wall_gradient[1, i]
            az += k * wall_gradient[2, i]
        velocity[0, i] -= dt * ax
        velocity[1, i] -= dt * ay
        velocity[2, i] -= dt * az
        total[i] += ki


@kernels.per_kernel
def continuity_density_rate(kind):
    """d rho_i / dt = sum_j m v_ij . grad W_ij + sum_b rho_0 V_b v_i . grad W_ib (the continuity
    equation, walls at rest) + the delta-SPH diffusion sum_j (m / rho_j) D_ij F (Molteni & Colagrossi
    2009, `terms.molteni_colagrossi_diffusion`; fluid pairs only)."""
    @nb.njit(**_PARALLEL)
    def continuity_density_rate(position, velocity, density, lists, walls, fluid_constants, delta,
                                speed_of_sound, rate):
        index, count = lists
        b_position, b_volume, b_index, b_count, use_boundary = walls
        mass, rest_density, h = fluid_constants
        _, cg = kernels.kernel_coefficients(kind, h)
        hs = 0.5 * h
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            vxi = velocity[0, i]
            vyi = velocity[1, i]
            vzi = velocity[2, i]
            rho_i = density[i]
            total = 0.0
            for n in range(count[i]):
                j = index[i, n]
                rx = xi - position[0, j]
                ry = yi - position[1, j]
                rz = zi - position[2, j]
                r2 = rx * rx + ry * ry + rz * rz
                f = kernels.kernel_gradient_over_r(kind, math.sqrt(r2), h, cg)
                rho_j = density[j]
                total += mass * f * ((vxi - velocity[0, j]) * rx + (vyi - velocity[1, j]) * ry
                                     + (vzi - velocity[2, j]) * rz)
                total += mass / rho_j * f * terms.molteni_colagrossi_diffusion(
                    rho_i, rho_j, r2, delta, hs, speed_of_sound)
            if use_boundary:
                for n in range(b_count[i]):
                    b = b_index[i, n]
                    rx = xi - b_position[0, b]
                    ry = yi - b_position[1, b]
                    rz = zi - b_position[2, b]
                    r2 = rx * rx + ry * ry + rz * rz
                    f = kernels.kernel_gradient_over_r(kind, math.sqrt(r2), h, cg)
                    total += rest_density * b_volume[b] * f * (vxi * rx + vyi * ry + vzi * rz)
            rate[i] = total
    return continuity_density_rate


@kernels.per_kernel
def dfsph_wall_hydrostatic(kind):
    """acceleration_i += -sum_b V_b dkappa_b grad W_ib with the hydrostatic part of the mirrored wall
    stiffness, dkappa_b = rho_0 / rho_i g_i.(x_b - x_i) (Adami et al. 2012, in stiffness units), plus
    `lagged` x the last step's kappa_i (`stiffness`), kept kappa_i + dkappa_b >= 0. The pressure
    solve carries the 2 kappa_i part of the mirrored term (wall factor 2); without this known rest a
    wall holds the fluid beside it up by only half its pressure gradient. `body` = (g_b (3,), w (3,),
    dw/dt (3,)): g_i is the body force with a turning frame's Euler and centrifugal terms at x_i
    (core/frame.py), which a spun container's wall must hold as it holds gravity."""
    @nb.njit(**_PARALLEL)
    def dfsph_wall_hydrostatic(position, density, stiffness, lagged, walls, body, rest_density, h,
                               acceleration):
        b_position, b_volume, b_index, b_count = walls.position, walls.volume, walls.index, walls.count
        _, cg = kernels.kernel_coefficients(kind, h)
        g, w, dw = body
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            # g_b - dw x r - w x (w x r); exactly g_b when the frame does not turn
            cx = w[1] * zi - w[2] * yi
            cy = w[2] * xi - w[0] * zi
            cz = w[0] * yi - w[1] * xi
            gx = g[0] - (dw[1] * zi - dw[2] * yi) - (w[1] * cz - w[2] * cy)
            gy = g[1] - (dw[2] * xi - dw[0] * zi) - (w[2] * cx - w[0] * cz)
            gz = g[2] - (dw[0] * yi - dw[1] * xi) - (w[0] * cy - w[1] * cx)
            scale = rest_density / density[i]
            ki = stiffness[i]
            floor = -ki
            ki *= lagged
            ax = 0.0
            ay = 0.0
            az = 0.0
            for n in range(b_count[i]):
                b = b_index[i, n]
                rx = xi - b_position[0, b]
                ry = yi - b_position[1, b]
                rz = zi - b_position[2, b]
                r2 = rx * rx + ry * ry + rz * rz
                dk = max(ki - scale * (gx * rx + gy * ry + gz * rz), floor)
                s = -b_volume[b] * dk * kernels.kernel_gradient_over_r(kind, math.sqrt(r2), h, cg)
                ax += s * rx
                ay += s * ry
                az += s * rz
            acceleration[0, i] += ax
            acceleration[1, i] += ay
            acceleration[2, i] += az
    return dfsph_wall_hydrostatic


@nb.njit(cache=True, nogil=True)
def stiffness_pressure(stiffness, density, rest_density, pressure):
    """p_i = kappa_i rho_i^2 / rho_0: the pressure whose Monaghan-form force the stiffness gives.
    Serial and exact: a parallel loop's vectorised chunks and scalar remainders, which move with the
    thread count, round the division differently."""
    for i in range(density.shape[0]):
        pressure[i] = stiffness[i] * density[i] * density[i] / rest_density


@nb.njit(cache=True, nogil=True)
def _jacobi_update(velocity, density, arrays, lists, pairs, system, viscous, with_viscous):
    """The rates of the current velocities (and, `with_viscous`, the viscous accelerations of
    `viscous` = (coefficients, acceleration); `dfsph_density_rate_and_viscous`), the next stiffness
    from them, and the solve's error."""
    if with_viscous:
        dfsph_density_rate_and_viscous(velocity, density, lists, pairs, system.walls, viscous[0],
                                       arrays.rate, viscous[1])
    else:
        dfsph_density_rate(velocity, lists, pairs, system.walls, arrays.rate)
    if system.divergence:
        dfsph_divergence_stiffness(arrays.rate, arrays.factor, arrays.neighbours,
                                   system.min_neighbours, system.dt, arrays.stiffness, arrays.error)
        return system.dt * mean(arrays.error)
    dfsph_density_stiffness(density, arrays.rate, arrays.factor, system.rest_density, system.dt,
                            arrays.stiffness, arrays.error)
    return mean(arrays.error)


@nb.njit(cache=True, nogil=True)
def dfsph_jacobi(velocity, density, arrays, lists, pairs, system, settings, viscous,
                 viscous_enabled):
    """One DFSPH solve's Jacobi iterations, all in compiled code (a Python loop between the parallel
    passes let the OpenMP threads fall asleep between them): the divergence-free solve
    (`system.divergence`, error dt x the average compression rate, `dfsph_divergence_stiffness`) or
    the constant-density solve (the average predicted compression, `dfsph_density_stiffness`), on
    the `JacobiArrays` `arrays` with the step's lists and `PairData`. Starts from
    `settings.warm_share` x the last step's stiffness `arrays.total` (0: from zero) at the particles
    slower than `settings.warm_speed_limit` (m/s; `dfsph.WARM_START_MAX_MOVE`), from zero at the
    others, iterates while the error exceeds the tolerance or fewer than `min_iterations` were made,
    at most `max_iterations`, and stops early (diverged) when the error exceeds `diverged_ratio` x
    max(its first value, tolerance) or has grown `growing_limit` iterations in a row. `arrays.total`
    ends as the stiffness applied.
    `settings.chebyshev` > 0: Chebyshev acceleration with that spectral-radius estimate rho (Golub &
    Varga 1961; Wang 2015, "A Chebyshev semi-iterative approach for accelerating projective and
    position-based dynamics", SIGGRAPH Asia): iteration k applies omega_k kappa +
    (omega_k - 1) x the stiffness applied in iteration k - 1, omega_1 = 1, omega_2 = 2 / (2 - rho^2),
    omega_k = 4 / (4 - rho^2 omega_(k-1)); both parts are >= 0, so the solve still only adds
    stiffness. `viscous_enabled`: the viscous accelerations of the final velocities into viscous[1]
    (`viscous` = (`ViscousCoefficients`, acceleration (3, N))), computed in every rate pass that may
    be the last (from min(min_iterations, max_iterations) iterations on), or after the loop if it
    ended before. Returns (iterations, error)."""
    tolerance, min_iterations, max_iterations = (settings.tolerance, settings.min_iterations,
                                                 settings.max_iterations)
    diverged_ratio, growing_limit, chebyshev = (settings.diverged_ratio, settings.growing_limit,
                                                settings.chebyshev)
    warm_share = settings.warm_share
    total, stiffness, last_applied = arrays.total, arrays.stiffness, arrays.last_applied
    use_boundary, wall_factor, dt = system.walls, system.wall_factor, system.dt
    may_end = min(min_iterations, max_iterations)
    if warm_share > 0.0:
        limit2 = settings.warm_speed_limit * settings.warm_speed_limit
        for i in range(total.shape[0]):
            speed2 = velocity[0, i] ** 2 + velocity[1, i] ** 2 + velocity[2, i] ** 2
            stiffness[i] = warm_share * total[i] if speed2 < limit2 else 0.0
            total[i] = 0.0
        dfsph_apply_stiffness(velocity, stiffness, total, lists, pairs, use_boundary, wall_factor, dt)
    else:
        total[:] = 0.0
    with_viscous = viscous_enabled and may_end == 0
    current = first = _jacobi_update(velocity, density, arrays, lists, pairs, system, viscous,
                                     with_viscous)
    iterations = 0
    growing = 0
    omega = 1.0
    while (current > tolerance or iterations < min_iterations) and iterations < max_iterations:
        if chebyshev > 0.0:
            if iterations == 1:
                omega = 2.0 / (2.0 - chebyshev * chebyshev)
            elif iterations > 1:
                omega = 4.0 / (4.0 - chebyshev * chebyshev * omega)
            for i in range(stiffness.shape[0]):
                accelerated = omega * stiffness[i] + (omega - 1.0) * last_applied[i]
                stiffness[i] = accelerated
                last_applied[i] = accelerated
        dfsph_apply_stiffness(velocity, stiffness, total, lists, pairs, use_boundary, wall_factor, dt)
        previous = current
        with_viscous = viscous_enabled and iterations + 1 >= may_end
        current = _jacobi_update(velocity, density, arrays, lists, pairs, system, viscous,
                                 with_viscous)
        iterations += 1
        growing = growing + 1 if current > previous else 0
        if current > diverged_ratio * max(first, tolerance) or growing >= growing_limit:
            break
    if viscous_enabled and not with_viscous:
        viscous_accelerations_from_gradients(velocity, density, lists, pairs, viscous[0], viscous[1])
    return iterations, current
