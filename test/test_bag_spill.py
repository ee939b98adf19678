"""Bags of a run whose particles leave it: a real recording (the project's recorder, clouds of a
small stepped tank turned upside down so that its liquid spills over the rim, with the particle ids
of the simulation) loads with load_particles with a row per particle id, NaN where a particle has
left, and the same frames read independently (the mcap library and rclpy's deserialiser, decoded
from the fields the clouds declare) agree; a re-simulation compares by id and is exact; bags of the
layout before the id field still load by row position; a cloud that repeats an id is skipped and
named. No ROS graph is started here (serialisation only)."""
import io
import itertools

import numpy as np
import pytest

from geometry_msgs.msg import Vector3, Vector3Stamped
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField, TimeReference
from std_msgs.msg import Header

from sph_ros.io.bag import BagDamageWarning, BagError, BagWriter, load_particles
from sph_ros.io.messages import PARTICLE_FIELDS, legacy_point_fields, ns_to_time_msg, \
    seconds_to_ns, time_msg_to_ns
from sph_ros.io.pointcloud import pack_particles
from sph_ros.io.recorder import Recorder, describe_run

T0 = 1_790_000_000_000_000_000
PARTICLES = "/particles"
APPLIED_GRAVITY = "/sim_node/applied/gravity"
APPLIED_RESET = "/sim_node/applied/reset"
FLIPPED = (0.0, 0.0, 9.81)
MAX_STEPS = 300
SPILLED = 500              # record until this many particles have left
FRAME_EVERY = 2
NUMPY_TYPES = {PointField.FLOAT32: "<f4", PointField.UINT32: "<u4"}


@pytest.fixture(scope="module")
def spill(tmp_path_factory):
    """A recording as sim_node makes one of the default tank at 2 cm flipped upside down at its
    start: the scene attached, the applied gravity, then every other step's cloud with its
    sim_time and /clock, packed with the particle ids of the state. Returns the bag and, per
    frame, the simulated time, the ids and the float32 values packed."""
    from sph_ros.nodes.runner import warm_up
    from sph_ros.simulation import Simulation

    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02})
    warm_up(sim)
    recorder = Recorder(tmp_path_factory.mktemp("spill") / "spill", flush_s=3600.0,
                        chunk_s=3600.0, record_rate=0.0,
                        clock=itertools.count(T0, 1_000_000).__next__)
    bag = recorder.start()
    qos = [QoSProfile(depth=10)]
    for name, type_name in ((PARTICLES, "sensor_msgs/msg/PointCloud2"),
                            ("/particles/sim_time", "sensor_msgs/msg/TimeReference"),
                            ("/clock", "rosgraph_msgs/msg/Clock"),
                            (APPLIED_GRAVITY, "geometry_msgs/msg/Vector3Stamped")):
        recorder.topic(name, type_name, qos)
    describe_run(recorder, sim.scene, {"frame_id": "container"}, "/sim_node",
                 (APPLIED_GRAVITY, APPLIED_RESET))
    sim.gravity = FLIPPED
    recorder.message(APPLIED_GRAVITY, Vector3Stamped(
        header=Header(stamp=ns_to_time_msg(seconds_to_ns(sim.time)), frame_id="container"),
        vector=Vector3(x=FLIPPED[0], y=FLIPPED[1], z=FLIPPED[2])))
    frames = []
    for step in range(1, MAX_STEPS + 1):
        if sim.spilled_count >= SPILLED and step % FRAME_EVERY == 1:
            break
        sim.step()
        if step % FRAME_EVERY:
            continue
        sim_ns = seconds_to_ns(sim.time)
        header = Header(stamp=ns_to_time_msg(sim_ns), frame_id="container")
        state = sim.state
        ids = state.particle_id
        np.testing.assert_array_equal(ids, np.sort(sim.raw_state.particle_id))
        recorder.message("/clock", Clock(clock=ns_to_time_msg(sim_ns)))
        recorder.frame(sim_ns, [
            ("/particles/sim_time", TimeReference(header=header, time_ref=ns_to_time_msg(sim_ns))),
            (PARTICLES, pack_particles(state.position, state.velocity, state.density,
                                       state.pressure, header, particle_id=ids))])
        values = np.column_stack([state.position, state.velocity, state.density,
                                  state.pressure]).astype(np.float32)
        frames.append((sim_ns, ids, values))
    assert recorder.stop()
    assert sim.spilled_count >= SPILLED and sim.leaked_count == 0
    return {"bag": bag, "frames": frames, "initial": sim.scene.particle_count}


