"""The ``recorder`` node: the contract topics into a rosbag2 (Jazzy) bag of MCAP files.

Subscribes to the contract topics (``uam_common.contract``) with their contract QoS and
``raw=True``, checks each message (``message_problem``) and appends the good ones to the bag as
they arrive (``bag_writer.BagWriter``: crash-safe, split by size or duration).

Parameters:
    output (string): the bag directory; '' = ``runs/recording-<UTC timestamp>`` under the
        working directory. Created if missing; other files in it are left alone.
    topics (string[]): contract topic names to record; default all of ``contract.TOPICS``.
    progress_period_s (double): period of the progress line on stdout [s]; 0 = none.
    flush_period_s (double): longest time a received message waits in memory [s]: what a
        SIGKILL of the recorder can lose.
    max_bag_size (int): split the bag into a new file when the current one reaches this size
        [bytes]; 0 = never (``ros2 bag record --max-bag-size``).
    max_bag_duration_s (double): split when the current file spans this much time [s]; 0 =
        never (``ros2 bag record --max-bag-duration``).
    resume (bool): if ``output`` already holds a bag, continue it in a new file (a restarted
        recorder); else that is an error.
    custom_data (string[]): ``KEY=VALUE`` entries for the bag's ``custom_data``
        (``ros2 bag record --custom-data``).

Message times: ``log_time`` is the receive time read from the node clock [ns]: wall time (UNIX
epoch) by default, simulation time when the node runs with ``use_sim_time:=true`` (then messages
received before the first ``/clock`` are stamped 0). ``publish_time`` is the publisher's source
timestamp from the middleware [ns, wall time].

Stopping: SIGINT, SIGTERM or an external ``rclpy`` shutdown end the spin; the bag is then
closed (summary of the last file, ``metadata.yaml`` marked closed) and a final line
``recorder: wrote N messages to PATH (topic: n, ...)`` is printed. A SIGKILL loses at most the
last ``flush_period_s`` of messages; what is on disk stays readable.
"""

import datetime
import os
import sys
import time

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
import yaml

# Imported here, not in the callbacks: a second of imports inside the first callback would
# stall the recorder while a lock-step simulator runs ahead (and its keep-last history drops).
from uam_common import contract
from uam_common.airspace import Airspace
from uam_common.participants import Announcer, ROLE_RECORDER
from uam_sim.scenario import scenario_from_dict, ScenarioError
from uam_tools.bag_writer import BagTopic, BagWriter, FLUSH_PERIOD_S
from uam_tools.recording import RecordingError

try:    # the shared message checks of every node (uam_common.validation), where installed
    from uam_common import validation
except ImportError:
    validation = None

TOPICS_BY_NAME = {topic.name: topic for topic in contract.TOPICS}
# A reader queue for bursts: a lock-step run or a fast replay sends hundreds of messages per
# second, and a keep-last reader drops the oldest once its queue is full.
RECORD_DEPTH = 1000
REJECTED_KEY = 'uam.rejected'
# Topics whose messages are checked before they are written: the project's own interfaces, what
# a report is computed from. /clock and /uam/markers are recorded as received (decoding every
# MarkerArray would cost the recorder milliseconds per step and nothing reads them back).
CHECKED_TOPICS = frozenset(t.name for t in contract.TOPICS
                           if t.type_name.startswith('uam_interfaces/')) | {contract.SCENARIO.name}


def default_output_path(now=None):
    """``runs/recording-<UTC timestamp>``, e.g. ``runs/recording-20250101T120000Z``."""
    now = now or datetime.datetime.now(datetime.UTC)
    return os.path.join('runs', f'recording-{now.strftime("%Y%m%dT%H%M%SZ")}')


def format_counts(counts):
    """``'/uam/traffic: 12, /clock: 12'`` for the topics with messages (or 'none')."""
    text = ', '.join(f'{topic}: {n}' for topic, n in counts.items() if n)
    return text or 'none'


def parse_custom_data(entries):
    """``['KEY=VALUE', ...]`` -> dict; raises ValueError naming an entry without '='."""
    data = {}
    for entry in entries:
        key, sep, value = entry.partition('=')
        if not sep or not key:
            raise ValueError(f'recorder: custom_data entry {entry!r}: expected KEY=VALUE')
        data[key] = value
    return data


def recording_qos(qos):
    """The recorder's subscription QoS: the contract's, with a queue of at least RECORD_DEPTH.

    Same reliability and durability (so it matches the publishers, and a transient-local topic
    delivers its current sample to the recorder), but a deeper queue: a burst (e.g. a latched
    topic republished several times in a row) waits for the recorder instead of overwriting.
    """
    return QoSProfile(history=qos.history, depth=max(qos.depth, RECORD_DEPTH),
                      reliability=qos.reliability, durability=qos.durability)


