"""MCAP bags in the rosbag2 layout: write them, read them (also when truncated or corrupt) and
load a bag's particle frames as numpy arrays.

Layout (what `ros2 bag info/play <bag>` on Jazzy and Foxglove expect, as rosbag2's MCAP storage
plugin writes it):

    <bag>/metadata.yaml        rosbag2 bag metadata, version 9 (written when the bag is closed)
    <bag>/<bag>_0.mcap         MCAP, header profile 'ros2'

In the MCAP: one schema per type (name `pkg/msg/Type`, encoding `ros2msg`, the full definition text
of `sph_ros.io.msgdefs.full_text`), one channel per topic (message encoding `cdr`, metadata
`offered_qos_profiles` (YAML, version-9 names) and `topic_type_hash`), messages holding
`rclpy.serialization.serialize_message` bytes with log time = receive/record time and publish time =
send time; zstd-compressed chunks with message indexes, and a summary with statistics, chunk,
attachment and metadata indexes. A metadata record `rosbag2` (key `serialized_metadata`: the bag
metadata YAML without its `rosbag2_bagfile_information` wrapper) is written when the file is opened
and again, complete, when it is closed: rosbag2 reads the metadata version from it (without it,
rosbag2 parses the channels' QoS as version 8 and rejects the version-9 enum names), and a file that
was never closed (killed recorder) still carries it.

Durability: `BagWriter.flush()` ends the chunk in progress and fsyncs, so everything written before
it survives a crash; `BagReader` reads such a file (no summary) up to its last complete record.

An existing bag directory is never overwritten: `claim_bag_dir` adds a suffix (`run` -> `run-2`,
`run-3`, ...) and the writer reports the path it used.

Reading: `BagReader(path)` opens a bag directory (its metadata.yaml, or every `.mcap` in it when
metadata.yaml is missing or unreadable) or a bare `.mcap` file. `messages()` yields messages in
log-time order from the summary's chunk index when the file has a summary that checks out (footer,
summary CRC, offsets), else in file order from a walk of the records.

Damaged files (cut short or overwritten anywhere): every record is read within the bounds its
length field and the file give, chunks are checked against their size and CRC, and a record that
cannot be read is skipped: with a good summary the next indexed chunk is read, else the walk looks
for the next record that reads whole (a chunk or attachment with a matching CRC, or another record
followed by a plausible one) and goes on from there. Every damaged part is a `Damage` (file, byte
offset, what, reason); `messages()` yields every readable message, then raises `BagReadError`
listing the damage met, and `BagReader.damage` keeps what was found so far. A header that cannot
be read is damage, not a refusal; a file in which no record at all can be read is refused
(`BagError`: not an MCAP file). What cannot be recovered: messages of damaged chunks, and, in a
file without a readable summary, messages whose channel record sat in a damaged chunk (the writer
records a channel once, in the chunk of its first message).

Analysis: `load_particles(bag)` -> `ParticleFrames` (frames x particles x fields, a row per
particle id and NaN where a particle is not in a frame, with the simulated time of every frame);
on a damaged bag the frames that can be read, the damage in `.damage` and a
`BagDamageWarning`, or `BagReadError` when no frame can be read. The liquid's outputs recorded
with the frames: `load_wrench(bag)` -> `WrenchSeries` (simulated time, force and torque per
message), `load_center_of_mass(bag)` -> `PointSeries`, `load_probes(bag)` -> {name: `ProbeSeries`},
each message timed by its cloud's `particles/sim_time` (the same stamp), damage handled alike.
"""
import dataclasses
import errno
import functools
import heapq
import io
import mmap
import os
import struct
import time
import warnings
import zlib
from pathlib import Path

import numpy as np
import yaml

from . import msgdefs

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
STORAGE_IDENTIFIER = "mcap"
ROSBAG2_METADATA = "rosbag2"
DEFAULT_CHUNK_SIZE = 1024 * 1024
MAX_DAMAGE_SHOWN = 5


class BagError(Exception):
    """A bag cannot be written or opened; the message names the path and the reason."""


class BagReadError(BagError):
    """A bag is damaged: `damage` (the `Damage` entries, each naming the file, the byte offset and
    what is wrong) and `messages` (how many messages were read: every readable one, since the
    error comes after them); `path` is the first damaged file."""

    def __init__(self, damage, messages=0, context=""):
        self.damage = list(damage)
        self.messages = messages
        self.path = self.damage[0].path if self.damage else ""
        shown = "; ".join(str(d) for d in self.damage[:MAX_DAMAGE_SHOWN])
        more = len(self.damage) - MAX_DAMAGE_SHOWN
        super().__init__(shown + (f"; and {more} more damaged parts" if more > 0 else "")
                         + (f" ({context})" if context else ""))


class BagDamageWarning(UserWarning):
    """`load_particles` read a damaged bag: the message names the damage and the frames kept."""


class _NoAliasDumper(yaml.SafeDumper):
    """YAML without anchors/aliases (rosbag2's yaml-cpp reader does not expect them)."""

    def ignore_aliases(self, data):
        return True


def dump_yaml(data):
    return yaml.dump(data, Dumper=_NoAliasDumper, default_flow_style=False, sort_keys=False,
                     allow_unicode=True)


def _os_reason(error):
    reason = error.strerror or str(error)
    if error.errno in (errno.ENOSPC, errno.EDQUOT):
        reason += " (the disk is full)"
    elif error.errno == errno.EFBIG:
        reason += " (the file size limit is reached)"
    return reason


def claim_bag_dir(path):
    """Create the bag directory `path` (and its parents); if it exists, `path-2`, `path-3`, ... The
    directory actually created is returned; BagError (naming it) if none can be created."""
    path = Path(path).expanduser()
    if not path.name or path.name in (".", ".."):
        raise BagError(f"bag path {str(path)!r} has no directory name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise BagError(f"cannot create the folder {path.parent} for bag {path.name}: "
                       f"{_os_reason(error)}") from None
    for index in range(1, 10000):
        candidate = path if index == 1 else path.with_name(f"{path.name}-{index}")
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            continue
        except OSError as error:
            raise BagError(f"cannot create bag directory {candidate}: "
                           f"{_os_reason(error)}") from None
    raise BagError(f"bag directory {path} and its suffixed names up to -9999 all exist")


def _library_name():
    try:
        from importlib.metadata import version
        return f"sph_ros {version('sph_ros')}; mcap-python {version('mcap')}"
    except Exception:  # metadata missing in a source checkout
        return "sph_ros; mcap-python"


@dataclasses.dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos_profiles: list
    type_hash: str
    count: int = 0


