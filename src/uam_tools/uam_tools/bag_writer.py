"""Writing ROS 2 recordings as rosbag2 (Jazzy) bags of MCAP files, crash-safe. No node code.

``BagWriter`` writes a bag directory (``metadata.yaml`` and ``<name>_<i>.mcap`` files, split by
size or duration as ``ros2 bag record --max-bag-size/--max-bag-duration`` does);
``Ros2McapWriter`` writes one file. What the files and the metadata hold: ``bag_format``.

Crash safety (a writer killed with SIGKILL loses at most the last ``flush_period_s``):

- messages are buffered in an open chunk that is compressed and written when it reaches
  ``chunk_size`` bytes or is ``flush_period_s`` old, whichever comes first;
- the file is written only at such commits, each one ``pwrite`` of the new records followed
  by a DataEnd and a Footer without summary, over the previous end: between two commits the
  file is a complete MCAP file (readers scan it: ``rosbags``, ``mcap``, ``recording``);
- ``metadata.yaml`` is rewritten (atomically: temporary file, then rename) after every commit
  with the counts of what is on disk, and says ``custom_data: uam.state: recording`` until the
  bag is closed (``closed``);
- closing a file writes its summary (statistics, schemas, channels, chunk and metadata
  indexes), so a finished file is indexed like any rosbag2 MCAP file;
- a writer opened on a directory that holds a bag, with ``resume``, continues it in a new file
  (the next index), after repairing a file whose last write was cut (``repair_file``).
"""

import dataclasses
import io
import os
import struct
import tempfile
import time

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, IndexType, MCAP0_MAGIC, Writer

from uam_tools import bag_format
from uam_tools.bag_format import message_definition
from uam_tools.recording import file_info, RecordingError, STARTS_KEY, STATE_KEY

LIBRARY = 'uam_tools.recording'
CHUNK_SIZE = 1024 * 1024
FLUSH_PERIOD_S = 1.0


def _end_records():
    """DataEnd + Footer (no summary) + magic: what makes a file a complete MCAP file."""
    builder = RecordBuilder()
    DataEnd(data_section_crc=0).write(builder)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    return builder.end() + MCAP0_MAGIC


_END = _end_records()


def _pwrite_all(fd, data, offset):
    view = memoryview(data)
    while view:
        written = os.pwrite(fd, view, offset)
        view, offset = view[written:], offset + written


