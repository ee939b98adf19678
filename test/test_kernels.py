"""The kernels: normalised over their support, gradients that are their derivatives, and the passes
compiled once per kernel."""
import math

import numpy as np
import pytest

from pass_arguments import NO_WALLS, fluid_lists
from sph_ros.core import kernels, passes
from sph_ros.core.grid import CellSorter, NeighbourGrid, NeighbourList

H = 0.02


def radial_integral(f, h):
    """int_0^h 4 pi r^2 f(r) dr by Gauss-Legendre quadrature (200 nodes)."""
    nodes, weights = np.polynomial.legendre.leggauss(200)
    r = 0.5 * h * (nodes + 1.0)
    values = np.array([f(x) for x in r])
    return float(0.5 * h * np.sum(weights * 4.0 * math.pi * r * r * values))


@pytest.mark.parametrize(
    "name, kernel",
    [
        ("poly6", lambda r: kernels.poly6(r * r, H * H, kernels.poly6_coefficient(H))),
        ("spiky", lambda r: kernels.spiky(r, H, kernels.spiky_coefficient(H))),
        ("viscosity", lambda r: kernels.viscosity_kernel(r, H, kernels.viscosity_coefficient(H))),
    ],
)
def test_kernel_integrates_to_one(name, kernel):
    """Each of Müller 2003's kernels integrates to one over its support sphere."""
    assert radial_integral(kernel, H) == pytest.approx(1.0, abs=1e-3), name


def test_kernels_vanish_outside_support():
    """Every kernel and the viscosity Laplacian are zero just beyond the support radius h."""
    assert kernels.poly6(H * H * 1.0001, H * H, kernels.poly6_coefficient(H)) == 0.0
    assert kernels.spiky(H * 1.0001, H, kernels.spiky_coefficient(H)) == 0.0
    assert kernels.viscosity_kernel(H * 1.0001, H, kernels.viscosity_coefficient(H)) == 0.0
    assert kernels.viscosity_laplacian(H * 1.0001, H, kernels.viscosity_laplacian_coefficient(H)) == 0.0


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5, 0.7, 0.95])
def test_spiky_gradient_matches_finite_difference(fraction):
    """The spiky gradient's radial component is the finite-difference derivative of W_spiky, and
    points inward."""
    r = fraction * H
    step = 1e-7 * H
    coefficient = kernels.spiky_coefficient(H)
    derivative = (kernels.spiky(r + step, H, coefficient) - kernels.spiky(r - step, H, coefficient)) / (2 * step)
    # grad W = g(r) r_vec, so its radial component is g(r) * r
    radial = kernels.spiky_gradient_over_r(r, 1.0 / r, H, kernels.spiky_gradient_coefficient(H)) * r
    assert radial == pytest.approx(derivative, rel=1e-6)
    assert radial < 0.0


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5, 0.7, 0.95])
def test_viscosity_laplacian_matches_finite_difference(fraction):
    """The viscosity kernel's Laplacian is the finite-difference 3D Laplacian of W_viscosity."""
    r = fraction * H
    step = 1e-5 * H
    coefficient = kernels.viscosity_coefficient(H)

    def w(x):
        return kernels.viscosity_kernel(x, H, coefficient)

    second = (w(r + step) - 2.0 * w(r) + w(r - step)) / step**2
    first = (w(r + step) - w(r - step)) / (2.0 * step)
    laplacian_3d = second + 2.0 / r * first
    expected = kernels.viscosity_laplacian(r, H, kernels.viscosity_laplacian_coefficient(H))
    assert expected == pytest.approx(laplacian_3d, rel=1e-5)


def periodic_jacobi_eigenvalue(kind, support_ratio, n=14, iterations=200):
    """D^-1 A's largest eigenvalue by power iteration on a periodic n^3 lattice (spacing 1), with A
    applied in real space as the DFSPH solve does: dv_i = -sum_j (kappa_i + kappa_j) G_ij, then
    the rate change sum_j (dv_i - dv_j) . G_ij; D_ii = sum_j |G_ij|^2."""
    _, cg = kernels.kernel_coefficients(kind, support_ratio)
    reach = int(support_ratio) + 1
    offsets = np.array([(i, j, k) for i in range(-reach, reach + 1) for j in range(-reach, reach + 1)
                        for k in range(-reach, reach + 1)
                        if 0 < i * i + j * j + k * k < support_ratio ** 2], dtype=float)
    gradient = np.array([kernels.kernel_gradient_over_r(kind, math.sqrt(o @ o), support_ratio, cg)
                         for o in offsets])[:, None] * offsets
    cells = np.indices((n, n, n)).reshape(3, -1).T
    neighbour = np.array([np.ravel_multi_index(((cells - o.astype(int)) % n).T, (n, n, n))
                          for o in offsets]).T
    diagonal = (gradient * gradient).sum()
    x = np.random.default_rng(1).standard_normal(len(cells))
    value = 0.0
    for _ in range(iterations):
        kappa = x / diagonal
        dv = -((kappa[:, None] + kappa[neighbour])[:, :, None] * gradient[None]).sum(1)
        y = ((dv[:, None, :] - dv[neighbour]) * gradient[None]).sum(2).sum(1)
        value = np.linalg.norm(y) / np.linalg.norm(x)
        x = y / np.linalg.norm(y)
    return value


