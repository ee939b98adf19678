"""Neighbour passes of the position-based fluids solver (core/solvers/pbf.py; Macklin & Müller 2013,
"Position Based Fluids", ACM TOG 32(4)). Like core/passes.py's, each loops over the particles in
parallel, visits particle i's fluid neighbours (`passes.FluidLists`) and, where the walls are
`enabled`, its wall particles (`passes.Walls`), with the kernel id first (`kernels.per_kernel`).
Unlike dfsph's solve, the density constraint is evaluated at the positions each iteration leaves, so
every pass evaluates the kernel anew.

All fluid particles have the same mass m and volume V = m / rho_0; a wall particle b stands for the
volume V_b (rho_0 V_b W_ib in the density, Akinci et al. 2012). Arrays: position, correction
(3, N); density, multiplier (N,). Each particle's sums run in a fixed order.
"""
from typing import NamedTuple

import numba as nb

from . import kernels

_PARALLEL = dict(parallel=True, fastmath=True, cache=True, nogil=True)


class ConstraintSettings(NamedTuple):
    """The density constraint's settings: the relaxation epsilon of the multipliers' denominator
    (1/m^2; Macklin & Müller 2013, eq. 11), the tensile correction s_corr = -k (W_ij / W(dq))^n
    (eq. 13): k (m^2), n and dq (m; k = 0 switches it off)."""

    relaxation: float
    tensile_k: float
    tensile_n: int
    tensile_dq: float


@kernels.per_kernel
def density_multipliers(kind):
    """rho_i = m sum_j W_ij + rho_0 sum_b V_b W_ib (self included) at the current positions, and the
    multiplier lambda_i = -C_i / (sum_k |grad_k C_i|^2 + epsilon) of the density constraint
    C_i = rho_i / rho_0 - 1 (Macklin & Müller 2013, eqs. 1, 9-11), with grad_i C_i = V sum_j
    grad W_ij + sum_b V_b grad W_ib and grad_j C_i = -V grad W_ij (walls do not move).
    C_i is clamped at 0: the constraint only pushes apart, so a free surface does not pull its
    particles together. Adds lambda_i to `total` (the step's sum, the pressure's source)."""
    @nb.njit(**_PARALLEL)
    def density_multipliers(position, lists, walls, fluid_constants, settings, density,
                            multiplier, total):
        index, count = lists
        b_position, b_volume, b_index, b_count, use_boundary = walls
        mass, rest_density, h = fluid_constants
        relaxation = settings.relaxation
        cw, cg = kernels.kernel_coefficients(kind, h)
        own = kernels.kernel_value(kind, 0.0, h, cw)
        volume = mass / rest_density
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            fluid = own
            gx = 0.0
            gy = 0.0
            gz = 0.0
            squares = 0.0
            for n in range(count[i]):
                j = index[i, n]
                rx = xi - position[0, j]
                ry = yi - position[1, j]
                rz = zi - position[2, j]
                w, f = kernels.kernel_value_and_gradient_over_r(kind, rx * rx + ry * ry + rz * rz,
                                                                h, cw, cg)
                fluid += w
                # V grad W_ij: grad_j C_i = -that
                vx = volume * f * rx
                vy = volume * f * ry
                vz = volume * f * rz
                gx += vx
                gy += vy
                gz += vz
                squares += vx * vx + vy * vy + vz * vz
            wall = 0.0
            if use_boundary:
                for n in range(b_count[i]):
                    b = b_index[i, n]
                    rx = xi - b_position[0, b]
                    ry = yi - b_position[1, b]
                    rz = zi - b_position[2, b]
                    w, f = kernels.kernel_value_and_gradient_over_r(
                        kind, rx * rx + ry * ry + rz * rz, h, cw, cg)
                    wall += b_volume[b] * w
                    gx += b_volume[b] * f * rx
                    gy += b_volume[b] * f * ry
                    gz += b_volume[b] * f * rz
            rho = mass * fluid + rest_density * wall
            density[i] = rho
            constraint = max(rho / rest_density - 1.0, 0.0)
            value = -constraint / (gx * gx + gy * gy + gz * gz + squares + relaxation)
            multiplier[i] = value
            total[i] += value
    return density_multipliers


