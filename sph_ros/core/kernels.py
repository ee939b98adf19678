"""SPH smoothing kernels, 3D, support radius h (the seed's R_eff): the set of Müller, Charypar & Gross
2003 (SCA: poly6, spiky, viscosity), Monaghan's cubic spline and Wendland C2, and the kernel dispatch of
the scene key `kernel` used by the accurate solvers (`kernel_value`, `kernel_gradient_over_r`).

Every kernel is written in terms of the distance r = |x_i - x_j| (m) and h (m); the coefficients are
the only place these constants appear in the project. Units: W in 1/m^3, grad W in 1/m^4, lap W in 1/m^5.
`lattice_sum`, `lattice_gradient_norm` and `lattice_jacobi_eigenvalue` measure a kernel on the particle
lattice at rest.
"""
import functools
import math

import numba as nb
import numpy as np

PI = math.pi
# The kernels used per pair are written without branches (max and selects; both pieces of the cubic
# spline are computed): a particle's neighbours fall on either side of q = 1/2 at random, so a branch
# mispredicts and keeps the pair loops from vectorising (figures: docs/speed_notes.md, "The pair
# loops are branch-free"). Divisions by r use max(r, _TINY), so that the unselected piece stays
# finite at r = 0.
_TINY = np.float32(1e-15)  # m: far below any real pair distance; 1/_TINY is finite in float32 too
_TINY_SQUARED = np.float32(1e-30)
# The kernels' constants are float32 and exact in both precisions: a kernel evaluated on float32
# arguments stays in float32 (dfsph's density pass, `passes.dfsph_density_and_factor`), on float64
# arguments in float64, with the same results as with float64 literals.
_ZERO, _HALF, _ONE, _TWO, _THREE, _FOUR, _SIX, _TWENTY = (
    np.float32(value) for value in (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 20.0))


@nb.njit(inline="always", cache=True)
def reciprocal(r):
    """1 / r (1/m) for a pair distance r, finite at r = 0 (`_TINY`); the gradients take it as an
    argument, so that `kernel_gradient_over_r` divides once for its three kernels."""
    return _ONE / max(r, _TINY)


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
    """-45 / (pi h^6): the factor of dW/dr of the spiky kernel, Müller 2003 eq. (21) differentiated."""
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
    """W_poly6 = 315/(64 pi h^9) (h^2 - r^2)^3 (Müller 2003, eq. 20) from the squared distance r2
    (m^2) and h2 = h^2; zero outside the support."""
    d = max(h2 - r2, _ZERO)
    return coefficient * d * d * d


@nb.njit(inline="always", cache=True)
def spiky(r, h, coefficient):
    """W_spiky(r) = 15/(pi h^6) (h - r)^3 (Müller 2003, eq. 21)."""
    d = max(h - r, _ZERO)
    return coefficient * d * d * d


@nb.njit(inline="always", cache=True)
def spiky_gradient_over_r(r, inverse_r, h, gradient_coefficient):
    """grad W_spiky = g(r) * r_vec with g(r) = -45/(pi h^6) (h - r)^2 / r; returns g(r) (1/m^5);
    inverse_r = `reciprocal(r)`.

    Zero at r = 0 (coincident particles exert no pressure force on each other in a given direction)."""
    d = max(h - r, _ZERO)
    value = gradient_coefficient * d * d * inverse_r
    return value if r > _ZERO else _ZERO


@nb.njit(inline="always", cache=True)
def viscosity_kernel(r, h, coefficient):
    """W_viscosity(r) = 15/(2 pi h^3) (-r^3/(2h^3) + r^2/h^2 + h/(2r) - 1) (Müller 2003, eq. 22);
    singular at r = 0."""
    if r >= h or r <= 0.0:
        return 0.0
    q = r / h
    return coefficient * (-0.5 * q * q * q + q * q + 0.5 / q - 1.0)


