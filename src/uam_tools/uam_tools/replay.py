"""``replay PATH``: republish a recording (a bag directory or one MCAP file) with its timing.

Every recorded message (but the participant announcements, unless named in ``--topics``) is
published on its topic with its type and the contract QoS (topics not
in the contract: the QoS in the channel's ``offered_qos_profiles``, else reliable/volatile/keep
last 100), as the raw CDR bytes of the file (nothing is decoded). The recorded inter-message
timing (log times) is kept, scaled by 1/rate; ``/clock`` is republished like any topic, so nodes
running with ``use_sim_time`` see simulation time advance at ``rate`` x the recorded pace.

Before the first message, the replay waits (up to ``--wait-subscribers`` s) until every topic
it publishes has a subscriber, so a listener started just before does not miss the start.

A bag split into several files is replayed file after file, as one recording.

With ``--foxglove [PORT]`` the ``live_view`` node runs beside the replay (a child process,
stopped at the end), so the Foxglove app shows it live.

Usage: ``replay PATH [--rate R] [--topics T ...] [--start-delay S] [--wait-subscribers S]
[--foxglove [PORT]] [--ros-args ...]`` (also ``uam replay ...``). Exit status: 0 after the last
message, 1 on bad input (missing file or directory, not a bag or MCAP file, unknown topic, type
not installed), 130 when interrupted. An unfinished recording (its recorder was killed) is
replayed as far as it is on disk, with a warning.
"""

import argparse
import copy
import sys
import time

import yaml

from uam_common import contract
from uam_tools import bag_format
from uam_tools.recording import read_messages, recording_info, RecordingError

DEFAULT_DEPTH = 100
BURST_DEPTH = 1000          # writer history of volatile topics (topic_qos)
TOPICS_BY_NAME = {topic.name: topic for topic in contract.TOPICS}


def replay_offset_s(log_time_ns, first_log_time_ns, rate):
    """Wall time after the start at which a message is republished [s].

    Args:
        log_time_ns: the message's recorded log time [ns].
        first_log_time_ns: log time of the first replayed message [ns].
        rate: replay speed factor (2 = twice as fast) [-], > 0.
    """
    return (log_time_ns - first_log_time_ns) * 1e-9 / rate


def qos_from_rosbag2_yaml(text):
    """QoSProfile from a channel's ``offered_qos_profiles`` (first profile), or None if unusable.

    Both forms are read: rosbag2 version 9 (policies by name) and version 8 (rmw integers).
    """
    try:
        profiles = bag_format.parse_offered_qos_profiles(text)
        return bag_format.qos_from_profile(profiles[0], default_depth=DEFAULT_DEPTH)
    except (yaml.YAMLError, ValueError, IndexError, TypeError, AttributeError):
        return None


