"""ROS 2 simulator node (thin adapter around ``uam_sim.simulation.Simulation``).

Loads a scenario, publishes ``/clock``, the scenario (``/uam/scenario``), flight plans, per-step
traffic, live metrics and RViz/Foxglove markers, and integrates the aircraft with the velocity
commands it receives on ``/uam/commands``. Two modes:

- ``lockstep``: step k is integrated as soon as commands for step k from every active aircraft
  have arrived, or when ``command_deadline_s`` of wall time has passed - then the aircraft
  without a command keeps its last one, and every such aircraft-step is counted as a deadline
  miss. Results equal the in-process batch runner's for the same scenario and seed.
- ``realtime``: the wall clock paces the steps (``dt_s / rate`` wall seconds per step); whatever
  commands arrived by the end of a step are used, the rest are deadline misses.

Scheduled no-fly zones of the scenario are applied through guidance's
``/uam/guidance/set_region_closed`` service at the step they start and end (when
``closures_via_service``), before that step's traffic is published, so guidance replans at the
same step as in the batch runner. At the end the run's summary is printed and, with
``output_dir``, written as ``summary.json`` (plus ``timeseries.npz``).
"""

import json
import os
import sys
import time

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray
import yaml

from uam_common import contract
from uam_common.conversions import (
    commands_from_msg,
    flight_plans_to_msg,
    time_msg,
    time_s_of,
    traffic_to_msg,
    xyz,
)
from uam_common.parameters import declare_parameters
from uam_interfaces.msg import Airspace as AirspaceMsg
from uam_interfaces.msg import Metrics, VelocityCommands
from uam_interfaces.srv import SetRegionClosed, SubmitFlight
from uam_sim.scenario import load_scenario
from uam_sim.simulation import ARRIVED, Simulation

PARAMETERS = {
    'scenario': ('', 'path of the scenario YAML (required)'),
    'seed': (-1, "demand seed; -1 = the scenario's"),
    'strategy': ('', "label of the run ('baseline', 'guidance', ...); empty = the scenario's"),
    'mode': ('lockstep', "'lockstep' (wait for every command, deterministic) or 'realtime' "
                         '(wall clock paces the steps)'),
    'rate': (1.0, 'realtime mode: simulated seconds per wall second'),
    'command_deadline_s': (10.0, 'lockstep mode: wall seconds to wait for the commands of a '
                                 'step before integrating without the missing ones'),
    'wait_for_subscribers': (0, 'before step 0, wait until /uam/traffic has this many '
                                'subscribers (guidance, avoidance hosts, recorder)'),
    'start_timeout_s': (60.0, 'start anyway after waiting this long for subscribers [s]'),
    'closures_via_service': (False, "apply the scenario's scheduled no-fly zones through "
                                    "guidance's set_region_closed service"),
    'plan_lookahead_s': (30.0, 'publish flight plans this long before departure [s]'),
    'metrics_period_s': (10.0, 'publish /uam/metrics every this many simulated seconds'),
    'markers_period_s': (1.0, 'publish /uam/markers every this many simulated seconds'),
    'output_dir': ('', 'write summary.json and timeseries.npz here at the end (empty = no)'),
    'progress_period_s': (5.0, 'log a progress line every this many wall seconds'),
}