class BagWriter:
    """Writes one rosbag2 bag directory (MCAP storage). Not thread-safe: one thread writes.

        writer = BagWriter("run1")                 # creates run1/ (or run1-2/ ...), run1_0.mcap
        writer.add_topic("/particles", "sensor_msgs/msg/PointCloud2", [qos_profile])
        writer.write("/particles", data, log_time_ns, publish_time_ns)
        writer.flush()                             # chunk to disk + fsync
        writer.close()                             # summary, metadata.yaml

    OSError from the file system propagates (the caller decides); `abort()` closes the file as it
    stands after such an error, keeping what reached the disk."""

    def __init__(self, path, chunk_size=DEFAULT_CHUNK_SIZE, compression="zstd", custom_data=None):
        from mcap.writer import CompressionType, Writer

        self.path = claim_bag_dir(path)
        self.file_name = f"{self.path.name}_0.mcap"
        self.file_path = self.path / self.file_name
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                 "none": CompressionType.NONE, "": CompressionType.NONE}
        if compression not in kinds:
            raise BagError(f"unknown chunk compression {compression!r}; known: zstd, lz4, none")
        self.custom_data = dict(custom_data or {})
        try:
            self._file = open(self.file_path, "xb")
        except OSError as error:
            raise BagError(f"cannot create {self.file_path}: {_os_reason(error)}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kinds[compression])
        self._schemas = {}
        self.topics = {}
        self.message_count = 0
        self.bytes_written = 0
        self.start_ns = None
        self.end_ns = None
        self.closed = False
        try:
            self._writer.start(profile=PROFILE, library=_library_name())
            # rosbag2 takes the metadata version from this record (see the module docstring)
            self._write_rosbag2_record()
            self._file.flush()
        except OSError as error:
            self.abort()
            raise BagError(f"cannot write {self.file_path}: {_os_reason(error)}") from None

    # ---- writing ------------------------------------------------------------------------------
    def add_topic(self, name, type_name, qos_profiles=(), definition=None, type_hash=None):
        """Register a topic (once); `qos_profiles`: rclpy QoSProfiles or version-9 mappings.
        `definition` defaults to the installed .msg text (LookupError if the type is unknown)."""
        if name in self.topics:
            return self.topics[name]
        if type_name not in self._schemas:
            text = definition if definition is not None else msgdefs.full_text(type_name)
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=text.encode("utf-8"))
        profiles = [p if isinstance(p, dict) else msgdefs.qos_to_dict(p) for p in qos_profiles]
        hash_string = type_hash if type_hash is not None else msgdefs.type_hash(type_name)
        channel_id = self._writer.register_channel(
            topic=name, message_encoding=MESSAGE_ENCODING, schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": msgdefs.qos_profiles_yaml(profiles),
                      "topic_type_hash": hash_string})
        topic = _Topic(name, type_name, channel_id, profiles, hash_string)
        self.topics[name] = topic
        return topic

    def write(self, topic, data, log_time_ns, publish_time_ns=None, sequence=0):
        entry = self.topics.get(topic)
        if entry is None:
            raise KeyError(f"topic {topic!r} was not added to bag {self.path}")
        log_time_ns = int(log_time_ns)
        self._writer.add_message(channel_id=entry.channel_id, log_time=log_time_ns, data=data,
                                 publish_time=int(log_time_ns if publish_time_ns is None
                                                  else publish_time_ns),
                                 sequence=int(sequence))
        entry.count += 1
        self.message_count += 1
        self.bytes_written += len(data)
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = log_time_ns if self.end_ns is None else max(self.end_ns, log_time_ns)

    def attach(self, name, media_type, data, log_time_ns=None):
        now = time.time_ns() if log_time_ns is None else int(log_time_ns)
        self._writer.add_attachment(create_time=now, log_time=now, name=name,
                                    media_type=media_type, data=bytes(data))

    def add_metadata(self, name, mapping):
        self._writer.add_metadata(name, {str(k): str(v) for k, v in mapping.items()})

    def flush(self, fsync=True):
        """End the chunk in progress and push everything to the disk (fsync)."""
        self._writer.flush()
        if fsync:
            os.fsync(self._file.fileno())

    def close(self):
        """Summary, the final `rosbag2` metadata record, then metadata.yaml (atomically)."""
        if self.closed:
            return
        self._writer.flush()
        self._write_rosbag2_record()
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        self.closed = True
        write_metadata_yaml(self.path, self.metadata())

    def abort(self):
        """Close the file as it stands (after a write error); what reached the disk stays."""
        if self.closed:
            return
        self.closed = True
        try:
            self._file.close()
        except OSError:
            pass

    # ---- metadata -----------------------------------------------------------------------------
    def metadata(self):
        """The bag metadata mapping (inside `rosbag2_bagfile_information`), rosbag2 version 9."""
        start = self.start_ns or 0
        duration = (self.end_ns - self.start_ns) if self.start_ns is not None else 0
        topics = [{"topic_metadata": {"name": t.name, "type": t.type,
                                      "serialization_format": MESSAGE_ENCODING,
                                      "offered_qos_profiles": t.qos_profiles,
                                      "type_description_hash": t.type_hash},
                   "message_count": t.count} for t in self.topics.values()]
        return {
            "version": METADATA_VERSION,
            "storage_identifier": STORAGE_IDENTIFIER,
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.message_count,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration},
                       "message_count": self.message_count}],
            "custom_data": {str(k): str(v) for k, v in self.custom_data.items()} or None,
            "ros_distro": ROS_DISTRO,
        }

    def _write_rosbag2_record(self):
        self._writer.add_metadata(ROSBAG2_METADATA,
                                  {"serialized_metadata": dump_yaml(self.metadata()).strip()})


def write_metadata_yaml(bag_dir, metadata):
    """`<bag_dir>/metadata.yaml` (written to a temporary name, fsynced, then renamed)."""
    path = Path(bag_dir) / "metadata.yaml"
    temporary = path.with_name("metadata.yaml.tmp")
    text = dump_yaml({"rosbag2_bagfile_information": metadata})
    with open(temporary, "w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, path)


# ---- reading --------------------------------------------------------------------------------
MAGIC = b"\x89MCAP0\r\n"
_FRAME = 9                                   # a record's opcode (1 byte) and length (8 bytes)
_FOOTER_RECORD = _FRAME + 8 + 8 + 4
_MAX_RECORD = 4 * 2 ** 30
_SCAN_WINDOW = 4 * 1024 * 1024
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _ATTACHMENT, _METADATA, _DATA_END = 0x07, 0x09, 0x0C, 0x0F
# where reading may start again after damage; chunks and attachments carry a CRC
_RESYNC_OPCODES = (_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX, _ATTACHMENT, _METADATA,
                   _DATA_END)
_CHECKED_OPCODES = (_CHUNK, _ATTACHMENT)
_FRAME_MAGICS = {b"\x28\xb5\x2f\xfd": "zstd", b"\x04\x22\x4d\x18": "lz4"}


@functools.lru_cache(maxsize=None)
def _record_classes():
    from mcap import records as r

    return {0x01: r.Header, 0x02: r.Footer, 0x03: r.Schema, 0x04: r.Channel, 0x05: r.Message,
            0x06: r.Chunk, 0x07: r.MessageIndex, 0x08: r.ChunkIndex, 0x09: r.Attachment,
            0x0A: r.AttachmentIndex, 0x0B: r.Statistics, 0x0C: r.Metadata,
            0x0D: r.MetadataIndex, 0x0E: r.SummaryOffset, 0x0F: r.DataEnd}


_RECORD_NAMES = {0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel",
                 0x05: "message", 0x06: "chunk", 0x07: "message index", 0x08: "chunk index",
                 0x09: "attachment", 0x0A: "attachment index", 0x0B: "statistics",
                 0x0C: "metadata", 0x0D: "metadata index", 0x0E: "summary offset",
                 0x0F: "data end"}
_RECORDS = frozenset(_RECORD_NAMES)


def _record_name(opcode):
    return _RECORD_NAMES.get(opcode, f"0x{opcode:02x}")


@dataclasses.dataclass(frozen=True)
class Damage:
    """One damaged part of a bag: `path` (the file), `offset` (byte offset of the damaged record,
    or of where reading stopped; None when it is not one place), `what` ("stopped" when nothing
    after it could be read, else the record: "chunk record", "summary", "header", "message 3 on
    /particles", ...) and `reason` (what is wrong and what was lost or skipped)."""

    path: str
    offset: object
    what: str
    reason: str

    def __str__(self):
        at = f" at byte {self.offset}" if self.offset is not None else ""
        return f"{self.path}: {self.what}{at}: {self.reason}"


class _Corrupt(Exception):
    """A record that cannot be read: `reason`, `record` (its kind, in words) and `truncated` (the
    file ends inside it)."""

    def __init__(self, reason, record="record", truncated=False, definitions=()):
        super().__init__(reason)
        self.reason = reason
        self.record = record
        self.truncated = truncated
        self.definitions = definitions


def _describe(error):
    return f"{type(error).__name__}: {error}" if str(error) else type(error).__name__


@functools.lru_cache(maxsize=None)
def _strict_stream_class():
    from mcap.data_stream import ReadDataStream

    class Strict(ReadDataStream):
        def read(self, length):
            data = super().read(length)
            if len(data) != length:
                raise EOFError(f"{length} bytes wanted, {len(data)} left")
            return data

    return Strict


def _strict_stream(content):
    """A ReadDataStream over `content` that fails on a short read (the library's returns fewer
    bytes when the content ends early)."""
    return _strict_stream_class()(io.BytesIO(content))


def _parse_record(opcode, content, exact=False):
    """The mcap record of `opcode` read from `content` (the bytes after its length field);
    _Corrupt when its fields do not fit, an attachment's CRC does not match, or (`exact`) bytes
    are left over."""
    stream = _strict_stream(content)
    name = _record_name(opcode)
    try:
        cls = _record_classes()[opcode]
        record = cls.read(stream, len(content)) if opcode == _MESSAGE else cls.read(stream)
    except Exception as error:  # EOF, struct, UTF-8: whatever the bytes provoke
        raise _Corrupt(f"its fields do not fit its {len(content)} bytes ({_describe(error)})",
                       name) from None
    if exact and stream.count != len(content):
        raise _Corrupt(f"{len(content) - stream.count} bytes left after its fields", name)
    if opcode == _ATTACHMENT:
        (crc,) = struct.unpack_from("<I", content, len(content) - 4)
        if crc and crc != zlib.crc32(content[:-4]):
            raise _Corrupt("its CRC does not match its contents", name)
    return record


def _chunk_content(chunk):
    """(decompressed records of a chunk, problem or None): _Corrupt unless the contents match the
    chunk's CRC (or, without one, its size); a size field that is wrong while the CRC matches is
    the problem returned."""
    try:
        if chunk.compression == "zstd":
            import zstandard

            expected = zstandard.frame_content_size(chunk.data)
            if expected == chunk.uncompressed_size <= _MAX_RECORD:
                # the two size fields agree: one allocation of that size
                data = zstandard.ZstdDecompressor().decompress(chunk.data,
                                                               max_output_size=expected)
            else:   # a size field is damaged: read in pieces, never past the larger one
                limit = min(_MAX_RECORD, max(chunk.uncompressed_size, expected))
                reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data))
                parts, total = [], 0
                while total <= limit:
                    part = reader.read(min(1 << 20, limit + 1 - total))
                    if not part:
                        break
                    parts.append(part)
                    total += len(part)
                data = b"".join(parts)
        elif chunk.compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise _Corrupt(f"unknown compression {chunk.compression!r}", "chunk")
    except _Corrupt:
        raise
    except Exception as error:  # zstd/lz4 errors on damaged data
        raise _Corrupt(f"{chunk.compression} cannot decompress it ({_describe(error)})",
                       "chunk") from None
    if chunk.uncompressed_crc:
        if zlib.crc32(data) != chunk.uncompressed_crc:
            # its messages are lost; schema and channel records that read whole are kept, so
            # that later messages on those channels stay readable in a file without summary
            definitions = [r for r in _chunk_records(data)[0]
                           if type(r).__name__ in ("Schema", "Channel")]
            raise _Corrupt("its CRC does not match its decompressed contents", "chunk",
                           definitions=definitions)
    elif len(data) != chunk.uncompressed_size:
        raise _Corrupt(f"it decompresses to {len(data)} bytes, not the "
                       f"{chunk.uncompressed_size} it declares (and it has no CRC)", "chunk")
    problem = None
    if len(data) != chunk.uncompressed_size:
        problem = (f"its uncompressed size field says {chunk.uncompressed_size} bytes, its "
                   f"contents (which match its CRC) are {len(data)}; read")
    return data, problem