def topic_qos(topic, type_name, offered_qos_profiles):
    """The QoS a topic is replayed with: contract, else recorded, else reliable default.

    Volatile keep-last topics get a history of at least BURST_DEPTH: a lock-step recording
    replayed fast is a burst (hundreds of messages per second), and a reliable keep-last
    writer drops the oldest unacknowledged samples of a slow reader once its history is full.
    Latched (transient local) topics keep their depth: late joiners get only what they would.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    known = TOPICS_BY_NAME.get(topic)
    if known is not None and known.type_name == type_name:
        qos = known.qos
    else:
        qos = (qos_from_rosbag2_yaml(offered_qos_profiles)
               or QoSProfile(depth=DEFAULT_DEPTH, reliability=ReliabilityPolicy.RELIABLE))
    if qos.durability == DurabilityPolicy.VOLATILE and qos.history == HistoryPolicy.KEEP_LAST \
            and qos.depth < BURST_DEPTH:
        qos = copy.copy(qos)       # the contract's profile is shared; liveliness etc. kept
        qos.depth = BURST_DEPTH
    return qos


def _parser():
    parser = argparse.ArgumentParser(
        prog='replay', description='Republish a recording (rosbag2 bag directory or one MCAP '
        'file) on its topics with its recorded timing; /clock included.')
    parser.add_argument('path', help='a bag directory (a run directory) or an .mcap file')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='speed factor: 2 = twice as fast (default 1)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='replay only these topics (default: all recorded)')
    parser.add_argument('--start-delay', type=float, default=0.0, metavar='S',
                        help='wait S seconds before the first message (after subscribers)')
    parser.add_argument('--wait-subscribers', type=float, default=None, metavar='S',
                        help='wait up to S seconds for every topic to have a subscriber '
                        f'(default {WAIT_SUBSCRIBERS_S:g}; with --foxglove '
                        f'{WAIT_LIVE_VIEW_S:g}, the live view takes seconds to start)')
    parser.add_argument('--progress-period', type=float, default=5.0, metavar='S',
                        help='progress line every S seconds, 0 = none (default 5)')
    parser.add_argument('--foxglove', type=int, nargs='?', const=8765, metavar='PORT',
                        help='serve the replay live to Foxglove (the live_view node) on PORT '
                        '(default 8765; 0 = any free port)')
    return parser


# Discovery is symmetric but not simultaneous: time for the other side to match.
SUBSCRIBER_MATCH_GRACE_S = 0.5
WAIT_SUBSCRIBERS_S = 2.0
WAIT_LIVE_VIEW_S = 60.0         # the replay starts as soon as the live view has subscribed


def _fail(text):
    print(f'replay: {text}', file=sys.stderr, flush=True)
    return 1


def main(argv=None):
    """Replay a recording; returns the exit status. ``argv`` None means ``sys.argv[1:]``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = []
    if '--ros-args' in argv:
        at = argv.index('--ros-args')
        argv, ros_args = argv[:at], argv[at:]
    args = _parser().parse_args(argv)
    if not args.rate > 0:
        return _fail(f'--rate must be > 0, got {args.rate}')
    if args.wait_subscribers is None:
        args.wait_subscribers = WAIT_LIVE_VIEW_S if args.foxglove is not None \
            else WAIT_SUBSCRIBERS_S
    if args.start_delay < 0 or args.wait_subscribers < 0:
        return _fail('--start-delay and --wait-subscribers must be >= 0')
    try:
        info = recording_info(args.path)
    except (FileNotFoundError, RecordingError) as error:
        return _fail(str(error))
    if not info.complete:
        if info.message_count == 0:
            return _fail(f'recording {args.path}: incomplete ({info.damage}) and no message is '
                         f'readable')
        print(f'replay: WARNING recording {args.path} is incomplete ({info.damage}); replaying '
              f'the {info.message_count} messages on disk', file=sys.stderr, flush=True)
    # Announcements describe the recorded run's processes, not its data: replayed into a live
    # graph they would announce participants that do not exist (only with --topics).
    topics = ([t for t in info.topics if t != contract.PARTICIPANTS.name] if args.topics is None
              else list(dict.fromkeys(args.topics)))
    missing = [t for t in topics if t not in info.topics]
    if missing:
        return _fail(f'{args.path}: topics {missing} are not in the recording; it has '
                     f'{sorted(info.topics)}')
    topics = [t for t in topics if info.topics[t].message_count > 0]
    classes = {}
    for topic in topics:
        type_name = info.topics[topic].type_name
        try:
            classes[topic] = contract.message_class(type_name)
        except (ImportError, AttributeError, ValueError) as error:
            return _fail(f'{args.path}: topic {topic}: message type {type_name!r} is not '
                         f'installed ({error})')
    live_view = _start_live_view(args.foxglove, ros_args) if args.foxglove is not None else None
    try:
        return _replay(args, info, topics, classes, ros_args)
    finally:
        if live_view is not None:
            _stop(live_view)


def _start_live_view(port, ros_args):
    """The live_view node as a child process serving Foxglove on ``port``."""
    import subprocess

    from uam_tools.executables import executable_path
    extra = ros_args[1:] if ros_args else []
    return subprocess.Popen([executable_path('uam_tools', 'live_view'), '--ros-args', '-p',
                             f'port:={int(port)}', *extra])