@kernels.per_kernel
def position_corrections(kind):
    """Delta x_i = V sum_j (lambda_i + lambda_j + s_corr_ij) grad W_ij + lambda_i sum_b V_b grad W_ib
    (Macklin & Müller 2013, eq. 12 with the walls of `density_multipliers`: a wall particle pushes
    with the fluid particle's own multiplier, as Akinci et al. 2012's pressure), with the tensile correction s_corr = -k (W_ij / W(dq))^n (eq. 13), into
    `correction` (m)."""
    @nb.njit(**_PARALLEL)
    def position_corrections(position, lists, walls, fluid_constants, settings, multiplier,
                             correction):
        index, count = lists
        b_position, b_volume, b_index, b_count, use_boundary = walls
        mass, rest_density, h = fluid_constants
        _, tensile_k, tensile_n, tensile_dq = settings
        cw, cg = kernels.kernel_coefficients(kind, h)
        reference = kernels.kernel_value(kind, tensile_dq * tensile_dq, h, cw)
        inverse_reference = 1.0 / reference if reference > 0.0 else 0.0
        volume = mass / rest_density
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            lam = multiplier[i]
            dx = 0.0
            dy = 0.0
            dz = 0.0
            for n in range(count[i]):
                j = index[i, n]
                rx = xi - position[0, j]
                ry = yi - position[1, j]
                rz = zi - position[2, j]
                w, f = kernels.kernel_value_and_gradient_over_r(kind, rx * rx + ry * ry + rz * rz,
                                                                h, cw, cg)
                ratio = w * inverse_reference
                scale = (lam + multiplier[j] - tensile_k * ratio ** tensile_n) * f
                dx += scale * rx
                dy += scale * ry
                dz += scale * rz
            dx *= volume
            dy *= volume
            dz *= volume
            if use_boundary:
                wx = 0.0
                wy = 0.0
                wz = 0.0
                for n in range(b_count[i]):
                    b = b_index[i, n]
                    rx = xi - b_position[0, b]
                    ry = yi - b_position[1, b]
                    rz = zi - b_position[2, b]
                    f = kernels.kernel_gradient_over_r(kind, (rx * rx + ry * ry + rz * rz) ** 0.5,
                                                       h, cg)
                    wx += b_volume[b] * f * rx
                    wy += b_volume[b] * f * ry
                    wz += b_volume[b] * f * rz
                dx += lam * wx
                dy += lam * wy
                dz += lam * wz
            correction[0, i] = dx
            correction[1, i] = dy
            correction[2, i] = dz
    return position_corrections


@nb.njit(**_PARALLEL)
def apply_corrections(position, correction, total):
    """x += Delta x, and the step's total correction += Delta x."""
    for i in nb.prange(position.shape[1]):
        for c in range(3):
            position[c, i] += correction[c, i]
            total[c, i] += correction[c, i]


@nb.njit(**_PARALLEL)
def velocities_from_corrections(velocity, total, inverse_dt):
    """v = (x_new - x_old) / dt as v* + (sum of the corrections) / dt (Macklin & Müller 2013, alg. 1,
    line 21), since x* = x_old + dt v*."""
    for i in nb.prange(velocity.shape[1]):
        for c in range(3):
            velocity[c, i] += total[c, i] * inverse_dt


