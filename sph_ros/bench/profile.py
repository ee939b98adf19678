"""Per-pass time of the solver step (`bench speed --profile`): every compiled kernel a step calls is
wrapped in a timer for the run (the solvers look them up as module globals at call time), and its
wall time is summed into the pass it belongs to. What no kernel accounts for is the Python between
them ("python"). The message a node would publish is built once per step too ("message build").
The wrappers add a little to every call, so the profiled step is a little slower than the plain one
that `bench speed` reports.
"""
import time
from contextlib import contextmanager

from ..core import boundary, grid, passes, state, timestep
from ..core.solvers import dfsph, muller2003, wcsph

# pass -> (module, kernel names)
PASSES = {
    "sort by cell": [(grid, ("compute_cells", "counting_sort")), (state, ("gather", "gather_columns"))],
    "neighbour search": [(grid, ("find_neighbours", "find_forward_neighbours",
                                 "find_forward_neighbours_branching", "transpose_forward",
                                 "forward_reach", "max_displacement_squared"))],
    "density": [(passes, ("density_summation", "tait_pressure", "dfsph_density_and_factor",
                          "continuity_density_rate")),
                (muller2003, ("density_and_pressure",))],
    "forces": [(passes, ("viscous_accelerations_from_gradients", "wcsph_accelerations",
                         "dfsph_wall_hydrostatic")),
               (muller2003, ("internal_accelerations",))],
    # dfsph_jacobi runs the solve's passes inside compiled code, where no wrapper sees them
    "pressure solve": [(passes, ("dfsph_jacobi", "stiffness_pressure"))],
    "integration": [(module, ("kick", "drift", "max_norm", "max_norm_shifted", "max_predicted_speed",
                              "mean", "symplectic_euler"))
                    for module in (timestep, muller2003, wcsph, dfsph)],
    "boundary": [(boundary, ("collide",)), (muller2003, ("collide",))],
}


@contextmanager
def timed_kernels(totals):
    """Within the block, calls of the kernels in PASSES add their wall seconds to totals[pass]."""
    saved = []

    def wrap(function, name):
        def timed(*arguments):
            started = time.perf_counter()
            try:
                return function(*arguments)
            finally:
                totals[name] = totals.get(name, 0.0) + time.perf_counter() - started
        return timed

    try:
        for name, places in PASSES.items():
            for module, kernels in places:
                for kernel in kernels:
                    function = getattr(module, kernel, None)
                    if function is None:
                        continue
                    saved.append((module, kernel, function))
                    setattr(module, kernel, wrap(function, name))
        yield totals
    finally:
        for module, kernel, function in reversed(saved):
            setattr(module, kernel, function)


def profile_steps(sim, steps):
    """Time `steps` steps of `sim` per pass; returns {pass: ms per step} with "step" the total."""
    from ..io.pointcloud import particle_records

    totals = {}
    started = time.perf_counter()
    with timed_kernels(totals):
        for _ in range(steps):
            sim.step()
            built = time.perf_counter()
            s = sim.raw_state
            particle_records(s.position.T, s.velocity.T, s.density, s.pressure)
            totals["message build"] = totals.get("message build", 0.0) + time.perf_counter() - built
    elapsed = time.perf_counter() - started
    step = elapsed - totals.get("message build", 0.0)
    result = {name: 1e3 * seconds / steps for name, seconds in totals.items()}
    result["python"] = 1e3 * (step - sum(v for k, v in totals.items() if k != "message build")) / steps
    result["step"] = 1e3 * step / steps
    return result
