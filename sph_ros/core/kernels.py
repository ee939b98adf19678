"""SPH smoothing kernels of Müller, Charypar & Gross 2003 (SCA), 3D, support radius h (the seed's R_eff).

Every kernel is written in terms of the distance r = |x_i - x_j| (m) and h (m); the coefficients are
the only place these constants appear in the project. Units: W in 1/m^3, grad W in 1/m^4, lap W in 1/m^5.
"""
import math

import numba as nb

PI = math.pi


@nb.njit(cache=True)
def poly6_coefficient(h):
    """315 / (64 pi h^9): Müller 2003 eq. (20)."""
    return 315.0 / (64.0 * PI * h**9)


@nb.njit(cache=True)
def spiky_coefficient(h):
    """15 / (pi h^6): Müller 2003 eq. (21)."""
    return 15.0 / (PI * h**6)


@nb.njit(cache=True)
def spiky_gradient_coefficient(h):
    """-45 / (pi h^6): the radial derivative factor of the spiky kernel."""
    return -45.0 / (PI * h**6)


@nb.njit(cache=True)
def viscosity_coefficient(h):
    """15 / (2 pi h^3): Müller 2003 eq. (22)."""
    return 15.0 / (2.0 * PI * h**3)


@nb.njit(cache=True)
def viscosity_laplacian_coefficient(h):
    """45 / (pi h^6): Müller 2003, the Laplacian of eq. (22)."""
    return 45.0 / (PI * h**6)


@nb.njit(inline="always", cache=True)
def poly6(r2, h2, coefficient):
    """W_poly6 from the squared distance r2 (m^2) and h2 = h^2; zero outside the support."""
    if r2 >= h2:
        return 0.0
    d = h2 - r2
    return coefficient * d * d * d


@nb.njit(inline="always", cache=True)
def spiky(r, h, coefficient):
    """W_spiky(r) = 15/(pi h^6) (h - r)^3."""
    if r >= h:
        return 0.0
    d = h - r
    return coefficient * d * d * d


@nb.njit(inline="always", cache=True)
def spiky_gradient_over_r(r, h, gradient_coefficient):
    """grad W_spiky = g(r) * r_vec with g(r) = -45/(pi h^6) (h - r)^2 / r; returns g(r) (1/m^5).

    Zero at r = 0 (coincident particles exert no pressure force on each other in a given direction)."""
    if r >= h or r <= 0.0:
        return 0.0
    d = h - r
    return gradient_coefficient * d * d / r


@nb.njit(inline="always", cache=True)
def viscosity_kernel(r, h, coefficient):
    """W_viscosity(r) = 15/(2 pi h^3) (-r^3/(2h^3) + r^2/h^2 + h/(2r) - 1); singular at r = 0."""
    if r >= h or r <= 0.0:
        return 0.0
    q = r / h
    return coefficient * (-0.5 * q * q * q + q * q + 0.5 / q - 1.0)


@nb.njit(inline="always", cache=True)
def viscosity_laplacian(r, h, laplacian_coefficient):
    """lap W_viscosity(r) = 45/(pi h^6) (h - r); valid in 3D only."""
    if r >= h:
        return 0.0
    return laplacian_coefficient * (h - r)
