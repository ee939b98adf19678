"""`bench message`: the wall time to build one `particles` PointCloud2 from float64 arrays and the
particle ids (the node's path: records, is_dense check, bytes into the message), in the container
frame and rotated into the world frame."""
import time

import numpy as np

from ..io.pointcloud import pack_particles

# a roll of about 20 degrees: any rotation takes the rotated path of `particle_records`
WORLD_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.94, -0.34], [0.0, 0.34, 0.94]])


def build_time(count, repeats=20, rotation=None, seed=0):
    """Median wall seconds to build one particles PointCloud2 of `count` random points, with ids
    in id order and gaps in them, as after particles have left the run."""
    from std_msgs.msg import Header

    rng = np.random.default_rng(seed)
    position = rng.random((count, 3))
    velocity = rng.random((count, 3))
    density = rng.random(count) + 1000.0
    pressure = rng.random(count)
    particle_id = np.sort(rng.choice(count + count // 4, count, replace=False))
    header = Header(frame_id="container")
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        pack_particles(position, velocity, density, pressure, header, rotation, particle_id)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def measure_messages(counts):
    """[(count, seconds in the container frame, seconds rotated into the world frame)]."""
    return [(count, build_time(count), build_time(count, rotation=WORLD_ROTATION))
            for count in counts]