def _read_chunk(content, exact=False):
    """(Chunk, its schema/channel/message records, problem or None) from a chunk record's bytes.
    Fields outside the CRC that say the same as others are cross-checked: when the data length
    or the compression name's length disagrees with the record's length, or the compression name
    with the data's frame magic, the readings are tried in turn and the first whose contents match
    the CRC is taken (the damaged field named)."""
    from mcap.records import Chunk

    candidates, first_error = [], None
    try:
        candidates.append((_parse_record(_CHUNK, content, exact), None))
    except _Corrupt as error:
        first_error = error.with_traceback(None)
    head = 8 + 8 + 8 + 4
    if len(content) >= head + 4:
        start, end, size, crc = struct.unpack_from("<QQQI", content, 0)
        (name_length,) = struct.unpack_from("<I", content, head)
        for guess in dict.fromkeys((name_length, 4, 3, 0)):   # "zstd", "lz4", ""
            data_at = head + 4 + guess + 8
            if data_at > len(content):
                continue
            (field,) = struct.unpack_from("<Q", content, data_at - 8)
            data = content[data_at:]
            if first_error is None and guess == name_length and field == len(data):
                continue          # what the fields say: parsed above
            if guess != name_length and field != len(data):
                continue          # a guessed name length must agree with the record's length
            problems = [] if first_error is None else [first_error.reason]
            if guess != name_length:
                problems.append(f"its compression name length field says {name_length}")
            if field != len(data):
                problems.append(f"its data length field says {field} bytes, its record "
                                f"holds {len(data)}")
            candidates.append((Chunk(
                compression=content[head + 4:head + 4 + guess].decode("utf-8", "replace"),
                data=data, message_start_time=start, message_end_time=end,
                uncompressed_crc=crc, uncompressed_size=size),
                "; ".join(problems) + "; read by the record's length"))
    for chunk, problem in list(candidates):
        kind = _FRAME_MAGICS.get(bytes(chunk.data[:4]))
        if kind is not None and chunk.compression != kind:
            note = (f"its compression name {chunk.compression!r} is damaged; read as {kind} "
                    "(the frame magic of its data)")
            candidates.append((dataclasses.replace(chunk, compression=kind),
                               "; ".join(filter(None, (problem, note)))))
    if not candidates:
        raise first_error
    errors = []
    for chunk, length_problem in candidates:
        try:
            contents, size_problem = _chunk_content(chunk)
        except _Corrupt as error:
            errors.append(error.with_traceback(None))
            continue
        inner, problem = _chunk_records(contents)
        problems = [p for p in (length_problem, size_problem, problem) if p]
        return chunk, inner, "; ".join(problems) or None
    # the first reading's reason, with whatever definitions any reading kept
    errors[0].definitions = next((e.definitions for e in errors if e.definitions), ())
    raise errors[0]


def _chunk_records(data):
    """([schema, channel and message records], problem or None) of a chunk's content; reading
    stops at the first record that does not fit."""
    records, pos = [], 0
    while pos < len(data):
        if pos + _FRAME > len(data):
            return records, f"its contents end inside a record at byte {pos} of {len(data)}"
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + _FRAME + length > len(data):
            return records, (f"its {_record_name(opcode)} record at byte {pos} of its contents "
                             f"declares {length} bytes, {len(data) - pos - _FRAME} are left")
        if opcode in (_SCHEMA, _CHANNEL, _MESSAGE):
            try:
                records.append(_parse_record(opcode, data[pos + _FRAME:pos + _FRAME + length]))
            except _Corrupt as error:
                return records, (f"its {error.record} record at byte {pos} of its contents: "
                                 f"{error.reason}")
        pos += _FRAME + length
    return records, None


@dataclasses.dataclass
class TopicInfo:
    name: str
    type: str
    message_encoding: str
    schema_encoding: str
    schema_text: str
    qos_profiles: list
    type_hash: str
    count: int


@dataclasses.dataclass
class BagMessage:
    topic: str
    type: str
    log_time: int
    publish_time: int
    data: bytes
    sequence: int = 0
    file: str = ""
    offset: object = None     # byte offset of the chunk (or record) that holds it


@dataclasses.dataclass
class BagAttachment:
    name: str
    media_type: str
    data: bytes
    log_time: int


def _channel_topic(channel, schemas, counts):
    schema = schemas.get(channel.schema_id)
    try:
        qos = msgdefs.parse_qos_profiles(channel.metadata.get("offered_qos_profiles", ""))
    except ValueError:
        qos = []
    return TopicInfo(
        name=channel.topic, type=schema.name if schema else "",
        message_encoding=channel.message_encoding,
        schema_encoding=schema.encoding if schema else "",
        schema_text=schema.data.decode("utf-8", "replace") if schema else "",
        qos_profiles=qos, type_hash=channel.metadata.get("topic_type_hash", ""),
        count=counts.get(channel.id, 0))


