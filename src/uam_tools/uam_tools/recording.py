"""Reading ROS 2 recordings: rosbag2 (Jazzy) bag directories of MCAP files, or one MCAP file.

A recording is a **bag directory** as ``ros2 bag record -s mcap`` writes it: ``metadata.yaml``
and the storage files ``<name>_0.mcap``, ``<name>_1.mcap``, ... (``bag_format`` says what they
hold; ``bag_writer`` writes them). ``ros2 bag info/play DIR``, ``rosbags`` on the directory,
Foxglove and ``mcap-ros2-support`` on the files open it. The readers here
(``recording_info``, ``read_messages``, ``read_decoded``, ``topic_counts``) take a bag
directory or a single ``.mcap`` file, and read an unfinished recording (its recorder killed) as
far as it is on disk: a file without summary is scanned, a file that ends inside a record up to
that record, a file that ``metadata.yaml`` does not list yet is found by its name.
"""

import dataclasses
import os
import struct

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
import zstandard

from uam_tools import bag_format
from uam_tools.bag_format import message_definition  # noqa: F401 - part of this module's API

STATE_KEY = 'uam.state'           # custom_data: 'recording' until the recorder closes the bag
STARTS_KEY = 'uam.recorder_starts'


class RecordingError(ValueError):
    """A recording cannot be read or written; the message names the file and what is wrong."""


# What the mcap reader raises on a file that is not MCAP, truncated or corrupt.
_READ_ERRORS = (McapError, EOFError, ValueError, AssertionError, KeyError, IndexError,
                struct.error, zstandard.ZstdError)


# ---------------------------------------------------------------------------------- reading

@dataclasses.dataclass(frozen=True)
class TopicInfo:
    """One recorded topic.

    Attributes:
        type_name: schema name, ``'pkg/msg/Type'``.
        message_count: messages recorded on it.
        offered_qos_profiles: the channel's rosbag2 QoS YAML ('' if absent).
        type_hash: the channel's ``topic_type_hash`` (RIHS01; '' if absent).
    """

    type_name: str
    message_count: int
    offered_qos_profiles: str
    type_hash: str = ''


@dataclasses.dataclass(frozen=True)
class FileInfo:
    """One MCAP file of a recording.

    Attributes:
        path: the file.
        profile: MCAP header profile (``'ros2'``).
        topics: topic -> ``TopicInfo``.
        start_ns, end_ns: log times of the first and last message [ns] (0 when empty).
        metadata: metadata record name -> its str -> str map.
        complete: the file has its summary (it was closed); else the figures come from a scan.
        damage: what an incomplete file lacks or where it breaks ('' when complete).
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


@dataclasses.dataclass(frozen=True)
class RecordingInfo:
    """What a recording (a bag directory or one MCAP file) holds.

    Attributes:
        path: the bag directory or the file.
        profile: MCAP header profile of the (first) file.
        topics: topic -> ``TopicInfo`` over all files.
        start_ns, end_ns: log times of the first and last message [ns] (0 when empty).
        metadata: the MCAP metadata records of the first file (name -> str -> str).
        complete: every file has its summary and the recorder closed the bag; False for a
            recording whose recorder was killed (what is on disk is still readable).
        damage: why it is not complete ('' when complete).
        files: the ``FileInfo`` of every file, in order.
        custom_data: the bag's ``custom_data`` ({} for a single file).
        is_bag: a bag directory (with or without ``metadata.yaml``), not a single file.
    """

    path: str
    profile: str
    topics: dict
    start_ns: int
    end_ns: int
    metadata: dict
    complete: bool = True
    damage: str = ''
    files: tuple = ()
    custom_data: dict = dataclasses.field(default_factory=dict)
    is_bag: bool = False

    @property
    def message_count(self):
        return sum(t.message_count for t in self.topics.values())

    @property
    def duration_s(self):
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def recorder_starts(self):
        """How many recorders wrote the bag (1 + restarts)."""
        try:
            return int(self.custom_data.get(STARTS_KEY, 1))
        except ValueError:
            return 1


def _not_mcap(path, error):
    return RecordingError(f'recording {path}: not a readable MCAP file ({type(error).__name__}: '
                          f'{error})')


def _describe(error):
    return f'{type(error).__name__}: {error}' if str(error) else type(error).__name__


def _open_file(path):
    if not os.path.exists(path):
        raise FileNotFoundError(f'recording {path}: no such file or directory')
    try:
        return open(path, 'rb')
    except OSError as error:
        raise RecordingError(f'recording {path}: cannot open: {error.strerror or error}'
                             ) from error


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
        return reader, header, None, 'not closed: no footer'
    if summary is None or summary.statistics is None:
        return reader, header, None, 'not closed: no summary'
    return reader, header, summary, ''


def _scan(stream):
    """Records of the data section in file order, up to the first damage.

    Yields Schema, Channel, Message and Metadata records. Returns (through
    StopIteration.value) the damage text, '' if the data section ended cleanly.
    """
    stream.seek(0)
    try:
        for record in StreamReader(stream).records:
            if isinstance(record, (Schema, Channel, Message, Metadata)):
                yield record
            elif isinstance(record, (DataEnd, Footer)):
                return ''
    except EndOfFile:
        return 'the file ends inside a record'
    except _READ_ERRORS as error:
        return f'damaged record ({_describe(error)})'
    return ''


def _scan_messages(stream, wanted=None):
    """(schema, channel, message) of a file without summary, in file order; returns damage."""
    schemas, channels = {}, {}
    scan = _scan(stream)
    while True:
        try:
            record = next(scan)
        except StopIteration as stop:
            return stop.value
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None or (wanted is not None and channel.topic not in wanted):
                continue
            yield schemas.get(channel.schema_id), channel, record


def file_info(path):
    """``FileInfo`` of one MCAP file (scanned when it has no summary).

    Raises:
        FileNotFoundError: no such file.
        RecordingError: a directory, or not an MCAP file.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise RecordingError(f'recording {path}: is a directory, expected an .mcap file')
    with _open_file(path) as stream:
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
                    record = next(scan)
                except StopIteration as stop:
                    damage = f'{damage}; {stop.value}' if stop.value else damage
                    break
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Message):
                    counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                    time_ns = record.log_time
                    start_ns = time_ns if start_ns is None else min(start_ns, time_ns)
                    end_ns = time_ns if end_ns is None else max(end_ns, time_ns)
    topics = {}
    for channel_id, channel in channels.items():
        schema = schemas.get(channel.schema_id)
        topics[channel.topic] = TopicInfo(
            type_name=schema.name if schema is not None else '',
            message_count=counts.get(channel_id, 0),
            offered_qos_profiles=channel.metadata.get('offered_qos_profiles', ''),
            type_hash=channel.metadata.get('topic_type_hash', ''))
    return FileInfo(path=path, profile=header.profile, topics=topics, start_ns=start_ns or 0,
                    end_ns=end_ns or 0, metadata=metadata, complete=summary is not None,
                    damage=damage)