@kernels.per_kernel
def xsph_and_vorticity(kind):
    """XSPH viscosity dv_i = c sum_j (m / rho_j) (v_j - v_i) W_ij (Macklin & Müller 2013, eq. 17;
    Schechter & Bridson 2012) into `smoothed` (the new velocity), and the vorticity
    omega_i = sum_j (m / rho_j) (v_j - v_i) x grad_j W_ij (eq. 15), the SPH curl of v, into
    `vorticity` (1/s)."""
    @nb.njit(**_PARALLEL)
    def xsph_and_vorticity(position, velocity, density, lists, fluid_constants, xsph, smoothed,
                           vorticity):
        index, count = lists
        mass, _, h = fluid_constants
        cw, cg = kernels.kernel_coefficients(kind, h)
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            vxi = velocity[0, i]
            vyi = velocity[1, i]
            vzi = velocity[2, i]
            sx = 0.0
            sy = 0.0
            sz = 0.0
            ox = 0.0
            oy = 0.0
            oz = 0.0
            for n in range(count[i]):
                j = index[i, n]
                rx = xi - position[0, j]
                ry = yi - position[1, j]
                rz = zi - position[2, j]
                w, f = kernels.kernel_value_and_gradient_over_r(kind, rx * rx + ry * ry + rz * rz,
                                                                h, cw, cg)
                volume = mass / density[j]
                ux = velocity[0, j] - vxi
                uy = velocity[1, j] - vyi
                uz = velocity[2, j] - vzi
                sx += volume * w * ux
                sy += volume * w * uy
                sz += volume * w * uz
                # omega_i = sum_j V (v_i - v_j) x grad_i W_ij = -sum_j V u x (f r): the SPH curl
                ox -= volume * f * (uy * rz - uz * ry)
                oy -= volume * f * (uz * rx - ux * rz)
                oz -= volume * f * (ux * ry - uy * rx)
            smoothed[0, i] = vxi + xsph * sx
            smoothed[1, i] = vyi + xsph * sy
            smoothed[2, i] = vzi + xsph * sz
            vorticity[0, i] = ox
            vorticity[1, i] = oy
            vorticity[2, i] = oz
    return xsph_and_vorticity


@kernels.per_kernel
def vorticity_confinement(kind):
    """v_i += dt eps N x omega_i, N = eta / |eta|, eta = grad |omega| = sum_j (m / rho_j)
    (|omega_j| - |omega_i|) grad_i W_ij (Macklin & Müller 2013, eq. 16; Fedkiw et al. 2001), with
    `strength` = dt eps (m/s per 1/s)."""
    @nb.njit(**_PARALLEL)
    def vorticity_confinement(position, density, vorticity, lists, fluid_constants, strength,
                              velocity):
        index, count = lists
        mass, _, h = fluid_constants
        _, cg = kernels.kernel_coefficients(kind, h)
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            wi = (vorticity[0, i] ** 2 + vorticity[1, i] ** 2 + vorticity[2, i] ** 2) ** 0.5
            ex = 0.0
            ey = 0.0
            ez = 0.0
            for n in range(count[i]):
                j = index[i, n]
                rx = xi - position[0, j]
                ry = yi - position[1, j]
                rz = zi - position[2, j]
                f = kernels.kernel_gradient_over_r(kind, (rx * rx + ry * ry + rz * rz) ** 0.5, h, cg)
                wj = (vorticity[0, j] ** 2 + vorticity[1, j] ** 2 + vorticity[2, j] ** 2) ** 0.5
                s = mass / density[j] * (wj - wi) * f
                ex += s * rx
                ey += s * ry
                ez += s * rz
            norm = (ex * ex + ey * ey + ez * ez) ** 0.5
            if norm > 1e-12:
                nx = ex / norm
                ny = ey / norm
                nz = ez / norm
                velocity[0, i] += strength * (ny * vorticity[2, i] - nz * vorticity[1, i])
                velocity[1, i] += strength * (nz * vorticity[0, i] - nx * vorticity[2, i])
                velocity[2, i] += strength * (nx * vorticity[1, i] - ny * vorticity[0, i])
    return vorticity_confinement
