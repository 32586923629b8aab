"""ROS 2 MCAP recordings in the rosbag2 layout: write, read, decode, summarise. No node code.

Layout written (what ``ros2 bag record -s mcap`` writes, so rosbag2, Foxglove, ``rosbags`` and
``mcap-ros2-support`` open it):

- header profile ``ros2``;
- one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data the type's
  ``.msg`` text followed, for every nested type (recursively, once each), by a line of 80 ``=``,
  ``MSG: pkg/Type`` and that type's ``.msg`` text;
- one channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles`` (the
  rosbag2 YAML of the publisher QoS; rosbag2 reads it to choose the QoS of ``ros2 bag play``);
- messages: the CDR bytes as received, ``log_time`` = receive time [ns], ``publish_time`` =
  publisher's source timestamp when known [ns];
- zstd-compressed chunks with message indexes, then a summary (statistics, schemas, channels,
  chunk indexes, metadata indexes) and footer, written when the file is closed.

The ``.msg`` texts are read from the ament index (``share/<pkg>/msg/<Type>.msg``), so the
definitions always match the installed interfaces.
"""

import dataclasses
import functools
import os
import re
import struct

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader, NonSeekingReader
from mcap.writer import CompressionType, IndexType, Writer
import zstandard

from uam_common import contract

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
SEPARATOR = '=' * 80
LIBRARY = 'uam_tools.recording'

_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))


class RecordingError(ValueError):
    """A recording cannot be read or written; the message names the file and what is wrong."""


# What the mcap reader raises on a file that is not MCAP, truncated or corrupt.
_READ_ERRORS = (McapError, EOFError, ValueError, AssertionError, KeyError, IndexError,
                struct.error, zstandard.ZstdError)


def _split_type(type_name):
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``('pkg', 'Type')``."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f'message type {type_name!r}: expected "pkg/msg/Type" or "pkg/Type"')


@functools.cache
def _msg_text(package, name):
    """The installed ``.msg`` text of ``package/name``."""
    try:
        share = get_package_share_directory(package)
    except (PackageNotFoundError, ValueError) as error:
        raise LookupError(f'message type {package}/{name}: package {package!r} is not in the '
                          f'ament index (is the workspace sourced?)') from error
    path = os.path.join(share, 'msg', f'{name}.msg')
    try:
        with open(path, encoding='utf-8') as msg_file:
            return msg_file.read()
    except OSError as error:
        raise LookupError(f'message type {package}/{name}: no definition at {path}') from error


def _nested_types(package, text):
    """Message types (``(pkg, Type)``) of the fields of a ``.msg`` text, in field order."""
    nested = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        base = re.sub(r'\[.*\]$', '', field_type)   # T[], T[3], T[<=3]
        base = re.sub(r'<=\d+$', '', base)         # string<=10
        if base in _PRIMITIVES:
            continue
        if '/' in base:
            nested.append(_split_type(base))
        else:
            nested.append((package, base))          # same-package reference
    return nested


@functools.cache
def message_definition(type_name):
    """Full ``ros2msg`` schema text of a message type, as rosbag2 stores it in MCAP.

    Args:
        type_name: ``'pkg/msg/Type'`` (or ``'pkg/Type'``), e.g. ``'uam_interfaces/msg/Traffic'``.

    Returns:
        The type's ``.msg`` text, then for every nested type used (depth first, each once) a
        line of 80 ``=``, a line ``MSG: pkg/Type`` and that type's ``.msg`` text.

    Raises:
        LookupError: the type or one of its nested types has no installed ``.msg`` file (the
            message names the type and the path searched).
    """
    package, name = _split_type(type_name)
    root_text = _msg_text(package, name)
    parts = [root_text if root_text.endswith('\n') else root_text + '\n']
    seen = {(package, name)}
    pending = list(reversed(_nested_types(package, root_text)))
    while pending:
        dep = pending.pop()
        if dep in seen:
            continue
        seen.add(dep)
        text = _msg_text(*dep)
        parts.append(f'{SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n')
        parts.append(text if text.endswith('\n') else text + '\n')
        pending.extend(reversed(_nested_types(dep[0], text)))
    return ''.join(parts)


