"""sph_ros: a live SPH fluid for ROS 2."""
import os

# Numba's OpenMP (libgomp) threads spin GOMP_SPINCOUNT times waiting for the next parallel loop,
# then sleep. A step runs many short loops, so waking sleepers is costly, while on a loaded machine a
# long spin steals the other thread's core: 3000 spins trades the two (figures: docs/node_design.md,
# "GOMP_SPINCOUNT"). Set before the OpenMP runtime starts; a user's own setting (or OMP_WAIT_POLICY)
# wins.
# OPENMP_DEFAULTS: what this set, which other programs (the SPlisHSPlasH peer) must not inherit.
OPENMP_DEFAULTS = {}
if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    OPENMP_DEFAULTS["GOMP_SPINCOUNT"] = os.environ["GOMP_SPINCOUNT"] = "3000"
