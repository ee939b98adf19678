"""Per-step health figures of a particle state. Compiled without fastmath so NaN checks hold."""
import numba as nb
import numpy as np

from .boundary import count_outside


@nb.njit(cache=True, nogil=True)
def density_error(density, rest_density):
    """(average, maximum) of |rho - rho_0| / rho_0 over the particles."""
    total = 0.0
    worst = 0.0
    for i in range(density.shape[0]):
        e = abs(density[i] - rest_density) / rest_density
        total += e
        if e > worst:
            worst = e
    return total / max(density.shape[0], 1), worst


@nb.njit(cache=True, nogil=True)
def count_nonfinite(position, velocity, density):
    """Particles with any NaN or Inf in position, velocity or density."""
    bad = 0
    for i in range(position.shape[1]):
        ok = np.isfinite(density[i])
        for c in range(3):
            ok = ok and np.isfinite(position[c, i]) and np.isfinite(velocity[c, i])
        if not ok:
            bad += 1
    return bad


def state_diagnostics(state, particle_mass, rest_density, distance_field):
    """Dict of the state's density error (avg, max of |rho - rho_0| / rho_0), compression (avg, max
    of max(rho - rho_0, 0) / rho_0), kinetic energy (J), particles outside the
    container and particles with non-finite values. Density is the one of the last step."""
    average, maximum = density_error(state.density, rest_density)
    squeeze, squeeze_max = compression(state.density, rest_density)
    speed2 = np.einsum("ij,ij->j", state.velocity, state.velocity)
    return {
        "density_error_avg": float(average),
        "density_error_max": float(maximum),
        "compression_avg": float(squeeze),
        "compression_max": float(squeeze_max),
        "kinetic_energy": float(0.5 * particle_mass * speed2.sum()),
        "outside_count": int(count_outside(state.position, distance_field.phi, distance_field.inside,
                                           distance_field.origin, distance_field.cell_size)),
        "nonfinite_count": int(count_nonfinite(state.position, state.velocity, state.density)),
    }


@nb.njit(cache=True, nogil=True)
def compression(density, rest_density):
    """(average, maximum) of max(rho - rho_0, 0) / rho_0: the compression that incompressible
    solvers bound (SPlisHSPlasH's and the DFSPH papers' density error). Summation density is
    legitimately low at a free surface, where particles lack neighbours; this measure ignores that."""
    total = 0.0
    worst = 0.0
    for i in range(density.shape[0]):
        e = (density[i] - rest_density) / rest_density
        if e > 0.0:
            total += e
            if e > worst:
                worst = e
    return total / max(density.shape[0], 1), worst
