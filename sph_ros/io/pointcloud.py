"""Particle arrays <-> `sensor_msgs/msg/PointCloud2` in the layout of `sph_ros.io.messages`.

Packing is whole-array numpy: the eight float columns and the id column are written into one
structured array (one strided copy per column, optionally rotated into another frame first) and its
bytes become `data` in one copy (`array.frombytes` of the array's buffer: the same bytes as
`.tobytes()`, one copy fewer). No per-point Python; `bench message` times a build.
"""
import array

import numpy as np

from sensor_msgs.msg import PointCloud2

from .messages import (CLOUD_FIELDS, LEGACY_PARTICLE_DTYPE, LEGACY_POINT_STEP, MAX_PARTICLE_ID,
                       PARTICLE_DTYPE, PARTICLE_FIELDS, PARTICLE_ID_FIELD, POINT_STEP,
                       legacy_point_fields, particle_point_fields)

_FLOATS = len(PARTICLE_FIELDS)
_WORDS = len(CLOUD_FIELDS)


def _check_ids(particle_id, count):
    ids = np.asarray(particle_id)
    if ids.shape != (count,):
        raise ValueError(f"particle_id must be ({count},), got {ids.shape}")
    if ids.dtype.kind not in "iu":
        raise ValueError(f"particle_id must be integers, got {ids.dtype}")
    if count and (ids.min() < 0 or ids.max() > MAX_PARTICLE_ID):
        raise ValueError(f"particle_id must lie in 0..{MAX_PARTICLE_ID}, got "
                         f"{ids.min()}..{ids.max()}")
    return ids


def particle_records(position, velocity, density, pressure, rotation=None, particle_id=None):
    """The structured (N,) array of PARTICLE_DTYPE; with `rotation` (3x3), positions and velocities
    are rotated by it (p' = R p), e.g. from the container into the world frame. `particle_id` (N,)
    integers: each particle's index in the scene's initial particles; None gives 0..N-1 (right
    while no particle has left the run)."""
    position = np.asarray(position)
    velocity = np.asarray(velocity)
    count = len(position)
    if position.shape != (count, 3) or np.shape(velocity) != (count, 3):
        raise ValueError(f"position and velocity must be (N, 3), got {position.shape} and "
                         f"{np.shape(velocity)}")
    if np.shape(density) != (count,) or np.shape(pressure) != (count,):
        raise ValueError(f"density and pressure must be ({count},), got {np.shape(density)} and "
                         f"{np.shape(pressure)}")
    ids = None if particle_id is None else _check_ids(particle_id, count)
    records = np.empty(count, dtype=PARTICLE_DTYPE)
    columns = records.view("<f4").reshape(count, _WORDS)
    if rotation is None:
        columns[:, 0:3] = position
        columns[:, 3:6] = velocity
    else:
        rotation = np.asarray(rotation, dtype=np.float64)
        if rotation.shape != (3, 3):
            raise ValueError(f"rotation must be 3x3, got {rotation.shape}")
        # Column by column: numpy's matmul of an (N,3) by a 3x3 goes through a slow generic path.
        for row in range(3):
            columns[:, row] = (rotation[row, 0] * position[:, 0] + rotation[row, 1] * position[:, 1]
                               + rotation[row, 2] * position[:, 2])
            columns[:, 3 + row] = (rotation[row, 0] * velocity[:, 0]
                                   + rotation[row, 1] * velocity[:, 1]
                                   + rotation[row, 2] * velocity[:, 2])
    columns[:, 6] = density
    columns[:, 7] = pressure
    id_column = records.view("<u4").reshape(count, _WORDS)[:, _FLOATS]
    if ids is None:
        id_column[:] = np.arange(count, dtype=np.uint32)
    else:
        id_column[:] = ids
    return records


def particle_values(records):
    """The (N, 8) float32 values (x y z vx vy vz density pressure) of particle records of either
    layout: a view, not a copy."""
    if records.dtype not in (PARTICLE_DTYPE, LEGACY_PARTICLE_DTYPE) or records.ndim != 1:
        raise ValueError(f"records must be a 1-D array of PARTICLE_DTYPE, got {records.dtype} "
                         f"{records.shape}")
    words = records.dtype.itemsize // 4
    return records.view("<f4").reshape(len(records), words)[:, :_FLOATS]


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
    # every word at once rather than the strided float columns: an id word is finite as float32
    # (MAX_PARTICLE_ID)
    cloud.is_dense = bool(np.isfinite(records.view("<f4")).all())
    data = array.array("B")  # the message's own uint8[] type: assigning it skips per-byte checks
    data.frombytes(np.ascontiguousarray(records).view(np.uint8))  # one copy, like .tobytes()
    cloud.data = data
    return cloud


def pack_particles(position, velocity, density, pressure, header, rotation=None,
                   particle_id=None):
    """One PointCloud2 of the particles (see `particle_records`)."""
    return records_to_cloud(particle_records(position, velocity, density, pressure, rotation,
                                             particle_id), header)


def _fields(fields):
    return [(f.name, f.offset, f.datatype, f.count) for f in fields]


def has_particle_ids(cloud):
    """Whether a cloud carries the `id` field (clouds recorded before it do not)."""
    return any(f.name == PARTICLE_ID_FIELD for f in cloud.fields)


def unpack_particles(cloud):
    """The (N,) PARTICLE_DTYPE array of a particles cloud, after checking that the message declares
    exactly this layout, or the layout before the id field, and that its sizes agree; raises
    ValueError naming the first mismatch. A cloud of the layout before the id field gets ids
    0..N-1, its row indices (see `has_particle_ids`): they name the same particle across clouds
    only while no particle has left the run."""
    fields = _fields(cloud.fields)
    expected = _fields(particle_point_fields())
    legacy = fields == _fields(legacy_point_fields())
    if fields != expected and not legacy:
        raise ValueError(f"PointCloud2 fields {fields} are not the particle layout {expected}")
    step = LEGACY_POINT_STEP if legacy else POINT_STEP
    if cloud.is_bigendian:
        raise ValueError("PointCloud2 is big-endian; the particle layout is little-endian")
    if cloud.point_step != step:
        raise ValueError(f"point_step {cloud.point_step} != {step}")
    if cloud.height != 1:
        raise ValueError(f"height {cloud.height} != 1")
    if cloud.row_step != step * cloud.width:
        raise ValueError(f"row_step {cloud.row_step} != point_step x width = {step * cloud.width}")
    if len(cloud.data) != cloud.row_step * cloud.height:
        raise ValueError(f"data has {len(cloud.data)} bytes, row_step x height = "
                         f"{cloud.row_step * cloud.height}")
    if not legacy:
        return np.frombuffer(cloud.data, dtype=PARTICLE_DTYPE).copy()
    old = np.frombuffer(cloud.data, dtype=LEGACY_PARTICLE_DTYPE)
    records = np.empty(len(old), dtype=PARTICLE_DTYPE)
    particle_values(records)[:] = particle_values(old)
    records[PARTICLE_ID_FIELD] = np.arange(len(old), dtype=np.uint32)
    return records