def bag_files(directory):
    """(storage files of a bag directory in order, its metadata or None, problems).

    The files are those ``metadata.yaml`` lists, then any ``<name>_<i>.mcap`` it does not list
    yet (a recorder killed between creating a file and listing it); without ``metadata.yaml``
    every ``.mcap`` file of the directory (a directory of loose recordings).

    Raises:
        RecordingError: the metadata is unreadable, or there is no storage file at all.
    """
    directory = os.fspath(directory)
    metadata_path = os.path.join(directory, bag_format.METADATA_FILE)
    name = os.path.basename(os.path.normpath(os.path.abspath(directory)))
    problems = []
    information = None
    listed = []
    if os.path.exists(metadata_path):
        try:
            with open(metadata_path, encoding='utf-8') as text:
                information = bag_format.parse_metadata(text.read(), metadata_path)
        except OSError as error:
            raise RecordingError(f'recording {directory}: cannot read {metadata_path}: '
                                 f'{error.strerror or error}') from error
        except bag_format.MetadataError as error:
            raise RecordingError(f'recording {directory}: {error}') from error
        if information['storage_identifier'] != bag_format.STORAGE_IDENTIFIER:
            raise RecordingError(f'recording {directory}: storage '
                                 f'{information["storage_identifier"]!r}; only mcap is read')
        for relative in information['relative_file_paths']:
            listed.append(os.path.basename(str(relative)))
        missing = [f for f in listed if not os.path.isfile(os.path.join(directory, f))]
        if missing:
            problems.append(f'files listed but missing: {", ".join(missing)}')
        listed = [f for f in listed if f not in missing]
        unlisted = sorted((bag_format.storage_file_index(f, name), f)
                          for f in os.listdir(directory)
                          if bag_format.storage_file_index(f, name) is not None
                          and f not in listed)
        if unlisted:
            problems.append(f'files not yet listed in {bag_format.METADATA_FILE}: '
                            f'{", ".join(f for _, f in unlisted)}')
        listed += [f for _, f in unlisted]
    else:
        loose = [f for f in os.listdir(directory) if f.endswith(bag_format.STORAGE_EXTENSION)]
        listed = sorted(loose, key=lambda f: (bag_format.storage_file_index(f, name) is None,
                                              bag_format.storage_file_index(f, name) or 0, f))
        if listed:
            problems.append(f'no {bag_format.METADATA_FILE}')
    if not listed:
        raise RecordingError(f'recording {directory}: not a bag (no {bag_format.METADATA_FILE} '
                             f'and no {bag_format.STORAGE_EXTENSION} file)')
    return [os.path.join(directory, f) for f in listed], information, problems


