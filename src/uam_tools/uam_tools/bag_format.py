"""The rosbag2 (ROS 2 Jazzy) bag format, as data: definitions, type hashes, QoS, metadata.yaml.

No file I/O beyond reading the installed interface files; ``recording`` writes and reads bags
with these. What rosbag2 Jazzy writes, and so what is written here:

- a bag is a directory: ``metadata.yaml`` plus one or more storage files
  ``<directory name>_<index>.mcap`` (index from 0, a new file at every split);
- ``metadata.yaml`` is version 9 (``rosbag2_bagfile_information``): storage identifier ``mcap``,
  duration and starting time [ns], message count, ``topics_with_message_count`` (each topic's
  name, type, serialization format ``cdr``, ``offered_qos_profiles`` as a YAML sequence with
  the policies by name, ``type_description_hash``), compression format and mode (empty: the
  MCAP chunks are compressed inside the storage), ``relative_file_paths``, ``files`` (path,
  starting time, duration, message count each), ``custom_data`` (str -> str) and ``ros_distro``;
- in every MCAP file each channel carries ``offered_qos_profiles`` (the same sequence, as YAML
  text) and ``topic_type_hash``; a metadata record ``rosbag2`` holds ``ROS_DISTRO``.

Version 9 writes QoS policies by name (``keep_last``, ``reliable``, ``transient_local``, ...)
where version 8 wrote the rmw enum integers (ros2/rosbag2 pull request 1476, released in Jazzy);
readers of both versions are accepted by ``qos_from_profile``. The type description hash is
RIHS01 as rosidl computes it; the generated ``share/<pkg>/msg/<Type>.json`` of every interface
holds it, so it is read from there rather than recomputed.
"""

import functools
import json
import os
import re
import textwrap

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
import yaml

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
STORAGE_EXTENSION = '.mcap'
SERIALIZATION_FORMAT = 'cdr'
PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
SEPARATOR = '=' * 80
DEFAULT_ROS_DISTRO = 'jazzy'

# rmw's RMW_DURATION_INFINITE as rosbag2 writes it (sec, nsec): what the middleware reports for a
# publisher whose deadline, lifespan or liveliness lease is left unset.
INFINITE_SEC_NSEC = (9223372036, 854775807)
# Durations older bags use for "infinite" (Foxy's Fast DDS, Cyclone DDS, Connext); read as such.
_LEGACY_INFINITE = {(2147483647, 4294967295), (9223372036, 854775807), (2147483647, 2147483647)}

_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))


class _IndentedDumper(yaml.SafeDumper):
    """Block sequences indented under their key, as yaml-cpp (rosbag2) writes them."""

    def increase_indent(self, flow=False, indentless=False):
        return super().increase_indent(flow, False)


def ros_distro():
    """The ROS distribution written into bags: ``$ROS_DISTRO``, else ``'jazzy'`` (the wheels)."""
    return os.environ.get('ROS_DISTRO') or DEFAULT_ROS_DISTRO


def split_type(type_name):
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``('pkg', 'Type')``."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f'message type {type_name!r}: expected "pkg/msg/Type" or "pkg/Type"')


def _interface_file(package, name, extension):
    try:
        share = get_package_share_directory(package)
    except (PackageNotFoundError, ValueError) as error:
        raise LookupError(f'message type {package}/{name}: package {package!r} is not in the '
                          f'ament index (is the workspace sourced?)') from error
    return os.path.join(share, 'msg', f'{name}{extension}')


@functools.cache
def _msg_text(package, name):
    """The installed ``.msg`` text of ``package/name``."""
    path = _interface_file(package, name, '.msg')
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
            nested.append(split_type(base))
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
    package, name = split_type(type_name)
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


@functools.cache
def type_description_hash(type_name):
    """The RIHS01 type description hash of a message type, '' when the interface has none.

    Read from the ``share/<pkg>/msg/<Type>.json`` that rosidl generates for every interface
    (ROS 2 Iron and later), the same hash ``rclpy`` reports for the topic's endpoints.

    Args:
        type_name: ``'pkg/msg/Type'``.

    Returns:
        e.g. ``'RIHS01_df668c74...'`` for ``std_msgs/msg/String``.
    """
    package, name = split_type(type_name)
    try:
        path = _interface_file(package, name, '.json')
        with open(path, encoding='utf-8') as description_file:
            description = json.load(description_file)
    except (LookupError, OSError, ValueError):
        return ''
    full_name = f'{package}/msg/{name}'
    for entry in description.get('type_hashes', ()):
        if entry.get('type_name') == full_name:
            return str(entry.get('hash_string', ''))
    return ''


