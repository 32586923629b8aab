"""rosbag2 bags: the metadata as rosbag2 Jazzy writes it, splitting, every reader on split and
unfinished bags, and crash safety with real processes killed by SIGKILL.
"""

import os
import pathlib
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
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
import yaml

from uam_common import contract
from uam_tools import bag_format, recording
from uam_tools.bag_writer import BagTopic, BagWriter, finish_file
from uam_tools.executables import executable_path
from uam_tools.smoke import expected_traffic

with warnings.catch_warnings():
    warnings.simplefilter('ignore', DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning:lark.*')

ROOT = pathlib.Path(__file__).resolve().parents[1]
TOPICS = [BagTopic(t.name, t.type_name, t.qos) for t in contract.TOPICS]
CLOCK_TYPE = contract.message_class(contract.CLOCK_TOPIC.type_name)


class FakeClock:
    """A monotonic clock the test advances by hand [s]."""

    def __init__(self):
        self.now_s = 0.0

    def __call__(self):
        return self.now_s


def write_steps(bag, steps, clock, aircraft=3, step_s=1.0):
    """Traffic and /clock for each step, log time = step * step_s [s], the clock advancing.

    An odd aircraft count: rclpy.serialization pads an even one with 4 trailing bytes that
    rosbags refuses (a message received over DDS has none).
    """
    for step in steps:
        log_ns = int(step * step_s * 1e9)
        bag.write('/uam/traffic', serialize_message(expected_traffic(step, aircraft)), log_ns)
        bag.write('/clock', serialize_message(CLOCK_TYPE()), log_ns)
        clock.now_s = step * step_s


def rosbags_steps(path):
    """Traffic steps of a bag directory as rosbags reads it (AnyReader on the directory)."""
    with AnyReader([pathlib.Path(path)]) as reader:
        traffic = [c for c in reader.connections if c.topic == '/uam/traffic']
        return [int(reader.deserialize(raw, c.msgtype).step)
                for c, _, raw in reader.messages(connections=traffic)]


def mcap_steps(path):
    """Traffic steps of every file of a bag, file after file, with mcap-ros2-support."""
    info = recording.recording_info(path)
    return [int(m.ros_msg.step) for f in info.files
            for m in read_ros2_messages(f.path, topics=['/uam/traffic'])]


def our_steps(path):
    return [int(msg.step) for _, _, msg in
            recording.read_decoded(path, ['/uam/traffic'], allow_incomplete=True)]


def data_section_bytes(path):
    """Where the summary of a closed MCAP file starts (its footer says) [bytes]."""
    with open(path, 'rb') as stream:
        stream.seek(-37, os.SEEK_END)
        return int.from_bytes(stream.read(37)[9:17], 'little')


def load_metadata(directory):
    text = (pathlib.Path(directory) / 'metadata.yaml').read_text()
    return yaml.safe_load(text)['rosbag2_bagfile_information']


# ---------------------------------------------------------------------------- the format

def test_metadata_has_every_key_of_rosbag2_jazzy_in_its_form(tmp_path):
    clock = FakeClock()
    with BagWriter(tmp_path / 'bag', TOPICS, max_bag_duration_s=10, clock=clock,
                   custom_data={'who': 'test'}) as bag:
        write_steps(bag, range(25), clock)
    meta = load_metadata(tmp_path / 'bag')
    assert list(meta) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['ros_distro'] == bag_format.ros_distro()
    assert meta['relative_file_paths'] == ['bag_0.mcap', 'bag_1.mcap', 'bag_2.mcap']
    assert [f['path'] for f in meta['files']] == meta['relative_file_paths']
    # 10 s per file: steps 0-9, 10-19, 20-24 (two messages per step).
    assert [f['message_count'] for f in meta['files']] == [20, 20, 10]
    assert [f['starting_time']['nanoseconds_since_epoch'] for f in meta['files']] == [
        0, 10_000_000_000, 20_000_000_000]
    assert [f['duration']['nanoseconds'] for f in meta['files']] == [9e9, 9e9, 4e9]
    assert meta['message_count'] == 50 and meta['duration']['nanoseconds'] == 24e9
    assert meta['starting_time']['nanoseconds_since_epoch'] == 0
    assert meta['custom_data'] == {'who': 'test', 'uam.state': 'closed',
                                   'uam.recorder_starts': '1'}
    assert meta['compression_format'] == '' and meta['compression_mode'] == ''
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert sorted(topics) == sorted(t.name for t in contract.TOPICS)
    assert topics['/uam/traffic']['message_count'] == 25
    assert topics['/uam/paths']['message_count'] == 0
    paths = topics['/uam/paths']['topic_metadata']
    assert paths['type'] == 'uam_interfaces/msg/FlightPaths'
    assert paths['serialization_format'] == 'cdr'
    # Version 9: a sequence of profiles, policies by name, rmw's infinite durations.
    assert paths['offered_qos_profiles'] == [{
        'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
        'durability': 'transient_local', 'deadline': {'sec': 9223372036, 'nsec': 854775807},
        'lifespan': {'sec': 9223372036, 'nsec': 854775807}, 'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
        'avoid_ros_namespace_conventions': False}]
    assert topics['/uam/traffic']['topic_metadata']['offered_qos_profiles'][0][
        'durability'] == 'volatile'


def test_type_description_hashes_equal_an_independent_rihs01_computation(tmp_path):
    """Rosidl's hash (read from the installed JSON) == rosbags' own RIHS01 from the .msg text."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    for topic in contract.TOPICS:
        text = recording.message_definition(topic.type_name)
        parts = text.split(f'{bag_format.SEPARATOR}\nMSG: ')
        types = get_types_from_msg(parts[0], topic.type_name)
        for part in parts[1:]:
            name, _, body = part.partition('\n')
            types.update(get_types_from_msg(body, name))
        typestore.register(types)
        ours = bag_format.type_description_hash(topic.type_name)
        assert re.fullmatch(r'RIHS01_[0-9a-f]{64}', ours), topic.type_name
        assert ours == typestore.hash_rihs01(topic.type_name), topic.type_name
    with BagWriter(tmp_path / 'bag', TOPICS) as bag:
        pass
    for entry in load_metadata(bag.directory)['topics_with_message_count']:
        name = entry['topic_metadata']['type']
        assert entry['topic_metadata']['type_description_hash'] == typestore.hash_rihs01(name)
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as stream:
        channels = make_reader(stream).get_summary().channels.values()
        assert {c.metadata['topic_type_hash'] for c in channels} == {
            bag_format.type_description_hash(t.type_name) for t in contract.TOPICS}


def test_a_bag_split_by_size_reads_whole_in_every_reader(tmp_path):
    clock = FakeClock()
    directory = tmp_path / 'split'
    with BagWriter(directory, TOPICS, max_bag_size_bytes=20_000, chunk_size=4_000,
                   clock=clock) as bag:
        write_steps(bag, range(400), clock, aircraft=21)
    info = recording.recording_info(directory)
    assert info.complete and info.is_bag and len(info.files) >= 4
    assert all(f.complete for f in info.files)
    # Each file is split once its data reach the size (plus at most one chunk); its summary
    # (schemas with their full definitions, channels, indexes) comes on top, as in rosbag2.
    assert all(data_section_bytes(f.path) < 20_000 + 8_000 for f in info.files)
    assert rosbags_steps(directory) == list(range(400))
    assert mcap_steps(directory) == list(range(400))
    assert our_steps(directory) == list(range(400))
    assert recording.topic_counts(directory)['/uam/traffic'] == 400
    with AnyReader([directory]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts['/uam/traffic'] == 400 and counts['/clock'] == 400
        assert reader.message_count == 800


def test_an_existing_bag_is_refused_without_resume(tmp_path):
    with BagWriter(tmp_path / 'bag', TOPICS):
        pass
    with pytest.raises(recording.RecordingError, match='already holds a bag'):
        BagWriter(tmp_path / 'bag', TOPICS)


def test_a_directory_of_loose_mcap_files_is_read_as_a_bag(tmp_path):
    """An old run directory (one run.mcap, no metadata.yaml) still reads, marked as such."""
    clock = FakeClock()
    with BagWriter(tmp_path / 'bag', TOPICS, clock=clock) as bag:
        write_steps(bag, range(5), clock)
    old = tmp_path / 'old-run'
    old.mkdir()
    (tmp_path / 'bag' / 'bag_0.mcap').rename(old / 'run.mcap')
    info = recording.recording_info(old)
    assert not info.complete and 'no metadata.yaml' in info.damage
    assert our_steps(old) == list(range(5))


# ------------------------------------------------------------ killed writers, real processes

WRITER = textwrap.dedent('''
    """Test writer: traffic into a bag until killed; prints each step once written."""
    import sys, time
    from rclpy.serialization import serialize_message
    from uam_common import contract
    from uam_tools.bag_writer import BagTopic, BagWriter
    from uam_tools.smoke import expected_traffic
    bag = BagWriter(sys.argv[1], [BagTopic(t.name, t.type_name, t.qos) for t in contract.TOPICS],
                    flush_period_s=float(sys.argv[2]), max_bag_duration_s=float(sys.argv[3]))
    step = 0
    while True:
        bag.write('/uam/traffic', serialize_message(expected_traffic(step, 21)), time.time_ns())
        print(step, flush=True)
        step += 1
        time.sleep(0.005)
''')


def kill_writer(tmp_path, directory, run_s, flush_period_s, max_duration_s=0.0):
    """Run the writer for ``run_s`` and SIGKILL it; returns (last step printed, kill time ns)."""
    script = tmp_path / 'writer.py'
    script.write_text(WRITER)
    proc = subprocess.Popen([sys.executable, str(script), str(directory), str(flush_period_s),
                             str(max_duration_s)], stdout=subprocess.PIPE, text=True)
    time.sleep(run_s)
    killed_ns = time.time_ns()
    proc.send_signal(signal.SIGKILL)
    out, _ = proc.communicate(timeout=30)
    return int(out.split()[-1]), killed_ns


def test_a_killed_writer_leaves_a_bag_every_reader_opens_and_resume_continues_it(tmp_path):
    directory = tmp_path / 'bag'
    last_printed, killed_ns = kill_writer(tmp_path, directory, run_s=4.0, flush_period_s=0.25,
                                          max_duration_s=1.5)
    files = sorted(directory.glob('*.mcap'))
    assert len(files) >= 2 and all(f.stat().st_size > 0 for f in files)
    info = recording.recording_info(directory)
    assert not info.complete and 'did not close' in info.damage
    steps = our_steps(directory)
    assert steps == list(range(len(steps)))                 # nothing lost before the end
    assert steps == rosbags_steps(directory) == mcap_steps(directory)
    # At most flush_period_s is lost (plus the scheduling of a loaded machine).
    assert len(steps) >= last_printed + 1 - 200
    assert killed_ns - info.end_ns < (0.25 + 1.0) * 1e9
    # The unfinished file is listed in metadata.yaml, with the counts on disk at its last flush.
    meta = load_metadata(directory)
    assert meta['relative_file_paths'] == [f.name for f in files]
    assert meta['custom_data']['uam.state'] == 'recording'
    assert meta['message_count'] <= len(steps)

    # A restarted writer finishes the old file (summary), continues in a new one.
    clock = FakeClock()
    with BagWriter(directory, TOPICS, resume=True, clock=clock) as bag:
        assert pathlib.Path(bag.current_file).name == f'bag_{len(files)}.mcap'
        for step in range(len(steps), len(steps) + 10):
            bag.write('/uam/traffic', serialize_message(expected_traffic(step, 21)),
                      time.time_ns())
    info = recording.recording_info(directory)
    assert info.complete and info.recorder_starts == 2 and len(info.files) == len(files) + 1
    assert all(f.complete for f in info.files)
    assert finish_file(files[-1]) is False                   # already has its summary
    everything = list(range(len(steps) + 10))
    assert our_steps(directory) == rosbags_steps(directory) == mcap_steps(directory) == everything
    assert load_metadata(directory)['message_count'] == len(everything)


@pytest.mark.system
def test_kill_9_of_the_recorder_keeps_all_but_the_last_second(ros_env, tmp_path):
    """The recorder node killed while smoke_talker publishes 20 Hz traffic of 100 aircraft."""
    directory = tmp_path / 'bag'
    talker = subprocess.Popen([executable_path('uam_tools', 'smoke_talker'), '--aircraft', '100',
                               '--period', '0.05'], env=ros_env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    recorder = subprocess.Popen(
        [executable_path('uam_tools', 'recorder'), '--ros-args', '-p', f'output:={directory}',
         '-p', 'progress_period_s:=0.5'], env=ros_env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        for line in recorder.stdout:
            match = re.search(r'/uam/traffic: (\d+)[,)]', line)
            if (match and int(match.group(1)) >= 60) or time.monotonic() > deadline:
                break
        killed_ns = time.time_ns()
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=30)
    finally:
        for proc in (recorder, talker):
            if proc.poll() is None:
                proc.kill()
            proc.wait()
    files = list(directory.glob('*.mcap'))
    assert files and all(f.stat().st_size > 0 for f in files)
    info = recording.recording_info(directory)
    assert not info.complete
    steps = our_steps(directory)
    assert len(steps) >= 40 and steps == list(range(steps[0], steps[0] + len(steps)))
    assert steps == rosbags_steps(directory) == mcap_steps(directory)
    assert killed_ns - info.end_ns < 1.5e9, 'more than the last second was lost'


def run_uam(env, out_dir, scenario, *args, timeout=240):
    return subprocess.Popen([sys.executable, '-m', 'uam_tools.cli', 'run',
                             str(ROOT / 'config' / 'scenarios' / scenario), '--out',
                             str(out_dir), '--timeout', str(timeout), *args],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.system
def test_recorder_killed_in_a_lockstep_run_leaves_a_bag_that_uam_report_reads(ros_env,
                                                                               tmp_path):
    """plus_2d in lock-step (about a minute of stepping), a new bag file every second.

    The recorder is killed after 4 s of it; every reader reads the split, unfinished bag.
    """
    # Without a restart: the bag stays unfinished (test_faults_process restarts it).
    launcher = run_uam(ros_env, tmp_path, 'plus_2d.yaml', '--max-bag-duration', '1',
                       '--restart', 'recorder=never')
    # Read its output all along: a full pipe would stall the launcher's log pumps and with them
    # every process it started (the recorder too).
    lines = []
    pump = threading.Thread(target=lambda: lines.extend(launcher.stdout), daemon=True)
    pump.start()
    try:
        deadline = time.monotonic() + 120
        while not any('steps/s' in line for line in list(lines)):    # the simulation steps
            assert time.monotonic() < deadline and launcher.poll() is None, ''.join(lines)
            time.sleep(0.1)
        time.sleep(4.0)
        killed_ns = time.time_ns()
        os.kill(_child_pid(launcher.pid, 'recorder'), signal.SIGKILL)
        launcher.wait(timeout=120)
        pump.join(timeout=30)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    files = list(tmp_path.glob('*.mcap'))
    assert len(files) >= 3 and all(f.stat().st_size > 0 for f in files), ''.join(lines)
    info = recording.recording_info(tmp_path)
    assert not info.complete
    steps = our_steps(tmp_path)
    assert len(steps) > 20 and steps == list(range(len(steps))), ''.join(lines)[-4000:]
    assert steps == rosbags_steps(tmp_path) == mcap_steps(tmp_path)
    assert killed_ns - info.end_ns < 1.5e9, 'more than the last second was lost'
    report = subprocess.run([sys.executable, '-m', 'uam_tools.cli', 'report', str(tmp_path)],
                            env=ros_env, capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stdout + report.stderr
    assert 'Unfinished recording' in report.stdout
    assert 'Unfinished recording' in (tmp_path / 'report.md').read_text()


def _child_pid(parent_pid, name):
    """PID of the child process of ``parent_pid`` whose command line contains ``name``."""
    children = pathlib.Path(f'/proc/{parent_pid}/task/{parent_pid}/children').read_text().split()
    for pid in children:
        command = pathlib.Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ')
        if name.encode() in command:
            return int(pid)
    raise AssertionError(f'no child {name} of {parent_pid}: {children}')
