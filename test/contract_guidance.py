#!/usr/bin/env python3
"""A minimal external guidance node written from the README's contract alone (no uam_common).

Direct routes with one midpoint waypoint (region id -1: not a region centroid), one snapshot
when flight plans arrive, and one GuidanceStatus per traffic step (the same again for a step
that comes again; status_version 0: it publishes no /uam/airspace) so that avoidance hosts with
guidance_sync can wait for it. Used by test_external_guidance_contract.py.
"""

import array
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

RELIABLE = {'reliability': ReliabilityPolicy.RELIABLE, 'history': HistoryPolicy.KEEP_LAST}
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, **RELIABLE)
LATCHED_IN = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL, **RELIABLE)
STREAM = QoSProfile(depth=100, durability=DurabilityPolicy.VOLATILE, **RELIABLE)
STATUS = QoSProfile(depth=100, durability=DurabilityPolicy.VOLATILE,
                    liveliness=LivelinessPolicy.AUTOMATIC,
                    liveliness_lease_duration=Duration(seconds=1.0), **RELIABLE)


class ContractGuidance(Node):
    def __init__(self):
        super().__init__('contract_guidance')
        self.paths = {}         # aircraft id -> flattened waypoints
        self.revision = 0       # of the latest snapshot
        self.acks = {}          # step -> GuidanceStatus sent for it
        self.paths_pub = self.create_publisher(FlightPaths, '/uam/paths', LATCHED)
        self.status_pub = self.create_publisher(GuidanceStatus, '/uam/guidance_status', STATUS)
        self.create_subscription(FlightPlans, '/uam/flight_plans', self.on_plans, LATCHED_IN)
        self.create_subscription(Traffic, '/uam/traffic', self.on_traffic, STREAM)

    def on_plans(self, msg):
        # struct of arrays: flight k flies origins[3k:3k+3] -> destinations[3k:3k+3]
        new = [k for k, i in enumerate(msg.aircraft_ids) if i not in self.paths]
        for k in new:
            o, d = msg.origins[3 * k:3 * k + 3], msg.destinations[3 * k:3 * k + 3]
            self.paths[msg.aircraft_ids[k]] = [*o, *((a + b) / 2 for a, b in zip(o, d)), *d]
        if not new:
            return
        self.revision += 1
        out = FlightPaths(revision=self.revision, method='contract-test')
        out.header.stamp, out.header.frame_id = msg.header.stamp, 'airspace'
        # struct of arrays: every path has 3 waypoints here, one of them standing for no region
        ids = sorted(self.paths)
        out.aircraft_ids = array.array('I', ids)
        out.waypoint_counts = array.array('I', [3] * len(ids))
        out.waypoints = array.array('d', [v for i in ids for v in self.paths[i]])
        out.region_ids = array.array('i', [-1] * len(ids))
        self.paths_pub.publish(out)

    def on_traffic(self, msg):
        if msg.step not in self.acks:
            ack = GuidanceStatus(step=msg.step, revision=self.revision, status_version=0)
            ack.header.stamp, ack.header.frame_id = msg.header.stamp, 'airspace'
            self.acks[msg.step] = ack
        self.status_pub.publish(self.acks[msg.step])


def main():
    rclpy.init()
    node = ContractGuidance()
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
