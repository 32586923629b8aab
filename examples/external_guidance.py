#!/usr/bin/env python3
"""A user's own guidance node: honours the uam-atm topic contract, imports nothing of ours.

It only needs rclpy and the uam_interfaces messages. Every time new flights appear in
/uam/flight_plans it publishes, on /uam/paths (reliable, transient local, keep last 1: a complete
snapshot each time), a path for every flight it knows: origin -> a detour waypoint -> destination,
the detour lying `offset_m` to the right of the straight line's midpoint (a toy policy that keeps
opposite streams apart). Run it in place of ours:

    ./uam run --guidance-cmd "python examples/external_guidance.py"

The avoidance agents follow whatever path revision they last received; this node does not take
part in lock-step synchronisation (no /uam/guidance_status), which is why the launcher starts
the agents with guidance_sync:=false for an external guidance command.
"""

import array
import math
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from uam_interfaces.msg import FlightPath, FlightPaths, FlightPlans

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class DetourGuidance(Node):
    def __init__(self):
        super().__init__('example_guidance')
        self.offset_m = self.declare_parameter('offset_m', 120.0).value
        self.paths = {}
        self.revision = 0
        self.publisher = self.create_publisher(FlightPaths, '/uam/paths', LATCHED)
        self.create_subscription(FlightPlans, '/uam/flight_plans', self.on_plans, LATCHED)
        self.get_logger().info(f'example guidance: detour {self.offset_m} m to the right')

    def detour(self, plan):
        o, d = plan.origin, plan.destination
        dx, dy = d.x - o.x, d.y - o.y
        length = math.hypot(dx, dy) or 1.0
        # right-hand normal of the direction of flight (ENU: x east, y north)
        nx, ny = dy / length, -dx / length
        mid = ((o.x + d.x) / 2 + self.offset_m * nx, (o.y + d.y) / 2 + self.offset_m * ny,
               (o.z + d.z) / 2)
        return [o.x, o.y, o.z, *mid, d.x, d.y, d.z]

    def on_plans(self, msg):
        new = [p for p in msg.plans if p.aircraft_id not in self.paths]
        if not new:
            return
        for plan in new:
            self.paths[plan.aircraft_id] = self.detour(plan)
        self.revision += 1
        out = FlightPaths(revision=self.revision, method='example-detour')
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'airspace'
        out.paths = [FlightPath(aircraft_id=i, revision=self.revision,
                                region_ids=array.array('i', [-1]),
                                waypoints=array.array('d', w))
                     for i, w in sorted(self.paths.items())]
        self.publisher.publish(out)
        self.get_logger().info(f'revision {self.revision}: {len(new)} new paths, '
                               f'{len(self.paths)} in all')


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
