#!/usr/bin/env python3
"""A user's own guidance node: honours the uam-atm topic contract, imports nothing of ours.

It only needs rclpy and the uam_interfaces messages. Every time new flights appear in
/uam/flight_plans it publishes, on /uam/paths (reliable, transient local, keep last 1: a complete
snapshot each time), a path for every flight it knows: origin -> a detour waypoint -> destination,
the detour lying `offset_m` to the right of the straight line's midpoint (a toy policy that keeps
opposite streams apart). Run it in place of ours:

    ./uam run --guidance-cmd "python examples/external_guidance.py"

The avoidance agents follow whatever path revision they last received. It also acknowledges
every traffic step on /uam/guidance_status (the revision of its latest snapshot; status_version
0, as it publishes no /uam/airspace; the same message when a step comes again), so it can take
part in lock-step too:

    ./uam run --guidance-cmd "python examples/external_guidance.py" --guidance-sync
"""

import array
import math
import sys

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from uam_interfaces.msg import FlightPaths, FlightPlans, GuidanceStatus, Traffic

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# The acknowledgements carry a liveliness lease of 1 s: hosts that wait for them (and ask for a
# lease) see in time when this node is gone, and fly their last paths meanwhile.
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                    liveliness=LivelinessPolicy.AUTOMATIC,
                    liveliness_lease_duration=Duration(seconds=1.0))


class DetourGuidance(Node):
    def __init__(self):
        super().__init__('example_guidance')
        self.offset_m = self.declare_parameter('offset_m', 120.0).value
        self.paths = {}
        self.revision = 0
        self.acks = {}      # traffic step -> its acknowledgement (sent again if it comes again)
        self.publisher = self.create_publisher(FlightPaths, '/uam/paths', LATCHED)
        self.status_pub = self.create_publisher(GuidanceStatus, '/uam/guidance_status', STATUS)
        self.create_subscription(FlightPlans, '/uam/flight_plans', self.on_plans, LATCHED)
        self.create_subscription(Traffic, '/uam/traffic', self.on_traffic, STREAM)
        self.get_logger().info(f'example guidance: detour {self.offset_m} m to the right')

    def detour(self, o, d):
        """Waypoints origin -> offset midpoint -> destination, flattened [m]."""
        dx, dy = d[0] - o[0], d[1] - o[1]
        length = math.hypot(dx, dy) or 1.0
        # right-hand normal of the direction of flight (ENU: x east, y north)
        nx, ny = dy / length, -dx / length
        mid = ((o[0] + d[0]) / 2 + self.offset_m * nx, (o[1] + d[1]) / 2 + self.offset_m * ny,
               (o[2] + d[2]) / 2)
        return [*o, *mid, *d]

    def on_plans(self, msg):
        # FlightPlans is a struct of arrays: flight k flies origins[3k:3k+3] to
        # destinations[3k:3k+3] (x, y, z in the ENU frame "airspace", m).
        new = [k for k, i in enumerate(msg.aircraft_ids) if i not in self.paths]
        if not new:
            return
        for k in new:
            self.paths[msg.aircraft_ids[k]] = self.detour(msg.origins[3 * k:3 * k + 3],
                                                          msg.destinations[3 * k:3 * k + 3])
        self.revision += 1
        out = FlightPaths(revision=self.revision, method='example-detour')
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'airspace'
        # FlightPaths is a struct of arrays too: path i has waypoint_counts[i] waypoints, the
        # paths' waypoints follow each other in `waypoints`, their intermediate waypoints' region
        # ids in `region_ids` (-1: the detour stands for no region).
        ids = sorted(self.paths)
        out.aircraft_ids = array.array('I', ids)
        out.waypoint_counts = array.array('I', [3] * len(ids))
        out.waypoints = array.array('d', [v for i in ids for v in self.paths[i]])
        out.region_ids = array.array('i', [-1] * len(ids))
        self.publisher.publish(out)
        self.get_logger().info(f'revision {self.revision}: {len(new)} new paths, '
                               f'{len(self.paths)} in all')

    def on_traffic(self, msg):
        if msg.step not in self.acks:
            # Only the latest snapshot counts for the agents: name its revision.
            ack = GuidanceStatus(step=msg.step, revision=self.revision, status_version=0)
            ack.header.stamp = msg.header.stamp
            ack.header.frame_id = 'airspace'
            self.acks = {s: a for s, a in self.acks.items() if s > msg.step - 100}
            self.acks[msg.step] = ack
        self.status_pub.publish(self.acks[msg.step])


def main(args=None):
    rclpy.init(args=args)
    node = DetourGuidance()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