class _CommittedFile:
    """The output stream of the MCAP writer: written only at commits, each a valid MCAP file.

    The writer's records are held in memory; ``commit`` writes them with one ``pwrite``
    followed by ``_END``, at the place of the previous end, so a process killed between two
    commits leaves a complete file. The last commit (``final``) writes no end (the writer's
    summary and footer are the end) and truncates anything after it.
    """

    def __init__(self, path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._committed = 0
        self._pending = bytearray()

    def tell(self):
        return self._committed + len(self._pending)

    def write(self, data):
        self._pending += data
        return len(data)

    def flush(self):
        """Nothing: data reaches the file at ``commit``."""

    @property
    def has_pending(self):
        return bool(self._pending)

    @property
    def committed_bytes(self):
        return self._committed

    def commit(self, final=False):
        _pwrite_all(self._fd, bytes(self._pending) + (b'' if final else _END), self._committed)
        self._committed += len(self._pending)
        self._pending.clear()
        if final:
            os.ftruncate(self._fd, self._committed)
            os.fsync(self._fd)

    def close(self):
        os.close(self._fd)


def _create_parent(path):
    parent = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(parent, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as error:
        raise RecordingError(f'cannot write recording {path}: a part of {error.filename} exists '
                             f'and is not a directory') from error
    except OSError as error:
        raise RecordingError(f'cannot write recording {path}: cannot create its directory '
                             f'{error.filename or parent} ({error.strerror or error})') from error


class Ros2McapWriter:
    """Writes one ROS 2 MCAP file as rosbag2 does, crash-safe; a context manager that closes it.

    Example::

        with Ros2McapWriter('run_0.mcap') as writer:
            writer.add_topic('/uam/traffic', 'uam_interfaces/msg/Traffic', contract.STREAM)
            writer.write('/uam/traffic', cdr_bytes, log_time_ns)

    The file is a valid MCAP file (without summary until ``close``) after every flush; messages
    are on disk at the latest ``flush_period_s`` after they were written (checked at each
    ``write`` and ``poll``).
    """

    def __init__(self, path, chunk_size=CHUNK_SIZE, flush_period_s=FLUSH_PERIOD_S,
                 library=LIBRARY, clock=time.monotonic):
        """Create (truncate) ``path`` and write the MCAP header and the ``rosbag2`` record.

        Args:
            path: output file; missing parent directories are created.
            chunk_size: uncompressed size at which a chunk is written [bytes].
            flush_period_s: age at which an open chunk is written [s]; 0 = only by size.
            library: the library string of the MCAP header.
            clock: monotonic time source [s] (tests pass their own).

        Raises:
            RecordingError: the file cannot be created (the message names the path and why).
        """
        self.path = os.fspath(path)
        _create_parent(self.path)
        try:
            self._stream = _CommittedFile(self.path)
        except OSError as error:
            raise RecordingError(f'cannot write recording {self.path}: '
                                 f'{error.strerror or error}') from error
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD, index_types=IndexType.ALL)
        self._writer.start(profile=bag_format.PROFILE, library=library)
        self._flush_period_s = float(flush_period_s)
        self._clock = clock
        self._chunk_opened = None          # clock time of the oldest unflushed message
        self._schemas = {}                 # type name -> schema id
        self._channels = {}                # topic -> (channel id, type name)
        self._sequence = {}                # topic -> next sequence number
        self.qos_profiles = {}             # topic -> offered profiles (rosbag2 v9 dicts)
        self.counts = {}                   # topic -> messages written
        self.flushed_counts = {}           # topic -> messages on disk
        self.first_log_time_ns = None      # of the messages written
        self.last_log_time_ns = None
        self.flushed_first_ns = None       # of the messages on disk
        self.flushed_last_ns = None
        self.closed = False
        self._writer.add_metadata('rosbag2', {'ROS_DISTRO': bag_format.ros_distro()})
        self._stream.commit()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()
        return False

    @property
    def message_count(self):
        """Messages written so far, all topics."""
        return sum(self.counts.values())

    @property
    def flushed_message_count(self):
        """Messages on disk, all topics."""
        return sum(self.flushed_counts.values())

    @property
    def size_bytes(self):
        """Bytes on disk (the open chunk not counted, as rosbag2 counts a file's size)."""
        return self._stream.committed_bytes

    def add_topic(self, topic, type_name, qos, metadata=None):
        """Register a topic (channel) and its type (schema, once per type).

        Args:
            topic: absolute topic name, e.g. ``'/uam/traffic'``.
            type_name: ``'pkg/msg/Type'``.
            qos: the publisher's ``rclpy.qos.QoSProfile`` (stored as ``offered_qos_profiles``).
            metadata: extra channel metadata (str -> str).

        Returns:
            The channel id.

        Raises:
            ValueError: the topic is already registered with another type.
            LookupError: the type's definition is not installed.
        """
        if topic in self._channels:
            channel_id, known_type = self._channels[topic]
            if known_type != type_name:
                raise ValueError(f'topic {topic}: already recorded as {known_type}, '
                                 f'not {type_name}')
            return channel_id
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=bag_format.SCHEMA_ENCODING,
                data=message_definition(type_name).encode('utf-8'))
        profiles = [bag_format.qos_profile(qos)]
        channel_metadata = {'offered_qos_profiles': bag_format.qos_profiles_yaml(profiles),
                            'topic_type_hash': bag_format.type_description_hash(type_name)}
        channel_metadata.update(metadata or {})
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=bag_format.SERIALIZATION_FORMAT,
            schema_id=self._schemas[type_name], metadata=channel_metadata)
        self._channels[topic] = (channel_id, type_name)
        self._sequence[topic] = 0
        self.qos_profiles[topic] = profiles
        self.counts[topic] = 0
        self.flushed_counts[topic] = 0
        return channel_id

    def topic_type(self, topic):
        """The type name a topic was registered with."""
        return self._channels[topic][1]

    def write(self, topic, cdr_bytes, log_time_ns, publish_time_ns=None):
        """Append one serialized message (on disk within ``flush_period_s``).

        Args:
            topic: a topic registered with ``add_topic``.
            cdr_bytes: the CDR-serialized message, as received.
            log_time_ns: receive time [ns since the epoch of the recorder's clock].
            publish_time_ns: publish time [ns]; ``log_time_ns`` when None.

        Raises:
            KeyError: the topic was not registered.
        """
        try:
            channel_id, _ = self._channels[topic]
        except KeyError:
            raise KeyError(f'topic {topic}: not registered with add_topic') from None
        log_time_ns = int(log_time_ns)
        self._writer.add_message(
            channel_id=channel_id, log_time=log_time_ns, data=bytes(cdr_bytes),
            publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
            sequence=self._sequence[topic])
        self._sequence[topic] += 1
        self.counts[topic] += 1
        if self.first_log_time_ns is None or log_time_ns < self.first_log_time_ns:
            self.first_log_time_ns = log_time_ns
        if self.last_log_time_ns is None or log_time_ns > self.last_log_time_ns:
            self.last_log_time_ns = log_time_ns
        if self._chunk_opened is None:
            self._chunk_opened = self._clock()
        if self._stream.has_pending:           # the writer closed a full chunk
            self._commit()
        self.poll()

    def poll(self):
        """Flush the open chunk if it is ``flush_period_s`` old; True if something was written."""
        if (self._chunk_opened is not None and self._flush_period_s > 0
                and self._clock() - self._chunk_opened >= self._flush_period_s):
            self.flush()
            return True
        return False

    def flush(self):
        """Write the open chunk (and everything buffered) to the file now."""
        self._writer.flush()
        self._commit()

    def _commit(self):
        """Write what the writer buffered; every message written so far is then on disk."""
        self._stream.commit()
        self.flushed_counts = dict(self.counts)
        self.flushed_first_ns, self.flushed_last_ns = self.first_log_time_ns, self.last_log_time_ns
        self._chunk_opened = None

    def add_metadata(self, name, data):
        """Write a metadata record (str -> str), e.g. the recorder's settings."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._stream.commit()

    def close(self):
        """Write the open chunk, the summary and the footer, and close the file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
            self._stream.commit(final=True)
            self.flushed_counts = dict(self.counts)
            self.flushed_first_ns = self.first_log_time_ns
            self.flushed_last_ns = self.last_log_time_ns
        finally:
            self._stream.close()