def _stop(process, timeout_s=10.0):
    import signal
    import subprocess

    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _replay(args, info, topics, classes, ros_args):
    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import ExternalShutdownException
    from rclpy.serialization import deserialize_message

    rclpy.init(args=['replay'] + ros_args)
    node = rclpy.create_node('replay')
    publishers = {
        topic: node.create_publisher(classes[topic], topic, topic_qos(
            topic, info.topics[topic].type_name, info.topics[topic].offered_qos_profiles))
        for topic in topics}
    total = sum(info.topics[t].message_count for t in topics)
    counts = dict.fromkeys(topics, 0)
    undecodable = {}        # topic -> messages skipped: they would not decode in a subscriber
    status = 0
    started = time.monotonic()
    try:
        deadline = started + args.wait_subscribers
        while (rclpy.ok() and time.monotonic() < deadline
               and any(p.get_subscription_count() == 0 for p in publishers.values())):
            time.sleep(0.05)
        if all(p.get_subscription_count() > 0 for p in publishers.values()):
            # The publisher has matched the subscriber; the subscriber may not have matched
            # the publisher yet, and a volatile reader drops what arrives before that.
            time.sleep(SUBSCRIBER_MATCH_GRACE_S)
        if args.start_delay:
            time.sleep(args.start_delay)
        print(f'replay: {args.path}: {total} messages on {len(topics)} topics, '
              f'{info.duration_s:.1f} s recorded, rate {args.rate:g}', flush=True)
        begin = time.monotonic()
        next_progress = begin + args.progress_period
        first_ns = None
        for topic, _, log_time_ns, data in read_messages(args.path, topics,
                                                            allow_incomplete=True):
            if first_ns is None:
                first_ns = log_time_ns
            target = begin + replay_offset_s(log_time_ns, first_ns, args.rate)
            while rclpy.ok():
                remaining = target - time.monotonic()
                if remaining <= 0:
                    break
                time.sleep(min(remaining, 0.05))
            if not rclpy.ok():
                raise ExternalShutdownException()
            try:
                deserialize_message(data, classes[topic])
            except Exception as error:      # rclpy's RMWError: another layout of the type
                if topic not in undecodable:
                    print(f'replay: WARNING {topic}: a message does not decode with the '
                          f'installed {info.topics[topic].type_name} ({error}); recorded with '
                          'another version of uam_interfaces? Such messages are skipped',
                          file=sys.stderr, flush=True)
                undecodable[topic] = undecodable.get(topic, 0) + 1
                continue
            publishers[topic].publish(data)
            counts[topic] += 1
            if args.progress_period > 0 and time.monotonic() >= next_progress:
                next_progress += args.progress_period
                print(f'replay: {sum(counts.values())}/{total} messages, '
                      f'{(log_time_ns - first_ns) * 1e-9:.1f} s of recording', flush=True)
        # Reliable samples may still be in flight: let subscribers acknowledge them.
        for publisher in publishers.values():
            publisher.wait_for_all_acked(Duration(seconds=2))
    except (KeyboardInterrupt, ExternalShutdownException):
        print('replay: interrupted', file=sys.stderr, flush=True)
        status = 130
    except (RecordingError, FileNotFoundError) as error:
        print(f'replay: {error}', file=sys.stderr, flush=True)
        status = 1
    except Exception:
        # Publishing races a signal's context shutdown (RCLError): interrupted, not a bug.
        if rclpy.ok():
            raise
        print('replay: interrupted', file=sys.stderr, flush=True)
        status = 130
    finally:
        published = sum(counts.values())
        summary = ', '.join(f'{t}: {n}' for t, n in counts.items() if n) or 'none'
        skipped = ''.join(f', skipped {n} on {t} that do not decode'
                          for t, n in undecodable.items())
        print(f'replay: published {published} of {total} messages from {args.path} in '
              f'{time.monotonic() - started:.1f} s ({summary}){skipped}', flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