class SimNode(Node):
    def __init__(self, context=None):
        super().__init__('sim', namespace='/uam', context=context)
        self.p = declare_parameters(self, {k: v[0] for k, v in PARAMETERS.items()},
                                    {k: v[1] for k, v in PARAMETERS.items()})
        if not self.p['scenario']:
            raise ValueError('parameter "scenario" (a scenario YAML path) is required')
        if self.p['mode'] not in ('lockstep', 'realtime'):
            raise ValueError(f"parameter mode: expected 'lockstep' or 'realtime', got "
                             f"{self.p['mode']!r}")
        scenario = load_scenario(self.p['scenario'])
        self.sim = Simulation(scenario, seed=None if self.p['seed'] < 0 else self.p['seed'],
                              strategy=self.p['strategy'] or None)
        self.scenario = self.sim.scenario
        self.lockstep = self.p['mode'] == 'lockstep'

        self.clock_pub = self.create_publisher(Clock, contract.CLOCK_TOPIC.name,
                                               contract.CLOCK_TOPIC.qos)
        self.scenario_pub = self.create_publisher(String, contract.SCENARIO.name,
                                                  contract.SCENARIO.qos)
        self.plans_pub = self.create_publisher(contract.message_class(
            contract.FLIGHT_PLANS.type_name), contract.FLIGHT_PLANS.name,
            contract.FLIGHT_PLANS.qos)
        self.traffic_pub = self.create_publisher(contract.message_class(
            contract.TRAFFIC.type_name), contract.TRAFFIC.name, contract.TRAFFIC.qos)
        self.metrics_pub = self.create_publisher(Metrics, contract.METRICS.name,
                                                 contract.METRICS.qos)
        self.markers_pub = self.create_publisher(MarkerArray, contract.MARKERS.name,
                                                 contract.MARKERS.qos)
        self.create_subscription(VelocityCommands, contract.COMMANDS.name, self.on_commands,
                                 contract.COMMANDS.qos)
        self.create_subscription(AirspaceMsg, contract.AIRSPACE.name, self.on_airspace,
                                 contract.AIRSPACE.qos)
        self.closure_client = (self.create_client(SetRegionClosed,
                                                  '/uam/guidance/set_region_closed')
                               if self.p['closures_via_service'] else None)
        self.create_service(SubmitFlight, '/uam/sim/submit_flight', self.on_submit)
        self.closed_regions = np.zeros(self.sim.airspace.n_regions, dtype=bool)
        self.closure_applied = [False] * len(self.scenario.closures)

        self.scenario_pub.publish(String(data=yaml.safe_dump(self.scenario.to_dict(),
                                                             sort_keys=False)))
        self.plans_published = 0
        self.publish_plans()
        self.traffic = None
        self.collected = {}
        self.excluded_now = 0
        self.step_latencies_ms = []     # traffic published -> last command of the step in
        self.step_published = 0.0
        self.latency_open = False
        self.last_arrived = np.zeros(0, dtype=np.int64)
        self.awaiting_closures = 0
        self.step_started = None
        self.wall_started = None
        self.last_progress = time.monotonic()
        self.finished = Future()
        self.waiting_since = time.monotonic()
        self.deadline_timer = None
        self.step_timer = None
        self.start_timer = self.create_timer(0.05, self.try_start)
        self.get_logger().info(
            f'scenario {self.scenario.name!r} seed {self.sim.seed} strategy '
            f'{self.sim.strategy!r}: {len(self.sim.flights)} flights, {self.scenario.n_steps} '
            f'steps of {self.sim.dt_s} s, mode {self.p["mode"]}')

    def on_submit(self, request, response):
        """A new flight during the run; it departs at the next step (or at its time)."""
        plan = request.plan
        if plan.aircraft_id != 0:
            response.accepted = False
            response.message = (f'aircraft_id {plan.aircraft_id}: ids are assigned by the '
                                'simulator; submit with aircraft_id 0')
            return response
        departure_s = time_s_of(plan.departure_time)
        try:
            new_id = self.sim.submit_flight(xyz(plan.origin), xyz(plan.destination),
                                            departure_s if departure_s > 0 else None)
        except ValueError as exc:
            response.accepted = False
            response.message = f'flight refused: {exc}'
            self.get_logger().warning(response.message)
            return response
        response.accepted = True
        response.aircraft_id = int(new_id)
        response.message = (f'aircraft {new_id} departs at t = '
                            f'{self.sim.flights.departure_s[new_id]:.0f} s')
        self.get_logger().info(f'submitted flight: {response.message}')
        return response

    # -- start-up ------------------------------------------------------------------------------
    def try_start(self):
        want = int(self.p['wait_for_subscribers'])
        have = self.traffic_pub.get_subscription_count()
        waited = time.monotonic() - self.waiting_since
        if have < want and waited < self.p['start_timeout_s']:
            return
        if have < want:
            self.get_logger().warning(f'starting with {have} of {want} traffic subscribers '
                                      f'after {waited:.0f} s')
        self.destroy_timer(self.start_timer)
        # Discovery of a subscriber precedes the end of its own matching: leave it a moment.
        time.sleep(0.5)
        self.wall_started = time.monotonic()
        if not self.lockstep:
            period = self.sim.dt_s / float(self.p['rate'])
            self.step_timer = self.create_timer(period, self.on_realtime_tick)
        self.begin()

    # -- one step ------------------------------------------------------------------------------
    def begin(self):
        if self.sim.done:
            self.complete()
            return
        self.traffic = self.sim.begin_step()
        self.collected = {}
        self.step_started = time.monotonic()
        pending = self.closure_requests(self.traffic.time_s)
        if pending:
            self.awaiting_closures = len(pending)
            for future in pending:
                future.add_done_callback(self.on_closure_done)
        else:
            self.publish_step()

    def closure_requests(self, time_s):
        """Service calls for scheduled closures that start or end at this step."""
        if self.closure_client is None:
            return []
        futures = []
        for index, closure in enumerate(self.scenario.closures):
            active = closure.start_s <= time_s < closure.end_s
            if active == self.closure_applied[index]:
                continue
            self.closure_applied[index] = active
            if not self.closure_client.wait_for_service(timeout_sec=2.0):
                self.get_logger().error('guidance has no set_region_closed service: scheduled '
                                        f'no-fly zone {closure} not applied')
                continue
            request = SetRegionClosed.Request(region_ids=list(closure.region_ids), closed=active,
                                              subcells=list(closure.subcells or ()))
            self.get_logger().info(f't = {time_s:.0f} s: {"closing" if active else "opening"} '
                                   f'regions {list(closure.region_ids)}')
            futures.append(self.closure_client.call_async(request))
        return futures

    def on_closure_done(self, future):
        response = future.result()
        if response is not None and not response.success:
            self.get_logger().error(f'set_region_closed refused: {response.message}')
        self.awaiting_closures -= 1
        if self.awaiting_closures == 0:
            self.publish_step()

    def publish_step(self):
        traffic = self.traffic
        self.clock_pub.publish(Clock(clock=time_msg(traffic.time_s)))
        self.publish_plans()
        self.publish_traffic(traffic)
        self.step_published = time.monotonic()
        self.latency_open = len(traffic.ids) > 0
        if self.lockstep:
            if len(traffic.ids) == 0:
                self.finish_step()
                return
            self.deadline_timer = self.create_timer(float(self.p['command_deadline_s']),
                                                    self.on_deadline)

    def publish_traffic(self, traffic):
        arrived = self.last_arrived
        self.traffic_pub.publish(traffic_to_msg(
            traffic.step, traffic.time_s, self.sim.dt_s, traffic.ids, traffic.positions,
            traffic.velocities, traffic.region_ids, arrived, self.sim.positions[arrived]))

    def on_commands(self, msg):
        if self.traffic is None or msg.step != self.traffic.step:
            return                      # late answer to an integrated step, or early
        _step, ids, velocities, excluded = commands_from_msg(msg)
        for aircraft_id, velocity in zip(ids.tolist(), velocities):
            self.collected[aircraft_id] = velocity
        self.excluded_now += len(excluded)
        if len(self.collected) >= len(self.traffic.ids) and all(
                int(i) in self.collected for i in self.traffic.ids):
            if self.latency_open:      # every command of this step is here
                self.latency_open = False
                self.step_latencies_ms.append((time.monotonic() - self.step_published) * 1e3)
            if self.lockstep:
                self.finish_step()

    def on_deadline(self):
        missing = [int(i) for i in self.traffic.ids if int(i) not in self.collected]
        self.get_logger().warning(f'step {self.traffic.step}: deadline passed without commands '
                                  f'for {len(missing)} aircraft (e.g. {missing[:5]}); they keep '
                                  'their last command')
        self.finish_step()

    def on_realtime_tick(self):
        if self.traffic is not None:
            self.finish_step(begin_next=False)
        self.begin()

    def finish_step(self, begin_next=True):
        if self.deadline_timer is not None:
            self.destroy_timer(self.deadline_timer)
            self.deadline_timer = None
        traffic = self.traffic
        known = [i for i in traffic.ids.tolist() if i in self.collected]
        ids = np.array(known, dtype=np.int64)
        commands = (np.array([self.collected[i] for i in known]) if known
                    else np.zeros((0, 3)))
        excluded = self.excluded_now
        self.excluded_now = 0
        self.last_arrived = self.sim.end_step(ids, commands, excluded_count=excluded)
        self.traffic = None
        self.after_step(traffic)
        if begin_next and self.lockstep:
            self.begin()

    # -- outputs -------------------------------------------------------------------------------
    def publish_plans(self):
        """Flight plans of the flights departing within the look-ahead, when new ones enter it."""
        flights = self.sim.flights
        horizon = self.sim.time_s + float(self.p['plan_lookahead_s'])
        in_window = flights.departure_s <= horizon
        count = int(np.count_nonzero(in_window))
        if count <= self.plans_published:
            return
        self.plans_published = count
        rows = np.flatnonzero(in_window & (self.sim.status != ARRIVED))
        arrived = np.flatnonzero(self.sim.status == ARRIVED)
        self.plans_pub.publish(flight_plans_to_msg(
            self.sim.time_s, flights.ids[rows], flights.origins[rows],
            flights.destinations[rows], flights.departure_s[rows], arrived))

    def after_step(self, traffic):
        step_time = traffic.time_s
        dt = self.sim.dt_s
        if self._due(step_time, self.p['metrics_period_s']):
            self.metrics_pub.publish(self.metrics_msg(traffic))
        if self._due(step_time, self.p['markers_period_s']) and len(traffic.ids):
            self.markers_pub.publish(self.markers_msg(traffic))
        now = time.monotonic()
        if now - self.last_progress >= self.p['progress_period_s']:
            self.last_progress = now
            elapsed = now - self.wall_started
            self.get_logger().info(
                f'step {traffic.step + 1}/{self.scenario.n_steps} (t = {step_time + dt:.0f} s): '
                f'{len(traffic.ids)} active, {self.sim.n_arrived} arrived, '
                f'{self.sim.step_index / max(elapsed, 1e-9):.1f} steps/s, '
                f'{self.sim.command_misses} deadline misses')

    def _due(self, time_s, period_s):
        steps = max(1, int(round(float(period_s) / self.sim.dt_s)))
        return self.sim.step_index % steps == 0

    def metrics_msg(self, traffic):
        summary = self.sim.summary(wall_s=time.monotonic() - self.wall_started)
        msg = Metrics()
        msg.header.stamp = time_msg(self.sim.time_s)
        msg.header.frame_id = contract.FRAME_ID
        msg.step = self.sim.step_index
        status = self.sim.status
        msg.n_scheduled = int(np.count_nonzero(status == 0))
        msg.n_active = int(np.count_nonzero(status == 1))
        msg.n_arrived = int(np.count_nonzero(status == 2))

        def num(key):
            value = summary.get(key, float('nan'))
            return float(value) if value is not None else float('nan')
        msg.avg_min_separation_m = num('average_min_separation_m')
        msg.avg_travel_speed_mps = num('average_travel_speed_mps')
        msg.trip_completion_rate_per_s = num('trip_completion_rate_per_s')
        msg.energy_per_trip_kwh = num('energy_per_trip_kwh')
        msg.steps_per_wall_s = num('steps_per_wall_s')
        msg.los_events = int(summary.get('los_events', 0))
        msg.deadline_misses = int(self.sim.command_misses)
        if len(traffic.ids) >= 2:
            from scipy.spatial import cKDTree
            distance, _ = cKDTree(traffic.positions).query(traffic.positions, k=2)
            msg.min_separation_m = float(distance[:, 1].min())
        else:
            msg.min_separation_m = float('inf')
        return msg

    def on_airspace(self, msg):
        closed = np.zeros(self.sim.airspace.n_regions, dtype=bool)
        for region in msg.regions:
            if 0 <= region.id < len(closed):
                closed[region.id] = region.closed or any(region.closed_subcells)
        self.closed_regions = closed

    def markers_msg(self, traffic):
        """Aircraft as a sphere list; region outlines coloured by accumulation, closed in red."""
        stamp = time_msg(traffic.time_s)
        lifetime = Duration(sec=int(max(1, 2 * self.p['markers_period_s'])))
        aircraft = Marker(ns='aircraft', id=0, type=Marker.SPHERE_LIST, action=Marker.ADD)
        aircraft.header.stamp, aircraft.header.frame_id = stamp, contract.FRAME_ID
        diameter = 2.0 * self.scenario.aircraft.orca.safety_radius_m
        aircraft.scale.x = aircraft.scale.y = aircraft.scale.z = diameter
        aircraft.pose.orientation.w = 1.0
        aircraft.color = ColorRGBA(r=0.1, g=0.4, b=1.0, a=0.9)
        aircraft.lifetime = lifetime
        aircraft.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                           for p in traffic.positions]
        airspace = self.sim.airspace
        valid = traffic.region_ids[traffic.region_ids >= 0]
        accumulation = np.bincount(valid, minlength=airspace.n_regions)
        n_cr = np.maximum(airspace.critical_accumulation, 1e-9)
        regions = Marker(ns='regions', id=1, type=Marker.LINE_LIST, action=Marker.ADD)
        regions.header.stamp, regions.header.frame_id = stamp, contract.FRAME_ID
        regions.scale.x = 8.0
        regions.pose.orientation.w = 1.0
        regions.lifetime = lifetime
        for region in range(airspace.n_regions):
            vertices = airspace.hexagon_vertices(region)
            load = min(1.0, accumulation[region] / (2.0 * n_cr[region]))
            colour = (ColorRGBA(r=1.0, g=0.0, b=0.0, a=1.0) if self.closed_regions[region]
                      else ColorRGBA(r=load, g=1.0 - 0.6 * load, b=0.2, a=0.8))
            for a, b in zip(vertices, np.roll(vertices, -1, axis=0)):
                regions.points += [Point(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                                   Point(x=float(b[0]), y=float(b[1]), z=float(b[2]))]
                regions.colors += [colour, colour]
        return MarkerArray(markers=[aircraft, regions])

    def complete(self):
        if self.step_timer is not None:
            self.destroy_timer(self.step_timer)
            self.step_timer = None
        wall_s = time.monotonic() - self.wall_started
        summary = self.sim.summary(wall_s=wall_s)
        latencies = np.array(self.step_latencies_ms)
        summary.update({
            'mode': self.p['mode'], 'deadline_misses': int(self.sim.command_misses),
            'source': 'sim_node', 'steps_with_all_commands': int(len(latencies)),
            'step_latency_p50_ms': float(np.percentile(latencies, 50)) if len(latencies)
            else float('nan'),
            'step_latency_p99_ms': float(np.percentile(latencies, 99)) if len(latencies)
            else float('nan'),
            'step_latency_max_ms': float(latencies.max()) if len(latencies) else float('nan')})
        final = self.sim.traffic()      # the state after the last step, for reports
        self.clock_pub.publish(Clock(clock=time_msg(final.time_s)))
        self.publish_traffic(final)
        self.metrics_pub.publish(self.metrics_msg(final))
        lines = [f'{k:32s} {v:.6g}' if isinstance(v, float) else f'{k:32s} {v}'
                 for k, v in summary.items()]
        self.get_logger().info('run finished:\n' + '\n'.join(lines))
        if self.p['output_dir']:
            os.makedirs(self.p['output_dir'], exist_ok=True)
            with open(os.path.join(self.p['output_dir'], 'summary.json'), 'w') as out:
                json.dump(summary, out, indent=2, default=float)
            np.savez_compressed(os.path.join(self.p['output_dir'], 'timeseries.npz'),
                                **self.sim.metrics.timeseries())
        self.summary = summary
        self.finished.set_result(summary)


def main(args=None):
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        node = SimNode()
        rclpy.spin_until_future_complete(node, node.finished)
        # Let the last messages (final metrics, traffic) leave before the node goes away.
        time.sleep(0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 130
    except ValueError as exc:
        print(f'sim_node: {exc}', file=sys.stderr)
        status = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
