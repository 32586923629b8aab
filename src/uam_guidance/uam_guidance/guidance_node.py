"""ROS 2 centralized route guidance node (thin adapter around ``uam_guidance.manager``).

Subscribes to flight plans and per-step traffic; replans - periodically, on new flights, on
airspace changes and on request - with the planner method chosen by parameter, and publishes
every current path on ``/uam/paths`` (latched snapshot) and one ``/uam/guidance_status`` per
traffic step (lock-step synchronisation). Publishes the airspace and its status on
``/uam/airspace`` (latched). Services under ``/uam/guidance/``: ``set_region_closed`` (whole
regions or triangular sub-cells: dynamic no-fly zones), ``set_region_capacity``, ``replan``.
"""

import collections
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
import yaml

from uam_common import contract
from uam_common.airspace import Airspace, AirspaceConfig
from uam_common.conversions import (
    airspace_to_msg,
    flight_plans_from_msg,
    paths_to_msg,
    time_msg,
    traffic_from_msg,
)
from uam_common.parameters import (
    airspace_config_from_parameters,
    AIRSPACE_DESCRIPTIONS,
    airspace_parameters,
    declare_parameters,
)
from uam_guidance.manager import GuidanceManager
from uam_guidance.planner import make_planner
from uam_interfaces.msg import Airspace as AirspaceMsg
from uam_interfaces.msg import FlightPaths, FlightPlans, GuidanceStatus, Traffic
from uam_interfaces.srv import Replan, SetRegionCapacity, SetRegionClosed

PARAMETERS = {
    'planner': ('fast', "planner method: 'fast' (the paper's Alg. 1-4), 'exhaustive' (exact, "
                        "small fleets), 'direct' (no guidance: direct routes)"),
    'replan_period_s': (60.0, 'replan at least this often [s of simulation time]'),
    'replan_on_new_flights': (True, 'replan when new flights become active'),
    'planner_params': ('{}', 'extra keyword arguments of the planner as a YAML mapping, e.g. '
                             "'{improvement_passes: 3, allow_closed_origin: true}'"),
    'replan_scope': ('all', "'all' (every active aircraft at every trigger, the paper's) or "
                            "'incremental' (new flights and touched aircraft only)"),
    'affected_by_new_flights': (False, "with 'incremental': also replan the aircraft sharing "
                                       "a cell with a new flight's path"),
    'keep_tube_commitments': (True, "aircraft out of their destination's layer keep their "
                                    'paths at replans (tube decisions stick)'),
    'asynchronous_replans': (False, 'plan in a worker thread and publish when ready (real '
                                    'time); false plans within the traffic callback (lock-step)'),
}