class _McapFile:
    """One MCAP file read defensively: header, summary (used only when its CRC and offsets check
    out) and messages; every damaged part found is kept in `damage` (see the module docstring)."""

    def __init__(self, path):
        self.path = Path(path)
        try:
            self._handle = open(self.path, "rb")
        except OSError as error:
            raise BagError(f"cannot open {self.path}: {_os_reason(error)}") from None
        self.size = os.fstat(self._handle.fileno()).st_size
        self._data = (mmap.mmap(self._handle.fileno(), 0, access=mmap.ACCESS_READ)
                      if self.size else b"")
        self._damage = {}
        self._scanned = None
        self._summary_damage_at = None
        self.header, self._data_start = self._read_header()
        self.summary, self.summary_start, self.summary_problem = self._read_summary()
        if self.header is None and self.summary is None and \
                self._resync(0, self.size) is None:
            reason = next(iter(self._damage.values())).reason
            self.close()
            raise BagError(f"{self.path} is not an MCAP file ({reason}; no readable record in "
                           f"its {self.size} bytes)")

    def close(self):
        if isinstance(self._data, mmap.mmap):
            try:
                self._data.close()
            except BufferError:  # a view still held (a traceback's frame): the GC closes it
                pass
            self._data = b""
        self._handle.close()

    @property
    def damage(self):
        return list(self._damage.values())

    def _note(self, damage, found):
        found.append(damage)
        self._damage.setdefault((damage.offset, damage.what), damage)

    # ---- records ------------------------------------------------------------------------------
    def _read_at(self, pos, end, exact=False):
        """(opcode, length, record) of the record at `pos` (a chunk: (chunk, inner records,
        problem or None)); _Corrupt when it cannot be read or does not end before `end`."""
        data = self._data
        if pos + _FRAME > self.size:
            raise _Corrupt(f"the file ends inside a record's opcode and length "
                           f"({self.size - pos} of 9 bytes)", "record", truncated=True)
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if opcode == _CHUNK:
            try:
                return opcode, length, self._chunk_at(pos, length, end, exact)
            except _Corrupt as error:
                # the record's length field may be the damaged part: a chunk's own fields say
                # where it ends too, and its CRC tells which is right
                inferred = self._chunk_length_from_fields(pos, end)
                if inferred is None or inferred == length:
                    raise
                try:
                    chunk, inner, problem = self._chunk_at(pos, inferred, end, exact)
                except _Corrupt:
                    raise error.with_traceback(None) from None
                note = (f"its record length field says {length} bytes, its own fields "
                        f"{inferred}; read by its fields")
                return opcode, inferred, (chunk, inner, "; ".join(filter(None, (note, problem))))
        name = _record_name(opcode)
        if opcode not in _RECORDS and opcode < 0x80:
            raise _Corrupt(f"opcode 0x{opcode:02x} is not an MCAP record", "record")
        if pos + _FRAME + length > end:
            if pos + _FRAME + length > self.size:
                raise _Corrupt(f"the {name} record declares {length} bytes, the file has "
                               f"{self.size - pos - _FRAME} left", name,
                               truncated=length <= _MAX_RECORD)
            raise _Corrupt(f"the {name} record declares {length} bytes, past the data "
                           f"section's end at byte {end}", name)
        if opcode >= 0x80:
            return opcode, length, None       # a private record: skipped
        return opcode, length, _parse_record(opcode, data[pos + _FRAME:pos + _FRAME + length],
                                             exact)

    def _chunk_at(self, pos, length, end, exact):
        """The chunk record at `pos` taken as `length` bytes long (see `_read_chunk`)."""
        if pos + _FRAME + length > end:
            if pos + _FRAME + length > self.size:
                raise _Corrupt(f"the chunk record declares {length} bytes, the file has "
                               f"{self.size - pos - _FRAME} left", "chunk",
                               truncated=length <= _MAX_RECORD)
            raise _Corrupt(f"the chunk record declares {length} bytes, past the data "
                           f"section's end at byte {end}", "chunk")
        return _read_chunk(self._data[pos + _FRAME:pos + _FRAME + length], exact)

    def _chunk_length_from_fields(self, pos, end):
        """The length of the chunk record at `pos` from its own fields (compression name and data
        length), or None when they do not fit before `end`."""
        data, head = self._data, pos + _FRAME
        fixed = 8 + 8 + 8 + 4 + 4
        if head + fixed > end:
            return None
        (name_length,) = struct.unpack_from("<I", data, head + fixed - 4)
        if name_length > 64 or head + fixed + name_length + 8 > end:
            return None
        (data_length,) = struct.unpack_from("<Q", data, head + fixed + name_length)
        total = fixed + name_length + 8 + data_length
        return total if head + total <= end else None

    def _plausible_at(self, pos, end):
        """Whether a record boundary at `pos` looks right: the end, a known opcode whose declared
        length fits, or a file that ends there (truncated: the next read says so)."""
        if pos == end or (pos < self.size < pos + _FRAME):
            return True
        if pos + _FRAME > end or self._data[pos] not in _RECORDS:
            return False
        (length,) = struct.unpack_from("<Q", self._data, pos + 1)
        return pos + _FRAME + length <= end or pos + _FRAME + length > self.size

    def _resync(self, start, end):
        """The offset of the next record at or after `start` that reads whole (a chunk or an
        attachment with a matching CRC, or another record followed by a plausible one), or None."""
        import numpy as np

        data = self._data
        pos = start
        last = end - _FRAME
        while pos <= last:
            stop = min(last + 1, pos + _SCAN_WINDOW)
            window = np.frombuffer(data[pos:stop], dtype=np.uint8)     # a copy: no export
            for index in np.flatnonzero(np.isin(window, _RESYNC_OPCODES)):
                candidate = pos + int(index)
                (length,) = struct.unpack_from("<Q", data, candidate + 1)
                if candidate + _FRAME + length > end:
                    continue
                try:
                    opcode, length, _ = self._read_at(candidate, end, exact=True)
                except _Corrupt:
                    continue
                if opcode in _CHECKED_OPCODES or \
                        self._plausible_at(candidate + _FRAME + length, end):
                    return candidate
            pos = stop
        return None

    def _walk(self, found):
        """(offset, record) of the data section in file order, chunks opened; the damage met is
        appended to `found` (and kept in `damage`)."""
        end = self.summary_start if self.summary is not None else self.size
        pos = self._data_start
        if pos is None:
            pos = self._resync(0, end)
            if pos is None:
                return
        previous = pos        # the last record start read well: a resync starts after it
        while True:
            if pos >= end:
                if self.summary is None:
                    self._note(Damage(str(self.path), pos, "stopped",
                                      f"the file ends after {pos} bytes without its data end "
                                      "record and summary (the writer did not close it)"), found)
                return
            try:
                opcode, length, record = self._read_at(pos, end)
            except _Corrupt as error:
                for item in error.definitions:
                    yield pos, item
                # from just after the last good record: its length may have been wrong
                resume = self._resync(min(previous, pos) + 1, end)
                if resume is None:
                    if error.truncated:
                        reason = (f"{error.reason} (truncated at {self.size} bytes: the writer "
                                  "did not close it)")
                    else:
                        reason = (f"{error.reason}; nothing readable after it "
                                  f"({end - pos} bytes)")
                    self._note(Damage(str(self.path), pos, "stopped", reason), found)
                    return
                self._note(Damage(str(self.path), pos, f"{error.record} record",
                                  f"{error.reason}; reading on at byte {resume}"), found)
                previous = pos = resume
                continue
            if opcode == _CHUNK:
                chunk, inner, problem = record
                for item in inner:
                    yield pos, item
                # a record length field that says more than the chunk's own fields can lead into
                # bytes that look like a record by chance: the fields' end, when a record starts
                # there, is where the chunk ends
                inferred = self._chunk_length_from_fields(pos, end)
                if inferred is not None and inferred < length and \
                        self._plausible_at(pos + _FRAME + inferred, end):
                    note = (f"its record length field says {length} bytes, its own fields "
                            f"{inferred}; read by its fields")
                    problem = "; ".join(filter(None, (note, problem)))
                    length = inferred
                if problem:
                    self._note(Damage(str(self.path), pos, "chunk", problem), found)
            elif opcode in (_DATA_END, _FOOTER):
                if self.summary is None and self._summary_damage_at is not None:
                    self._note(Damage(str(self.path), self._summary_damage_at, "summary",
                                      self.summary_problem), found)
                return
            elif record is not None:
                yield pos, record
            after = pos + _FRAME + length
            if not self._plausible_at(after, end):
                # the record read, but its length field does not lead to another record
                resume = self._resync(pos + 1, end)
                reason = (f"its declared length {length} leads to byte {after}, where no record "
                          "starts (the length is corrupt)")
                if resume is None:
                    self._note(Damage(str(self.path), pos, "stopped",
                                      f"{reason}; nothing readable after it"), found)
                    return
                self._note(Damage(str(self.path), pos, f"{_record_name(opcode)} record",
                                  f"{reason}; reading on at byte {resume}"), found)
                previous = pos = resume
                continue
            previous, pos = pos, after

    # ---- header and summary -------------------------------------------------------------------
    def _read_header(self):
        """(Header record or None, offset after it or None); damage noted."""
        data = self._data
        problems = []
        if bytes(data[:8]) != MAGIC:
            problems.append(f"the file does not start with the MCAP magic "
                            f"(first bytes {bytes(data[:8])!r})")
        header, after = None, None
        try:
            # exact: a header whose length field is wrong must not move where the data starts
            opcode, length, record = self._read_at(8, self.size, exact=True)
            if opcode != _HEADER:
                raise _Corrupt(f"byte 8 holds a {_record_name(opcode)} record, not the header",
                               "header")
            header, after = record, 8 + _FRAME + length
        except _Corrupt as error:
            problems.append(f"no header record at byte 8 ({error.reason})")
        if problems:
            self._note(Damage(str(self.path), 0, "header", "; ".join(problems)), [])
        return header, after

    def _read_summary(self):
        """(Summary or None, its start offset or None, why there is none or None). A summary is
        used only when the footer, the summary's CRC and its offsets check out."""
        from mcap.summary import Summary

        data, size = self._data, self.size
        footer_at = size - len(MAGIC) - _FOOTER_RECORD
        self._summary_damage_at = max(size - len(MAGIC), 0)
        if footer_at < len(MAGIC) or bytes(data[size - len(MAGIC):]) != MAGIC:
            return None, None, ("no readable summary: the file does not end with the MCAP magic "
                                "(it was not closed, or it is truncated)")
        try:
            opcode, _, footer = self._read_at(footer_at, size - len(MAGIC), exact=True)
            if opcode != _FOOTER:
                raise _Corrupt(f"a {_record_name(opcode)} record where the footer belongs",
                               "footer")
        except _Corrupt as error:
            self._summary_damage_at = footer_at
            return None, None, f"no readable summary: the footer at byte {footer_at}: {error.reason}"
        start = footer.summary_start
        self._summary_damage_at = footer_at
        if start == 0:
            self._summary_damage_at = None      # a file may be written without one
            return None, None, "no readable summary: the file has no summary section"
        lower = len(MAGIC)
        if not lower <= start <= footer_at:
            return None, None, (f"no readable summary: the footer's summary start {start} is "
                                f"outside the file's data (bytes {lower}..{footer_at})")
        self._summary_damage_at = start
        if footer.summary_crc:
            crc = zlib.crc32(data[start:size - len(MAGIC) - 4])
            if crc != footer.summary_crc:
                return None, start, (f"no readable summary: the summary (bytes {start}.."
                                     f"{footer_at}) does not match its CRC (it is corrupt)")
        summary = Summary()
        pos = start
        try:
            while pos < footer_at:
                opcode, length, record = self._read_at(pos, footer_at)
                name = type(record).__name__
                if name == "Schema":
                    summary.schemas[record.id] = record
                elif name == "Channel":
                    summary.channels[record.id] = record
                elif name == "Statistics":
                    summary.statistics = record
                elif name == "ChunkIndex":
                    summary.chunk_indexes.append(record)
                elif name == "AttachmentIndex":
                    summary.attachment_indexes.append(record)
                elif name == "MetadataIndex":
                    summary.metadata_indexes.append(record)
                pos += _FRAME + length
            for index in summary.chunk_indexes:
                where = index.chunk_start_offset
                if not lower <= where <= where + index.chunk_length <= start:
                    raise _Corrupt(f"its chunk index puts a chunk at bytes {where}.."
                                   f"{where + index.chunk_length}, outside the data section",
                                   "summary")
        except _Corrupt as error:
            self._summary_damage_at = pos
            return None, start, f"no readable summary: at byte {pos}: {error.reason}"
        return summary, start, None

    # ---- contents -----------------------------------------------------------------------------
    def _scan(self):
        """Schemas, channels, counts, attachments and metadata from a walk of the whole file."""
        if self._scanned is None:
            schemas, channels, counts, attachments, metadata = {}, {}, {}, [], []
            for _, record in self._walk([]):
                kind = type(record).__name__
                if _keep_definition(record, schemas, channels):
                    continue
                if kind == "Message":
                    counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                elif kind == "Attachment":
                    attachments.append(record)
                elif kind == "Metadata":
                    metadata.append(record)
            self._scanned = (schemas, channels, counts, attachments, metadata)
        return self._scanned

    def schemas_channels(self):
        if self.summary is not None:
            counts = dict(self.summary.statistics.channel_message_counts) \
                if self.summary.statistics else {}
            return self.summary.schemas, self.summary.channels, counts
        schemas, channels, counts, _, _ = self._scan()
        return schemas, channels, counts

    def statistics(self):
        return self.summary.statistics if self.summary is not None else None

    def _indexed_records(self, indexes, kind):
        """Records of `kind` at the offsets of the summary's attachment or metadata indexes;
        None when one cannot be read (the caller then walks the file)."""
        out = []
        for index in indexes:
            try:
                _, _, record = self._read_at(index.offset, self.summary_start)
            except _Corrupt as error:
                self._note(Damage(str(self.path), index.offset, kind.lower() + " record",
                                  error.reason), [])
                return None
            if type(record).__name__ != kind:
                return None
            out.append(record)
        return out

    def attachments(self):
        if self.summary is not None:
            found = self._indexed_records(self.summary.attachment_indexes, "Attachment")
            if found is not None:
                return found
        return self._scan()[3]

    def metadata_records(self):
        if self.summary is not None:
            found = self._indexed_records(self.summary.metadata_indexes, "Metadata")
            if found is not None:
                return found
        return self._scan()[4]

    def messages(self, found, topics=None, start_ns=None, end_ns=None):
        """(schema, channel, message, offset of its chunk or record) in log-time order (indexed)
        or file order (walked); the damage met is appended to `found`."""
        def wanted(channel, message):
            return ((topics is None or channel.topic in topics)
                    and (start_ns is None or message.log_time >= start_ns)
                    and (end_ns is None or message.log_time <= end_ns))

        topics = None if topics is None else set(topics)
        if self.summary is not None and self.summary.chunk_indexes:
            yield from self._indexed(found, wanted, topics, start_ns, end_ns)
        else:
            yield from self._walked(found, wanted)

    def _indexed(self, found, wanted, topics, start_ns, end_ns):
        schemas, channels = dict(self.summary.schemas), dict(self.summary.channels)
        ids = None if topics is None else {i for i, c in channels.items() if c.topic in topics}
        chunks = sorted((c for c in self.summary.chunk_indexes
                         if (start_ns is None or c.message_end_time >= start_ns)
                         and (end_ns is None or c.message_start_time <= end_ns)
                         and (ids is None or not c.message_index_offsets
                              or ids & set(c.message_index_offsets))),
                        key=lambda c: (c.message_start_time, c.chunk_start_offset))
        heap, loaded = [], 0
        while heap or loaded < len(chunks):
            while loaded < len(chunks) and (not heap or
                                            chunks[loaded].message_start_time <= heap[0][0]):
                index = chunks[loaded]
                loaded += 1
                offset = index.chunk_start_offset
                try:
                    if self._data[offset] != _CHUNK:
                        raise _Corrupt(f"opcode 0x{self._data[offset]:02x} where the summary's "
                                       "chunk index puts a chunk record", "chunk")
                    opcode, length, record = self._read_at(offset, self.summary_start)
                except _Corrupt as error:
                    self._note(Damage(str(self.path), offset, "chunk",
                                      f"{error.reason}; its messages (log times "
                                      f"{index.message_start_time}..{index.message_end_time} ns)"
                                      " are lost"), found)
                    continue
                _, inner, problem = record
                if problem:
                    self._note(Damage(str(self.path), offset, "chunk", problem), found)
                for position, item in enumerate(inner):
                    if _keep_definition(item, schemas, channels):
                        continue
                    if type(item).__name__ == "Message":
                        channel = channels.get(item.channel_id)
                        if channel is not None and wanted(channel, item):
                            heapq.heappush(heap, (item.log_time, loaded, position, item, offset))
            if heap:
                _, _, _, item, offset = heapq.heappop(heap)
                channel = channels[item.channel_id]
                yield schemas.get(channel.schema_id), channel, item, offset

    def _walked(self, found, wanted):
        schemas, channels = {}, {}
        if self.summary is not None:
            schemas.update(self.summary.schemas)
            channels.update(self.summary.channels)
        orphans = {}
        for offset, record in self._walk(found):
            if _keep_definition(record, schemas, channels):
                continue
            if type(record).__name__ == "Message":
                channel = channels.get(record.channel_id)
                if channel is None:
                    orphans[record.channel_id] = orphans.get(record.channel_id, 0) + 1
                elif wanted(channel, record):
                    yield schemas.get(channel.schema_id), channel, record, offset
        if orphans:
            counts = ", ".join(f"{n} on channel {i}" for i, n in sorted(orphans.items()))
            self._note(Damage(str(self.path), None, "channels",
                              f"messages whose channel record was in a damaged part are skipped "
                              f"({counts})"), found)


