"""Surface tension (scene key `surface_tension`): an acceleration added to a solver's non-pressure
forces, computed only where a scene enables it (a solver holds `SurfaceTension.of(parameters)`,
None when off, and its step calls `add` once).

- `muller2003`: the colour field of Müller, Charypar & Gross 2003 (SCA), Sec. 4.4: c_i = sum_j V_j
  W_poly6(x_ij) (eq. 15), n_i = grad c_i (eq. 16), curvature kappa_i = -lap c_i / |n_i| (eq. 17), and
  the force density f_i = sigma kappa_i n_i (eqs. 18-19), evaluated only where |n_i| exceeds the
  threshold l; here a_i = f_i / rho_i. V_j = m / rho_j; the sums include j = i.
- `akinci2013`: cohesion and curvature of Akinci, Akinci & Teschner 2013 ("Versatile surface
  tension and adhesion for SPH fluids", ACM TOG 32(6)), per unit mass:
      a_i = -sum_j K_ij [gamma m C(r_ij) x_ij / r_ij + gamma_n (n_i - n_j)]   (eqs. 1, 4, 5)
            - beta sum_b rho_0 V_b A(r_ib) x_ib / r_ib                           (eq. 6, the walls)
  with C the cohesion kernel (eq. 2), A the adhesion kernel (eq. 7), K_ij = 2 rho_0 / (rho_i + rho_j)
  and the normals n_i = h sum_j V_j grad W_ij (eq. 3, the scene's kernel). The paper's gamma is not
  tied to a surface tension in N/m; here gamma = sigma / (4 rho_0^2 h^2 J), the value for which the
  cohesion pair force alone gives a flat interface the tension sigma in the continuum limit (the
  work of separating two half-spaces, sigma = (pi / 8) gamma rho_0^2 int_0^h C(r) r^4 dr, with J =
  int_0^1 c(t) t^4 dt of the kernel's shape c). The curvature term's gamma_n = CURVATURE_SHARE x gamma m
  C(h/2) gives it gamma's units through the cohesion kernel's peak; beta = adhesion x gamma.

Arrays (3, N) / (N,) in SI units; lists as in `passes.py` (full rows: j != i, both directions).
"""
import math
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from . import kernels

_PARALLEL = dict(parallel=True, fastmath=True, cache=True, nogil=True)

MODELS = ("muller2003", "akinci2013")
# akinci2013's curvature weight gamma_n as a share of the cohesion pair term's peak gamma m C(h/2) =
# gamma m / (2 pi h^3) per unit normal difference. The paper leaves the ratio of its two terms to the
# units of its scenes; its normals point into the fluid, so -gamma_n (n_i - n_j) pushes the outer
# layer outwards, and at a share near 1 that bursts a drop (docs/surface_tension.md, "Choices").
CURVATURE_SHARE = 1.0 / 16.0


@dataclass(frozen=True)
class SurfaceTensionParameters:
    """Scene key `surface_tension`: the model (one of MODELS), sigma (N/m), the wall adhesion as a
    multiple of the cohesion coefficient (akinci2013) and the colour-field threshold l h
    (muller2003, dimensionless: |n| > threshold / h)."""

    model: str
    coefficient: float
    adhesion: float = 0.0
    threshold: float = 0.32


class ColourFieldSettings(NamedTuple):
    """`muller2003_colour_field`'s constants: sigma (N/m) and the threshold l on |n| (1/m)."""

    coefficient: float
    threshold: float


class AkinciSettings(NamedTuple):
    """`akinci2013_forces`'s constants: cohesion gamma m (m^4/s^2, times C in 1/m^3), curvature
    gamma_n = CURVATURE_SHARE gamma m / (2 pi h^3) (m/s^2) and adhesion beta rho_0 (m/s^2, times V_b A)."""

    cohesion: float
    curvature: float
    adhesion: float


def cohesion_moment():
    """J = int_0^1 c(t) t^4 dt of the cohesion kernel's shape (Akinci et al. 2013, eq. 2, C(r) =
    32 / (pi h^3) c(r / h)): c = (1 - t)^3 t^3 for t > 1/2, 2 (1 - t)^3 t^3 - 1/64 below."""
    t = np.linspace(0.0, 1.0, 200001)
    c = np.where(t > 0.5, (1.0 - t) ** 3 * t ** 3, 2.0 * (1.0 - t) ** 3 * t ** 3 - 1.0 / 64.0)
    return float(np.trapezoid(c * t ** 4, t))