# ------------------------------------------------------------------------------------- QoS

def _sec_nsec(duration):
    """Rclpy Duration -> {'sec', 'nsec'}; unset (0) -> infinite, as the middleware offers it."""
    nanoseconds = int(duration.nanoseconds)
    if nanoseconds <= 0:
        sec, nsec = INFINITE_SEC_NSEC
    else:
        sec, nsec = divmod(nanoseconds, 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def qos_profile(qos):
    """One offered QoS profile in rosbag2's version 9 form (a dict, policies by name).

    Args:
        qos: an ``rclpy.qos.QoSProfile`` (the publisher's offer).

    Returns:
        ``{'history': 'keep_last', 'depth': 1, 'reliability': 'reliable', 'durability':
        'transient_local', 'deadline': {'sec', 'nsec'}, 'lifespan': ..., 'liveliness':
        'automatic', 'liveliness_lease_duration': ..., 'avoid_ros_namespace_conventions':
        False}``. Unset durations are written infinite and a system-default liveliness as
        ``automatic``: what the middleware reports for such a publisher.
    """
    liveliness = qos.liveliness.name.lower()
    return {
        'history': qos.history.name.lower(),
        'depth': int(qos.depth),
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
        'deadline': _sec_nsec(qos.deadline),
        'lifespan': _sec_nsec(qos.lifespan),
        'liveliness': 'automatic' if liveliness == 'system_default' else liveliness,
        'liveliness_lease_duration': _sec_nsec(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles):
    """A list of profile dicts as the YAML text rosbag2 puts in a channel's metadata."""
    return yaml.dump(list(profiles), Dumper=_IndentedDumper, sort_keys=False,
                     default_flow_style=False)


_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}


def _policy_name(value, names):
    if isinstance(value, bool):
        raise ValueError(f'QoS policy {value!r}')
    if isinstance(value, int):
        return names.get(value, 'unknown')
    return str(value).lower()


def qos_from_profile(profile, default_depth=100):
    """An ``rclpy.qos.QoSProfile`` from one recorded profile (version 9 names or version 8 ints).

    Only history, depth, reliability and durability are taken (what decides whether a replayed
    topic reaches its subscribers); system-default, unknown and best-available policies become
    keep last / reliable / volatile, and a depth of 0 (what discovery reports) ``default_depth``.

    Raises:
        ValueError: the profile is not a mapping of policies.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if not isinstance(profile, dict):
        raise ValueError(f'QoS profile {profile!r}: expected a mapping')
    try:
        history = _policy_name(profile.get('history', 'keep_last'), _HISTORY)
        reliability = _policy_name(profile.get('reliability', 'reliable'), _RELIABILITY)
        durability = _policy_name(profile.get('durability', 'volatile'), _DURABILITY)
        depth = int(profile.get('depth', 0))
    except (TypeError, ValueError) as error:
        raise ValueError(f'QoS profile {profile!r}: {error}') from error
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if history == 'keep_all' else HistoryPolicy.KEEP_LAST,
        depth=depth if depth > 0 else int(default_depth),
        reliability=(ReliabilityPolicy.BEST_EFFORT if reliability == 'best_effort'
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


def parse_offered_qos_profiles(value):
    """The profile dicts of an ``offered_qos_profiles`` value: a YAML sequence or its text."""
    if isinstance(value, str):
        if not value.strip():
            return []
        value = yaml.safe_load(value)
    if value is None:
        return []
    if isinstance(value, dict):
        return [value]
    if not isinstance(value, list):
        raise ValueError(f'offered_qos_profiles: expected a sequence, got {type(value).__name__}')
    return value


def is_infinite(sec_nsec):
    """True for every spelling of an infinite duration found in bags ({'sec', 'nsec'} dict)."""
    return (int(sec_nsec['sec']), int(sec_nsec['nsec'])) in _LEGACY_INFINITE


# ------------------------------------------------------------------------------ metadata.yaml

def storage_file_name(bag_name, index):
    """``'<bag name>_<index>.mcap'``: the name rosbag2 gives the index-th file of a bag."""
    return f'{bag_name}_{int(index)}{STORAGE_EXTENSION}'


def storage_file_index(file_name, bag_name):
    """The index of a storage file named as ``storage_file_name`` does, else None."""
    match = re.fullmatch(re.escape(bag_name) + r'_(\d+)' + re.escape(STORAGE_EXTENSION),
                         file_name)
    return int(match.group(1)) if match else None


def bag_metadata(topics, files, custom_data=None, distro=None):
    """The content of ``metadata.yaml`` (a dict) as rosbag2 Jazzy writes it.

    Args:
        topics: per topic, in order: ``(name, type_name, offered profiles (list of dicts),
            type_description_hash, message_count)``.
        files: per storage file, in order: ``(relative path, first log time [ns], last log time
            [ns], message count)``; the times are ignored when the count is 0.
        custom_data: str -> str written as ``custom_data``.
        distro: ``ros_distro``; default ``ros_distro()``.

    Returns:
        ``{'rosbag2_bagfile_information': {...}}`` with the keys in rosbag2's order.
    """
    with_messages = [(first, last) for _path, first, last, count in files if count]
    start_ns = min((first for first, _ in with_messages), default=0)
    end_ns = max((last for _, last in with_messages), default=0)
    information = {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'duration': {'nanoseconds': int(end_ns - start_ns)},
        'starting_time': {'nanoseconds_since_epoch': int(start_ns)},
        'message_count': int(sum(count for *_, count in files)),
        'topics_with_message_count': [
            {'topic_metadata': {'name': name, 'type': type_name,
                                'serialization_format': SERIALIZATION_FORMAT,
                                'offered_qos_profiles': list(profiles),
                                'type_description_hash': type_hash},
             'message_count': int(count)}
            for name, type_name, profiles, type_hash, count in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [path for path, *_ in files],
        'files': [
            {'path': path,
             'starting_time': {'nanoseconds_since_epoch': int(first if count else 0)},
             'duration': {'nanoseconds': int(last - first if count else 0)},
             'message_count': int(count)}
            for path, first, last, count in files],
        'custom_data': {str(k): str(v) for k, v in (custom_data or {}).items()},
        'ros_distro': distro or ros_distro(),
    }
    return {'rosbag2_bagfile_information': information}


def _block(value):
    return yaml.dump(value, Dumper=_IndentedDumper, sort_keys=False, default_flow_style=False)


@functools.lru_cache(maxsize=1024)
def _topic_block(topic_metadata_json):
    """The YAML of one ``topics_with_message_count`` entry but its count (rendered once)."""
    entry = [{'topic_metadata': json.loads(topic_metadata_json)}]
    return textwrap.indent(_block(entry), '    ')


def dump_metadata(metadata):
    """``metadata.yaml`` text of a ``bag_metadata`` dict.

    The same text as one ``yaml.dump`` of it; the topics' entries, which do not change while a
    bag is written, are rendered once (the metadata is rewritten after every flush).
    """
    information = metadata['rosbag2_bagfile_information']
    parts = ['rosbag2_bagfile_information:\n']
    for key, value in information.items():
        if key == 'topics_with_message_count' and value:
            parts.append('  topics_with_message_count:\n')
            for entry in value:
                parts.append(_topic_block(json.dumps(entry['topic_metadata'])))
                parts.append(f'      message_count: {int(entry["message_count"])}\n')
        else:
            parts.append(textwrap.indent(_block({key: value}), '  '))
    return ''.join(parts)


class MetadataError(ValueError):
    """A ``metadata.yaml`` cannot be used; the message names the file and the key."""


def parse_metadata(text, source=METADATA_FILE):
    """The ``rosbag2_bagfile_information`` mapping of a ``metadata.yaml`` text, checked.

    Accepts versions 1-9; checks the keys every version has (``version``,
    ``storage_identifier``, ``relative_file_paths``, ``topics_with_message_count``).

    Raises:
        MetadataError: not YAML, not a bag's metadata, a newer version, or a key missing.
    """
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise MetadataError(f'{source}: not YAML ({error})') from error
    if not isinstance(document, dict) or not isinstance(
            document.get('rosbag2_bagfile_information'), dict):
        raise MetadataError(f'{source}: expected a mapping rosbag2_bagfile_information')
    information = document['rosbag2_bagfile_information']
    for key in ('version', 'storage_identifier', 'relative_file_paths',
                'topics_with_message_count'):
        if key not in information:
            raise MetadataError(f'{source}: rosbag2_bagfile_information.{key} is missing')
    version = information['version']
    if not isinstance(version, int) or not 1 <= version <= METADATA_VERSION:
        raise MetadataError(f'{source}: version {version!r}: expected 1..{METADATA_VERSION}')
    if not isinstance(information['relative_file_paths'], list):
        raise MetadataError(f'{source}: relative_file_paths: expected a list of file names')
    return information
