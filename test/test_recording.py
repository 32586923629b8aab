"""Recording and replay: rosbag2 layout, independent readers, real recorder/replay runs."""

import datetime
import hashlib
import pathlib
import queue
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
import warnings

from mcap.reader import make_reader
import pytest
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader

from uam_common import contract
from uam_common.conversions import flight_plans_to_msg
from uam_tools import bag_format, recording, replay
from uam_tools.bag_writer import repair_file, Ros2McapWriter
from uam_tools.executables import executable_path
from uam_tools.recorder import default_output_path
from uam_tools.smoke import expected_traffic

with warnings.catch_warnings():
    # mcap_ros2.reader warns at import that it will move; it is still the documented reader.
    warnings.simplefilter('ignore', DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning:lark.*')

N_AIRCRAFT = 100
TRAFFIC_FIELDS = ('aircraft_ids', 'positions', 'velocities', 'region_ids')


def assert_traffic_equals_expected(msg):
    """Content of a decoded Traffic (any reader's class) equals what smoke_talker sent."""
    want = expected_traffic(int(msg.step), N_AIRCRAFT)
    assert msg.header.frame_id == want.header.frame_id
    assert msg.dt_s == want.dt_s
    for field in TRAFFIC_FIELDS:
        assert list(getattr(msg, field)) == list(getattr(want, field)), (msg.step, field)


def assert_traffic_equals_traffic(got, want):
    assert int(got.step) == want.step
    for field in TRAFFIC_FIELDS:
        assert list(getattr(got, field)) == list(getattr(want, field)), field


def deserialize_step(data):
    return int(deserialize_message(data, contract.message_class(contract.TRAFFIC.type_name)).step)


def write_paths_of_two_layouts(path, traffic_steps=()):
    """A recording whose first /uam/paths message has another layout (a Handover's bytes, like
    the nested FlightPath[] of FlightPaths before it became flat arrays) and whose second is
    today's (aircraft 7, method 'fast', log time 20); then traffic of the steps given.
    """
    from uam_common.conversions import handover_to_msg, paths_to_msg
    agents = {a: ([[0.0, 0.0, 500.0], [9.0, 0.0, 500.0]] * 5, 1) for a in range(40)}
    with Ros2McapWriter(path) as writer:
        writer.add_topic('/uam/paths', contract.PATHS.type_name, contract.PATHS.qos)
        writer.add_topic('/uam/traffic', contract.TRAFFIC.type_name, contract.TRAFFIC.qos)
        writer.write('/uam/paths', serialize_message(handover_to_msg(3, 3.0, 0, 2, agents)), 10)
        writer.write('/uam/paths', serialize_message(paths_to_msg(
            4.0, 2, 4, 'fast', {7: ([[0.0, 0.0, 500.0], [1.0, 0.0, 500.0]], [])})), 20)
        for step in traffic_steps:
            writer.write('/uam/traffic', serialize_message(expected_traffic(step, 2)), 30 + step)


# ---------------------------------------------------------------- layout, without processes

def test_traffic_definition_has_every_nested_type_once():
    text = recording.message_definition('uam_interfaces/msg/Traffic')
    assert text.startswith('# Every active aircraft')
    separator = '=' * 80
    assert text.count(f'{separator}\nMSG: std_msgs/Header\n') == 1
    assert text.count(f'{separator}\nMSG: builtin_interfaces/Time\n') == 1
    assert text.count('MSG: ') == 2


def test_marker_array_definition_lists_each_dependency_once():
    text = recording.message_definition('visualization_msgs/msg/MarkerArray')
    names = re.findall(r'^MSG: (\S+)$', text, flags=re.MULTILINE)
    assert len(names) == len(set(names))
    for name in ('visualization_msgs/Marker', 'std_msgs/Header', 'geometry_msgs/Pose',
                 'builtin_interfaces/Duration', 'std_msgs/ColorRGBA'):
        assert name in names


def test_unknown_type_names_the_type():
    with pytest.raises(LookupError, match='uam_interfaces/NoSuchType'):
        recording.message_definition('uam_interfaces/msg/NoSuchType')
    with pytest.raises(LookupError, match='no_such_pkg'):
        recording.message_definition('no_such_pkg/msg/X')


def test_every_contract_type_decodes_in_both_independent_readers(tmp_path):
    path = tmp_path / 'all.mcap'
    with Ros2McapWriter(path) as writer:
        for index, topic in enumerate(contract.TOPICS):
            writer.add_topic(topic.name, topic.type_name, topic.qos)
            # The struct-of-arrays types with some rows: rosbags 0.11 takes the padding Fast
            # CDR writes after an empty float64[] that follows another empty array for a size
            # mismatch, so an all-empty message does not decode there.
            msg = (expected_traffic(7, 3) if topic is contract.TRAFFIC
                   else flight_plans_to_msg(5.0, [1, 4], [[0.0, 0.0, 500.0]] * 2,
                                            [[900.0, 0.0, 500.0]] * 2, [3.0, 4.0], [2])
                   if topic is contract.FLIGHT_PLANS
                   else contract.message_class(topic.type_name)())
            writer.write(topic.name, serialize_message(msg), 1_000 + index)
        writer.add_metadata('scenario', {'name': 'unit'})
    with open(path, 'rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        assert summary.chunk_indexes and summary.chunk_indexes[0].compression == 'zstd'
        for channel in summary.channels.values():
            topic = next(t for t in contract.TOPICS if t.name == channel.topic)
            assert channel.metadata['offered_qos_profiles'] == bag_format.qos_profiles_yaml(
                [bag_format.qos_profile(topic.qos)])
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        assert {m.name: dict(m.metadata) for m in reader.iter_metadata()} == {
            'rosbag2': {'ROS_DISTRO': bag_format.ros_distro()}, 'scenario': {'name': 'unit'}}
    decoded = {m.channel.topic: m.ros_msg for m in read_ros2_messages(str(path))}
    assert sorted(decoded) == sorted(t.name for t in contract.TOPICS)
    assert_traffic_equals_traffic(decoded[contract.TRAFFIC.name], expected_traffic(7, 3))
    with AnyReader([path]) as reader:
        seen = {}
        for connection, _, raw in reader.messages():
            seen[connection.topic] = reader.deserialize(raw, connection.msgtype)
    assert sorted(seen) == sorted(t.name for t in contract.TOPICS)
    assert_traffic_equals_traffic(seen[contract.TRAFFIC.name], expected_traffic(7, 3))
    assert recording.topic_counts(path) == {t.name: 1 for t in contract.TOPICS}


def test_read_messages_is_in_log_time_order_and_filters_topics(tmp_path):
    path = tmp_path / 'order.mcap'
    with Ros2McapWriter(path) as writer:
        writer.add_topic('/uam/traffic', contract.TRAFFIC.type_name, contract.TRAFFIC.qos)
        writer.add_topic('/clock', contract.CLOCK_TOPIC.type_name, contract.CLOCK)
        for step in (2, 0, 1):      # written out of order: readers sort by log time
            writer.write('/uam/traffic', serialize_message(expected_traffic(step, 2)),
                         10 + step)
            writer.write('/clock', serialize_message(
                contract.message_class(contract.CLOCK_TOPIC.type_name)()), 20 + step)
    traffic = list(recording.read_decoded(path, topics=['/uam/traffic']))
    assert [(topic, t, msg.step) for topic, t, msg in traffic] == [
        ('/uam/traffic', 10, 0), ('/uam/traffic', 11, 1), ('/uam/traffic', 12, 2)]
    times = [t for _, _, t, _ in recording.read_messages(path)]
    assert times == sorted(times) and len(times) == 6


def test_a_message_of_another_layout_is_named_or_skipped_never_misread(tmp_path):
    """A /uam/paths message recorded with another definition of FlightPaths (here the bytes of
    a Handover, whose nested FlightPath[] the old layout had): read_decoded names it, or skips
    it through on_undecodable and goes on to the messages after it.
    """
    path = tmp_path / 'layouts.mcap'
    write_paths_of_two_layouts(path)
    with pytest.raises(recording.RecordingError, match=r'/uam/paths .*another version'):
        list(recording.read_decoded(path))
    skipped = []
    read = list(recording.read_decoded(path, on_undecodable=lambda *what: skipped.append(what)))
    assert skipped == [('/uam/paths', contract.PATHS.type_name)]
    assert [(t, msg.method, list(msg.aircraft_ids)) for _, t, msg in read] == [(20, 'fast', [7])]


def test_topic_registered_twice_with_another_type_is_refused(tmp_path):
    with Ros2McapWriter(tmp_path / 'x.mcap') as writer:
        writer.add_topic('/uam/traffic', contract.TRAFFIC.type_name, contract.STREAM)
        with pytest.raises(ValueError, match='/uam/traffic'):
            writer.add_topic('/uam/traffic', 'std_msgs/msg/String', contract.STREAM)


def test_recording_cut_short_is_reported_incomplete_and_readable_up_to_the_damage(tmp_path):
    path = tmp_path / 'killed.mcap'
    with Ros2McapWriter(path, chunk_size=1) as writer:    # one chunk per message
        writer.add_topic('/uam/traffic', contract.TRAFFIC.type_name, contract.STREAM)
        for step in range(5):
            writer.write('/uam/traffic', serialize_message(expected_traffic(step, 3)), step)
    with open(path, 'rb') as stream:
        last_chunk = make_reader(stream).get_summary().chunk_indexes[-1]
    # What a SIGKILL leaves: the last chunk half written, no summary, no footer.
    path.write_bytes(path.read_bytes()[:last_chunk.chunk_start_offset + 20])

    info = recording.recording_info(path)
    assert not info.complete and 'not closed' in info.damage
    assert info.topics['/uam/traffic'].message_count == 4
    with pytest.raises(recording.RecordingError, match='incomplete'):
        list(recording.read_messages(path))
    steps = [msg.step for _, _, msg in recording.read_decoded(path, allow_incomplete=True)]
    assert steps == [0, 1, 2, 3]
    # Repaired (cut after its last whole record, ended) it opens in rosbags again.
    assert repair_file(path) and not repair_file(path)
    with AnyReader([path]) as reader:
        assert [int(reader.deserialize(raw, c.msgtype).step)
                for c, _, raw in reader.messages()] == [0, 1, 2, 3]


@pytest.mark.parametrize('qos', [contract.LATCHED, contract.STREAM, contract.CLOCK],
                         ids=['latched', 'stream', 'clock'])
def test_replay_reads_back_the_recorded_qos(qos):
    parsed = replay.qos_from_rosbag2_yaml(
        bag_format.qos_profiles_yaml([bag_format.qos_profile(qos)]))
    for policy in ('history', 'depth', 'reliability', 'durability'):
        assert getattr(parsed, policy) == getattr(qos, policy), policy


def test_replay_reads_the_legacy_integer_qos_of_older_bags():
    legacy = ('- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n  deadline:\n'
              '    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n')
    assert replay.qos_from_rosbag2_yaml(legacy) == contract.LATCHED


def test_replay_qos_fallbacks():
    assert replay.topic_qos('/uam/paths', contract.PATHS.type_name, '') == contract.LATCHED
    default = replay.topic_qos('/other', 'std_msgs/msg/String', 'not: [valid')
    assert isinstance(default, QoSProfile) and default.depth == replay.BURST_DEPTH
    # Volatile contract topics: a deeper writer history for fast replays, the rest kept.
    status = replay.topic_qos(contract.GUIDANCE_STATUS.name, contract.GUIDANCE_STATUS.type_name,
                              '')
    assert status.depth == replay.BURST_DEPTH > contract.GUIDANCE_STATUS.qos.depth
    assert status.liveliness == contract.GUIDANCE_STATUS.qos.liveliness
    lease = contract.GUIDANCE_STATUS.qos.liveliness_lease_duration
    assert status.liveliness_lease_duration == lease
    assert status.reliability == contract.GUIDANCE_STATUS.qos.reliability


def test_replay_timing_scales_with_rate():
    assert replay.replay_offset_s(3_000_000_000, 1_000_000_000, 1.0) == pytest.approx(2.0)
    assert replay.replay_offset_s(3_000_000_000, 1_000_000_000, 4.0) == pytest.approx(0.5)


def test_replay_of_missing_or_non_mcap_file_names_it(tmp_path, capsys):
    missing = tmp_path / 'missing.mcap'
    assert replay.main([str(missing)]) != 0
    assert str(missing) in capsys.readouterr().err
    text_file = tmp_path / 'notes.mcap'
    text_file.write_text('not an mcap file\n' * 10)
    assert replay.main([str(text_file)]) != 0
    err = capsys.readouterr().err
    assert str(text_file) in err and 'not a readable MCAP file' in err


def test_replay_of_unknown_topic_lists_the_recorded_ones(tmp_path, capsys):
    path = tmp_path / 'one.mcap'
    with Ros2McapWriter(path) as writer:
        writer.add_topic('/uam/traffic', contract.TRAFFIC.type_name, contract.STREAM)
    assert replay.main([str(path), '--topics', '/nope']) == 1
    err = capsys.readouterr().err
    assert '/nope' in err and '/uam/traffic' in err


# ---------------------------------------------------------------- real processes over DDS

class LineReader:
    """Collects a process's stdout lines in a thread, so the test can wait for one."""

    def __init__(self, proc):
        self.lines = []
        self._queue = queue.Queue()
        self._thread = threading.Thread(target=self._pump, args=(proc.stdout,), daemon=True)
        self._thread.start()

    def _pump(self, stream):
        for line in iter(stream.readline, ''):
            self._queue.put(line.rstrip('\n'))
        self._queue.put(None)

    def wait_for(self, pattern, timeout_s):
        """First line matching ``pattern`` (a regex match object) within the timeout, or None."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            if line is None:
                return None
            self.lines.append(line)
            match = re.search(pattern, line)
            if match:
                return match
        return None

    def rest(self, timeout_s=10):
        self._thread.join(timeout_s)
        while not self._queue.empty():
            line = self._queue.get()
            if line is not None:
                self.lines.append(line)
        return self.lines


def record_smoke_traffic(env, path, min_messages, stop_signal=signal.SIGINT):
    """Run smoke_talker and the recorder until ``min_messages`` traffic messages were recorded.

    Returns:
        (recorder exit status, its stdout lines).
    """
    talker = subprocess.Popen([executable_path('uam_tools', 'smoke_talker'), '--aircraft',
                               str(N_AIRCRAFT), '--period', '0.05'], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    recorder = subprocess.Popen(
        [executable_path('uam_tools', 'recorder'), '--ros-args', '-p', f'output:={path}',
         '-p', 'progress_period_s:=0.5'], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    lines = LineReader(recorder)
    try:
        progress = lines.wait_for(r'/uam/traffic: (\d+)[,)]', timeout_s=30)
        while progress and int(progress.group(1)) < min_messages:
            progress = lines.wait_for(r'/uam/traffic: (\d+)[,)]', timeout_s=30)
        assert progress, 'recorder never reported traffic:\n' + '\n'.join(lines.lines)
        recorder.send_signal(stop_signal)
        status = recorder.wait(timeout=30)
    finally:
        for proc in (recorder, talker):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    return status, lines.rest()


@pytest.mark.system
def test_recorder_writes_a_rosbag2_mcap_that_independent_readers_decode(ros_env, tmp_path):
    path = tmp_path / 'runs' / 'smoke'       # the bag directory, created by the recorder
    status, out = record_smoke_traffic(ros_env, path, min_messages=30)
    assert status == 0, '\n'.join(out)
    final = re.search(r'^recorder: wrote (\d+) messages to (\S+) ', out[-1])
    assert final, out[-1]
    assert final.group(2) == str(path)
    printed = int(final.group(1))
    assert printed >= 30
    counts = {t: n for t, n in recording.topic_counts(path).items() if n}
    assert sum(counts.values()) == printed
    # the traffic, and the recorder's own announcement (it records /uam/participants too)
    assert counts == {'/uam/traffic': printed - 1, '/uam/participants': 1}
    printed -= 1

    files = sorted(path.glob('*.mcap'))
    assert [f.name for f in files] == ['smoke_0.mcap']
    with open(files[0], 'rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        traffic_schema = schemas['uam_interfaces/msg/Traffic']
        assert traffic_schema.encoding == 'ros2msg'
        assert 'MSG: std_msgs/Header' in traffic_schema.data.decode()
        assert 'MSG: builtin_interfaces/Time' in traffic_schema.data.decode()
        assert len(summary.chunk_indexes) >= 1

    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if c.topic == '/uam/traffic']
        steps = []
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            assert_traffic_equals_expected(msg)
            steps.append(int(msg.step))
    assert len(steps) == printed
    # Nothing lost between the first and the last message the recorder received.
    assert steps == list(range(steps[0], steps[0] + printed))

    decoded = [m for m in read_ros2_messages(str(files[0])) if m.channel.topic == '/uam/traffic']
    assert len(decoded) == printed
    for message in decoded:
        assert message.channel.topic == '/uam/traffic'
        assert_traffic_equals_expected(message.ros_msg)
    assert [int(m.ros_msg.step) for m in decoded] == steps


LISTENER = textwrap.dedent('''
    """Test listener: prints "step K SHA256" per /uam/traffic message, as received (raw)."""
    import hashlib
    import sys
    import time

    import rclpy
    from rclpy.serialization import deserialize_message

    from uam_common import contract
    from uam_interfaces.msg import Traffic

    count, timeout_s = int(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('replay_test_listener')
    received = []

    def on_traffic(data):
        step = deserialize_message(data, Traffic).step
        received.append(step)
        print(f'step {step} {hashlib.sha256(data).hexdigest()}', flush=True)

    node.create_subscription(Traffic, contract.TRAFFIC.name, on_traffic, contract.TRAFFIC.qos,
                             raw=True)
    print('listening', flush=True)
    deadline = time.monotonic() + timeout_s
    while len(received) < count and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    sys.exit(0 if len(received) >= count else 1)
''')


@pytest.mark.system
def test_replay_republishes_the_recorded_traffic_byte_for_byte(ros_env, tmp_path):
    path = tmp_path / 'smoke'
    status, out = record_smoke_traffic(ros_env, path, min_messages=20,
                                       stop_signal=signal.SIGTERM)
    assert status == 0, '\n'.join(out)
    recorded = [(deserialize_step(data), hashlib.sha256(data).hexdigest())
                for _, _, _, data in recording.read_messages(path, topics=['/uam/traffic'])]
    assert len(recorded) >= 20

    script = tmp_path / 'listener.py'
    script.write_text(LISTENER)
    listener = subprocess.Popen([sys.executable, str(script), str(len(recorded)), '60'],
                                env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
    lines = LineReader(listener)
    try:
        assert lines.wait_for('^listening$', timeout_s=30), '\n'.join(lines.lines)
        replayed = subprocess.run(
            [executable_path('uam_tools', 'replay'), str(path), '--rate', '4',
             '--wait-subscribers', '20'], env=ros_env, capture_output=True, text=True,
            timeout=60)
        listener_status = listener.wait(timeout=60)
    finally:
        if listener.poll() is None:
            listener.kill()
            listener.wait()
    assert replayed.returncode == 0, replayed.stdout + replayed.stderr
    assert f'published {len(recorded)} of {len(recorded)} messages' in replayed.stdout
    received = [(int(step), digest) for step, digest in
                (line.split()[1:] for line in lines.rest() if line.startswith('step '))]
    assert listener_status == 0, '\n'.join(lines.lines)
    assert received == recorded


@pytest.mark.system
def test_replay_skips_messages_of_another_layout_and_says_so(ros_env, tmp_path):
    """A recording made with another definition of FlightPaths (here a Handover's bytes, the
    old nested layout): the replay publishes the rest and skips those, since no subscriber
    could decode them.
    """
    path = tmp_path / 'old.mcap'
    write_paths_of_two_layouts(path, traffic_steps=(0, 1))
    done = subprocess.run([executable_path('uam_tools', 'replay'), str(path),
                           '--wait-subscribers', '0'], env=ros_env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'published 3 of 4 messages' in done.stdout, done.stdout
    assert 'skipped 1 on /uam/paths' in done.stdout
    assert done.stderr.count('/uam/paths: a message does not decode') == 1, done.stderr


@pytest.mark.system
def test_recorder_with_unwritable_output_fails_naming_the_path(ros_env, tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('')
    output = blocker / 'bag'
    proc = subprocess.run([executable_path('uam_tools', 'recorder'), '--ros-args', '-p',
                           f'output:={output}'], env=ros_env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode != 0
    assert str(output) in proc.stderr and 'not a directory' in proc.stderr


@pytest.mark.system
def test_replay_executable_rejects_a_missing_file(ros_env, tmp_path):
    missing = tmp_path / 'nowhere'
    proc = subprocess.run([executable_path('uam_tools', 'replay'), str(missing)], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert str(missing) in proc.stderr and 'no such file or directory' in proc.stderr


def test_default_output_is_a_utc_stamped_file_under_runs():
    when = datetime.datetime(2025, 3, 4, 5, 6, 7, tzinfo=datetime.UTC)
    assert pathlib.PurePath(default_output_path(when)) == pathlib.PurePath(
        'runs/recording-20250304T050607Z')


def test_the_recorder_refuses_what_does_not_decode_and_what_validation_rejects():
    from uam_tools import recorder
    traffic_type = contract.message_class(contract.TRAFFIC.type_name)
    assert recorder.message_problem('/uam/traffic', b'\x00\x01', traffic_type)[0] == \
        'undecodable'
    good = serialize_message(expected_traffic(3, 5))
    assert recorder.message_problem('/uam/traffic', good, traffic_type)[0] is None
    # /clock and /uam/markers are written as received (decoding markers would cost too much).
    assert recorder.message_problem('/uam/markers', b'\x00', traffic_type)[0] is None
    if recorder.validation is None:
        pytest.skip('uam_common.validation is not installed: content checks are not applied')
    import yaml

    from uam_sim.scenario import load_scenario
    scenario_type = contract.message_class(contract.SCENARIO.type_name)
    scenario = load_scenario(str(pathlib.Path(__file__).parents[1] / 'config' / 'scenarios'
                                 / 'default.yaml'))
    limits, airspace = recorder.limits_of_scenario(
        scenario_type(data=yaml.safe_dump(scenario.to_dict())))
    bad = expected_traffic(3, 5)
    bad.positions[0] = float('nan')
    assert recorder.message_problem('/uam/traffic', serialize_message(bad), traffic_type,
                                    limits, airspace)[0] is not None
