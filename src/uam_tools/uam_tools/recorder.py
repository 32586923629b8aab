"""The ``recorder`` node: every contract topic to one MCAP file in the rosbag2 layout.

Subscribes to the contract topics (``uam_common.contract``) with their contract QoS and
``raw=True`` (nothing is deserialized), and appends each message to the file as it arrives.

Parameters:
    output (string): the .mcap file; '' = ``runs/recording-<UTC timestamp>.mcap`` under the
        working directory. Parent directories are created.
    topics (string[]): contract topic names to record; default all of ``contract.TOPICS``.
    progress_period_s (double): period of the progress line on stdout [s]; 0 = none.

Message times: ``log_time`` is the receive time read from the node clock [ns]: wall time (UNIX
epoch) by default, simulation time when the node runs with ``use_sim_time:=true`` (then messages
received before the first ``/clock`` are stamped 0). ``publish_time`` is the publisher's source
timestamp from the middleware [ns, wall time].

Stopping: SIGINT, SIGTERM or an external ``rclpy`` shutdown end the spin; the file is then
finished (open chunk, summary, indexes, footer) and a final line
``recorder: wrote N messages to PATH (topic: n, ...)`` is printed. Every message whose callback
ran is in the file. A SIGKILL loses the open chunk and the summary (``mcap recover`` rebuilds
the rest).
"""

import datetime
import os
import sys
import time

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile

from uam_common import contract
from uam_common.participants import Announcer, ROLE_RECORDER
from uam_tools.recording import RecordingError, Ros2McapWriter

TOPICS_BY_NAME = {topic.name: topic for topic in contract.TOPICS}
RECORD_DEPTH = 100


def default_output_path(now=None):
    """``runs/recording-<UTC timestamp>.mcap``, e.g. ``runs/recording-20250101T120000Z.mcap``."""
    now = now or datetime.datetime.now(datetime.UTC)
    return os.path.join('runs', f'recording-{now.strftime("%Y%m%dT%H%M%SZ")}.mcap')


def format_counts(counts):
    """``'/uam/traffic: 12, /clock: 12'`` for the topics with messages (or 'none')."""
    text = ', '.join(f'{topic}: {n}' for topic, n in counts.items() if n)
    return text or 'none'


def recording_qos(qos):
    """The recorder's subscription QoS: the contract's, with a queue of at least RECORD_DEPTH.

    Same reliability and durability (so it matches the publishers, and a transient-local topic
    delivers its current sample to the recorder), but a deeper queue: a burst (e.g. a latched
    topic republished several times in a row) waits for the recorder instead of overwriting.
    """
    return QoSProfile(history=qos.history, depth=max(qos.depth, RECORD_DEPTH),
                      reliability=qos.reliability, durability=qos.durability)


class Recorder(Node):
    """Writes every message of the chosen contract topics to an MCAP file as it arrives."""

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        output = self.declare_parameter(
            'output', '', ParameterDescriptor(
                type=ParameterType.PARAMETER_STRING, read_only=True,
                description='MCAP file to write; empty = runs/recording-<UTC timestamp>.mcap'
            )).value
        topic_names = self.declare_parameter(
            'topics', [topic.name for topic in contract.TOPICS], ParameterDescriptor(
                type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
                description='contract topics to record (default: all of them)')).value
        progress_period_s = self.declare_parameter(
            'progress_period_s', 5.0, ParameterDescriptor(
                type=ParameterType.PARAMETER_DOUBLE, read_only=True,
                description='period of the progress line on stdout [s]; 0 = none')).value
        unknown = [name for name in topic_names if name not in TOPICS_BY_NAME]
        if unknown:
            raise RecordingError(f'recorder: topics {unknown} are not contract topics; known: '
                                 f'{sorted(TOPICS_BY_NAME)}')
        self.output = output or default_output_path()
        self.writer = Ros2McapWriter(self.output, library='uam_tools.recorder')
        self.writer.add_metadata('uam_recording', {
            'recorder': 'uam_tools.recorder',
            'started_utc': datetime.datetime.now(datetime.UTC).isoformat(),
            'log_time': 'sim' if self.get_parameter('use_sim_time').value else 'wall',
            'topics': ' '.join(topic_names),
        })
        self._started = time.monotonic()
        self.subscriptions_by_topic = {}
        for name in dict.fromkeys(topic_names):      # once each, in the order given
            topic = TOPICS_BY_NAME[name]
            self.writer.add_topic(topic.name, topic.type_name, topic.qos)
            self.subscriptions_by_topic[name] = self.create_subscription(
                contract.message_class(topic.type_name), topic.name, self._callback(topic.name),
                recording_qos(topic.qos), raw=True)
        # Announce the recorder so that a lock-step simulator waits for it before step 0.
        self.announcer = Announcer(self, ROLE_RECORDER)
        self.announcer.announce(ready=True,
                                traffic_subscriptions=int(contract.TRAFFIC.name in topic_names))
        self.progress_timer = None
        if progress_period_s > 0:
            self.progress_timer = self.create_timer(progress_period_s, self.print_progress)
        print(f'recorder: recording {len(self.subscriptions_by_topic)} topics to {self.output}',
              flush=True)

    def _callback(self, topic):
        def on_message(data, info):
            # Receive time from the node clock (wall or sim time); source timestamp as publish.
            self.writer.write(topic, data, self.get_clock().now().nanoseconds,
                              info.get('source_timestamp') or None)
        return on_message

    def print_progress(self):
        elapsed_s = time.monotonic() - self._started
        print(f'recorder: {elapsed_s:.1f} s, {self.writer.message_count} messages '
              f'({format_counts(self.writer.counts)})', flush=True)

    def finish(self):
        """Finish the file (summary, indexes, footer) and print the final count line."""
        if self.writer.closed:
            return
        self.writer.close()
        print(f'recorder: wrote {self.writer.message_count} messages to {self.output} '
              f'({format_counts(self.writer.counts)})', flush=True)


def main(args=None):
    """Run the recorder until SIGINT/SIGTERM; returns the exit status (1 if it cannot start)."""
    rclpy.init(args=args)
    try:
        node = Recorder()
    except (RecordingError, LookupError) as error:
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
