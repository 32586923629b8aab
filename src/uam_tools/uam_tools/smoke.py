"""Smoke run of the DDS plumbing: one process publishes uam_interfaces/Traffic, another checks it.

``smoke_talker`` publishes ``/uam/traffic`` messages with a known content (aircraft i at
x = i m, step number k); ``smoke_listener`` receives them, checks every field against the same
rule, prints one line per message and exits 0 after ``--count`` good messages (1 on a bad
message or a timeout).
"""

import argparse
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from uam_interfaces.msg import Traffic

TOPIC = '/uam/traffic'
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def expected_traffic(step, n_aircraft):
    """What the talker publishes at ``step``: aircraft i at (i, k, 500) m, velocity (1, 0, 0)."""
    msg = Traffic()
    msg.header.frame_id = 'airspace'
    msg.step = step
    msg.dt_s = 1.0
    msg.aircraft_ids = list(range(n_aircraft))
    msg.positions = [v for i in range(n_aircraft) for v in (float(i), float(step), 500.0)]
    msg.velocities = [v for _ in range(n_aircraft) for v in (1.0, 0.0, 0.0)]
    msg.region_ids = [0] * n_aircraft
    return msg


class SmokeTalker(Node):
    def __init__(self, n_aircraft, period_s):
        super().__init__('smoke_talker')
        self.n_aircraft = n_aircraft
        self.step = 0
        self.publisher = self.create_publisher(Traffic, TOPIC, QOS)
        self.timer = self.create_timer(period_s, self.publish)

    def publish(self):
        self.publisher.publish(expected_traffic(self.step, self.n_aircraft))
        self.step += 1


class SmokeListener(Node):
    def __init__(self, count):
        super().__init__('smoke_listener')
        self.count = count
        self.good = 0
        self.error = None
        self.subscription = self.create_subscription(Traffic, TOPIC, self.on_traffic, QOS)

    def on_traffic(self, msg):
        want = expected_traffic(msg.step, len(msg.aircraft_ids))
        fields = ('aircraft_ids', 'positions', 'velocities', 'region_ids')
        bad = [f for f in fields if list(getattr(msg, f)) != list(getattr(want, f))]
        if bad or msg.header.frame_id != 'airspace':
            self.error = f'step {msg.step}: fields differ from what was sent: {bad}'
            return
        self.good += 1
        print(f'smoke_listener: step {msg.step}: {len(msg.aircraft_ids)} aircraft ok', flush=True)


def talker_main(args=None):
    parser = argparse.ArgumentParser(prog='smoke_talker')
    parser.add_argument('--aircraft', type=int, default=100)
    parser.add_argument('--period', type=float, default=0.1, help='publish period [s]')
    parsed, ros_args = parser.parse_known_args(args)
    rclpy.init(args=ros_args)
    node = SmokeTalker(parsed.aircraft, parsed.period)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def listener_main(args=None):
    parser = argparse.ArgumentParser(prog='smoke_listener')
    parser.add_argument('--count', type=int, default=5, help='good messages to wait for')
    parser.add_argument('--timeout', type=float, default=30.0, help='give up after [s]')
    parsed, ros_args = parser.parse_known_args(args)
    rclpy.init(args=ros_args)
    node = SmokeListener(parsed.count)
    deadline = time.monotonic() + parsed.timeout
    status = 1
    try:
        while rclpy.ok() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
            if node.error:
                print(f'smoke_listener: ERROR {node.error}', file=sys.stderr)
                break
            if node.good >= parsed.count:
                status = 0
                break
        else:
            print(f'smoke_listener: timed out after {parsed.timeout} s with {node.good} of '
                  f'{parsed.count} messages', file=sys.stderr)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(status)
