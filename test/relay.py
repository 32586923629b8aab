#!/usr/bin/env python3
"""A lossy link on purpose: forwards the lock-step streams between an avoidance host and the
rest, dropping and delaying messages at random.

The host is started with its topics remapped onto ``/relay/...``
(``-r /uam/traffic:=/relay/traffic -r /uam/commands:=/relay/commands
-r /uam/guidance_status:=/relay/guidance_status``); this node forwards /uam/traffic and
/uam/guidance_status to it and its /relay/commands back to /uam/commands, as raw CDR bytes,
each message dropped with probability ``--drop`` and otherwise delayed by a uniform
0..``--delay-ms``. Prints one line per 100 messages and a final ``relay: forwarded F, dropped D,
delayed L`` on SIGINT/SIGTERM.

Usage: ``python relay.py --drop 0.1 --delay-ms 200 --seed 1``.
"""

import argparse
import random
import sys

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from uam_common import contract

LINKS = (  # (from, to, contract topic)
    ('/uam/traffic', '/relay/traffic', contract.TRAFFIC),
    ('/uam/guidance_status', '/relay/guidance_status', contract.GUIDANCE_STATUS),
    ('/relay/commands', '/uam/commands', contract.COMMANDS),
)


class Relay(Node):
    def __init__(self, drop, delay_ms, seed):
        super().__init__('relay')
        self.rng = random.Random(seed)
        self.drop, self.delay_s = float(drop), float(delay_ms) / 1e3
        self.counts = {'forwarded': 0, 'dropped': 0, 'delayed': 0}
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.delayed = set()
        for source, target, topic in LINKS:
            kind = contract.message_class(topic.type_name)
            publisher = self.create_publisher(kind, target, topic.qos)
            qos = contract.GUIDANCE_WATCH if topic is contract.GUIDANCE_STATUS else topic.qos
            self.create_subscription(kind, source, lambda data, p=publisher: self.on(data, p),
                                     qos, raw=True)

    def on(self, data, publisher):
        if self.rng.random() < self.drop:
            self.counts['dropped'] += 1
            return
        delay = self.rng.uniform(0.0, self.delay_s)
        if delay <= 0.0:
            self.forward(data, publisher)
            return
        self.counts['delayed'] += 1
        timer = None

        def fire():
            self.destroy_timer(timer)
            self.delayed.discard(timer)
            self.forward(data, publisher)
        timer = self.create_timer(delay, fire, clock=self.steady)
        self.delayed.add(timer)

    def forward(self, data, publisher):
        publisher.publish(data)
        self.counts['forwarded'] += 1
        if self.counts['forwarded'] % 100 == 0:
            print(f'relay: {self.counts}', flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--drop', type=float, default=0.1)
    parser.add_argument('--delay-ms', type=float, default=200.0)
    parser.add_argument('--seed', type=int, default=1)
    args, ros_args = parser.parse_known_args()
    rclpy.init(args=ros_args)
    node = Relay(args.drop, args.delay_ms, args.seed)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        c = node.counts
        print(f'relay: forwarded {c["forwarded"]}, dropped {c["dropped"]}, delayed '
              f'{c["delayed"]}', flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