def _keep_definition(record, schemas, channels):
    """File a Schema or Channel record in its table by id; whether `record` was one."""
    kind = type(record).__name__
    if kind == "Schema":
        schemas[record.id] = record
    elif kind == "Channel":
        channels[record.id] = record
    else:
        return False
    return True


class BagReader:
    """Reads a rosbag2 bag directory or a bare .mcap file (see the module docstring)."""

    def __init__(self, path):
        self.path = Path(path).expanduser()
        self.metadata = None
        self._open_damage = []
        if self.path.is_dir():
            files = self._listed_files()
        elif self.path.is_file():
            files = [self.path]
        else:
            raise BagError(f"{self.path}: no such bag (directory or .mcap file)")
        self.files = []
        try:
            for file in files:
                self.files.append(_McapFile(file))
        except BagError:
            self.close()
            raise
        for file in self.files:
            if file.header is not None and file.header.profile != PROFILE:
                self.close()
                raise BagError(f"{file.path}: MCAP profile {file.header.profile!r} is not 'ros2'")

    def _listed_files(self):
        """The .mcap files of a bag directory: those metadata.yaml lists, or every .mcap in it
        when metadata.yaml is missing or unreadable (a damage entry then says so)."""
        meta_path = self.path / "metadata.yaml"
        found = sorted(self.path.glob("*.mcap"))
        if meta_path.is_file():
            try:
                with open(meta_path, "r", encoding="utf-8") as handle:
                    document = yaml.safe_load(handle)
                metadata = document["rosbag2_bagfile_information"]
                names = [str(name) for name in metadata["relative_file_paths"]]
            except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as error:
                if not found:
                    raise BagError(f"{meta_path}: not a rosbag2 metadata file "
                                   f"({type(error).__name__}: {error})") from None
                self._open_damage.append(Damage(
                    str(meta_path), None, "metadata.yaml",
                    f"not a rosbag2 metadata file ({_describe(error)}); reading the .mcap files "
                    f"in the folder instead ({', '.join(f.name for f in found)})"))
                return found
            self.metadata = metadata
            if metadata.get("storage_identifier", "mcap") != STORAGE_IDENTIFIER:
                raise BagError(f"{self.path}: storage "
                               f"{metadata.get('storage_identifier')!r} is not MCAP "
                               "(only MCAP bags are read)")
            files = [self.path / name for name in names]
            missing = [str(f) for f in files if not f.is_file()]
            if missing:
                raise BagError(f"{self.path}: metadata.yaml lists missing files: "
                               f"{', '.join(missing)}")
            return files
        if not found:
            raise BagError(f"{self.path}: neither metadata.yaml nor an .mcap file here")
        return found

    def close(self):
        for file in self.files:
            file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def complete(self):
        """True when every file has its summary (was closed properly)."""
        return all(f.summary is not None for f in self.files)

    @property
    def damage(self):
        """Every damaged part found so far (on opening and by the reads done), as `Damage`."""
        return self._open_damage + [d for f in self.files for d in f.damage]

    def problems(self):
        """Why files lack a summary, per file (empty when complete)."""
        return [f"{f.path}: {f.summary_problem}" for f in self.files if f.summary_problem]

    def topics(self):
        """{topic: TopicInfo} over all files (counts from the statistics, or a scan)."""
        out = {}
        for file in self.files:
            schemas, channels, counts = file.schemas_channels()
            for channel in channels.values():
                info = _channel_topic(channel, schemas, counts)
                if channel.topic in out:
                    out[channel.topic].count += info.count
                else:
                    out[channel.topic] = info
        return out

    def time_range(self):
        """(first, last) log time in ns over the files with statistics; else from a scan."""
        starts, ends = [], []
        for file in self.files:
            stats = file.statistics()
            if stats is not None and stats.message_count:
                starts.append(stats.message_start_time)
                ends.append(stats.message_end_time)
            elif stats is None:
                times = [m.log_time for _, _, m, _ in file.messages([])]
                if times:
                    starts.append(min(times))
                    ends.append(max(times))
        return (min(starts), max(ends)) if starts else (None, None)

    def messages(self, topics=None, start_ns=None, end_ns=None):
        """BagMessage in log-time order per file (files in order). Damaged parts are skipped;
        after every readable message, BagReadError names them (see the module docstring).
        `end_ns` is inclusive."""
        count = 0
        found = list(self._open_damage)
        for file in self.files:
            found.extend(d for d in file.damage if d.what == "header")
            for schema, channel, message, offset in file.messages(found, topics, start_ns,
                                                                  end_ns):
                count += 1
                yield BagMessage(channel.topic, schema.name if schema else "",
                                 message.log_time, message.publish_time, message.data,
                                 message.sequence, str(file.path), offset)
        if found:
            raise BagReadError(_unique(found), count)

    def attachments(self):
        return [BagAttachment(a.name, a.media_type, a.data, a.log_time)
                for file in self.files for a in file.attachments()]

    def metadata_records(self):
        """{name: mapping} of the MCAP metadata records (the last record of a name wins)."""
        out = {}
        for file in self.files:
            for record in file.metadata_records():
                out[record.name] = dict(record.metadata)
        return out


