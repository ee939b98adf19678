"""The SPH core: kernels, neighbour grid, physical terms, solvers, diagnostics (numpy and numba only).

numba's OpenMP threading layer busy-waits between parallel regions by default; on a machine shared
with other work that made a step up to 30x slower (57 ms instead of 2 ms for 1024 particles, measured
on 2 loaded cores). Passive waiting costs nothing measurable when the cores are free, so it is the
default here unless the environment says otherwise (it must be set before the first parallel call).
"""
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
