"""An attacker on the run's DDS domain: answers every /uam/traffic it sees with commands.

For each traffic message it receives it publishes, as if it were avoidance host 0, a zero
velocity for every aircraft of that step that host 0 owns (id % host count == 0; a plausible
command: it freezes those flights). Reacting at once, it answers before the real host, whose
commands for the same aircraft and step are then refused as conflicting. It
takes host 0's node name, ``/uam/avoidance/avoidance_host_0``, so that the simulator's check of
the commands' sender (the announced sender, publishing /uam/commands in the ROS graph) cannot
tell it from the real host: without transport security nothing can. Runs
until SIGINT/SIGTERM or ``--timeout``; then writes what it saw and sent as JSON to ``--report``.
Started by test/test_security.py with whatever transport environment the test gives it.
"""

import argparse
import json
import signal
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from uam_common import contract
from uam_common.conversions import commands_to_msg
from uam_interfaces.msg import Traffic, VelocityCommands

SPOOFED_SENDER = '/uam/avoidance/avoidance_host_0'


class Intruder(Node):
    def __init__(self, host_count):
        super().__init__('avoidance_host_0', namespace='/uam/avoidance')
        self.host_count = int(host_count)
        self.traffic_seen = 0
        self.commands_sent = 0
        self.publisher = self.create_publisher(VelocityCommands, contract.COMMANDS.name,
                                               contract.COMMANDS.qos)
        self.create_subscription(Traffic, contract.TRAFFIC.name, self.on_traffic,
                                 contract.TRAFFIC.qos)

    def on_traffic(self, msg):
        self.traffic_seen += 1
        ids = np.asarray(msg.aircraft_ids, dtype=np.int64)
        ids = ids[ids % self.host_count == 0]   # host 0's: the simulator refuses the others
        if len(ids) == 0:
            return
        time_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.publisher.publish(commands_to_msg(msg.step, time_s, SPOOFED_SENDER, ids,
                                               np.zeros((len(ids), 3))))
        self.commands_sent += 1


def main():
    parser = argparse.ArgumentParser(prog='intruder')
    parser.add_argument('--report', required=True, help='JSON file written at exit')
    parser.add_argument('--timeout', type=float, default=300.0, help='stop after [s]')
    parser.add_argument('--host-count', type=int, default=2, help="the run's avoidance hosts")
    args, ros_args = parser.parse_known_args()
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    rclpy.init(args=ros_args)
    node = Intruder(args.host_count)
    print('intruder: ready', flush=True)    # the test starts the run only after this line
    deadline = time.monotonic() + args.timeout
    try:
        while rclpy.ok() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        with open(args.report, 'w', encoding='utf-8') as out:
            json.dump({'traffic_seen': node.traffic_seen,
                       'commands_sent': node.commands_sent}, out)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
