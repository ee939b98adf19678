"""The seed's kernels: normalised over their support, derivatives match finite differences."""
import math

import numpy as np
import pytest

from sph_ros.core import kernels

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
    assert radial_integral(kernel, H) == pytest.approx(1.0, abs=1e-3), name


def test_kernels_vanish_outside_support():
    assert kernels.poly6(H * H * 1.0001, H * H, kernels.poly6_coefficient(H)) == 0.0
    assert kernels.spiky(H * 1.0001, H, kernels.spiky_coefficient(H)) == 0.0
    assert kernels.viscosity_kernel(H * 1.0001, H, kernels.viscosity_coefficient(H)) == 0.0
    assert kernels.viscosity_laplacian(H * 1.0001, H, kernels.viscosity_laplacian_coefficient(H)) == 0.0


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5, 0.7, 0.95])
def test_spiky_gradient_matches_finite_difference(fraction):
    r = fraction * H
    step = 1e-7 * H
    coefficient = kernels.spiky_coefficient(H)
    derivative = (kernels.spiky(r + step, H, coefficient) - kernels.spiky(r - step, H, coefficient)) / (2 * step)
    # grad W = g(r) r_vec, so its radial component is g(r) * r
    radial = kernels.spiky_gradient_over_r(r, H, kernels.spiky_gradient_coefficient(H)) * r
    assert radial == pytest.approx(derivative, rel=1e-6)
    assert radial < 0.0


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5, 0.7, 0.95])
def test_viscosity_laplacian_matches_finite_difference(fraction):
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
