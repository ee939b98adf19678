"""sph_ros: a live SPH fluid for ROS 2."""
import os

# Numba's OpenMP (libgomp) threads wait for the next parallel loop by spinning GOMP_SPINCOUNT times,
# then sleep. A step runs 10-100 short parallel loops, and waking a sleeping thread costs about 90 us
# here (a loop over one element took 94 us with OMP_WAIT_POLICY=PASSIVE, 2.5 us spinning); but on a
# loaded machine a long spin steals the other thread's core. Measured (bench speed, 2 cores,
# M particle-steps/s, tank / splash): idle, passive 0.23-0.32 / 0.55-0.67, 3000 spins 0.35-0.39 /
# 0.69-0.91, libgomp's default 300000 0.42 / 1.07; beside two busy processes, passive 0.20-0.25 /
# 0.44-0.58, 3000 spins 0.18 / 0.47, 300000 0.10 / 0.29. Set before the OpenMP runtime starts; a
# user's own setting (or OMP_WAIT_POLICY) wins.
# OPENMP_DEFAULTS: what this set, which other programs (the SPlisHSPlasH peer) must not inherit.
OPENMP_DEFAULTS = {}
if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    OPENMP_DEFAULTS["GOMP_SPINCOUNT"] = os.environ["GOMP_SPINCOUNT"] = "3000"
