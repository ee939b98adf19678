"""Bags cut short or overwritten anywhere: a real recording (the project's recorder, clouds of a
stepped simulation) is cut at offsets across the file and overwritten with random bytes at offsets
across it (header, record lengths, chunks, schema/channel records, the summary, the footer, the
closing magic), the boundaries included. For every such file an independent reader (the mcap
library) says how many particle frames precede the damage and which chunks are intact;
load_particles must give at least those frames, each equal to the recorded one, name the damage
(file and byte offset) and raise nothing but the project's BagError/BagReadError, and that only
when nothing is readable. Also: a damaged message in a good bag, metadata.yaml overwritten, a
recorder abandoned without closing, one replay run with a probe subscriber and one re-simulation.
"""
import io
import struct
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, TimeReference
from std_msgs.msg import Header

from conftest import RosProbe, ros_environment, wait_for
from sph_ros.io.bag import (BagDamageWarning, BagError, BagWriter, Damage,
                            load_particles)
from sph_ros.io.messages import ns_to_time_msg, seconds_to_ns
from sph_ros.io.pointcloud import pack_particles, particle_values, unpack_particles
from sph_ros.io.recorder import Recorder, describe_run

DOMAIN = 10
FRAMES = 12
T0 = 1_790_000_000_000_000_000
CHUNK_SIZE = 30_000        # bytes: below one cloud of the recording, so each cloud ends a chunk
SEED = 26
CASES = 52                 # offsets per kind: every section boundary, then seeded random ones
MAGIC = b"\x89MCAP0\r\n"
CHUNK, FOOTER, DATA_END = 0x06, 0x02, 0x0F
PARTICLES = "/particles"


def record(path, frames=FRAMES, flush_s=None, close=True):
    """A recording as sim_node makes one: the scene attached, then clouds of a stepped tank with
    their sim_time and /clock. By default the file is the same on every run (log times from a
    counter, a chunk ended by size at each cloud, no timed flush); with `flush_s` the recorder
    flushes by time and one frame is handed over per flush period. Returns the recorder (stopped
    when `close`) and the bag directory."""
    import itertools

    from sph_ros.nodes.runner import warm_up
    from sph_ros.simulation import Simulation

    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02})
    warm_up(sim)
    if flush_s is None:
        recorder = Recorder(path, flush_s=3600.0, chunk_s=3600.0, chunk_size=CHUNK_SIZE,
                            record_rate=0.0, clock=itertools.count(T0, 1_000_000).__next__)
    else:
        recorder = Recorder(path, flush_s=flush_s, record_rate=0.0)
    bag = recorder.start()
    qos = [QoSProfile(depth=10)]
    for name, type_name in ((PARTICLES, "sensor_msgs/msg/PointCloud2"),
                            ("/particles/sim_time", "sensor_msgs/msg/TimeReference"),
                            ("/clock", "rosgraph_msgs/msg/Clock")):
        recorder.topic(name, type_name, qos)
    describe_run(recorder, sim.scene, {"frame_id": "container"}, "/sim_node",
                 ("/sim_node/applied/gravity", "/sim_node/applied/reset"))
    for _ in range(frames):
        sim.step()
        sim_ns = seconds_to_ns(sim.time)
        header = Header(stamp=ns_to_time_msg(sim_ns), frame_id="container")
        state = sim.state
        recorder.message("/clock", Clock(clock=ns_to_time_msg(sim_ns)))
        recorder.frame(sim_ns, [
            ("/particles/sim_time", TimeReference(header=header, time_ref=ns_to_time_msg(sim_ns))),
            (PARTICLES, pack_particles(state.position, state.velocity, state.density,
                                       state.pressure, header))])
        if flush_s is not None:
            time.sleep(flush_s * 1.6)
    if close:
        assert recorder.stop()
    return recorder, bag


