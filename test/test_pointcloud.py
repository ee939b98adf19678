"""PointCloud2 packing of particles: the declared layout (with the id field), exact values and ids,
rotation, is_dense, checks, and clouds of the layout before the id field."""
import numpy as np
import pytest

from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from sph_ros.io.messages import CLOUD_FIELDS, LEGACY_PARTICLE_DTYPE, MAX_PARTICLE_ID, \
    PARTICLE_FIELDS, POINT_STEP, legacy_point_fields, ns_to_time_msg, seconds_to_ns, \
    time_msg_to_ns
from sph_ros.io.pointcloud import has_particle_ids, pack_particles, particle_values, \
    unpack_particles
from sph_ros.nodes.inputs import quaternion_from_rpy, quaternion_to_matrix


def particles(count, seed=1):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(count, 3)), rng.normal(size=(count, 3)),
            1000.0 + rng.random(count), rng.normal(size=count) * 100.0)


def test_layout_is_the_declared_one():
    """A packed cloud declares exactly the layout of sph_ros.io.messages."""
    position, velocity, density, pressure = particles(57)
    cloud = pack_particles(position, velocity, density, pressure,
                           Header(frame_id="container", stamp=ns_to_time_msg(1_500_000_001)))
    assert [f.name for f in cloud.fields] == list(PARTICLE_FIELDS) + ["id"] == list(CLOUD_FIELDS)
    assert [f.offset for f in cloud.fields] == [0, 4, 8, 12, 16, 20, 24, 28, 32]
    assert all(f.datatype == PointField.FLOAT32 and f.count == 1 for f in cloud.fields[:8])
    assert cloud.fields[8].datatype == PointField.UINT32 and cloud.fields[8].count == 1
    assert (cloud.height, cloud.width, cloud.point_step, cloud.row_step) == (1, 57, 36, 36 * 57)
    assert POINT_STEP == 36 and not cloud.is_bigendian and cloud.is_dense
    assert len(cloud.data) == cloud.row_step
    assert cloud.header.frame_id == "container"
    assert time_msg_to_ns(cloud.header.stamp) == 1_500_000_001


def test_values_round_trip_through_serialisation():
    """Packed values survive serialisation and decode the same through unpack_particles and from
    the raw bytes."""
    from rclpy.serialization import deserialize_message, serialize_message

    position, velocity, density, pressure = particles(1000)
    ids = np.sort(np.random.default_rng(2).choice(5000, 1000, replace=False))
    cloud = pack_particles(position, velocity, density, pressure, Header(frame_id="c"),
                           particle_id=ids)
    decoded = unpack_particles(deserialize_message(serialize_message(cloud), PointCloud2))
    # Independent decoding from the raw bytes: 8 little-endian float32 then one uint32 per point.
    raw = np.frombuffer(bytes(cloud.data), dtype="<f4").reshape(1000, 9)
    expected = np.column_stack([position, velocity, density, pressure]).astype(np.float32)
    np.testing.assert_array_equal(raw[:, :8], expected)
    np.testing.assert_array_equal(np.frombuffer(bytes(cloud.data), "<u4").reshape(1000, 9)[:, 8],
                                  ids)
    for i, name in enumerate(PARTICLE_FIELDS):
        np.testing.assert_array_equal(decoded[name], expected[:, i])
    np.testing.assert_array_equal(decoded["id"], ids)
    np.testing.assert_array_equal(particle_values(decoded), expected)
    assert has_particle_ids(cloud)


def test_ids_default_to_row_indices_and_bad_ids_are_refused():
    """Without particle_id the ids are 0..N-1; ids of the wrong shape, type or range are refused
    with a ValueError naming particle_id."""
    position, velocity, density, pressure = particles(6)
    cloud = pack_particles(position, velocity, density, pressure, Header())
    np.testing.assert_array_equal(unpack_particles(cloud)["id"], np.arange(6))
    for bad, match in ((np.arange(5), r"\(6,\)"), (np.arange(6.0), "integers"),
                       (np.arange(6) - 1, r"0\.\."), (np.arange(6) + MAX_PARTICLE_ID, r"0\.\.")):
        with pytest.raises(ValueError, match="particle_id") as caught:
            pack_particles(position, velocity, density, pressure, Header(), particle_id=bad)
        assert caught.match(match)