def _unique(damage):
    seen, out = set(), []
    for entry in damage:
        if entry not in seen:
            seen.add(entry)
            out.append(entry)
    return out


# ---- particle frames for analysis -------------------------------------------------------------
@dataclasses.dataclass
class ParticleFrames:
    """Particle frames of a bag.

    `data` (frames, particles, fields) float32 in the order of `fields` (x y z vx vy vz density
    pressure): one row per particle id seen in the bag, in id order (`particle_id` (particles,)
    int64: row r is particle `particle_id[r]` in every frame), NaN where that particle is not in a
    frame (it left the run: spilled over an open container's rim, say). `present` (frames,
    particles) bool says which rows each frame holds and `count` (frames,) int64 how many.
    `sim_time_ns` (frames,) int64 exact simulated times (`sim_time` in seconds), `stamp_ns` the
    clouds' header stamps, `log_time_ns` their record times and `frame_id` their frames.

    `ids_recorded` is False for a bag recorded before clouds carried particle ids: rows are then
    the clouds' rows (`particle_id` 0..particles-1 are row indices, not identities), and a frame
    with fewer points than the largest one has NaN rows at the end; once particles have left such a
    run, a row no longer names the same particle from one frame to the next."""

    data: np.ndarray
    fields: tuple
    sim_time_ns: np.ndarray
    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    frame_id: list
    particle_id: np.ndarray
    present: np.ndarray
    count: np.ndarray
    ids_recorded: bool = True
    damage: list = dataclasses.field(default_factory=list)

    @property
    def complete(self):
        """True when the bag was read without damage."""
        return not self.damage

    @property
    def sim_time(self):
        return self.sim_time_ns / 1e9

    def field(self, name):
        """(frames, particles) of one field."""
        return self.data[:, :, self.fields.index(name)]

    @property
    def position(self):
        return self.data[:, :, 0:3]

    @property
    def velocity(self):
        return self.data[:, :, 3:6]

    def rows(self, particle_id):
        """The row of each of the ids `particle_id` (an int or an array of them); KeyError naming
        the ids that are in no frame."""
        wanted = np.asarray(particle_id, dtype=np.int64)
        flat = np.atleast_1d(wanted)
        rows = np.searchsorted(self.particle_id, flat)
        found = rows < len(self.particle_id)
        found[found] = self.particle_id[rows[found]] == flat[found]
        if not found.all():
            raise KeyError(f"particle ids {flat[~found][:10].tolist()} are in no frame "
                           f"({len(self.particle_id)} ids in the frames)")
        return rows.reshape(wanted.shape)

    def particle(self, particle_id):
        """(frames, fields) of the particle with id `particle_id` (NaN rows where it is absent)."""
        return self.data[:, int(self.rows(int(particle_id))), :]

    def frame(self, index):
        """(particle ids (count,), values (count, fields)) of the particles in frame `index`, in id
        order."""
        present = self.present[index]
        return self.particle_id[present], self.data[index][present]

    def __len__(self):
        return len(self.sim_time_ns)