def independent_clouds(bag):
    """[(simulated time ns, ids, (N, 8) float32 values)] of the bag's clouds, read with the mcap
    library and rclpy's deserialiser and decoded from the fields each cloud declares."""
    from mcap.reader import make_reader

    [path] = sorted(bag.glob("*.mcap"))
    refs, clouds = {}, []
    with open(path, "rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages(log_time_order=True):
            if channel.topic == "/particles/sim_time":
                ref = deserialize_message(message.data, TimeReference)
                refs[time_msg_to_ns(ref.header.stamp)] = time_msg_to_ns(ref.time_ref)
            elif channel.topic == PARTICLES:
                cloud = deserialize_message(message.data, PointCloud2)
                raw = bytes(cloud.data)
                columns = {}
                for field in cloud.fields:
                    dtype = np.dtype({"names": [field.name],
                                      "formats": [NUMPY_TYPES[field.datatype]],
                                      "offsets": [field.offset], "itemsize": cloud.point_step})
                    columns[field.name] = np.frombuffer(raw, dtype=dtype)[field.name]
                assert len(raw) == cloud.point_step * cloud.width
                values = np.column_stack([columns[name] for name in PARTICLE_FIELDS])
                clouds.append((refs[time_msg_to_ns(cloud.header.stamp)], columns["id"], values))
    return clouds


def test_a_spill_loads_with_a_row_per_particle_id(spill):
    """load_particles gives every frame of the spill: counts falling, a row per id in id order,
    each frame's particles in their id's row and NaN in the rows of those gone."""
    frames = load_particles(spill["bag"])
    recorded = spill["frames"]
    assert frames.complete and frames.ids_recorded and len(frames) == len(recorded)
    counts = [len(ids) for _, ids, _ in recorded]
    assert list(frames.count) == counts
    assert all(a >= b for a, b in zip(counts, counts[1:])) and counts[-1] < counts[0] - 100
    assert counts[0] == spill["initial"]
    np.testing.assert_array_equal(frames.particle_id, np.arange(spill["initial"]))
    assert frames.data.shape == (len(recorded), spill["initial"], 8)
    for index, (sim_ns, ids, values) in enumerate(recorded):
        assert frames.sim_time_ns[index] == sim_ns
        np.testing.assert_array_equal(frames.present[index], np.isin(frames.particle_id, ids))
        np.testing.assert_array_equal(frames.data[index][frames.present[index]], values)
        assert np.isnan(frames.data[index][~frames.present[index]]).all()
        got_ids, got_values = frames.frame(index)
        np.testing.assert_array_equal(got_ids, ids)
        np.testing.assert_array_equal(got_values, values)
    # one particle that spilled: its row follows it until it leaves, then NaN
    gone = np.setdiff1d(recorded[0][1], recorded[-1][1])[0]
    track = frames.particle(gone)
    last = max(k for k, (_, ids, _) in enumerate(recorded) if gone in ids)
    for index in range(last + 1):
        row = int(np.searchsorted(recorded[index][1], gone))
        np.testing.assert_array_equal(track[index], recorded[index][2][row])
    assert np.isnan(track[last + 1:]).all() and last + 1 < len(recorded)
    with pytest.raises(KeyError, match=str(spill["initial"] + 5)):
        frames.rows([0, spill["initial"] + 5])


def test_the_spill_read_independently_agrees(spill):
    """The mcap library and rclpy's deserialiser read the same clouds: counts falling, ids unique
    and in id order, the present mask of load_particles their ids, and every id's row there the
    cloud's row for that id."""
    clouds = independent_clouds(spill["bag"])
    frames = load_particles(spill["bag"])
    assert [sim_ns for sim_ns, _, _ in clouds] == list(frames.sim_time_ns)
    counts = [len(ids) for _, ids, _ in clouds]
    assert all(a >= b for a, b in zip(counts, counts[1:])) and counts[-1] < counts[0] - 100
    for index, (_, ids, values) in enumerate(clouds):
        assert np.all(np.diff(ids.astype(np.int64)) > 0)
        np.testing.assert_array_equal(frames.particle_id[frames.present[index]], ids)
        rows = frames.rows(ids)
        np.testing.assert_array_equal(frames.data[index, rows], values)
        for row in (0, len(ids) // 2, len(ids) - 1):
            np.testing.assert_array_equal(frames.particle(ids[row])[index], values[row])


def test_the_spill_resimulates_exactly_by_id(spill, tmp_path):
    """replay --resimulate on the spill compares every frame by particle id, finds no difference
    and no id in one run only, and its output bag loads as the recording does."""
    from sph_ros.nodes.replay import parse_arguments
    from sph_ros.nodes.resimulate import resimulate

    output = tmp_path / "again"
    out, err = io.StringIO(), io.StringIO()
    code = resimulate(parse_arguments([str(spill["bag"]), "--resimulate", "--tolerance", "0",
                                       "--output", str(output)]), out, err)
    assert code == 0, out.getvalue() + err.getvalue()
    lines = [line for line in out.getvalue().splitlines() if line.startswith("frame")]
    assert len(lines) == len(spill["frames"])
    assert all("max 0.000e+00 m" in line and "recorded only" not in line for line in lines)
    assert "(identical)" in out.getvalue()
    recorded, again = load_particles(spill["bag"]), load_particles(output)
    np.testing.assert_array_equal(again.particle_id, recorded.particle_id)
    np.testing.assert_array_equal(again.present, recorded.present)
    np.testing.assert_array_equal(again.data, recorded.data)


def thinned_copy(bag, path):
    """A copy of the recording `bag` (attachments, metadata, every topic) whose clouds keep only
    the particles of even id."""
    from sph_ros.io.bag import BagReader
    from sph_ros.io.pointcloud import particle_values, unpack_particles

    writer = BagWriter(path)
    with BagReader(bag) as reader:
        for name, info in reader.topics().items():
            writer.add_topic(name, info.type, info.qos_profiles)
        for attachment in reader.attachments():
            writer.attach(attachment.name, attachment.media_type, attachment.data,
                          attachment.log_time)
        for name, mapping in reader.metadata_records().items():
            if name != "rosbag2":
                writer.add_metadata(name, mapping)
        for message in reader.messages():
            data = message.data
            if message.topic == PARTICLES:
                cloud = deserialize_message(data, PointCloud2)
                records = unpack_particles(cloud)
                keep = records["id"] % 2 == 0
                values = particle_values(records)[keep]
                data = serialize_message(pack_particles(
                    values[:, 0:3], values[:, 3:6], values[:, 6], values[:, 7], cloud.header,
                    particle_id=records["id"][keep]))
            writer.write(message.topic, data, message.log_time, message.publish_time)
    writer.close()
    return writer.path


def test_a_recording_with_other_ids_is_compared_over_the_ids_in_both(spill, tmp_path):
    """Clouds that hold only some of the re-simulated particles are compared over the ids in both
    (exactly equal here), and each frame says how many ids the re-simulation has alone."""
    from sph_ros.io.bag import BagReader
    from sph_ros.nodes.resimulate import Resimulation, _format

    with BagReader(thinned_copy(spill["bag"], tmp_path / "thinned")) as reader:
        results = list(Resimulation(reader, folder=str(tmp_path / "files")).run())
    assert len(results) == len(spill["frames"])
    for result, (_, ids, _) in zip(results, spill["frames"]):
        odd = int(np.count_nonzero(ids % 2))
        assert result["max"] == 0.0 and result["recorded_only"] == 0
        assert result["simulated_only"] == odd and result["count"] == len(ids)
        assert result["recorded_count"] == len(ids) - odd
        assert f"0 recorded only, {odd} re-simulated only" in _format(result)


def write_clouds(path, clouds, legacy=False):
    """A bag of clouds [(ids, (N, 8) values)] stamped 1, 2, ... ns; with `legacy`, in the layout
    before the id field (eight float32 fields, point_step 32, no ids)."""
    writer = BagWriter(path)
    writer.add_topic(PARTICLES, "sensor_msgs/msg/PointCloud2")
    for k, (ids, values) in enumerate(clouds):
        header = Header(stamp=ns_to_time_msg(k + 1), frame_id="container")
        if legacy:
            cloud = PointCloud2(header=header, height=1, width=len(values),
                                fields=legacy_point_fields(), is_bigendian=False, point_step=32,
                                row_step=32 * len(values), is_dense=True)
            cloud.data = np.ascontiguousarray(values, dtype="<f4").tobytes()
        else:
            cloud = pack_particles(values[:, 0:3], values[:, 3:6], values[:, 6], values[:, 7],
                                   header, particle_id=ids)
        writer.write(PARTICLES, serialize_message(cloud), k + 1)
    writer.close()
    return path


def test_a_bag_of_the_layout_before_ids_loads_by_row_padded_with_nan(spill, tmp_path):
    """Clouds without the id field load by row position as before; a frame with fewer points has
    NaN rows at the end, and the result says that no ids were recorded."""
    clouds = [(None, values) for _, _, values in spill["frames"][::6]]
    frames = load_particles(write_clouds(tmp_path / "old", clouds, legacy=True))
    counts = [len(values) for _, values in clouds]
    assert not frames.ids_recorded and frames.complete and counts[-1] < counts[0]
    assert list(frames.count) == counts and frames.data.shape == (len(clouds), counts[0], 8)
    np.testing.assert_array_equal(frames.particle_id, np.arange(counts[0]))
    for index, (_, values) in enumerate(clouds):
        np.testing.assert_array_equal(frames.data[index, :len(values)], values)
        assert np.isnan(frames.data[index, len(values):]).all()
        assert frames.present[index, :len(values)].all()
        assert not frames.present[index, len(values):].any()
    # a constant count loads exactly as it did before the id field
    same = [(None, clouds[0][1])] * 3
    frames = load_particles(write_clouds(tmp_path / "old_same", same, legacy=True))
    assert frames.data.shape == (3, counts[0], 8) and not np.isnan(frames.data).any()


def test_clouds_in_any_id_order_and_repeated_ids(tmp_path):
    """Clouds list their particles in any order: each goes to its id's row. A cloud that names an
    id twice is skipped and named; a bag mixing clouds with and without ids is refused."""
    rng = np.random.default_rng(26)
    values = rng.random((6, 8)).astype(np.float32)
    clouds = [(np.array([5, 1, 3, 0]), values[:4]), (np.array([7, 5]), values[4:]),
              (np.array([2, 2]), values[:2]), (np.array([1]), values[:1])]
    with pytest.warns(BagDamageWarning, match="3 frames on /particles recovered"):
        frames = load_particles(write_clouds(tmp_path / "shuffled", clouds))
    assert [d.what for d in frames.damage] == ["message 2 on /particles"]
    assert "particle ids repeat" in frames.damage[0].reason
    np.testing.assert_array_equal(frames.particle_id, [0, 1, 3, 5, 7])
    np.testing.assert_array_equal(frames.count, [4, 2, 1])
    np.testing.assert_array_equal(frames.particle(5)[:2], [values[0], values[5]])
    np.testing.assert_array_equal(frames.particle(3)[0], values[2])
    assert np.isnan(frames.particle(3)[1:]).all()
    np.testing.assert_array_equal(frames.present.sum(axis=1), frames.count)
    mixed = write_clouds(tmp_path / "mixed", clouds[:1])
    writer_bag = write_clouds(tmp_path / "mixed_old", [(None, values[:3])], legacy=True)
    with pytest.raises(BagError, match="1 clouds carry particle ids and 1 do not"):
        load_particles(_merge(tmp_path / "both", mixed, writer_bag))


def _merge(path, *bags):
    """One bag holding the clouds of `bags`, in their order (log times 1, 2, ...)."""
    from sph_ros.io.bag import BagReader

    writer = BagWriter(path)
    writer.add_topic(PARTICLES, "sensor_msgs/msg/PointCloud2")
    log = itertools.count(1)
    for bag in bags:
        with BagReader(bag) as reader:
            for message in reader.messages(topics=[PARTICLES]):
                writer.write(PARTICLES, message.data, next(log))
    writer.close()
    return path