@nb.njit(inline="always", cache=True)
def viscosity_laplacian(r, h, laplacian_coefficient):
    """lap W_viscosity(r) = 45/(pi h^6) (h - r) (Müller 2003, eq. 22's Laplacian); valid in 3D only."""
    return laplacian_coefficient * max(h - r, 0.0)


# ---- kernel sets selectable by the scene key `kernel` ---------------------------------------------
# Every kernel has support radius h (q = r / h in [0, 1]). A solver asks for W (density) and for
# grad W = F(r) r_vec through `kernel_value` / `kernel_gradient_over_r`, which branch on the kernel's
# id. Passes whose pair loops evaluate a kernel are compiled once per kernel (`per_kernel`), so that
# the id is a constant there and the branch is gone.
MULLER2003 = 0  # density: poly6; gradient: spiky (Müller 2003 eqs. 20, 21)
CUBIC_SPLINE = 1  # Monaghan's M4 cubic spline
WENDLAND_C2 = 2  # Wendland 1995 C2
KERNELS = {"muller2003": MULLER2003, "cubic_spline": CUBIC_SPLINE, "wendland_c2": WENDLAND_C2}


class per_kernel:  # noqa: N801 (used as a decorator)
    """A pass compiled once per kernel: decorates `make(kind)`, which returns the pass for the kernel
    id `kind` as a Numba function that closes over kind, a compile-time constant there. Called as
    pass(kind, *arguments), it runs that kernel's pass (compiling it, or loading it from Numba's
    cache, on first use). With kind a runtime argument, a vectorised pair loop evaluates all three
    kernels and selects one (figures: docs/speed_notes.md, "Passes that evaluate a kernel in their
    pair loop are compiled once per kernel")."""

    def __init__(self, make):
        self._make = make
        self._compiled = {}
        functools.update_wrapper(self, make)

    def __call__(self, kind, *arguments):
        compiled = self._compiled.get(kind)
        if compiled is None:
            compiled = self._compiled[kind] = self._make(int(kind))
        return compiled(*arguments)


@nb.njit(cache=True)
def cubic_spline_coefficient(h):
    """8 / (pi h^3): the cubic spline normalised over support h (Monaghan 1992, in the support-radius
    form of SPlisHSPlasH: W = k (6q^3 - 6q^2 + 1) for q <= 1/2, 2k (1 - q)^3 for q <= 1)."""
    return 8.0 / (PI * h**3)


@nb.njit(cache=True)
def wendland_c2_coefficient(h):
    """21 / (2 pi h^3): Wendland C2 in 3D, W = c (1 - q)^4 (1 + 4q) (Wendland 1995; Dehnen & Aly 2012)."""
    return 21.0 / (2.0 * PI * h**3)


@nb.njit(inline="always", cache=True)
def cubic_spline(r, h, coefficient):
    """W_cubic(r) with support h."""
    q = r / h
    d = max(_ONE - q, _ZERO)
    inner = coefficient * (_SIX * q * q * (q - _ONE) + _ONE)
    outer = _TWO * coefficient * d * d * d
    return inner if q <= _HALF else outer


@nb.njit(inline="always", cache=True)
def cubic_spline_gradient_over_r(r, inverse_r, h, coefficient):
    """F(r) with grad W_cubic = F(r) r_vec: 6k(3q - 2)/h^2 for q <= 1/2, -6k(1 - q)^2 / (h^2 q) beyond;
    inverse_r = `reciprocal(r)`."""
    q = r / h
    d = max(_ONE - q, _ZERO)
    inner = _SIX * coefficient * (_THREE * q - _TWO) / (h * h)
    outer = -_SIX * coefficient * d * d / h * inverse_r
    return inner if q <= _HALF else outer


@nb.njit(inline="always", cache=True)
def wendland_c2(r, h, coefficient):
    """W_wendland(r) = 21/(2 pi h^3) (1 - q)^4 (1 + 4q)."""
    q = r / h
    d = max(_ONE - q, _ZERO)
    d2 = d * d
    return coefficient * d2 * d2 * (_ONE + _FOUR * q)