def test_a_cloud_of_the_layout_before_the_id_field_unpacks():
    """A cloud with the eight float fields alone (point_step 32) unpacks to the same values, with
    its row indices as ids, and says it has no ids."""
    position, velocity, density, pressure = particles(7)
    values = np.column_stack([position, velocity, density, pressure]).astype(np.float32)
    cloud = PointCloud2(height=1, width=7, fields=legacy_point_fields(), is_bigendian=False,
                        point_step=32, row_step=32 * 7, is_dense=True)
    cloud.data = values.tobytes()
    assert LEGACY_PARTICLE_DTYPE.itemsize == 32 and not has_particle_ids(cloud)
    records = unpack_particles(cloud)
    np.testing.assert_array_equal(particle_values(records), values)
    np.testing.assert_array_equal(records["id"], np.arange(7))
    cloud.point_step = 36
    with pytest.raises(ValueError, match="point_step 36 != 32"):
        unpack_particles(cloud)


def test_rotation_turns_positions_and_velocities_only():
    """A rotation turns positions and velocities and leaves density and pressure as they are."""
    position, velocity, density, pressure = particles(200)
    rotation = quaternion_to_matrix(*quaternion_from_rpy(np.radians(20.0), np.radians(-5.0), 0.3))
    cloud = unpack_particles(pack_particles(position, velocity, density, pressure, Header(),
                                            rotation))
    xyz = np.column_stack([cloud["x"], cloud["y"], cloud["z"]])
    vxyz = np.column_stack([cloud["vx"], cloud["vy"], cloud["vz"]])
    np.testing.assert_allclose(xyz, position @ rotation.T, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(vxyz, velocity @ rotation.T, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(cloud["density"], density.astype(np.float32))


def test_is_dense_false_with_a_non_finite_value():
    """is_dense is false as soon as one value is not finite."""
    position, velocity, density, pressure = particles(10)
    pressure[3] = np.nan
    assert not pack_particles(position, velocity, density, pressure, Header()).is_dense
    position[0, 0] = np.inf
    pressure[3] = 0.0
    assert not pack_particles(position, velocity, density, pressure, Header()).is_dense


def test_empty_cloud():
    """Zero particles pack into an empty cloud that unpacks to an empty array."""
    cloud = pack_particles(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), Header())
    assert (cloud.width, cloud.row_step, len(cloud.data)) == (0, 0, 0)
    assert len(unpack_particles(cloud)) == 0


def test_bad_shapes_are_refused():
    """Arrays of the wrong shape are refused with a ValueError naming them."""
    position, velocity, density, pressure = particles(10)
    with pytest.raises(ValueError, match="position and velocity"):
        pack_particles(position[:, :2], velocity, density, pressure, Header())
    with pytest.raises(ValueError, match="density and pressure"):
        pack_particles(position, velocity, density[:5], pressure, Header())


def test_unpack_refuses_other_layouts():
    """unpack_particles refuses a cloud whose fields or sizes differ from the particle layout."""
    position, velocity, density, pressure = particles(4)
    cloud = pack_particles(position, velocity, density, pressure, Header())
    cloud.fields[6].offset = 28
    with pytest.raises(ValueError, match="fields"):
        unpack_particles(cloud)
    cloud = pack_particles(position, velocity, density, pressure, Header())
    cloud.fields[8].datatype = PointField.FLOAT32
    with pytest.raises(ValueError, match="fields"):
        unpack_particles(cloud)
    cloud = pack_particles(position, velocity, density, pressure, Header())
    cloud.row_step = 100
    with pytest.raises(ValueError, match="row_step"):
        unpack_particles(cloud)
    cloud = pack_particles(position, velocity, density, pressure, Header())
    cloud.data = cloud.data[:-1]
    with pytest.raises(ValueError, match="data has"):
        unpack_particles(cloud)


def test_sim_time_ns_round_trip():
    """Simulated seconds round to nanoseconds and survive a Time message exactly; negative times
    are refused."""
    for seconds in (0.0, 1e-9, 0.123456789, 1.0, 3600.000000001, 12345.678901234):
        ns = seconds_to_ns(seconds)
        assert ns == round(seconds * 1e9)
        assert time_msg_to_ns(ns_to_time_msg(ns)) == ns
    with pytest.raises(ValueError):
        ns_to_time_msg(-1)