def top_level_records(data):
    """[(offset, opcode, length)] of the file's top-level records (plain MCAP framing)."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(data):
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        out.append((pos, opcode, length))
        if opcode == FOOTER:
            break
        pos += 9 + length
    return out


def particles_per_chunk(data, records, channel_id):
    """{chunk offset: (end offset, particle messages in it)}, read with the mcap library."""
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    out = {}
    for offset, opcode, length in records:
        if opcode != CHUNK:
            continue
        chunk = next(iter(StreamReader(io.BytesIO(data[offset:offset + 9 + length]),
                                       skip_magic=True, emit_chunks=True).records))
        assert isinstance(chunk, Chunk)
        count = sum(isinstance(r, Message) and r.channel_id == channel_id
                    for r in breakup_chunk(chunk, validate_crc=True))
        out[offset] = (offset + 9 + length, count)
    return out


def independent_count(data, channel_id):
    """Particle messages the mcap library's streaming reader (CRCs checked) gets before the first
    error."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    count = 0
    try:
        for item in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            count += isinstance(item, Message) and item.channel_id == channel_id
    except Exception:  # whatever the damage provokes in the library: the count so far
        pass
    return count


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from mcap.reader import make_reader

    _, bag = record(tmp_path_factory.mktemp("recording") / "run")
    path = bag / f"{bag.name}_0.mcap"
    data = path.read_bytes()
    with open(path, "rb") as handle:
        summary = make_reader(handle).get_summary()
    [channel_id] = [i for i, c in summary.channels.items() if c.topic == PARTICLES]
    records = top_level_records(data)
    chunks = particles_per_chunk(data, records, channel_id)
    assert sum(n for _, n in chunks.values()) == FRAMES and len(chunks) >= 6
    frames = load_particles(bag)
    assert len(frames) == FRAMES and frames.complete
    footer = [o for o, op, _ in records if op == FOOTER][0]
    data_end = [o for o, op, _ in records if op == DATA_END][0]
    summary_start = data_end + 13
    return {"bag": bag, "path": path, "data": data, "records": records, "chunks": chunks,
            "channel": channel_id, "frames": frames, "footer": footer, "data_end": data_end,
            "summary_start": summary_start}