@nb.njit(inline="always", cache=True)
def wendland_c2_gradient_over_r(r, h, coefficient):
    """F(r) with grad W_wendland = F(r) r_vec: -20 c (1 - q)^3 / h^2."""
    q = r / h
    d = max(_ONE - q, _ZERO)
    return -_TWENTY * coefficient * d * d * d / (h * h)


@nb.njit(cache=True)
def kernel_coefficients(kind, h):
    """(value coefficient, gradient coefficient) of kernel `kind` for support h, computed once per pass."""
    if kind == MULLER2003:
        return poly6_coefficient(h), spiky_gradient_coefficient(h)
    if kind == CUBIC_SPLINE:
        c = cubic_spline_coefficient(h)
        return c, c
    c = wendland_c2_coefficient(h)
    return c, c


@nb.njit(inline="always", cache=True)
def kernel_value(kind, r2, h, coefficient):
    """W(r) of kernel `kind` from the squared distance r2 (poly6 for the Müller set)."""
    if kind == MULLER2003:
        return poly6(r2, h * h, coefficient)
    if kind == CUBIC_SPLINE:
        return cubic_spline(np.sqrt(r2), h, coefficient)
    return wendland_c2(np.sqrt(r2), h, coefficient)


@nb.njit(inline="always", cache=True)
def kernel_gradient_over_r(kind, r, h, coefficient):
    """F(r) with grad W = F(r) r_vec (spiky for the Müller set); 0 at r = 0 and outside the support.

    The kernels share one `reciprocal(r)`: where a pass's pair loop is vectorised, the compiler
    evaluates every kernel and selects, so one division serves all three (figures:
    docs/core_design.md, "kernels.kernel_gradient_over_r")."""
    inverse_r = reciprocal(r)
    if kind == MULLER2003:
        value = spiky_gradient_over_r(r, inverse_r, h, coefficient)
    elif kind == CUBIC_SPLINE:
        value = cubic_spline_gradient_over_r(r, inverse_r, h, coefficient)
    else:
        value = wendland_c2_gradient_over_r(r, h, coefficient)
    return value if r > _ZERO else _ZERO


@nb.njit(inline="always", cache=True)
def kernel_value_and_gradient_over_r(kind, r2, h, value_coefficient, gradient_coefficient):
    """(W, F) of kernel `kind` from the squared distance r2, as `kernel_value` and
    `kernel_gradient_over_r` give them, with r and 1/r from one reciprocal square root (on float32
    arguments the compiler's estimate and a Newton step instead of a square root and a division)."""
    inverse_r = _ONE / math.sqrt(max(r2, _TINY_SQUARED))
    r = r2 * inverse_r
    if kind == MULLER2003:
        value = poly6(r2, h * h, value_coefficient)
        gradient = spiky_gradient_over_r(r, inverse_r, h, gradient_coefficient)
    elif kind == CUBIC_SPLINE:
        value = cubic_spline(r, h, value_coefficient)
        gradient = cubic_spline_gradient_over_r(r, inverse_r, h, gradient_coefficient)
    else:
        value = wendland_c2(r, h, value_coefficient)
        gradient = wendland_c2_gradient_over_r(r, h, gradient_coefficient)
    return value, (gradient if r > _ZERO else _ZERO)


def lattice_sum(kind, h, spacing):
    """sum_j W(x_j) over a cubic lattice of pitch `spacing` around a lattice point (itself included),
    1/m^3: the number density SPH sees in a particle lattice at rest. rest_density / lattice_sum is
    the particle mass that gives that lattice exactly rest_density (1.0000 rho_0 s^3 for the cubic
    spline at h = 2 spacings, 1/1.034 of it for Wendland C2, 1/1.0098 for poly6)."""
    reach = int(math.floor(h / spacing))
    cw, _ = kernel_coefficients(kind, h)
    total = 0.0
    for i in range(-reach, reach + 1):
        for j in range(-reach, reach + 1):
            for k in range(-reach, reach + 1):
                r2 = spacing * spacing * (i * i + j * j + k * k)
                total += kernel_value(kind, r2, h, cw)
    return total