def recording_info(path):
    """What a recording holds: topics with types and counts, time range, files, completeness.

    Args:
        path: a bag directory (a run directory is one) or a single ``.mcap`` file.

    Raises:
        FileNotFoundError: no such file or directory.
        RecordingError: not a bag or not an MCAP file (the message names it).
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f'recording {path}: no such file or directory')
    if not os.path.isdir(path):
        info = file_info(path)
        return RecordingInfo(path=path, profile=info.profile, topics=info.topics,
                             start_ns=info.start_ns, end_ns=info.end_ns, metadata=info.metadata,
                             complete=info.complete, damage=info.damage, files=(info,))
    file_paths, information, problems = bag_files(path)
    files = tuple(file_info(f) for f in file_paths)
    custom_data = dict((information or {}).get('custom_data') or {})
    topics = {}
    for info in files:
        for topic, t in info.topics.items():
            known = topics.get(topic)
            topics[topic] = t if known is None else dataclasses.replace(
                known, message_count=known.message_count + t.message_count)
    with_messages = [f for f in files if f.message_count]
    reasons = list(problems)
    if custom_data.get(STATE_KEY, 'closed') != 'closed':
        reasons.insert(0, 'unfinished: the recorder did not close the bag (killed, or still '
                          'recording)')
    reasons += [f'{os.path.basename(f.path)}: {f.damage}' for f in files if not f.complete]
    return RecordingInfo(
        path=path, profile=files[0].profile, topics=topics,
        start_ns=min((f.start_ns for f in with_messages), default=0),
        end_ns=max((f.end_ns for f in with_messages), default=0), metadata=files[0].metadata,
        complete=not reasons, damage='; '.join(reasons), files=files, custom_data=custom_data,
        is_bag=True)


def topic_counts(path):
    """Messages per topic of a recording: ``{topic: count}``."""
    return {topic: info.message_count for topic, info in recording_info(path).topics.items()}


def _file_messages(path, wanted):
    """(topic, type, log time, data) of one file: log-time order, or file order if unfinished."""
    with _open_file(path) as stream:
        reader, _, summary, _ = _seeking_reader(path, stream)
        if summary is None:
            for schema, channel, message in _scan_messages(stream, wanted):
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


def read_messages(path, topics=None, allow_incomplete=False):
    """Messages of a recording, undecoded, file after file.

    Within a closed file the messages come in log-time order, within an unfinished one in file
    (arrival) order; the files of a bag follow each other in the order of the bag.

    Args:
        path: a bag directory or one ``.mcap`` file.
        topics: topic names to read (None: all).
        allow_incomplete: read an unfinished recording (its recorder was killed): every message
            on disk, up to any damage; without it such a recording raises.

    Yields:
        ``(topic, type_name, log_time_ns, cdr_bytes)``.

    Raises:
        FileNotFoundError: no such file or directory.
        RecordingError: not a bag or MCAP file, corrupt, or unfinished without
            ``allow_incomplete`` (the message names the recording).
    """
    path = os.fspath(path)
    info = recording_info(path)
    if not info.complete and not allow_incomplete:
        raise RecordingError(f'recording {path}: incomplete, {info.damage}; what is on disk can '
                             f'be read (allow_incomplete=True)')
    wanted = None if topics is None else set(topics)
    for file in info.files:
        yield from _file_messages(file.path, wanted)


def read_decoded(path, topics=None, allow_incomplete=False, on_undecodable=None):
    """Messages of a recording, deserialized with rclpy.

    Args: as ``read_messages``, and
        on_undecodable: called as ``on_undecodable(topic, type_name)`` for a message that does
            not decode with the installed definition of its type (a recording made with another
            version of uam_interfaces), which is then skipped; None: such a message raises
            RecordingError.

    Yields:
        ``(topic, log_time_ns, message)``; the message classes come from
        ``contract.message_class`` (the types must be installed).
    """
    from rclpy.serialization import deserialize_message

    from uam_common import contract

    classes = {}
    for topic, type_name, log_time_ns, data in read_messages(path, topics, allow_incomplete):
        if type_name not in classes:
            classes[type_name] = contract.message_class(type_name)
        try:
            message = deserialize_message(data, classes[type_name])
        except Exception as error:      # rclpy raises its RMWError for bytes of another layout
            if on_undecodable is None:
                raise RecordingError(
                    f'recording {path}: a {topic} message ({type_name}, log time '
                    f'{log_time_ns} ns) does not decode with the installed definition of its '
                    f'type ({error}); was it recorded with another version of uam_interfaces? '
                    'Its schema is in the recording (other tools read it from there)') from error
            on_undecodable(topic, type_name)
            continue
        yield topic, log_time_ns, message