def message_problem(topic, data, message_type, limits=None, airspace=None):
    """Why a received message must not reach the bag, or None if it may.

    The bag is the record a report is computed from, so what is written must be what the nodes
    could accept. Checked, for ``CHECKED_TOPICS``: the bytes deserialize as the topic's type,
    and, once the run's scenario is known (``limits``, ``airspace``), the stateless checks of
    ``uam_common.validation`` (lengths, finiteness, ids, plausible positions and speeds) that
    every node applies.

    Args:
        topic: the topic name.
        data: the CDR bytes as received.
        message_type: the topic's message class.
        limits: the run's ``validation.Limits``, None before the scenario is known.
        airspace: the run's ``Airspace`` (for ``/uam/airspace``), or None.

    Returns:
        ``(reason, detail, message)``: the reason a short code (``'undecodable'`` or one of
        ``validation.REASONS``), None when the message may be written; the message decoded
        (None if not checked or undecodable).
    """
    if topic not in CHECKED_TOPICS:
        return None, '', None
    try:
        msg = deserialize_message(data, message_type)
    except Exception as error:  # noqa: BLE001 - whatever the type support raises, bytes are bad
        return 'undecodable', str(error), None
    if limits is None or validation is None:
        return None, '', msg
    rejection = validation.check_message(topic, msg, limits, airspace)
    if rejection is not None:
        return rejection.reason, rejection.detail, msg
    return None, '', msg


def limits_of_scenario(msg):
    """(Limits, Airspace) of a ``/uam/scenario`` message; raises ValueError if it is not one.

    Limits is None where ``uam_common.validation`` is not installed.
    """
    try:
        scenario = scenario_from_dict(yaml.safe_load(msg.data), source='/uam/scenario')
    except (yaml.YAMLError, ScenarioError, TypeError, AttributeError) as error:
        raise ValueError(f'not a scenario: {error}') from error
    airspace = Airspace(scenario.airspace)
    if validation is None:
        return None, airspace
    return validation.Limits.from_airspace(airspace, scenario.aircraft.orca.max_speed_mps,
                                dt_s=scenario.dt_s), airspace