class GuidanceNode(Node):
    def __init__(self, context=None):
        super().__init__('guidance', namespace='/uam', context=context)
        values = declare_parameters(self, {k: v[0] for k, v in PARAMETERS.items()},
                                    {k: v[1] for k, v in PARAMETERS.items()})
        values.update(declare_parameters(self, airspace_parameters(AirspaceConfig()),
                                         AIRSPACE_DESCRIPTIONS))
        self.airspace = Airspace(airspace_config_from_parameters(values))
        self.method = values['planner']
        planner_params = yaml.safe_load(values['planner_params']) or {}
        if not isinstance(planner_params, dict):
            raise ValueError(f'parameter planner_params: expected a YAML mapping, got '
                             f"{values['planner_params']!r}")
        self.manager = GuidanceManager(
            self.airspace, make_planner(self.method, self.airspace, **planner_params),
            replan_period_s=float(values['replan_period_s']),
            replan_on_new_flights=bool(values['replan_on_new_flights']),
            replan_scope=str(values['replan_scope']),
            affected_by_new_flights=bool(values['affected_by_new_flights']),
            asynchronous=bool(values['asynchronous_replans']),
            keep_tube_commitments=bool(values['keep_tube_commitments']))
        self.plans = {}            # id -> (origin, destination)
        self.known = set()         # ids handed to the manager
        self.pending = collections.deque()
        self.last_time_s = 0.0
        self.published_revision = 0
        self.airspace_pub = self.create_publisher(AirspaceMsg, contract.AIRSPACE.name,
                                                  contract.AIRSPACE.qos)
        self.paths_pub = self.create_publisher(FlightPaths, contract.PATHS.name,
                                               contract.PATHS.qos)
        self.status_pub = self.create_publisher(GuidanceStatus, contract.GUIDANCE_STATUS.name,
                                                contract.GUIDANCE_STATUS.qos)
        self.create_subscription(FlightPlans, contract.FLIGHT_PLANS.name, self.on_plans,
                                 contract.FLIGHT_PLANS.qos)
        self.create_subscription(Traffic, contract.TRAFFIC.name, self.on_traffic,
                                 contract.TRAFFIC.qos)
        self.create_service(SetRegionClosed, '/uam/guidance/set_region_closed', self.on_closed)
        self.create_service(SetRegionCapacity, '/uam/guidance/set_region_capacity',
                            self.on_capacity)
        self.create_service(Replan, '/uam/guidance/replan', self.on_replan)
        self.publish_airspace()
        self.get_logger().info(f'guidance: planner {self.method!r}, {self.airspace.n_regions} '
                               f'regions in {self.airspace.n_layers} layer(s)')

    def publish_airspace(self):
        self.airspace_pub.publish(airspace_to_msg(self.airspace, self.last_time_s))

    # -- inputs ------------------------------------------------------------------------------
    def on_plans(self, msg):
        plans = flight_plans_from_msg(msg)
        for i, origin, destination in zip(plans.ids, plans.origins, plans.destinations):
            self.plans[int(i)] = (origin, destination)
        self.try_process()

    def on_traffic(self, msg):
        self.pending.append(traffic_from_msg(msg))
        self.try_process()

    def try_process(self):
        while self.pending:
            traffic = self.pending[0]
            new = [int(i) for i in traffic.ids if int(i) not in self.known]
            if any(i not in self.plans for i in new):
                return          # a flight plan is still on its way
            self.pending.popleft()
            self.handle_step(traffic, new)

    def handle_step(self, traffic, new):
        active = {int(i) for i in traffic.ids}
        gone = sorted(i for i in self.known if i not in active)
        if gone:
            self.manager.remove_flights(np.array(gone, dtype=np.int64))
            self.known.difference_update(gone)
        if new:
            self.manager.add_flights(np.array(new, dtype=np.int64),
                                     np.array([self.plans[i][0] for i in new]),
                                     np.array([self.plans[i][1] for i in new]))
            self.known.update(new)
        self.last_time_s = traffic.time_s
        version = self.airspace.status_version
        # As in the in-process runner: guidance is consulted only when aircraft are flying.
        result = (self.manager.update(traffic.time_s, traffic.ids, traffic.positions)
                  if len(traffic.ids) else None)
        if self.airspace.status_version != version:    # a scheduled closure started or ended
            self.publish_airspace()
        if result is not None:
            self.published_revision = int(self.manager.revision)
            paths = {i: (p.waypoints, p.region_ids) for i, p in result.paths.items()}
            self.paths_pub.publish(paths_to_msg(
                traffic.time_s, self.published_revision, traffic.step, self.method, paths,
                result.failures, result.plan_ms, result.cost_s))
            for aircraft_id, reason in sorted(result.failures.items()):
                self.get_logger().warning(f'aircraft {aircraft_id}: {reason}')
        status = GuidanceStatus(step=traffic.step, revision=self.published_revision,
                                status_version=int(self.airspace.status_version),
                                replanned=result is not None)
        status.header.stamp = time_msg(traffic.time_s)
        status.header.frame_id = contract.FRAME_ID
        self.status_pub.publish(status)

    # -- services ----------------------------------------------------------------------------
    def on_closed(self, request, response):
        try:
            regions = [int(r) for r in request.region_ids]
            if not regions:
                raise ValueError('no region_ids given')
            if len(request.subcells):
                for region in regions:
                    self.airspace.set_subcells_closed(region, list(request.subcells),
                                                      bool(request.closed))
            else:
                self.airspace.set_region_closed(regions, bool(request.closed))
        except (ValueError, IndexError) as exc:
            response.success, response.message = False, str(exc)
        else:
            what = (f'sub-cells {list(request.subcells)} of ' if len(request.subcells) else '')
            response.success = True
            response.message = (f'{"closed" if request.closed else "opened"} {what}regions '
                                f'{regions}; replanning at the next step')
            self.get_logger().info(response.message)
            self.publish_airspace()
        response.status_version = int(self.airspace.status_version)
        return response

    def on_capacity(self, request, response):
        try:
            self.airspace.set_critical_accumulation([int(r) for r in request.region_ids],
                                                    float(request.critical_accumulation))
        except (ValueError, IndexError) as exc:
            response.success, response.message = False, str(exc)
        else:
            response.success = True
            response.message = (f'N_cr of regions {list(request.region_ids)} set to '
                                f'{request.critical_accumulation}; replanning at the next step')
            self.publish_airspace()
        response.status_version = int(self.airspace.status_version)
        return response

    def on_replan(self, request, response):
        started = time.perf_counter()
        self.manager.request_replan()
        response.success = True
        response.message = 'replan scheduled for the next traffic step'
        response.revision = int(self.manager.revision) + 1
        response.plan_ms = (time.perf_counter() - started) * 1e3
        return response


def main(args=None):
    rclpy.init(args=args)
    node = None
    try:
        node = GuidanceNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f'guidance_node: {exc}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