def akinci_gamma(sigma, rest_density, h):
    """gamma (m^4/(kg s^2)) whose cohesion force gives a flat interface the tension sigma (N/m):
    sigma = (pi / 8) gamma rho_0^2 int_0^h C(r) r^4 dr = 4 gamma rho_0^2 h^2 J."""
    return sigma / (4.0 * rest_density * rest_density * h * h * cohesion_moment())


@nb.njit(inline="always", cache=True)
def akinci_cohesion(r, h):
    """C(r) = 32 / (pi h^9) [(h - r)^3 r^3 for h/2 < r <= h; 2 (h - r)^3 r^3 - h^6 / 64 for
    0 < r <= h/2; 0 beyond] (Akinci et al. 2013, eq. 2), 1/m^3; branch-free."""
    d = max(h - r, 0.0)
    outer = d * d * d * r * r * r
    h3 = h * h * h
    inner = 2.0 * outer - h3 * h3 / 64.0
    return 32.0 / (math.pi * h3 * h3 * h3) * (outer if 2.0 * r > h else inner)


@nb.njit(inline="always", cache=True)
def akinci_adhesion(r, h):
    """A(r) = 0.007 / h^3.25 (-4 r^2 / h + 6 r - 2 h)^(1/4) for h/2 < r <= h, else 0 (Akinci et al.
    2013, eq. 7), 1/m^3."""
    inside = -4.0 * r * r / h + 6.0 * r - 2.0 * h
    value = 0.007 / h ** 3.25 * max(inside, 0.0) ** 0.25
    return value if 2.0 * r > h and r <= h else 0.0


@nb.njit(**_PARALLEL)
def muller2003_colour_field(position, density, lists, fluid_constants, settings, acceleration):
    """a_i += sigma kappa_i n_i / rho_i where |n_i| > l (Müller 2003, eqs. 15-19, poly6 throughout:
    grad W = -945/(32 pi h^9) (h^2 - r^2)^2 x, lap W = -945/(32 pi h^9) (h^2 - r^2)(3 h^2 - 7 r^2))."""
    index, count = lists
    mass, rest_density, h = fluid_constants
    sigma, threshold = settings
    h2 = h * h
    coefficient = -945.0 / (32.0 * math.pi * h2 * h2 * h2 * h2 * h)
    for i in nb.prange(position.shape[1]):
        xi = position[0, i]
        yi = position[1, i]
        zi = position[2, i]
        laplacian = mass / density[i] * coefficient * 3.0 * h2 * h2
        nx = 0.0
        ny = 0.0
        nz = 0.0
        for k in range(count[i]):
            j = index[i, k]
            rx = xi - position[0, j]
            ry = yi - position[1, j]
            rz = zi - position[2, j]
            r2 = rx * rx + ry * ry + rz * rz
            d = max(h2 - r2, 0.0)
            volume = mass / density[j]
            g = volume * coefficient * d * d
            nx += g * rx
            ny += g * ry
            nz += g * rz
            laplacian += volume * coefficient * d * (3.0 * h2 - 7.0 * r2)
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if norm > threshold:
            s = -sigma * laplacian / (norm * density[i])
            acceleration[0, i] += s * nx
            acceleration[1, i] += s * ny
            acceleration[2, i] += s * nz


@kernels.per_kernel
def akinci2013_normals(kind):
    """n_i = h sum_j (m / rho_j) grad W_ij (Akinci et al. 2013, eq. 3), dimensionless, into `normal`."""
    @nb.njit(**_PARALLEL)
    def akinci2013_normals(position, density, lists, fluid_constants, normal):
        index, count = lists
        mass, rest_density, h = fluid_constants
        _, cg = kernels.kernel_coefficients(kind, h)
        for i in nb.prange(position.shape[1]):
            xi = position[0, i]
            yi = position[1, i]
            zi = position[2, i]
            nx = 0.0
            ny = 0.0
            nz = 0.0
            for k in range(count[i]):
                j = index[i, k]
                rx = xi - position[0, j]
                ry = yi - position[1, j]
                rz = zi - position[2, j]
                f = kernels.kernel_gradient_over_r(kind, math.sqrt(rx * rx + ry * ry + rz * rz), h, cg)
                s = h * mass / density[j] * f
                nx += s * rx
                ny += s * ry
                nz += s * rz
            normal[0, i] = nx
            normal[1, i] = ny
            normal[2, i] = nz
    return akinci2013_normals