class Recorder(Node):
    """Writes every good message of the chosen contract topics to a bag as it arrives."""

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)

        def declare(name, default, kind, description, **ranges):
            return self.declare_parameter(name, default, ParameterDescriptor(
                type=kind, read_only=True, description=description, **ranges)).value

        output = declare('output', '', ParameterType.PARAMETER_STRING,
                         'bag directory to write; empty = runs/recording-<UTC timestamp>')
        topic_names = declare('topics', [topic.name for topic in contract.TOPICS],
                              ParameterType.PARAMETER_STRING_ARRAY,
                              'contract topics to record (default: all of them)')
        progress_period_s = declare(
            'progress_period_s', 5.0, ParameterType.PARAMETER_DOUBLE,
            'period of the progress line on stdout [s]; 0 = none',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)])
        flush_period_s = declare(
            'flush_period_s', FLUSH_PERIOD_S, ParameterType.PARAMETER_DOUBLE,
            'longest time a received message waits in memory before it is on disk [s]',
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=60.0)])
        max_bag_size = declare(
            'max_bag_size', 0, ParameterType.PARAMETER_INTEGER,
            'split into a new file when the current one reaches this size [bytes]; 0 = never',
            integer_range=[IntegerRange(from_value=0, to_value=2**62)])
        max_bag_duration_s = declare(
            'max_bag_duration_s', 0.0, ParameterType.PARAMETER_DOUBLE,
            'split into a new file when the current one spans this much time [s]; 0 = never',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e9)])
        resume = declare('resume', False, ParameterType.PARAMETER_BOOL,
                         'continue a bag already in output in a new file (restarted recorder)')
        custom_entries = declare('custom_data', [''], ParameterType.PARAMETER_STRING_ARRAY,
                                 'KEY=VALUE entries for the custom_data of metadata.yaml')
        unknown = [name for name in topic_names if name not in TOPICS_BY_NAME]
        if unknown:
            raise RecordingError(f'recorder: topics {unknown} are not contract topics; known: '
                                 f'{sorted(TOPICS_BY_NAME)}')
        custom_data = parse_custom_data(e for e in custom_entries if e)
        custom_data.setdefault('uam.recorder', 'uam_tools.recorder')
        self.output = output or default_output_path()
        started_utc = datetime.datetime.now(datetime.UTC).isoformat()
        topics = [TOPICS_BY_NAME[name] for name in dict.fromkeys(topic_names)]
        self.bag = BagWriter(
            self.output, [BagTopic(t.name, t.type_name, t.qos) for t in topics],
            max_bag_size_bytes=max_bag_size, max_bag_duration_s=max_bag_duration_s,
            flush_period_s=flush_period_s, resume=resume, custom_data=custom_data,
            library='uam_tools.recorder',
            file_metadata={'uam_recording': {
                'recorder': 'uam_tools.recorder', 'started_utc': started_utc,
                'log_time': 'sim' if self.get_parameter('use_sim_time').value else 'wall',
                'topics': ' '.join(t.name for t in topics)}})
        self.rejected = {}                 # (topic, reason) -> count
        self.limits = None                 # the run's validation limits, from /uam/scenario
        self.airspace = None
        self._started = time.monotonic()
        self.subscriptions_by_topic = {}
        for topic in topics:
            message_type = contract.message_class(topic.type_name)
            self.subscriptions_by_topic[topic.name] = self.create_subscription(
                message_type, topic.name, self._callback(topic.name, message_type),
                recording_qos(topic.qos), raw=True)
        # Flush an idle open chunk on time even when no message arrives.
        self.flush_timer = self.create_timer(min(flush_period_s / 2, 0.5), self.bag.poll)
        # Announce the recorder so that a lock-step simulator waits for it before step 0.
        self.announcer = Announcer(self, ROLE_RECORDER)
        self.announcer.announce(ready=True,
                                traffic_subscriptions=int(contract.TRAFFIC.name in topic_names))
        self.progress_timer = None
        if progress_period_s > 0:
            self.progress_timer = self.create_timer(progress_period_s, self.print_progress)
        starts = self.bag.custom_data.get('uam.recorder_starts', '1')
        print(f'recorder: recording {len(self.subscriptions_by_topic)} topics to {self.output} '
              f'(file {os.path.basename(self.bag.current_file)}'
              f'{f", recorder start {starts} of this bag" if starts != "1" else ""})',
              flush=True)

    def _callback(self, topic, message_type):
        def on_message(data, info):
            problem, detail, msg = message_problem(topic, data, message_type, self.limits,
                                                   self.airspace)
            if problem is None and topic == contract.SCENARIO.name and self.airspace is None:
                try:
                    self.limits, self.airspace = limits_of_scenario(msg)
                except ValueError as error:
                    problem, detail = 'bad_value', str(error)
            if problem is not None:
                key = (topic, problem)
                if key not in self.rejected:
                    self.get_logger().warning(f'{topic}: message rejected ({problem}: {detail}); '
                                              f'not recorded (logged once per topic and reason)')
                self.rejected[key] = self.rejected.get(key, 0) + 1
                self.bag.set_custom_data(REJECTED_KEY, self.rejected_text())
                return
            # Receive time from the node clock (wall or sim time); source timestamp as publish.
            self.bag.write(topic, data, self.get_clock().now().nanoseconds,
                           info.get('source_timestamp') or None)
        return on_message

    def rejected_text(self):
        """``'/uam/traffic undecodable: 2, ...'`` (or '')."""
        return ', '.join(f'{topic} {reason}: {n}' for (topic, reason), n in self.rejected.items())

    def print_progress(self):
        elapsed_s = time.monotonic() - self._started
        print(f'recorder: {elapsed_s:.1f} s, {self.bag.message_count} messages '
              f'({format_counts(self.bag.counts)})', flush=True)

    def finish(self):
        """Close the bag (summary, metadata) and print the final count line."""
        if self.bag.closed:
            return
        self.bag.close()
        rejected = f'; rejected {self.rejected_text()}' if self.rejected else ''
        splits = f', {len(self.bag.files)} files' if len(self.bag.files) > 1 else ''
        print(f'recorder: wrote {self.bag.message_count} messages to {self.output} '
              f'({format_counts(self.bag.counts)}){splits}{rejected}', flush=True)


def main(args=None):
    """Run the recorder until SIGINT/SIGTERM; returns the exit status (1 if it cannot start)."""
    rclpy.init(args=args)
    try:
        node = Recorder()
    except (RecordingError, LookupError, ValueError) as error:
        print(str(error) if str(error).startswith('recorder:') else f'recorder: {error}',
              file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 1
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # A signal that shuts the context down between two waits of the executor surfaces as
        # RCLError ('context is not valid'): that is a shutdown too; anything else is a bug.
        if node.context.ok():
            raise
    finally:
        node.finish()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
