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
it survives a crash; a streaming reader (`BagReader` falls back to one) reads such a file up to its
last complete record.

An existing bag directory is never overwritten: `claim_bag_dir` adds a suffix (`run` -> `run-2`,
`run-3`, ...) and the writer reports the path it used.

Reading: `BagReader(path)` opens a bag directory (its metadata.yaml, or every `.mcap` in it when
metadata.yaml is missing) or a bare `.mcap` file. `messages()` yields messages in log-time order
from the index when the file has a summary, else in file order from a streaming read; a file that
ends early or holds a corrupt record stops the iteration with `BagReadError`, which names the file,
the byte offset or log time and the reason, after every readable message was yielded.

Analysis: `load_particles(bag)` -> `ParticleFrames` (frames x particles x fields, with the simulated
time of every frame).
"""
import dataclasses
import errno
import os
import time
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


class BagError(Exception):
    """A bag cannot be written or opened; the message names the path and the reason."""


class BagReadError(BagError):
    """Reading stopped early: `path`, `where` (byte offset or log time, in words) and `reason`;
    `messages` is the number of messages read before."""

    def __init__(self, path, where, reason, messages=0):
        self.path = str(path)
        self.where = where
        self.reason = reason
        self.messages = messages
        super().__init__(f"{path}: stopped {where}: {reason}")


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
    """One MCAP file: header check, summary (if the file was closed) and message iteration."""

    def __init__(self, path):
        from mcap.reader import SeekingReader

        self.path = Path(path)
        try:
            self._handle = open(self.path, "rb")
        except OSError as error:
            raise BagError(f"cannot open {self.path}: {_os_reason(error)}") from None
        self.size = os.fstat(self._handle.fileno()).st_size
        try:
            self._reader = SeekingReader(self._handle, validate_crcs=True)
            self.header = self._reader.get_header()
        except Exception as error:  # McapError, struct.error, ...: whatever the bytes provoke
            self.close()
            raise BagError(f"{self.path} is not an MCAP file ({type(error).__name__}: {error})") \
                from None
        self.summary = None
        self.summary_problem = None
        try:
            self.summary = self._reader.get_summary()
            if self.summary is None:
                self.summary_problem = "the file has no summary section"
        except Exception as error:  # a truncated file has no footer: many error kinds
            self.summary_problem = (f"no readable summary (the file was not closed, or is "
                                    f"truncated: {type(error).__name__}: {error})")
        self._scanned = None

    def close(self):
        self._handle.close()

    def _scan(self):
        """Schemas, channels, counts, attachments and metadata from a streaming read of the whole
        file (for files without a summary); stops quietly at the first unreadable record."""
        if self._scanned is None:
            schemas, channels, counts, attachments, metadata = {}, {}, {}, [], []
            try:
                for record, _ in self._records():
                    kind = type(record).__name__
                    if kind == "Schema":
                        schemas[record.id] = record
                    elif kind == "Channel":
                        channels[record.id] = record
                    elif kind == "Message":
                        counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                    elif kind == "Attachment":
                        attachments.append(record)
                    elif kind == "Metadata":
                        metadata.append(record)
            except BagReadError:
                pass
            self._scanned = (schemas, channels, counts, attachments, metadata)
        return self._scanned

    def _records(self):
        """(record, offset after it) in file order from a streaming read, chunks opened;
        BagReadError at the first record that cannot be read."""
        from mcap.stream_reader import StreamReader

        handle = open(self.path, "rb")
        try:
            reader = StreamReader(handle, skip_magic=False, validate_crcs=True)
            records = reader.records
            offset = 0
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    return
                except Exception as error:
                    at = handle.tell()
                    if at >= self.size:
                        reason = (f"the file ends inside a record (truncated at {self.size} "
                                  "bytes: the writer did not close it)")
                    else:
                        reason = f"unreadable record ({type(error).__name__}: {error})"
                    raise BagReadError(self.path, f"at byte {offset} of {self.size}", reason)
                offset = handle.tell()
                if type(record).__name__ == "Footer":
                    return
                yield record, offset
        finally:
            handle.close()

    def schemas_channels(self):
        if self.summary is not None:
            counts = dict(self.summary.statistics.channel_message_counts) \
                if self.summary.statistics else {}
            return self.summary.schemas, self.summary.channels, counts
        schemas, channels, counts, _, _ = self._scan()
        return schemas, channels, counts

    def statistics(self):
        return self.summary.statistics if self.summary is not None else None

    def attachments(self):
        if self.summary is not None and self.summary.attachment_indexes is not None:
            try:
                return list(self._reader.iter_attachments())
            except Exception:
                pass
        return self._scan()[3]

    def metadata_records(self):
        if self.summary is not None:
            try:
                return list(self._reader.iter_metadata())
            except Exception:
                pass
        return self._scan()[4]

    def messages(self, topics=None, start_ns=None, end_ns=None):
        """(schema, channel, message) in log-time order (indexed) or file order (streaming)."""
        if self.summary is not None and self.summary.chunk_indexes:
            yield from self._indexed(topics, start_ns, end_ns)
        else:
            yield from self._streamed(topics, start_ns, end_ns)

    def _indexed(self, topics, start_ns, end_ns):
        count, last = 0, None
        iterator = self._reader.iter_messages(topics=topics, start_time=start_ns,
                                              end_time=None if end_ns is None else end_ns + 1,
                                              log_time_order=True)
        while True:
            try:
                item = next(iterator)
            except StopIteration:
                return
            except Exception as error:
                where = (f"after {count} messages (last log time {last} ns)" if last is not None
                         else "before the first message")
                raise BagReadError(self.path, where, f"a chunk cannot be read "
                                   f"({type(error).__name__}: {error})", count) from None
            count += 1
            last = item[2].log_time
            yield item

    def _streamed(self, topics, start_ns, end_ns):
        schemas, channels = {}, {}
        count = 0
        wanted = None if topics is None else set(topics)
        try:
            for record, _ in self._records():
                kind = type(record).__name__
                if kind == "Schema":
                    schemas[record.id] = record
                elif kind == "Channel":
                    channels[record.id] = record
                elif kind == "Message":
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        continue
                    if wanted is not None and channel.topic not in wanted:
                        continue
                    if start_ns is not None and record.log_time < start_ns:
                        continue
                    if end_ns is not None and record.log_time > end_ns:
                        continue
                    count += 1
                    yield schemas.get(channel.schema_id), channel, record
        except BagReadError as error:
            error.messages = count
            raise


class BagReader:
    """Reads a rosbag2 bag directory or a bare .mcap file (see the module docstring)."""

    def __init__(self, path):
        self.path = Path(path).expanduser()
        self.metadata = None
        if self.path.is_dir():
            meta_path = self.path / "metadata.yaml"
            if meta_path.is_file():
                try:
                    with open(meta_path, "r", encoding="utf-8") as handle:
                        document = yaml.safe_load(handle)
                    self.metadata = document["rosbag2_bagfile_information"]
                    names = list(self.metadata["relative_file_paths"])
                except (OSError, yaml.YAMLError, KeyError, TypeError) as error:
                    raise BagError(f"{meta_path}: not a rosbag2 metadata file "
                                   f"({type(error).__name__}: {error})") from None
                if self.metadata.get("storage_identifier", "mcap") != STORAGE_IDENTIFIER:
                    raise BagError(f"{self.path}: storage "
                                   f"{self.metadata.get('storage_identifier')!r} is not MCAP "
                                   "(only MCAP bags are read)")
                files = [self.path / name for name in names]
                missing = [str(f) for f in files if not f.is_file()]
                if missing:
                    raise BagError(f"{self.path}: metadata.yaml lists missing files: "
                                   f"{', '.join(missing)}")
            else:
                files = sorted(self.path.glob("*.mcap"))
                if not files:
                    raise BagError(f"{self.path}: neither metadata.yaml nor an .mcap file here")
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
            if file.header.profile != PROFILE:
                self.close()
                raise BagError(f"{file.path}: MCAP profile {file.header.profile!r} is not 'ros2'")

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
                times = [m.log_time for _, _, m in _quiet(file.messages())]
                if times:
                    starts.append(min(times))
                    ends.append(max(times))
        return (min(starts), max(ends)) if starts else (None, None)

    def messages(self, topics=None, start_ns=None, end_ns=None):
        """BagMessage in log-time order per file (files in order); BagReadError after the readable
        ones when a file stops early (see the module docstring). `end_ns` is inclusive."""
        count = 0
        for file in self.files:
            try:
                for schema, channel, message in file.messages(topics, start_ns, end_ns):
                    count += 1
                    yield BagMessage(channel.topic, schema.name if schema else "",
                                     message.log_time, message.publish_time, message.data,
                                     message.sequence)
            except BagReadError as error:
                error.messages = count
                raise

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


def _quiet(iterator):
    try:
        yield from iterator
    except BagReadError:
        return


# ---- particle frames for analysis -------------------------------------------------------------
@dataclasses.dataclass
class ParticleFrames:
    """Particle frames of a bag: `data` (frames, particles, fields) float32 in the order of
    `fields` (x y z vx vy vz density pressure), `sim_time_ns` (frames,) int64 exact simulated
    times (`sim_time` in seconds), `stamp_ns` the clouds' header stamps, `log_time_ns` their record
    times and `frame_id` their frames."""

    data: np.ndarray
    fields: tuple
    sim_time_ns: np.ndarray
    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    frame_id: list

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

    def __len__(self):
        return len(self.sim_time_ns)


def load_particles(bag, topic=None, sim_time_topic=None, start=None, end=None):
    """The particle frames of a bag (path or BagReader) as `ParticleFrames`.

    `topic` defaults to the bag's `.../particles` PointCloud2 topic; each cloud's simulated time is
    the `time_ref` of the `particles/sim_time` message with the same stamp (clouds without one take
    their stamp, which is the simulated time when the node published /clock). `start`/`end`:
    simulated seconds (inclusive). A truncated bag gives the frames read before the damage."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2, TimeReference

    from .messages import PARTICLE_FIELDS, time_msg_to_ns
    from .pointcloud import unpack_particles

    reader = bag if isinstance(bag, BagReader) else BagReader(bag)
    try:
        topics = reader.topics()
        if topic is None:
            candidates = [t.name for t in topics.values() if t.type == "sensor_msgs/msg/PointCloud2"
                          and t.name.rstrip("/").endswith("particles")]
            if not candidates:
                raise BagError(f"{reader.path}: no particles PointCloud2 topic; topics: "
                               f"{', '.join(sorted(topics)) or 'none'}")
            topic = sorted(candidates, key=len)[0]
        elif topic not in topics:
            raise BagError(f"{reader.path}: no topic {topic!r}; topics: "
                           f"{', '.join(sorted(topics))}")
        if sim_time_topic is None:
            sim_time_topic = topic.rstrip("/") + "/sim_time"
        wanted = [topic] + ([sim_time_topic] if sim_time_topic in topics else [])
        refs = {}
        clouds = []
        try:
            for message in reader.messages(topics=wanted):
                if message.topic == sim_time_topic:
                    ref = deserialize_message(message.data, TimeReference)
                    refs[time_msg_to_ns(ref.header.stamp)] = time_msg_to_ns(ref.time_ref)
                else:
                    clouds.append((message.log_time,
                                   deserialize_message(message.data, PointCloud2)))
        except BagReadError:
            pass  # the readable part
    finally:
        if reader is not bag:
            reader.close()
    frames, times, stamps, logs, frame_ids = [], [], [], [], []
    for log_time, cloud in clouds:
        stamp = time_msg_to_ns(cloud.header.stamp)
        sim_ns = refs.get(stamp, stamp)
        if start is not None and sim_ns < round(start * 1e9):
            continue
        if end is not None and sim_ns > round(end * 1e9):
            continue
        records = unpack_particles(cloud)
        if frames and len(records) != len(frames[0]):
            raise BagError(f"{getattr(reader, 'path', bag)}: topic {topic}: frame at simulated "
                           f"time {sim_ns} ns has {len(records)} particles, earlier frames "
                           f"{len(frames[0])}")
        frames.append(records)
        times.append(sim_ns)
        stamps.append(stamp)
        logs.append(log_time)
        frame_ids.append(cloud.header.frame_id)
    count = len(frames[0]) if frames else 0
    data = np.empty((len(frames), count, len(PARTICLE_FIELDS)), dtype=np.float32)
    for index, records in enumerate(frames):
        data[index] = records.view("<f4").reshape(count, len(PARTICLE_FIELDS))
    return ParticleFrames(data, tuple(PARTICLE_FIELDS), np.array(times, dtype=np.int64),
                          np.array(stamps, dtype=np.int64), np.array(logs, dtype=np.int64),
                          frame_ids)