def lattice_gradient_norm(kind, h, spacing):
    """G0 = -(1/3) sum_j V r_ij . grad W_ij over a cubic lattice (V = 1 / lattice_sum): the factor by
    which the SPH gradient of a linear field is off on the particle lattice at rest (1 would be exact;
    the cubic spline at h = 2 spacings gives 1.0201, Wendland C2 0.950, the spiky gradient 0.947).
    The accurate solvers divide their pressure accelerations by it, so that a fluid at rest holds
    exactly the hydrostatic pressure (a constant form of Bonet & Lok 1999's gradient correction)."""
    reach = int(math.floor(h / spacing)) + 1
    _, cg = kernel_coefficients(kind, h)
    volume = 1.0 / lattice_sum(kind, h, spacing)
    total = 0.0
    for i in range(-reach, reach + 1):
        for j in range(-reach, reach + 1):
            for k in range(-reach, reach + 1):
                r = spacing * math.sqrt(i * i + j * j + k * k)
                total -= volume * kernel_gradient_over_r(kind, r, h, cg) * r * r
    return total / 3.0


@functools.lru_cache(maxsize=None)
def lattice_jacobi_eigenvalue(kind, support_ratio, samples=33):
    """The largest eigenvalue of DFSPH's pressure system scaled by its diagonal, D^-1 A, on an
    unbounded cubic lattice at rest (dimensionless). A maps the stiffnesses kappa to the change of
    the predicted density ratio they cause (Bender & Koschier 2017, the constant-density solve);
    the diagonal D = 1 / alpha_i = sum_o |G_o|^2 with G_o = V grad W at lattice offset o
    (sum_o G_o = 0 in the bulk). A is translation invariant there, so each Fourier mode
    kappa_j = exp(i q.x_j) is an eigenvector, of eigenvalue |sum_o G_o sin(q.o)|^2 / sum_o |G_o|^2; it is maximised over
    q in [0, pi / spacing]^3 (a grid of `samples` per axis, refined twice around its best point). It
    depends only on the kernel and `support_ratio` = h / spacing (cached per pair).

    The Jacobi update kappa_i += omega alpha_i s_i reduces every mode only while
    0 < omega lambda < 2 (e.g. Saad 2003, Iterative Methods for Sparse Linear Systems, ch. 4). Values:
    cubic spline 2.82 at h = 2 spacings, 4.38 at 2.5, 7.47 at 3; Wendland C2 2.61 at 2, 6.25 at 3."""
    h = float(support_ratio)  # in spacings
    _, cg = kernel_coefficients(kind, h)
    reach = int(math.floor(h)) + 1
    steps = np.arange(-reach, reach + 1)
    offsets = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), -1).reshape(-1, 3)
    r = np.sqrt((offsets * offsets).sum(1))
    offsets = offsets[(r > 0.0) & (r < h)].astype(np.float64)
    gradient = np.array([kernel_gradient_over_r(kind, math.sqrt(o @ o), h, cg)
                         for o in offsets])[:, None] * offsets
    diagonal = float((gradient * gradient).sum())

    def largest(axis_values):
        q = np.stack(np.meshgrid(*axis_values, indexing="ij"), -1).reshape(-1, 3)
        best, best_q = -1.0, None
        for start in range(0, len(q), 4096):
            block = q[start:start + 4096]
            s = np.sin(block @ offsets.T) @ gradient
            values = (s * s).sum(1)
            k = int(np.argmax(values))
            if values[k] > best:
                best, best_q = float(values[k]), block[k]
        return best, best_q

    width = math.pi / (samples - 1)
    value, centre = largest([np.linspace(0.0, math.pi, samples)] * 3)
    for _ in range(2):
        value, centre = largest([np.clip(c + np.linspace(-width, width, 11), 0.0, math.pi)
                                 for c in centre])
        width /= 5.0
    return value / diagonal