# ------------------------------------------------------------------------------------- bags

@dataclasses.dataclass(frozen=True)
class BagTopic:
    """A topic a bag records: name, type and the QoS its publishers offer."""

    name: str
    type_name: str
    qos: object          # rclpy.qos.QoSProfile


def _atomic_write(path, text):
    directory = os.path.dirname(os.path.abspath(path))
    handle, temporary = tempfile.mkstemp(dir=directory, prefix='.metadata-', suffix='.yaml')
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as out:
            out.write(text)
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


class BagWriter:
    """Writes a rosbag2 bag directory, split by size or duration, crash-safe; a context manager.

    Example::

        with BagWriter('runs/x', [BagTopic('/uam/traffic', TRAFFIC_TYPE, contract.STREAM)],
                       max_bag_duration_s=60) as bag:
            bag.write('/uam/traffic', cdr_bytes, log_time_ns)

    Every topic gets a channel in every file (as rosbag2 does at a split). ``metadata.yaml`` is
    rewritten after every flush of the current file, at every split and at ``close``.
    """

    def __init__(self, directory, topics, max_bag_size_bytes=0, max_bag_duration_s=0.0,
                 flush_period_s=FLUSH_PERIOD_S, chunk_size=CHUNK_SIZE, resume=False,
                 custom_data=None, file_metadata=None, library=LIBRARY, clock=time.monotonic):
        """Create the bag (or continue it with ``resume``) and open its first new file.

        Args:
            directory: the bag directory; created if missing. Other files in it are left alone.
            topics: the ``BagTopic`` s to record.
            max_bag_size_bytes: split when the current file reaches this size [bytes]; 0 = never.
            max_bag_duration_s: split when the current file spans this much log time [s];
                0 = never.
            flush_period_s, chunk_size: as ``Ros2McapWriter``.
            resume: if the directory already holds a bag, continue it in a new file (else that
                is an error, as for ``ros2 bag record``).
            custom_data: str -> str for ``metadata.yaml``'s ``custom_data``.
            file_metadata: name -> (str -> str) metadata records written into every file.
            library: the MCAP header's library string.
            clock: monotonic time source [s].

        Raises:
            RecordingError: the directory cannot be created or written, or already holds a bag
                and ``resume`` is False.
        """
        self.directory = os.fspath(directory)
        self.name = os.path.basename(os.path.normpath(os.path.abspath(self.directory)))
        self.metadata_path = os.path.join(self.directory, bag_format.METADATA_FILE)
        if os.path.exists(self.directory) and not os.path.isdir(self.directory):
            raise RecordingError(f'cannot write recording {self.directory}: it exists and is '
                                 f'not a directory')
        _create_parent(os.path.join(self.directory, bag_format.METADATA_FILE))
        self._topics = list({t.name: t for t in topics}.values())
        self._max_size = int(max_bag_size_bytes)
        self._max_duration_ns = int(float(max_bag_duration_s) * 1e9)
        self._file_options = {'chunk_size': chunk_size, 'flush_period_s': flush_period_s,
                                  'library': library, 'clock': clock}
        self._file_metadata = dict(file_metadata or {})
        self.custom_data = {}
        self._closed_files = []           # (relative path, first, last, count, counts by topic)
        self._extra_topics = {}           # topic -> TopicInfo of the files of earlier recorders
        self._written = {}                # topic -> messages of this writer's closed files
        existing = self._existing_files()
        starts = 1
        if existing:
            if not resume:
                raise RecordingError(
                    f'cannot write recording {self.directory}: it already holds a bag '
                    f'({", ".join(existing)}); choose another output, or resume it')
            starts = self._adopt(existing) + 1
        self.custom_data.update({str(k): str(v) for k, v in (custom_data or {}).items()})
        self.custom_data[STATE_KEY] = 'recording'
        self.custom_data[STARTS_KEY] = str(starts)
        self.splits = 0
        self.closed = False
        self._index = self._next_index(existing)
        self._file = None
        self._open_file()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()
        return False

    # -- existing bag ----------------------------------------------------------------------

    def _existing_files(self):
        """Storage files of a bag already in the directory (listed or left unlisted), in order."""
        listed = []
        if os.path.exists(self.metadata_path):
            try:
                with open(self.metadata_path, encoding='utf-8') as text:
                    information = bag_format.parse_metadata(text.read(), self.metadata_path)
                listed = [os.path.basename(p) for p in information['relative_file_paths']]
                self.custom_data = dict(information.get('custom_data') or {})
            except (OSError, bag_format.MetadataError):
                listed = []
        found = sorted((bag_format.storage_file_index(f, self.name), f)
                       for f in os.listdir(self.directory)
                       if bag_format.storage_file_index(f, self.name) is not None)
        names = list(listed) + [f for _, f in found if f not in listed]
        return [f for f in names if os.path.isfile(os.path.join(self.directory, f))]

    def _adopt(self, existing):
        """Take the files of an earlier recorder into this bag; returns its start count."""
        for name in existing:
            path = os.path.join(self.directory, name)
            repair_file(path)
            finish_file(path)
            info = file_info(path)
            counts = {topic: t.message_count for topic, t in info.topics.items()}
            self._closed_files.append((name, info.start_ns, info.end_ns, info.message_count,
                                       counts))
            for topic, t in info.topics.items():
                self._extra_topics.setdefault(topic, t)
        try:
            return int(self.custom_data.get(STARTS_KEY, '1'))
        except ValueError:
            return 1

    def _next_index(self, existing):
        indexes = [bag_format.storage_file_index(f, self.name) for f in existing]
        return 1 + max((i for i in indexes if i is not None), default=len(existing) - 1)

    # -- writing ---------------------------------------------------------------------------

    def _open_file(self):
        path = os.path.join(self.directory, bag_format.storage_file_name(self.name, self._index))
        self._file = Ros2McapWriter(path, **self._file_options)
        for name, data in self._file_metadata.items():
            self._file.add_metadata(name, data)
        for topic in self._topics:
            self._file.add_topic(topic.name, topic.type_name, topic.qos)
        self.write_metadata()

    @property
    def current_file(self):
        """Path of the file being written."""
        return self._file.path

    @property
    def files(self):
        """Relative paths of the bag's files, in order."""
        current = [] if self.closed else [os.path.basename(self._file.path)]
        return [f[0] for f in self._closed_files] + current

    @property
    def counts(self):
        """Messages written by this writer per topic (all its files)."""
        total = dict(self._written)
        for topic, count in self._file.counts.items():
            total[topic] = total.get(topic, 0) + count
        return total

    @property
    def message_count(self):
        return sum(self.counts.values())

    def _split_due(self, log_time_ns):
        if self._file.message_count == 0:
            return False
        if self._max_size and self._file.size_bytes >= self._max_size:
            return True
        return bool(self._max_duration_ns and self._file.first_log_time_ns is not None
                    and log_time_ns - self._file.first_log_time_ns >= self._max_duration_ns)

    def split(self):
        """Close the current file and continue in the next one."""
        self._file.close()
        self._closed_files.append(self._file_entry(self._file))
        for topic, count in self._file.counts.items():
            self._written[topic] = self._written.get(topic, 0) + count
        self._index += 1
        self.splits += 1
        self._open_file()

    @staticmethod
    def _file_entry(writer):
        return (os.path.basename(writer.path), writer.flushed_first_ns or 0,
                writer.flushed_last_ns or 0, writer.flushed_message_count,
                dict(writer.flushed_counts))

    def write(self, topic, cdr_bytes, log_time_ns, publish_time_ns=None):
        """Append one message to the current file, splitting first if the file is full."""
        if self._split_due(int(log_time_ns)):
            self.split()
        flushed = self._file.flushed_message_count
        self._file.write(topic, cdr_bytes, log_time_ns, publish_time_ns)
        if self._file.flushed_message_count != flushed:
            self.write_metadata()

    def poll(self):
        """Flush the current file if its open chunk is due; True if something was written."""
        if self._file.poll():
            self.write_metadata()
            return True
        return False

    def flush(self):
        """Write everything buffered to disk now, and the metadata."""
        self._file.flush()
        self.write_metadata()

    def set_custom_data(self, key, value):
        """Set a ``custom_data`` entry (written with the next metadata)."""
        self.custom_data[str(key)] = str(value)

    def metadata(self):
        """The bag's ``metadata.yaml`` content (a dict) for what is on disk now."""
        files = list(self._closed_files)
        if not self.closed:
            files.append(self._file_entry(self._file))
        totals = {}
        for *_, counts in files:
            for topic, count in counts.items():
                totals[topic] = totals.get(topic, 0) + count
        topics = [(t.name, t.type_name, [bag_format.qos_profile(t.qos)],
                   bag_format.type_description_hash(t.type_name), totals.get(t.name, 0))
                  for t in self._topics]
        recorded = {t.name for t in self._topics}
        for name, info in self._extra_topics.items():
            if name not in recorded:
                profiles = bag_format.parse_offered_qos_profiles(info.offered_qos_profiles)
                topics.append((name, info.type_name, profiles, info.type_hash,
                               totals.get(name, 0)))
        return bag_format.bag_metadata(topics, [f[:4] for f in files], self.custom_data)

    def write_metadata(self):
        """Rewrite ``metadata.yaml`` atomically."""
        _atomic_write(self.metadata_path, bag_format.dump_metadata(self.metadata()))

    def close(self):
        """Close the current file (summary, footer), mark the bag closed (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self._file.close()
        self._closed_files.append(self._file_entry(self._file))
        self.custom_data[STATE_KEY] = 'closed'
        self.write_metadata()


# -------------------------------------------------------------------------- repairing a file

_OPCODES = frozenset(range(0x01, 0x10))
_OP_FOOTER, _OP_CHUNK, _OP_DATA_END = 0x02, 0x06, 0x0F
_FOOTER_TAIL = 37            # footer record (1 + 8 + 20) + magic (8)


def _valid_end(stream, size):
    if size < 8 + _FOOTER_TAIL:
        return False
    stream.seek(size - _FOOTER_TAIL)
    tail = stream.read(_FOOTER_TAIL)
    return tail[-8:] == MCAP0_MAGIC and tail[:9] == struct.pack('<BQ', _OP_FOOTER, 20)


def repair_file(path):
    """Make a cut MCAP file whole again: truncate it after its last whole record, end it.

    A file whose last write was cut (its process killed inside the write) ends inside a record;
    it is truncated there and a DataEnd and Footer (no summary) are appended, so every reader
    opens it again. A file that ends properly is not touched.

    Returns:
        True if the file was repaired.

    Raises:
        RecordingError: not an MCAP file, or it cannot be written.
    """
    path = os.fspath(path)
    try:
        with open(path, 'r+b') as stream:
            size = stream.seek(0, os.SEEK_END)
            stream.seek(0)
            if stream.read(8) != MCAP0_MAGIC:
                raise RecordingError(f'recording {path}: not an MCAP file (no magic)')
            offset = 8
            while True:
                stream.seek(offset)
                head = stream.read(9)
                if len(head) < 9:
                    break
                opcode, length = struct.unpack('<BQ', head)
                end = offset + 9 + length
                if (opcode not in _OPCODES or opcode == _OP_FOOTER or end > size
                        or (opcode == _OP_CHUNK and length < 40)):
                    break
                if opcode == _OP_DATA_END:
                    if _valid_end(stream, size):
                        return False
                    break
                offset = end
            stream.truncate(offset)
            stream.seek(offset)
            stream.write(_END)
            return True
    except OSError as error:
        raise RecordingError(f'recording {path}: cannot repair: {error.strerror or error}'
                             ) from error




def _walk(stream, size):
    """(opcode, record offset, body length) of the whole records of the data section.

    Leaves the stream at the body of the record yielded (so a caller may read it).
    """
    offset = 8
    while True:
        stream.seek(offset)
        head = stream.read(9)
        if len(head) < 9:
            return
        opcode, length = struct.unpack('<BQ', head)
        if opcode not in _OPCODES or opcode == _OP_FOOTER or offset + 9 + length > size:
            return
        yield opcode, offset, length
        if opcode == _OP_DATA_END:
            return
        offset += 9 + length


def finish_file(path):
    """Give an MCAP file without summary (its writer was killed) the summary a close writes.

    Rebuilds, from the records of the data section, the schemas, channels, statistics, chunk
    indexes and metadata indexes, and writes them with a footer after the DataEnd, so the file
    is indexed like a closed one. Call ``repair_file`` first for a file that may be cut.

    Returns:
        True if a summary was written; False if the file has one already.

    Raises:
        RecordingError: not an MCAP file, or it cannot be written.
    """
    path = os.fspath(path)
    schemas, channels, chunk_indexes, metadata_indexes = {}, {}, [], []
    counts, times = {}, []
    data_end = None
    try:
        with open(path, 'r+b') as stream:
            size = stream.seek(0, os.SEEK_END)
            stream.seek(0)
            if stream.read(8) != MCAP0_MAGIC:
                raise RecordingError(f'recording {path}: not an MCAP file (no magic)')
            chunk_index = None
            for opcode, offset, length in _walk(stream, size):
                if opcode != Opcode.MESSAGE_INDEX:
                    chunk_index = None
                if opcode == _OP_DATA_END:
                    data_end = offset
                elif opcode == Opcode.METADATA:
                    name = Metadata.read(ReadDataStream(io.BytesIO(stream.read(length)))).name
                    metadata_indexes.append(MetadataIndex(offset=offset, length=9 + length,
                                                          name=name))
                elif opcode == Opcode.MESSAGE_INDEX and chunk_index is not None:
                    channel_id = struct.unpack('<H', stream.read(2))[0]
                    chunk_index.message_index_offsets[channel_id] = offset
                    chunk_index.message_index_length = (
                        offset + 9 + length - chunk_index.chunk_start_offset
                        - chunk_index.chunk_length)
                elif opcode == Opcode.CHUNK:
                    chunk = Chunk.read(ReadDataStream(io.BytesIO(stream.read(length))))
                    for record in breakup_chunk(chunk):
                        if isinstance(record, Schema):
                            schemas[record.id] = record
                        elif isinstance(record, Channel):
                            channels[record.id] = record
                        elif isinstance(record, Message):
                            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                            times.append(record.log_time)
                    chunk_index = ChunkIndex(
                        message_start_time=chunk.message_start_time,
                        message_end_time=chunk.message_end_time, chunk_start_offset=offset,
                        chunk_length=9 + length, message_index_offsets={},
                        message_index_length=0, compression=chunk.compression,
                        compressed_size=len(chunk.data), uncompressed_size=chunk.uncompressed_size)
                    chunk_indexes.append(chunk_index)
            if data_end is None:
                raise RecordingError(f'recording {path}: no DataEnd record (repair it first)')
            if _valid_end(stream, size):
                stream.seek(size - _FOOTER_TAIL + 9)
                if struct.unpack('<Q', stream.read(8))[0] != 0:
                    return False                      # it has a summary
            summary_start = data_end + 9 + 4
            builder = RecordBuilder()
            offsets = []

            def group(opcode, items):
                start = builder.count
                for item in items:
                    item.write(builder)
                offsets.append(SummaryOffset(group_opcode=opcode,
                                             group_start=summary_start + start,
                                             group_length=builder.count - start))

            group(Opcode.SCHEMA, schemas.values())
            group(Opcode.CHANNEL, channels.values())
            group(Opcode.STATISTICS, [Statistics(
                attachment_count=0, channel_count=len(channels), channel_message_counts=counts,
                chunk_count=len(chunk_indexes), message_count=len(times),
                message_end_time=max(times, default=0), message_start_time=min(times, default=0),
                metadata_count=len(metadata_indexes), schema_count=len(schemas))])
            group(Opcode.CHUNK_INDEX, chunk_indexes)
            group(Opcode.METADATA_INDEX, metadata_indexes)
            summary_offset_start = summary_start + builder.count
            for summary_offset in offsets:
                summary_offset.write(builder)
            summary = builder.end()
            end = RecordBuilder()
            Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                   summary_crc=0).write(end)
            stream.seek(summary_start)
            stream.write(summary + end.end() + MCAP0_MAGIC)
            stream.truncate()
            return True
    except OSError as error:
        raise RecordingError(f'recording {path}: cannot finish: {error.strerror or error}'
                             ) from error
