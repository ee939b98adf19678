"""The SPH core: kernels, neighbour grid, physical terms, solvers, diagnostics (numpy and numba only)."""