def offsets(recording, seed):
    """CASES offsets across the file: the boundaries of the header, the chunks (first, middle,
    last: opcode, length field, inside), the data end, the summary, the footer and the magic, then
    as many more from a generator seeded with `seed` as make CASES."""
    data, records = recording["data"], recording["records"]
    chunk_starts = sorted(recording["chunks"])
    picked = [chunk_starts[0], chunk_starts[len(chunk_starts) // 2], chunk_starts[-1]]
    header_end = records[0][0] + 9 + records[0][2]
    found = {0, 1, 7, 8, 9, 17, header_end - 1, header_end, header_end + 9}
    for start in picked:
        end = recording["chunks"][start][0]
        found.update({start, start + 1, start + 9, start + 9 + 28, (start + end) // 2, end - 1,
                      end})
    found.update({recording["data_end"], recording["data_end"] + 1, recording["summary_start"],
                  recording["summary_start"] + 40, recording["footer"],
                  recording["footer"] + 9, len(data) - 8, len(data) - 1})
    assert len(found) <= CASES, len(found)
    rng = np.random.default_rng(seed)
    while len(found) < CASES:
        found.add(int(rng.integers(0, len(data))))
    return sorted(found)


def record_start(recording, offset):
    """Start of the top-level record holding `offset` (0 inside the magic; the summary's start
    anywhere in the summary, whose CRC covers it all)."""
    if offset >= recording["summary_start"]:
        return recording["summary_start"]
    starts = [o for o, _, _ in recording["records"] if o <= offset]
    return starts[-1] if starts else 0


def check_load(recording, damaged, tmp_path, expected, damage_range):
    """load_particles on `damaged` bytes: at least `expected` frames, each as recorded; the
    damage named with a byte offset within `damage_range`; only BagError when nothing is
    readable."""
    path = tmp_path / "damaged.mcap"
    path.write_bytes(damaged)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            frames = load_particles(path)
        except BagError as error:      # BagReadError included: nothing readable
            assert expected == 0, f"{error}; {expected} frames were readable"
            assert str(path) in str(error)
            return None
    original = recording["frames"]
    assert len(frames) >= expected, \
        f"{path}: {len(frames)} frames, {expected} readable: {[str(d) for d in frames.damage]}"
    for index, sim_ns in enumerate(frames.sim_time_ns):
        [at] = np.flatnonzero(original.sim_time_ns == sim_ns)
        np.testing.assert_array_equal(frames.data[index], original.data[at])
    if len(frames) < FRAMES:
        assert frames.damage and all(isinstance(d, Damage) for d in frames.damage)
        low, high = damage_range
        assert any(d.offset is not None and low <= d.offset <= high for d in frames.damage), \
            f"no damage named within bytes {low}..{high}: {[str(d) for d in frames.damage]}"
        messages = [str(w.message) for w in caught if w.category is BagDamageWarning]
        assert len(messages) == 1 and str(path) in messages[0]
        assert f"{len(frames)} frames on {PARTICLES} recovered" in messages[0]
    return frames


@pytest.mark.parametrize("which", range(CASES))
def test_a_bag_cut_short_anywhere_gives_the_frames_before_the_cut(recording, tmp_path, which):
    """A bag cut at any offset gives at least the frames the mcap library reads before the cut,
    and names where it stopped."""
    cut = offsets(recording, SEED + 1)[which]
    damaged = recording["data"][:cut]
    before = independent_count(damaged, recording["channel"])
    complete = sum(n for end, n in recording["chunks"].values() if end <= cut)
    assert before == complete
    check_load(recording, damaged, tmp_path, before,
               (record_start(recording, cut) - 8, cut))


@pytest.mark.parametrize("which", range(CASES))
def test_a_bag_overwritten_anywhere_gives_every_intact_chunk(recording, tmp_path, which):
    """Random bytes written at any offset lose at most the chunks they hit: every other frame is
    read, and the damage is named at the damaged record."""
    offset = offsets(recording, SEED + 2)[which]
    rng = np.random.default_rng(SEED * 1000 + offset)
    damaged = bytearray(recording["data"])
    width = int(rng.integers(1, 33))
    damaged[offset:offset + width] = rng.bytes(len(damaged[offset:offset + width]))
    damaged = bytes(damaged)
    last = min(offset + width, len(damaged)) - 1
    intact = sum(n for start, (end, n) in recording["chunks"].items()
                 if end <= offset or start > last)
    before = independent_count(damaged, recording["channel"])
    check_load(recording, damaged, tmp_path, max(intact, before),
               (record_start(recording, offset) - 8, last))


# a chunk record's fields: (offset after the opcode and length, bytes), see the MCAP spec
CHUNK_FIELDS = {"uncompressed size": (16, 8), "crc": (24, 4), "name length": (28, 4),
                "compression name": (32, 4), "data length": (36, 8)}


@pytest.mark.parametrize("chunk", ["first", "middle"])
@pytest.mark.parametrize("field", ["record length +1000", "record length -1000",
                                   "record length 2^40", *CHUNK_FIELDS])
def test_a_damaged_chunk_field_is_named_and_what_the_crc_vouches_for_is_read(
        recording, tmp_path, chunk, field):
    """In a file without summary (as a killed recorder leaves it), a chunk whose length, size or
    compression fields are damaged is read by the fields that agree with each other and with its
    CRC; a damaged CRC loses the chunk's messages only (the channels defined in it are kept, the
    later chunks read). Either way the chunk is named."""
    starts = sorted(recording["chunks"])
    start = starts[0] if chunk == "first" else starts[len(starts) // 2]
    _, in_chunk = recording["chunks"][start]
    damaged = bytearray(recording["data"][:recording["data_end"]])
    if field.startswith("record length"):
        (length,) = struct.unpack_from("<Q", damaged, start + 1)
        change = {"+1000": 1000, "-1000": -1000, "2^40": 2 ** 40}[field.split()[-1]]
        struct.pack_into("<Q", damaged, start + 1, length + change)
    else:
        offset, width = CHUNK_FIELDS[field]
        damaged[start + 9 + offset:start + 9 + offset + width] = b"\xa7" * width
    expected = FRAMES - in_chunk if field == "crc" else FRAMES
    frames = check_load(recording, bytes(damaged), tmp_path, expected, (start, start))
    assert len(frames) == expected
    assert [d.offset for d in frames.damage if d.what != "stopped"] == [start], \
        [str(d) for d in frames.damage]


def test_a_damaged_message_in_a_good_bag_is_skipped_by_its_index(tmp_path):
    """A cloud whose data does not match its fields, and one whose bytes do not decode, are
    skipped and named by their index on the topic; the other frames load."""
    rng = np.random.default_rng(SEED)
    writer = BagWriter(tmp_path / "clouds")
    writer.add_topic(PARTICLES, "sensor_msgs/msg/PointCloud2")
    for k in range(6):
        header = Header(stamp=ns_to_time_msg(1000 + k), frame_id="container")
        cloud = pack_particles(rng.random((20, 3)), rng.random((20, 3)), rng.random(20),
                               rng.random(20), header)
        data = serialize_message(cloud)
        if k == 2:
            cloud.data = cloud.data[:-32]           # one point short of width x point_step
            data = serialize_message(cloud)
        elif k == 4:
            data = b"\x00\x01\x00\x00" + rng.bytes(40)
        writer.write(PARTICLES, data, 1000 + k)
    writer.close()
    with pytest.warns(BagDamageWarning, match="4 frames on /particles recovered") as caught:
        frames = load_particles(tmp_path / "clouds")
    assert list(frames.stamp_ns) == [1000, 1001, 1003, 1005]
    assert [d.what for d in frames.damage] == ["message 2 on /particles",
                                               "message 4 on /particles"]
    assert "data has 688 bytes" in frames.damage[0].reason
    assert str(tmp_path / "clouds" / "clouds_0.mcap") in str(caught[0].message)


def test_an_unreadable_metadata_yaml_falls_back_to_the_mcap_files(recording, tmp_path):
    """A bag directory whose metadata.yaml is garbage is read from its .mcap file, and says so."""
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(recording["data"])
    (bag / "metadata.yaml").write_bytes(b"rosbag2_bagfile_information: [\x00\xff")
    with pytest.warns(BagDamageWarning, match="metadata.yaml"):
        frames = load_particles(bag)
    assert len(frames) == FRAMES
    assert frames.damage[0].path == str(bag / "metadata.yaml")


def test_an_abandoned_recorder_leaves_every_flushed_frame_readable(tmp_path):
    """A recorder abandoned mid-run (as a killed node leaves it): the file as it stands on disk
    gives every frame flushed so far, and says that the writer did not close it."""
    recorder, bag = record(tmp_path / "abandoned", frames=5, flush_s=0.05, close=False)
    try:
        wait_for(lambda: recorder.status()["on_disk_messages"] >= 15, timeout=30,
                 what="the frames on disk")
        snapshot = tmp_path / "snapshot.mcap"
        snapshot.write_bytes((bag / "abandoned_0.mcap").read_bytes())
    finally:
        recorder.stop()
    with pytest.warns(BagDamageWarning, match="did not close it"):
        frames = load_particles(snapshot)
    assert len(frames) == 5


def test_replay_plays_the_readable_frames_of_a_cut_bag_and_names_the_cut(recording, tmp_path):
    """replay on a bag cut inside a chunk publishes every frame before the cut, then names the
    file and the byte where it stopped, once."""
    starts = sorted(recording["chunks"])
    target = starts[len(starts) // 2 + 1]
    end, _ = recording["chunks"][target]
    cut = (target + end) // 2
    expected = sum(n for e, n in recording["chunks"].values() if e <= cut)
    path = tmp_path / "cut.mcap"
    path.write_bytes(recording["data"][:cut])
    probe = RosProbe(DOMAIN, "damage_probe")
    try:
        clouds = probe.subscribe(PointCloud2, PARTICLES, QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE))
        result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.replay", str(path),
                                 "--rate", "0", "--topics", PARTICLES, "--wait-for-subscribers"],
                                env=ros_environment(DOMAIN), capture_output=True, text=True,
                                timeout=120)
        assert result.returncode == 1, result.stdout + result.stderr
        assert result.stderr.count(f"replay: stopped: {path}: stopped at byte {target}: ") == 1
        assert f"truncated at {cut} bytes" in result.stderr
        assert f"played {expected} messages" in result.stdout
        wait_for(lambda: clouds.count() == expected, timeout=30, what="the readable frames")
        original = recording["frames"]
        for index, cloud in enumerate(clouds.all()):
            records = particle_values(unpack_particles(cloud))
            np.testing.assert_array_equal(records, original.data[index])
    finally:
        probe.close()


def test_resimulation_skips_a_damaged_chunk_and_stays_exact(recording, tmp_path):
    """--resimulate on a bag with one overwritten chunk compares every other frame (exactly, the
    inputs being intact) and names the chunk."""
    starts = sorted(recording["chunks"])
    target = starts[-3]
    end, lost = recording["chunks"][target]
    damaged = bytearray(recording["data"])
    damaged[(target + end) // 2:(target + end) // 2 + 16] = b"\xa5" * 16
    path = tmp_path / "overwritten.mcap"
    path.write_bytes(bytes(damaged))
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.replay", str(path),
                             "--resimulate", "--tolerance", "0"], env=ros_environment(DOMAIN),
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    assert f"{FRAMES - lost} frames compared" in result.stdout and "(identical)" in result.stdout
    assert f"replay: skipped: {path}: chunk at byte {target}" in result.stderr