@nb.njit(**_PARALLEL)
def akinci2013_forces(position, density, normal, lists, walls, fluid_constants, settings,
                      acceleration):
    """a_i += the cohesion, curvature (eqs. 1, 4, 5) and wall adhesion (eq. 6) accelerations of
    Akinci et al. 2013 (see the module's text), with `settings` an `AkinciSettings`. Pairs listed
    beyond h (a Verlet skin) add nothing: C and A vanish there, the curvature term is masked."""
    index, count = lists
    b_position, b_volume, b_index, b_count, use_boundary = walls
    mass, rest_density, h = fluid_constants
    cohesion, curvature, adhesion = settings
    with_adhesion = use_boundary and adhesion != 0.0
    for i in nb.prange(position.shape[1]):
        xi = position[0, i]
        yi = position[1, i]
        zi = position[2, i]
        nxi = normal[0, i]
        nyi = normal[1, i]
        nzi = normal[2, i]
        rho_i = density[i]
        ax = 0.0
        ay = 0.0
        az = 0.0
        for k in range(count[i]):
            j = index[i, k]
            rx = xi - position[0, j]
            ry = yi - position[1, j]
            rz = zi - position[2, j]
            r = math.sqrt(rx * rx + ry * ry + rz * rz)
            correction = 2.0 * rest_density / (rho_i + density[j])
            c = correction * cohesion * akinci_cohesion(r, h) * kernels.reciprocal(r)
            n = correction * curvature if r < h else 0.0
            ax -= c * rx + n * (nxi - normal[0, j])
            ay -= c * ry + n * (nyi - normal[1, j])
            az -= c * rz + n * (nzi - normal[2, j])
        if with_adhesion:
            for k in range(b_count[i]):
                b = b_index[i, k]
                rx = xi - b_position[0, b]
                ry = yi - b_position[1, b]
                rz = zi - b_position[2, b]
                r = math.sqrt(rx * rx + ry * ry + rz * rz)
                s = adhesion * b_volume[b] * akinci_adhesion(r, h) * kernels.reciprocal(r)
                ax -= s * rx
                ay -= s * ry
                az -= s * rz
        acceleration[0, i] += ax
        acceleration[1, i] += ay
        acceleration[2, i] += az


class SurfaceTension:
    """The surface tension a solver adds (`add`), built by `of` from its parameters (None when the
    scene has none). It allocates its arrays (akinci2013's normals) on first use."""

    def __init__(self, settings, kernel, fluid_constants):
        self.settings = settings
        self.kernel = kernel
        self.fluid_constants = fluid_constants
        mass, rest_density, h = fluid_constants
        if settings.model == "muller2003":
            self.constants = ColourFieldSettings(settings.coefficient, settings.threshold / h)
        else:
            gamma = akinci_gamma(settings.coefficient, rest_density, h)
            curvature = CURVATURE_SHARE * gamma * mass / (2.0 * math.pi * h ** 3)
            self.constants = AkinciSettings(gamma * mass, curvature,
                                            settings.adhesion * gamma * rest_density)
        self._normal = None

    @classmethod
    def of(cls, parameters):
        """The surface tension of a solver's `SolverParameters`, or None when it has none."""
        settings = parameters.surface_tension
        if settings is None:
            return None
        from .passes import fluid_constants

        return cls(settings, parameters.kernel, fluid_constants(parameters))

    @property
    def capillary_speed_squared(self):
        """sigma / rho_0 (m^3/s^2), for the capillary time-step limit (`timestep`)."""
        return self.settings.coefficient / self.fluid_constants.rest_density

    def add(self, position, density, lists, walls, acceleration):
        """acceleration (3, N) += the model's surface tension at `position` with `density`, over the
        full fluid rows `lists` and the `walls` (`passes.FluidLists`, `passes.Walls`)."""
        if self.settings.model == "muller2003":
            muller2003_colour_field(position, density, lists, self.fluid_constants, self.constants,
                                    acceleration)
            return
        if self._normal is None or self._normal.shape != position.shape:
            self._normal = np.zeros_like(position)
        akinci2013_normals(self.kernel, position, density, lists, self.fluid_constants, self._normal)
        akinci2013_forces(position, density, self._normal, lists, walls, self.fluid_constants,
                          self.constants, acceleration)

