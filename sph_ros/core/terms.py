"""The physical terms of the accurate solvers, one small function per model, each written as its
paper's formula for one particle (i) or one pair (i, j). The neighbour loops that sum them are in
`passes.py`. Notation: x_ij = x_i - x_j, v_ij = v_i - v_j, grad W_ij = F(r) x_ij (F from
`kernels.kernel_gradient_over_r`), h the kernel support, h_s = h / 2 the smoothing length.
"""
import numba as nb

# Tait exponent gamma (Becker & Teschner 2007; Monaghan 1994)
TAIT_EXPONENT = 7.0
# eta^2 = 0.01 h_s^2 keeps the viscous pair terms finite at r -> 0 (Monaghan 1992)
SOFTENING = 0.01


@nb.njit(cache=True)
def tait_stiffness(rest_density, speed_of_sound):
    """B = rho_0 c0^2 / gamma: the Tait stiffness for sound speed c0 (Becker & Teschner 2007, eq. 7)."""
    return rest_density * speed_of_sound * speed_of_sound / TAIT_EXPONENT


@nb.njit(inline="always", cache=True)
def tait_equation_of_state(density, rest_density, stiffness):
    """p = B ((rho / rho_0)^7 - 1), clamped at 0 (Becker & Teschner 2007, eq. 7; the clamp keeps
    free-surface particles, which lack neighbours, from attracting each other)."""
    ratio = density / rest_density
    r2 = ratio * ratio
    p = stiffness * (r2 * r2 * r2 * ratio - 1.0)
    return p if p > 0.0 else 0.0


@nb.njit(inline="always", cache=True)
def monaghan_artificial_viscosity(v_ij, x_ij, r2, mean_density, alpha, speed_of_sound,
                                  smoothing_length):
    """Pi_ij = -alpha c0 h_s mu_ij / rho_ij, mu_ij = v_ij . x_ij / (r^2 + 0.01 h_s^2) for approaching
    pairs (v_ij . x_ij < 0), else 0 (Monaghan 1992, eq. 4.1, beta = 0), with v_ij (m/s) and x_ij (m)
    as (x, y, z). Returns Pi_ij (m^5/(kg s^2)); the acceleration is -sum_j m_j Pi_ij grad W_ij."""
    vx, vy, vz = v_ij[0], v_ij[1], v_ij[2]
    rx, ry, rz = x_ij[0], x_ij[1], x_ij[2]
    approach = min(vx * rx + vy * ry + vz * rz, 0.0)
    mu = approach / (r2 + SOFTENING * smoothing_length * smoothing_length)
    return -alpha * speed_of_sound * smoothing_length * mu / mean_density


@nb.njit(inline="always", cache=True)
def laminar_viscosity(v_ij, x_ij, r2, kinematic_viscosity, smoothing_length):
    """2 (d + 2) nu v_ij . x_ij / (r^2 + 0.01 h_s^2), d = 3: the laminar viscosity of Monaghan 2005
    (Rep. Prog. Phys. 68, Sec. 6, after Morris et al. 1997), as SPlisHSPlasH's 'Standard', with
    v_ij (m/s) and x_ij (m) as (x, y, z). The acceleration is sum_j m_j (1/rho_i + 1/rho_j) / 2
    times this times grad W_ij (symmetric in i, j, so momentum is conserved pairwise)."""
    vx, vy, vz = v_ij[0], v_ij[1], v_ij[2]
    rx, ry, rz = x_ij[0], x_ij[1], x_ij[2]
    return 10.0 * kinematic_viscosity * (vx * rx + vy * ry + vz * rz) / (
        r2 + SOFTENING * smoothing_length * smoothing_length)


@nb.njit(inline="always", cache=True)
def molteni_colagrossi_diffusion(density_i, density_j, r2, delta, smoothing_length, speed_of_sound):
    """delta h_s c0 psi_ij . grad W_ij / F with psi_ij = 2 (rho_j - rho_i) x_ji / r^2: the density
    diffusion of delta-SPH (Molteni & Colagrossi 2009, eq. 7). Since x_ji . x_ij = -r^2 the pair term
    of d rho_i / dt is -2 delta h_s c0 (rho_j - rho_i) F(r) V_j, returned here without F V_j."""
    return -2.0 * delta * smoothing_length * speed_of_sound * (density_j - density_i)