@pytest.mark.parametrize("name, support_ratio", [("cubic_spline", 2.0), ("cubic_spline", 2.5),
                                                 ("wendland_c2", 3.0)])
def test_lattice_jacobi_eigenvalue_matches_a_power_iteration(name, support_ratio):
    """The Fourier-symbol maximum equals, and bounds from above, the largest eigenvalue that power
    iteration finds for the real-space operator on a periodic lattice."""
    kind = kernels.KERNELS[name]
    symbol = kernels.lattice_jacobi_eigenvalue(kind, support_ratio)
    iterated = periodic_jacobi_eigenvalue(kind, support_ratio)
    assert iterated == pytest.approx(symbol, rel=0.02)
    assert iterated <= symbol * (1.0 + 1e-6)


@pytest.mark.parametrize("kind", [kernels.CUBIC_SPLINE, kernels.WENDLAND_C2])
def test_kernel_is_normalised_and_its_gradient_is_the_derivative(kind):
    """The cubic spline and Wendland C2 integrate to one, vanish beyond h, and their gradient is
    their derivative."""
    cw, cg = kernels.kernel_coefficients(kind, H)
    assert radial_integral(lambda r: kernels.kernel_value(kind, r * r, H, cw), H) == pytest.approx(1.0, abs=1e-6)
    assert kernels.kernel_value(kind, (1.0001 * H) ** 2, H, cw) == 0.0
    for fraction in (0.1, 0.3, 0.5, 0.7, 0.95):
        r, step = fraction * H, 1e-7 * H
        derivative = (kernels.kernel_value(kind, (r + step) ** 2, H, cw)
                      - kernels.kernel_value(kind, (r - step) ** 2, H, cw)) / (2 * step)
        assert kernels.kernel_gradient_over_r(kind, r, H, cg) * r == pytest.approx(derivative, rel=1e-5)


def test_passes_compiled_per_kernel_evaluate_that_kernel():
    """`kernels.per_kernel`: each kernel's density summation, called in turn in one process (so that
    a compiled or cached pass shared between kernels would show), gives the centre of a rest lattice
    that kernel's own lattice sum m sum_j W_j."""
    spacing, h, mass = 0.01, 0.02, 1e-3
    axis = np.arange(-3, 4) * spacing
    position = np.ascontiguousarray(np.stack(np.meshgrid(axis, axis, axis, indexing="ij")).reshape(3, -1))
    n = position.shape[1]
    centre = int(np.argmin((position ** 2).sum(axis=0)))
    grid = NeighbourGrid.covering(position.min(1) - h, position.max(1) + h, h)
    sorter = CellSorter(grid, n)
    sorter.sort(position)
    position = np.ascontiguousarray(position[:, sorter.order])
    centre = int(np.nonzero(sorter.order == centre)[0][0])
    found = NeighbourList().find_mutual(position, sorter.sorted_cell, grid.dims, sorter.cell_start, h)
    densities = {}
    for kind in (kernels.CUBIC_SPLINE, kernels.WENDLAND_C2, kernels.MULLER2003, kernels.CUBIC_SPLINE):
        density = np.zeros(n)
        passes.density_summation(kind, position, fluid_lists(found), NO_WALLS,
                                 passes.FluidConstants(mass, 1000.0, h), density)
        expected = mass * kernels.lattice_sum(kind, h, spacing)
        assert density[centre] == pytest.approx(expected, rel=1e-9), kind
        densities[kind] = density[centre]
    values = sorted(densities.values())
    assert values[1] > 1.005 * values[0] and values[2] > 1.005 * values[1]


def test_lattice_gradient_norm():
    """G0 of the cubic spline is 1.0201 at h = 2 spacings and within 0.2% of 1 at 2.2 spacings, and
    Wendland C2's is 0.9501 at 2 spacings."""
    assert kernels.lattice_gradient_norm(kernels.CUBIC_SPLINE, 0.02, 0.01) == pytest.approx(1.0201, abs=1e-4)
    assert kernels.lattice_gradient_norm(kernels.CUBIC_SPLINE, 0.022, 0.01) == pytest.approx(1.0, abs=2e-3)
    assert kernels.lattice_gradient_norm(kernels.WENDLAND_C2, 0.02, 0.01) == pytest.approx(0.9501, abs=1e-4)