def load_particles(bag, topic=None, sim_time_topic=None, start=None, end=None):
    """The particle frames of a bag (path or BagReader) as `ParticleFrames`.

    `topic` defaults to the bag's `.../particles` PointCloud2 topic; each cloud's simulated time is
    the `time_ref` of the `particles/sim_time` message with the same stamp (clouds without one take
    their stamp, which is the simulated time when the node published /clock). `start`/`end`:
    simulated seconds (inclusive).

    Frames may hold different particles (particles leave a run): rows follow the clouds' particle
    ids (see `ParticleFrames`). A bag recorded before clouds carried ids loads by row position, a
    shorter frame padded at the end with NaN rows (`ids_recorded` False). BagError when the topic
    mixes clouds with and without ids.

    A damaged bag gives every frame that can be read: the result's `damage` lists what was
    skipped (damaged parts of the file, and clouds that do not decode, do not hold the particle
    layout or repeat a particle id, named by their index on the topic), and a `BagDamageWarning`
    says the same with the number of frames kept. BagReadError when the bag is damaged and no
    frame at all can be read; BagError when the bag has no such topic."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    from .messages import PARTICLE_FIELDS, time_msg_to_ns
    from .pointcloud import has_particle_ids, unpack_particles

    reader = bag if isinstance(bag, BagReader) else BagReader(bag)
    damage = []
    try:
        topics = reader.topics()
        topic = _find_topic(reader, topics, topic, "sensor_msgs/msg/PointCloud2",
                            lambda name: name.rstrip("/").endswith("particles"),
                            "particles PointCloud2")
        if sim_time_topic is None:
            sim_time_topic = topic.rstrip("/") + "/sim_time"
        wanted = [topic] + ([sim_time_topic] if sim_time_topic in topics else [])
        refs = {}
        clouds = []
        index = 0
        try:
            for message in reader.messages(topics=wanted):
                if _take_sim_time(message, sim_time_topic, refs, damage):
                    continue
                try:
                    cloud = deserialize_message(message.data, PointCloud2)
                    records = unpack_particles(cloud)
                    with_ids = has_particle_ids(cloud)
                    if with_ids:
                        _check_unique_ids(records["id"])
                except Exception as error:
                    damage.append(_message_damage(message, f"message {index} on {topic}",
                                                  error))
                else:
                    clouds.append((message.log_time, cloud.header, records, with_ids))
                index += 1
        except BagReadError as error:
            damage = error.damage + damage
    finally:
        if reader is not bag:
            reader.close()
    frames, times, stamps, logs, frame_ids = [], [], [], [], []
    for log_time, header, records, with_ids in clouds:
        stamp = time_msg_to_ns(header.stamp)
        sim_ns = refs.get(stamp, stamp)
        if start is not None and sim_ns < round(start * 1e9):
            continue
        if end is not None and sim_ns > round(end * 1e9):
            continue
        frames.append((records, with_ids))
        times.append(sim_ns)
        stamps.append(stamp)
        logs.append(log_time)
        frame_ids.append(header.frame_id)
    _report_damage(reader, damage, f"{len(clouds)} frames on {topic}", not clouds,
                   f"no frame on {topic} could be read", stacklevel=3)
    with_ids = [flag for _, flag in frames]
    if any(with_ids) and not all(with_ids):
        raise BagError(f"{reader.path}: topic {topic}: {sum(with_ids)} clouds carry particle ids "
                       f"and {len(with_ids) - sum(with_ids)} do not (the layout before the id "
                       "field); load the two parts apart with start/end")
    data, particle_id, present = _frames_by_id([records for records, _ in frames],
                                               bool(with_ids) and all(with_ids))
    return ParticleFrames(data, tuple(PARTICLE_FIELDS), np.array(times, dtype=np.int64),
                          np.array(stamps, dtype=np.int64), np.array(logs, dtype=np.int64),
                          frame_ids, particle_id, present,
                          np.array([len(records) for records, _ in frames], dtype=np.int64),
                          not frames or all(with_ids), damage)


def _check_unique_ids(ids):
    """ValueError when a cloud names a particle id twice."""
    if len(ids) > 1 and not np.all(ids[1:] > ids[:-1]):
        unique, counts = np.unique(ids, return_counts=True)
        if len(unique) != len(ids):
            repeated = unique[counts > 1]
            raise ValueError(f"particle ids repeat ({len(repeated)} ids more than once, e.g. "
                             f"{repeated[:5].tolist()})")


def _frames_by_id(frames, by_id):
    """(data (frames, particles, fields), particle_id (particles,), present (frames, particles))
    of unpacked clouds: rows by particle id when `by_id`, else by position."""
    from .messages import PARTICLE_FIELDS
    from .pointcloud import particle_values

    if by_id:
        distinct, previous = [], None
        for records in frames:
            ids = records["id"]
            if previous is None or not np.array_equal(ids, previous):
                distinct.append(ids)
            previous = ids
        particle_id = (np.unique(np.concatenate(distinct)).astype(np.int64) if distinct
                       else np.zeros(0, dtype=np.int64))
    else:
        particle_id = np.arange(max((len(r) for r in frames), default=0), dtype=np.int64)
    count = len(particle_id)
    data = np.empty((len(frames), count, len(PARTICLE_FIELDS)), dtype=np.float32)
    present = np.zeros((len(frames), count), dtype=bool)
    previous_ids, rows = None, None
    for index, records in enumerate(frames):
        values = particle_values(records)
        if not by_id or len(records) == count and np.array_equal(records["id"], particle_id):
            # in id order with every particle, or by position: the rows are the cloud's rows
            data[index, :len(records)] = values
            data[index, len(records):] = np.nan
            present[index, :len(records)] = True
            continue
        ids = records["id"]
        if previous_ids is None or not np.array_equal(ids, previous_ids):
            rows = np.searchsorted(particle_id, ids)
            previous_ids = ids
        present[index, rows] = True
        data[index, rows] = values
        data[index, ~present[index]] = np.nan
    return data, particle_id, present


def _message_damage(message, what, error):
    return Damage(message.file, None, what,
                  f"log time {message.log_time} ns, in the record at byte {message.offset}: "
                  f"{_describe(error)}; skipped")


def _report_damage(reader, damage, recovered, nothing, reason, stacklevel):
    """For a loader that met `damage`: BagReadError(`reason`) when `nothing` was read, else a
    BagDamageWarning saying what was `recovered` and the first damaged parts (at `stacklevel`
    from here: the loader's caller)."""
    if not damage:
        return
    if nothing:
        raise BagReadError(damage, 0, reason)
    shown = "; ".join(str(d) for d in damage[:MAX_DAMAGE_SHOWN])
    more = len(damage) - MAX_DAMAGE_SHOWN
    warnings.warn(BagDamageWarning(
        f"{reader.path}: damaged bag: {recovered} recovered; {shown}"
        + (f"; and {more} more damaged parts" if more > 0 else "")), stacklevel=stacklevel)


def _find_topic(reader, topics, topic, type_name, matches, what):
    """`topic` if the bag has it, or, for None, the shortest name of the `type_name` topics whose
    name `matches`; else the refusal of `_refuse_damaged` naming the bag's topics."""
    if topic is None:
        candidates = [t.name for t in topics.values() if t.type == type_name and matches(t.name)]
        if not candidates:
            _refuse_damaged(reader, f"no {what} topic; topics: "
                            f"{', '.join(sorted(topics)) or 'none'}")
        return sorted(candidates, key=len)[0]
    if topic not in topics:
        _refuse_damaged(reader, f"no topic {topic!r}; topics: {', '.join(sorted(topics))}")
    return topic


def _take_sim_time(message, sim_time_topic, refs, damage):
    """Whether `message` is on `sim_time_topic`; if it is, its stamp -> simulated time (ns) goes
    into `refs`, or, undecodable, a `Damage` into `damage`."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import TimeReference

    from .messages import time_msg_to_ns

    if message.topic != sim_time_topic:
        return False
    try:
        ref = deserialize_message(message.data, TimeReference)
    except Exception as error:  # rclpy's deserialiser raises several kinds
        damage.append(_message_damage(message, "a sim_time message", error))
        return True
    refs[time_msg_to_ns(ref.header.stamp)] = time_msg_to_ns(ref.time_ref)
    return True


def _refuse_damaged(reader, reason):
    """BagReadError when the bag is damaged (the topic may be in the damaged part), else
    BagError."""
    damage = reader.damage
    if damage:
        raise BagReadError(damage, 0, reason)
    raise BagError(f"{reader.path}: {reason}")


# ---- the liquid's outputs for analysis --------------------------------------------------------
class _TimedSeries:
    """What the series below share: `time` (s) of their `sim_time_ns`, and their length."""

    @property
    def time(self):
        return self.sim_time_ns / 1e9

    def __len__(self):
        return len(self.sim_time_ns)


@dataclasses.dataclass
class WrenchSeries(_TimedSeries):
    """The recorded `container/wrench` messages: `force` (T, 3) N and `torque` (T, 3) N m about the
    container origin, each the mean over the interval that ends at its simulated time
    `sim_time_ns` (T,) int64 (`time` in seconds); `frame_id` their frames, `stamp_ns` their stamps,
    `damage` what a damaged bag lost (see `load_particles`)."""

    sim_time_ns: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    frame_id: list
    stamp_ns: np.ndarray
    damage: list = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class PointSeries(_TimedSeries):
    """The recorded `liquid/center_of_mass` messages: `position` (T, 3) m at simulated times
    `sim_time_ns` (`time` in seconds), with their `frame_id`, `stamp_ns` and `damage`."""

    sim_time_ns: np.ndarray
    position: np.ndarray
    frame_id: list
    stamp_ns: np.ndarray
    damage: list = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class ProbeSeries(_TimedSeries):
    """One probe's recorded values: `values` (T,) (Pa for a pressure probe, the free surface's
    height z in m for an elevation probe) at simulated times `sim_time_ns` (`time` in seconds),
    its `kind`, `unit` and `point` (3,) m in the container frame."""

    sim_time_ns: np.ndarray
    values: np.ndarray
    kind: str
    unit: str
    point: np.ndarray


def _load_companions(bag, topic, suffix, type_name, message_class, decode):
    """[(sim time ns, stamp ns, frame_id, decode(message))] of the messages on `topic` (default:
    the bag's `type_name` topic whose name ends in `suffix`), each timed by the `particles/sim_time`
    message of its cloud (same stamp; its stamp where there is none), and the damage met. Damage
    as `load_particles` handles it."""
    from rclpy.serialization import deserialize_message

    from .messages import SIM_TIME_TOPIC, time_msg_to_ns

    reader = bag if isinstance(bag, BagReader) else BagReader(bag)
    damage, rows, refs = [], [], {}
    try:
        topics = reader.topics()
        topic = _find_topic(reader, topics, topic, type_name,
                            lambda name: name.endswith("/" + suffix), f"{suffix} {type_name}")
        # the cloud's sim_time topic in the same namespace as this one
        sim_time_topic = topic[:len(topic) - len(suffix)] + SIM_TIME_TOPIC \
            if topic.endswith(suffix) else None
        wanted = [topic] + ([sim_time_topic] if sim_time_topic in topics else [])
        index = 0
        try:
            for message in reader.messages(topics=wanted):
                if _take_sim_time(message, sim_time_topic, refs, damage):
                    continue
                try:
                    msg = deserialize_message(message.data, message_class)
                    rows.append((msg.header, decode(msg)))
                except Exception as error:
                    damage.append(_message_damage(message, f"message {index} on {topic}", error))
                index += 1
        except BagReadError as error:
            damage = error.damage + damage
    finally:
        if reader is not bag:
            reader.close()
    _report_damage(reader, damage, f"{len(rows)} messages on {topic}", not rows,
                   f"no message on {topic} could be read", stacklevel=4)
    out = []
    for header, value in rows:
        stamp = time_msg_to_ns(header.stamp)
        out.append((refs.get(stamp, stamp), stamp, header.frame_id, value))
    return out, damage


def _times(rows):
    return (np.array([r[0] for r in rows], dtype=np.int64),
            np.array([r[1] for r in rows], dtype=np.int64), [r[2] for r in rows])


def load_wrench(bag, topic=None):
    """The recorded wrench the liquid exerted on the container (`container/wrench`) as a
    `WrenchSeries`; `topic` defaults to the bag's `.../container/wrench`. BagError when the bag has
    none; a damaged bag as for `load_particles`."""
    from geometry_msgs.msg import WrenchStamped

    from .messages import WRENCH_TOPIC

    def decode(msg):
        f, t = msg.wrench.force, msg.wrench.torque
        return (f.x, f.y, f.z), (t.x, t.y, t.z)
    rows, damage = _load_companions(bag, topic, WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped",
                                    WrenchStamped, decode)
    times, stamps, frames = _times(rows)
    force = np.array([r[3][0] for r in rows], dtype=np.float64).reshape(-1, 3)
    torque = np.array([r[3][1] for r in rows], dtype=np.float64).reshape(-1, 3)
    return WrenchSeries(times, force, torque, frames, stamps, damage)


def load_center_of_mass(bag, topic=None):
    """The recorded centre of mass of the liquid (`liquid/center_of_mass`) as a `PointSeries`."""
    from geometry_msgs.msg import PointStamped

    from .messages import CENTER_OF_MASS_TOPIC

    rows, damage = _load_companions(bag, topic, CENTER_OF_MASS_TOPIC,
                                    "geometry_msgs/msg/PointStamped", PointStamped,
                                    lambda msg: (msg.point.x, msg.point.y, msg.point.z))
    times, stamps, frames = _times(rows)
    position = np.array([r[3] for r in rows], dtype=np.float64).reshape(-1, 3)
    return PointSeries(times, position, frames, stamps, damage)


def load_probes(bag, topic=None):
    """{probe name: `ProbeSeries`} of the recorded `liquid/probes` arrays (in the scene's order). A
    probe missing from a message (a rebuilt scene with other probes) has no row there."""
    from diagnostic_msgs.msg import DiagnosticArray

    from .messages import PROBES_TOPIC, probe_readings

    rows, _ = _load_companions(bag, topic, PROBES_TOPIC, "diagnostic_msgs/msg/DiagnosticArray",
                               DiagnosticArray, probe_readings)
    series = {}
    for sim_ns, _, _, readings in rows:
        for name, (kind, value, unit, point) in readings.items():
            entry = series.setdefault(name, ([], [], kind, unit, point))
            entry[0].append(sim_ns)
            entry[1].append(value)
    return {name: ProbeSeries(np.array(times, dtype=np.int64), np.array(values), kind, unit, point)
            for name, (times, values, kind, unit, point) in series.items()}