class Ros2McapWriter:
    """Writes a ROS 2 MCAP file in the rosbag2 layout; a context manager whose exit finishes it.

    Example::

        with Ros2McapWriter('run.mcap') as writer:
            writer.add_topic('/uam/traffic', 'uam_interfaces/msg/Traffic', contract.STREAM)
            writer.write('/uam/traffic', cdr_bytes, log_time_ns)

    Nothing is readable by index until ``close()`` (or the ``with`` exit) wrote the summary and
    footer; messages are buffered in the open chunk (at most ``chunk_size`` bytes) until then.
    """

    def __init__(self, path, chunk_size=1024 * 1024, library=LIBRARY):
        """Create (truncate) ``path`` and write the MCAP header.

        Args:
            path: output file; missing parent directories are created.
            chunk_size: uncompressed chunk size before a chunk is compressed and written [bytes].
            library: the library string of the MCAP header.

        Raises:
            RecordingError: the file cannot be created (the message names the path and why).
        """
        self.path = os.fspath(path)
        parent = os.path.dirname(os.path.abspath(self.path))
        try:
            os.makedirs(parent, exist_ok=True)
        except FileExistsError as error:
            raise RecordingError(f'cannot write recording {self.path}: {error.filename} exists '
                                 f'and is not a directory') from error
        except OSError as error:
            raise RecordingError(f'cannot write recording {self.path}: cannot create its '
                                 f'directory {error.filename or parent} '
                                 f'({error.strerror or error})') from error
        try:
            self._stream = open(self.path, 'wb')
        except OSError as error:
            raise RecordingError(f'cannot write recording {self.path}: {error.strerror or error}'
                                 ) from error
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD, index_types=IndexType.ALL)
        self._writer.start(profile=PROFILE, library=library)
        self._schemas = {}        # type name -> schema id
        self._channels = {}       # topic -> (channel id, type name)
        self._sequence = {}       # topic -> next sequence number
        self.counts = {}          # topic -> messages written
        self.closed = False

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()
        return False

    @property
    def message_count(self):
        """Messages written so far, all topics."""
        return sum(self.counts.values())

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
                name=type_name, encoding=SCHEMA_ENCODING,
                data=message_definition(type_name).encode('utf-8'))
        channel_metadata = {'offered_qos_profiles': contract.qos_to_rosbag2_yaml(qos)}
        channel_metadata.update(metadata or {})
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=self._schemas[type_name],
            metadata=channel_metadata)
        self._channels[topic] = (channel_id, type_name)
        self._sequence[topic] = 0
        self.counts[topic] = 0
        return channel_id

    def write(self, topic, cdr_bytes, log_time_ns, publish_time_ns=None):
        """Append one serialized message.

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

    def add_metadata(self, name, data):
        """Write a metadata record (str -> str), e.g. the scenario or the recorder's settings."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def close(self):
        """Write the open chunk, the summary and the footer, and close the file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()


@dataclasses.dataclass(frozen=True)
class TopicInfo:
    """One recorded topic.

    Attributes:
        type_name: schema name, ``'pkg/msg/Type'``.
        message_count: messages recorded on it.
        offered_qos_profiles: the channel's rosbag2 QoS YAML ('' if absent).
    """

    type_name: str
    message_count: int
    offered_qos_profiles: str


@dataclasses.dataclass(frozen=True)
class RecordingInfo:
    """What a recording holds.

    Attributes:
        path: the file.
        profile: MCAP header profile (``'ros2'`` for the rosbag2 layout).
        topics: topic -> ``TopicInfo``.
        start_ns, end_ns: log times of the first and last message [ns] (0 when empty).
        metadata: metadata record name -> its str -> str map.
        complete: False when the file has no readable summary and footer (a recorder that was
            killed): then the figures come from a scan of the messages before the damage.
        damage: what was wrong with an incomplete file ('' when complete).
    """

    path: str
    profile: str
    topics: dict
    start_ns: int
    end_ns: int
    metadata: dict
    complete: bool = True
    damage: str = ''

    @property
    def message_count(self):
        return sum(t.message_count for t in self.topics.values())

    @property
    def duration_s(self):
        return (self.end_ns - self.start_ns) * 1e-9


def _open(path):
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f'recording {path}: no such file')
    if os.path.isdir(path):
        raise RecordingError(f'recording {path}: is a directory, expected an .mcap file')
    try:
        return open(path, 'rb')
    except OSError as error:
        raise RecordingError(f'recording {path}: cannot open: {error.strerror or error}'
                             ) from error


def _not_mcap(path, error):
    return RecordingError(f'recording {path}: not a readable MCAP file ({type(error).__name__}: '
                          f'{error})')


def _describe(error):
    return f'{type(error).__name__}: {error}' if str(error) else type(error).__name__


def _seeking_reader(path, stream):
    """(reader, header, summary or None, damage) of an open file; RecordingError if not MCAP."""
    try:
        reader = make_reader(stream)
        header = reader.get_header()
    except _READ_ERRORS as error:
        raise _not_mcap(path, error) from error
    try:
        summary = reader.get_summary()
    except _READ_ERRORS:
        return reader, header, None, 'no summary or footer'
    if summary is None or summary.statistics is None:
        return reader, header, None, 'no summary statistics'
    return reader, header, summary, ''


def _scan(stream):
    """Messages in file order up to the first damage: yields (schema, channel, message).

    Returns (through StopIteration.value) the damage text, '' if the file ended cleanly.
    """
    stream.seek(0)
    try:
        yield from NonSeekingReader(stream).iter_messages(log_time_order=False)
    except EndOfFile:
        return 'the file ends inside a record'
    except _READ_ERRORS as error:
        return f'damaged record ({_describe(error)})'
    return ''


def recording_info(path):
    """Summary of a recording: profile, topics with types and counts, time range, metadata.

    A file without a readable summary (a recorder that was killed) is scanned up to the first
    damage instead, and reported with ``complete=False``.

    Raises:
        FileNotFoundError: no such file.
        RecordingError: not an MCAP file (the message names the file).
    """
    path = os.fspath(path)
    with _open(path) as stream:
        reader, header, summary, damage = _seeking_reader(path, stream)
        if summary is not None:
            try:
                metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            except _READ_ERRORS as error:
                raise _not_mcap(path, error) from error
            counts = dict(summary.statistics.channel_message_counts)
            channels, schemas = summary.channels, summary.schemas
            start_ns = summary.statistics.message_start_time
            end_ns = summary.statistics.message_end_time
        else:
            counts, channels, schemas, metadata = {}, {}, {}, {}
            start_ns = end_ns = None
            scan = _scan(stream)
            while True:
                try:
                    schema, channel, message = next(scan)
                except StopIteration as stop:
                    damage = f'{damage}; {stop.value}' if stop.value else damage
                    break
                channels[channel.id] = channel
                if schema is not None:
                    schemas[schema.id] = schema
                counts[channel.id] = counts.get(channel.id, 0) + 1
                start_ns = message.log_time if start_ns is None else min(start_ns,
                                                                         message.log_time)
                end_ns = message.log_time if end_ns is None else max(end_ns, message.log_time)
    topics = {}
    for channel_id, channel in channels.items():
        schema = schemas.get(channel.schema_id)
        topics[channel.topic] = TopicInfo(
            type_name=schema.name if schema is not None else '',
            message_count=counts.get(channel_id, 0),
            offered_qos_profiles=channel.metadata.get('offered_qos_profiles', ''))
    return RecordingInfo(path=path, profile=header.profile, topics=topics,
                         start_ns=start_ns or 0, end_ns=end_ns or 0, metadata=metadata,
                         complete=summary is not None, damage=damage)


def topic_counts(path):
    """Messages per topic of a recording (from its summary): ``{topic: count}``."""
    return {topic: info.message_count for topic, info in recording_info(path).topics.items()}


def read_messages(path, topics=None, allow_incomplete=False):
    """Messages of a recording in log-time order, undecoded.

    Args:
        path: the .mcap file.
        topics: topic names to read (None: all).
        allow_incomplete: for a file without summary (a recorder that was killed), yield the
            messages before the damage in file order (the recorder's arrival order) instead of
            raising.

    Yields:
        ``(topic, type_name, log_time_ns, cdr_bytes)``.

    Raises:
        FileNotFoundError: no such file.
        RecordingError: not an MCAP file, corrupt, or incomplete without ``allow_incomplete``
            (the message names the file).
    """
    path = os.fspath(path)
    wanted = None if topics is None else set(topics)
    with _open(path) as stream:
        reader, _, summary, damage = _seeking_reader(path, stream)
        if summary is None:
            if not allow_incomplete:
                raise RecordingError(f'recording {path}: incomplete, {damage} (was the recorder '
                                     f'killed?); only the messages before the damage can be '
                                     f'read (allow_incomplete=True)')
            for schema, channel, message in _scan(stream):
                if wanted is None or channel.topic in wanted:
                    yield (channel.topic, schema.name if schema is not None else '',
                           message.log_time, message.data)
            return
        try:
            messages = reader.iter_messages(topics=None if wanted is None else list(wanted),
                                            log_time_order=True)
            for schema, channel, message in messages:
                yield (channel.topic, schema.name if schema is not None else '',
                       message.log_time, message.data)
        except _READ_ERRORS as error:
            raise _not_mcap(path, error) from error


def read_decoded(path, topics=None, allow_incomplete=False):
    """Messages of a recording in log-time order, deserialized with rclpy.

    Args: as ``read_messages``.

    Yields:
        ``(topic, log_time_ns, message)``; the message classes come from
        ``contract.message_class`` (the types must be installed).
    """
    from rclpy.serialization import deserialize_message

    classes = {}
    for topic, type_name, log_time_ns, data in read_messages(path, topics, allow_incomplete):
        if type_name not in classes:
            classes[type_name] = contract.message_class(type_name)
        yield topic, log_time_ns, deserialize_message(data, classes[type_name])
