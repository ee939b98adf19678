"""sph_ros: a live SPH fluid for ROS 2."""
import os

# Numba's OpenMP threads spin while waiting by default; on a shared 2-core machine that spinning
# steals the other thread's core: the tank stepped at 0.5-0.7 M particle-steps/s with spinning and
# 0.9-1.25 M with passive waiting (load average 4, `bench speed --quick`). Set before the OpenMP
# runtime starts; an explicit user setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
