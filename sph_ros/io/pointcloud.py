"""Particle arrays <-> `sensor_msgs/msg/PointCloud2` in the layout of `sph_ros.io.messages`.

Packing is whole-array numpy: the eight columns are written into one structured array (one strided
copy per column, optionally rotated into another frame first) and its bytes become `data` in one copy
(`array.frombytes` of the array's buffer: the same bytes as `.tobytes()`, one copy fewer).
No per-point Python; `bench message` times a build.
"""
import array

import numpy as np

from sensor_msgs.msg import PointCloud2

from .messages import PARTICLE_DTYPE, PARTICLE_FIELDS, POINT_STEP, particle_point_fields


def particle_records(position, velocity, density, pressure, rotation=None):
    """The structured (N,) array of PARTICLE_DTYPE; with `rotation` (3x3), positions and velocities
    are rotated by it (p' = R p), e.g. from the container into the world frame."""
    position = np.asarray(position)
    velocity = np.asarray(velocity)
    count = len(position)
    if position.shape != (count, 3) or np.shape(velocity) != (count, 3):
        raise ValueError(f"position and velocity must be (N, 3), got {position.shape} and "
                         f"{np.shape(velocity)}")
    if np.shape(density) != (count,) or np.shape(pressure) != (count,):
        raise ValueError(f"density and pressure must be ({count},), got {np.shape(density)} and "
                         f"{np.shape(pressure)}")
    records = np.empty(count, dtype=PARTICLE_DTYPE)
    columns = records.view("<f4").reshape(count, len(PARTICLE_FIELDS))
    if rotation is None:
        columns[:, 0:3] = position
        columns[:, 3:6] = velocity
    else:
        rotation = np.asarray(rotation, dtype=np.float64)
        if rotation.shape != (3, 3):
            raise ValueError(f"rotation must be 3x3, got {rotation.shape}")
        # Column by column (numpy's matmul of an (N,3) by a 3x3 is several times slower here).
        for row in range(3):
            columns[:, row] = (rotation[row, 0] * position[:, 0] + rotation[row, 1] * position[:, 1]
                               + rotation[row, 2] * position[:, 2])
            columns[:, 3 + row] = (rotation[row, 0] * velocity[:, 0]
                                   + rotation[row, 1] * velocity[:, 1]
                                   + rotation[row, 2] * velocity[:, 2])
    columns[:, 6] = density
    columns[:, 7] = pressure
    return records


def records_to_cloud(records, header):
    """A PointCloud2 holding `records` (PARTICLE_DTYPE, (N,)) under `header`."""
    if records.dtype != PARTICLE_DTYPE or records.ndim != 1:
        raise ValueError(f"records must be a 1-D array of PARTICLE_DTYPE, got {records.dtype} "
                         f"{records.shape}")
    count = len(records)
    cloud = PointCloud2()
    cloud.header = header
    cloud.height = 1
    cloud.width = count
    cloud.fields = particle_point_fields()
    cloud.is_bigendian = False
    cloud.point_step = POINT_STEP
    cloud.row_step = POINT_STEP * count
    cloud.is_dense = bool(np.isfinite(records.view("<f4")).all())
    data = array.array("B")  # the message's own uint8[] type: assigning it skips per-byte checks
    data.frombytes(np.ascontiguousarray(records).view(np.uint8))  # one copy, like .tobytes()
    cloud.data = data
    return cloud


def pack_particles(position, velocity, density, pressure, header, rotation=None):
    """One PointCloud2 of the particles (see `particle_records`)."""
    return records_to_cloud(particle_records(position, velocity, density, pressure, rotation), header)


def unpack_particles(cloud):
    """The (N,) PARTICLE_DTYPE array of a particles cloud, after checking that the message declares
    exactly this layout and that its sizes agree; raises ValueError naming the first mismatch."""
    fields = [(f.name, f.offset, f.datatype, f.count) for f in cloud.fields]
    expected = [(f.name, f.offset, f.datatype, f.count) for f in particle_point_fields()]
    if fields != expected:
        raise ValueError(f"PointCloud2 fields {fields} are not the particle layout {expected}")
    if cloud.is_bigendian:
        raise ValueError("PointCloud2 is big-endian; the particle layout is little-endian")
    if cloud.point_step != POINT_STEP:
        raise ValueError(f"point_step {cloud.point_step} != {POINT_STEP}")
    if cloud.height != 1:
        raise ValueError(f"height {cloud.height} != 1")
    if cloud.row_step != POINT_STEP * cloud.width:
        raise ValueError(f"row_step {cloud.row_step} != point_step x width = {POINT_STEP * cloud.width}")
    if len(cloud.data) != cloud.row_step * cloud.height:
        raise ValueError(f"data has {len(cloud.data)} bytes, row_step x height = "
                         f"{cloud.row_step * cloud.height}")
    return np.frombuffer(cloud.data, dtype=PARTICLE_DTYPE).copy()
