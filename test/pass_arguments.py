"""Arguments that the solver tests hand to the passes of `sph_ros.core.passes` directly."""
import numpy as np

from sph_ros.core import passes, terms

# A pass's wall bundle for a fluid with no walls.
NO_WALLS = passes.Walls(np.zeros((3, 0)), np.zeros(0), np.zeros((0, 1), dtype=np.int32),
                        np.zeros(0, dtype=np.int32), False)


def fluid_lists(found):
    """The passes' fluid-list bundle of a `grid.NeighbourList`."""
    return passes.FluidLists(found.index, found.count)


def viscous_pair_by_terms(dv, r, rho_i, rho_j, mass, nu, alpha, c0, hs):
    """s_ij of the viscous accelerations a_i += s_ij grad W_ij, term by term as the papers write
    them (core/terms.py): m (1/rho_i + 1/rho_j) / 2 x the laminar term - m Pi_ij."""
    r2 = float(r @ r)
    s = 0.0
    if nu > 0.0:
        s += mass * 0.5 * (1.0 / rho_i + 1.0 / rho_j) * terms.laminar_viscosity(dv, r, r2, nu, hs)
    if alpha > 0.0:
        s -= mass * terms.monaghan_artificial_viscosity(dv, r, r2, 0.5 * (rho_i + rho_j), alpha,
                                                        c0, hs)
    return s
