"""The solvers: `muller2003` (the seed's model), `wcsph`, `dfsph` and `pbf`. Each steps a
`core.state.ParticleState` with `step(state, body_acceleration)` and takes its settings as a frozen
dataclass that extends `SolverParameters`, the fields every solver shares, one name per quantity.
"""
from dataclasses import dataclass

from ..timestep import TimeStepControl


@dataclass(frozen=True, kw_only=True)
class SolverParameters:
    """What every solver needs, SI units."""

    rest_density: float  # rho_0, kg/m^3
    particle_mass: float  # m, kg
    support: float  # kernel support h, m (scene key effective_radius)
    kernel: int  # kernels.MULLER2003 / CUBIC_SPLINE / WENDLAND_C2 (muller2003 uses its own three)
    time_step: TimeStepControl  # the fixed or the adaptive step
    kinematic_viscosity: float = 0.0  # nu of the laminar viscosity in effect (0: off), m^2/s
    pressure_enabled: bool = True
    neighbour_skin: float = 0.0  # Verlet skin of the neighbour lists, fraction of h
    # scene key surface_tension (core/surface_tension.SurfaceTensionParameters; None: off)
    surface_tension: object = None


@dataclass(frozen=True, kw_only=True)
class AccurateSolverParameters(SolverParameters):
    """What the solvers with wall particles and kernels of their choice (wcsph, dfsph) add."""

    speed_of_sound: float  # c0, m/s: wcsph's equation of state, both solvers' artificial viscosity
    artificial_viscosity: float = 0.0  # Monaghan's alpha (0: off)
    # G0 of the kernel on the rest lattice (kernels.lattice_gradient_norm): the SPH gradient of a
    # linear field on that lattice is G0 times the true one
    gradient_norm: float = 1.0
