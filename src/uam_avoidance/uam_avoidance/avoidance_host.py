"""ROS 2 host of per-aircraft avoidance agents (thin adapter around ``uam_avoidance.agents``).

Each aircraft's avoidance is its own agent, named ``/uam/aircraft/a<id>``: it holds only its own
path (from ``/uam/paths``, else the direct route of its flight plan) and computes its velocity
command from its own state and the neighbour states it received on ``/uam/traffic`` within its
detection radius. Agents are hosted many per process: this host takes the aircraft with
``id % host_count == host_index``, so several host processes (on one machine or several) share
the fleet. ``agents_per_node`` sets the hosting granularity inside a process: 0 puts every
agent of the host behind one rclpy Node that publishes one ``VelocityCommands`` per step; 1 gives
every aircraft its own Node ``/uam/aircraft/a<id>`` with its own subscriptions and publisher
(for small fleets: a Node costs milliseconds and about a megabyte each).

Lock-step: the commands for traffic step k are computed once step k's traffic is here, every
hosted aircraft has a path or a flight plan, and - with ``guidance_sync`` - guidance has
acknowledged step k (``/uam/guidance_status``) and its paths of that revision have arrived. That
reproduces the batch runner's order (replan at step k applies to step k's commands).
"""

import collections
import sys

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from uam_avoidance.agents import AvoidanceAgents
from uam_avoidance.orca import OrcaParams
from uam_common import contract
from uam_common.airspace import Airspace, AirspaceConfig
from uam_common.conversions import (
    apply_airspace_status,
    commands_to_msg,
    flight_plans_from_msg,
    paths_from_msg,
    traffic_from_msg,
)
from uam_common.parameters import (
    airspace_config_from_parameters,
    AIRSPACE_DESCRIPTIONS,
    airspace_parameters,
    dataclass_from_parameters,
    dataclass_parameters,
    declare_parameters,
)
from uam_interfaces.msg import Airspace as AirspaceMsg
from uam_interfaces.msg import FlightPaths, FlightPlans, GuidanceStatus, Traffic, VelocityCommands

ORCA_DESCRIPTIONS = {
    'orca.safety_radius_m': 'safety radius r_s; a loss of separation is a distance < 2 r_s [m]',
    'orca.detection_radius_m': 'detection radius r_d: neighbours seen within it [m]',
    'orca.max_speed_mps': 'maximum speed v_max [m/s]',
    'orca.time_horizon_s': 'ORCA time horizon tau [s]',
    'orca.max_neighbors': 'at most this many nearest neighbours per agent',
    'orca.time_step_s': 'simulation time step (used for already-colliding pairs) [s]',
    'orca.symmetry_breaking_rad': 'deterministic id-based rotation of the preferred velocity '
                                  'that breaks exact symmetry (see docs/orca.md) [rad]',
}


_WARMED = set()     # ORCA dimensions whose kernels this process has run once


class AgentGroup(Node):
    """One rclpy Node serving the agents of the aircraft ``select(id)`` picks."""

    def __init__(self, name, namespace, select, settings, guidance_sync, sender, context=None):
        super().__init__(name, namespace=namespace, context=context)
        self.select = select
        self.sender = sender
        self.guidance_sync = guidance_sync
        # The agents' own copy of the airspace: closed regions and sub-cells are hard limits
        # for them, kept in line with guidance's through /uam/airspace.
        self.airspace = Airspace(settings['airspace'])
        self.airspace_version = 0
        self.agents = AvoidanceAgents(
            settings['orca'], settings['dim'], airspace=self.airspace,
            waypoint_capture_radius_m=settings['waypoint_capture_radius_m'],
            arrival_radius_m=settings['arrival_radius_m'],
            control_gain_per_s=settings['control_gain_per_s'])
        self.warm_up(settings)
        self.plans = {}                 # id -> (origin, destination) of flights we may host
        self.flying = set()             # hosted ids in the last traffic
        self.done = set()               # hosted ids that arrived (never hosted again)
        self.paths_revision = -1
        self.acks = {}                  # step -> paths revision guidance had published
        self.pending = collections.deque()
        self.steps_done = 0
        self.publisher = self.create_publisher(VelocityCommands, contract.COMMANDS.name,
                                               contract.COMMANDS.qos)
        self.create_subscription(Traffic, contract.TRAFFIC.name, self.on_traffic,
                                 contract.TRAFFIC.qos)
        self.create_subscription(FlightPlans, contract.FLIGHT_PLANS.name, self.on_plans,
                                 contract.FLIGHT_PLANS.qos)
        self.create_subscription(FlightPaths, contract.PATHS.name, self.on_paths,
                                 contract.PATHS.qos)
        self.create_subscription(AirspaceMsg, contract.AIRSPACE.name, self.on_airspace,
                                 contract.AIRSPACE.qos)
        if guidance_sync:
            self.create_subscription(GuidanceStatus, contract.GUIDANCE_STATUS.name,
                                     self.on_status, contract.GUIDANCE_STATUS.qos)

    @staticmethod
    def warm_up(settings):
        """Compile (or load from numba's cache) the ORCA kernels before subscribing, so the
        first traffic step is not answered late: the simulator waits for our subscription.
        """
        if settings['dim'] in _WARMED:
            return
        _WARMED.add(settings['dim'])
        probe = AvoidanceAgents(settings['orca'], settings['dim'],
                                airspace=Airspace(settings['airspace']),
                                control_gain_per_s=settings['control_gain_per_s'])
        config = settings['airspace']
        z = config.layers[0].z_m
        positions = np.array([[0.0, 0.0, z], [150.0, 0.0, z]])
        for aircraft_id, (start, goal) in enumerate(zip(positions, positions[::-1])):
            probe.set_path(aircraft_id, np.vstack([start, goal]))
        probe.commands(np.arange(2), np.arange(2), positions,
                       np.array([[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0]]))

    def on_plans(self, msg):
        plans = flight_plans_from_msg(msg)
        for i, origin, destination in zip(plans.ids, plans.origins, plans.destinations):
            if self.select(int(i)) and int(i) not in self.done:
                self.plans[int(i)] = (origin, destination)
        self.try_process()

    def on_paths(self, msg):
        for aircraft_id, (waypoints, _regions) in paths_from_msg(msg).items():
            if self.select(aircraft_id) and aircraft_id not in self.done:
                self.agents.set_path(aircraft_id, np.array(waypoints), int(msg.revision))
        self.paths_revision = max(self.paths_revision, int(msg.revision))
        self.try_process()

    def on_status(self, msg):
        self.acks[int(msg.step)] = (int(msg.revision), int(msg.status_version))
        self.try_process()

    def on_airspace(self, msg):
        apply_airspace_status(self.airspace, msg)
        self.airspace_version = max(self.airspace_version, int(msg.status_version))
        self.try_process()

    def on_traffic(self, msg):
        self.pending.append(traffic_from_msg(msg))
        self.try_process()

    def _ready(self, traffic, own_ids):
        if self.guidance_sync:
            ack = self.acks.get(traffic.step)
            if ack is None or self.paths_revision < ack[0] or self.airspace_version < ack[1]:
                return False
        for aircraft_id in own_ids:
            if not self.agents.has(int(aircraft_id)) and int(aircraft_id) not in self.plans:
                return False        # its flight plan is still on its way
        return True

    def try_process(self):
        while self.pending:
            traffic = self.pending[0]
            own = np.array([self.select(int(i)) for i in traffic.ids], dtype=bool)
            own_ids = traffic.ids[own]
            if not self._ready(traffic, own_ids):
                return
            self.pending.popleft()
            self.compute(traffic, own_ids)

    def compute(self, traffic, own_ids):
        present = {int(i) for i in own_ids}
        for aircraft_id in self.flying - present:    # arrived: it left the traffic
            if self.agents.has(aircraft_id):
                self.agents.remove(aircraft_id)
            self.plans.pop(aircraft_id, None)
            self.done.add(aircraft_id)
        self.flying = present
        for aircraft_id in own_ids:
            aircraft_id = int(aircraft_id)
            if not self.agents.has(aircraft_id):     # no guidance path yet: its direct route
                origin, destination = self.plans[aircraft_id]
                self.agents.set_path(aircraft_id, np.vstack([origin, destination]), 0)
        if len(own_ids):
            velocities, excluded = self.agents.commands(own_ids, traffic.ids, traffic.positions,
                                                        traffic.velocities)
            for aircraft_id, reason in excluded.items():
                self.get_logger().warning(f'{contract.agent_name(aircraft_id)}: {reason}')
        else:
            velocities, excluded = np.zeros((0, 3)), {}
        # Every row, excluded ones included, exactly as the in-process runner passes them on.
        self.publisher.publish(commands_to_msg(traffic.step, traffic.time_s, self.sender,
                                               own_ids, velocities, excluded))
        for step in [s for s in self.acks if s <= traffic.step]:
            del self.acks[step]
        self.steps_done += 1


PARAMETERS = {
    'dim': (2, 'ORCA dimension: 2 = in the horizontal plane (v_z = 0), 3 = with altitude bands'),
    'waypoint_capture_radius_m': (100.0, 'advance to the next waypoint within this distance [m]'),
    'arrival_radius_m': (50.0, 'an aircraft within this distance of its destination arrives [m]'),
    'control_gain_per_s': (5.0, 'velocity tracking gain l of the aircraft [1/s] (the agents '
                                'correct the altitude band for the velocity lag)'),
    'host_index': (0, 'this host serves the aircraft with id % host_count == host_index'),
    'host_count': (1, 'number of avoidance host processes sharing the fleet'),
    'agents_per_node': (0, 'hosting granularity: 0 = all agents of this host behind one Node; '
                           '1 = one rclpy Node per aircraft, /uam/aircraft/a<id>'),
    'guidance_sync': (True, 'lock-step: wait for guidance to acknowledge each step '
                            '(/uam/guidance_status); false for a guidance node that does not '
                            'publish it, or for the baseline'),
}


class AvoidanceHost(Node):
    """The host process's own node: parameters, and the per-aircraft Nodes when asked."""

    def __init__(self, executor, context=None):
        super().__init__('avoidance_host', context=context)
        values = declare_parameters(self, {k: v[0] for k, v in PARAMETERS.items()},
                                    {k: v[1] for k, v in PARAMETERS.items()})
        values.update(declare_parameters(self, dataclass_parameters(OrcaParams(), 'orca'),
                                         ORCA_DESCRIPTIONS))
        values.update(declare_parameters(self, airspace_parameters(AirspaceConfig()),
                                         AIRSPACE_DESCRIPTIONS))
        get = values.__getitem__
        try:
            self.settings = {
                'dim': int(get('dim')), 'orca': dataclass_from_parameters(OrcaParams, values,
                                                                          'orca'),
                'airspace': airspace_config_from_parameters(values),
                'waypoint_capture_radius_m': float(get('waypoint_capture_radius_m')),
                'arrival_radius_m': float(get('arrival_radius_m')),
                'control_gain_per_s': float(get('control_gain_per_s'))}
        except ValueError as exc:
            raise SystemExit(f'avoidance_host: bad parameter: {exc}') from None
        self.index, self.count = int(get('host_index')), int(get('host_count'))
        if self.count < 1 or not 0 <= self.index < self.count:
            raise SystemExit(f'avoidance_host: host_index={self.index} must be in '
                             f'[0, host_count={self.count})')
        self.spin_executor = executor
        self.context_ = context
        self.sync = bool(get('guidance_sync'))
        self.per_aircraft = int(get('agents_per_node')) == 1
        self.groups = {}
        if self.per_aircraft:
            # One Node per aircraft, created when its flight plan appears, removed on arrival.
            self.create_subscription(FlightPlans, contract.FLIGHT_PLANS.name, self.on_plans,
                                     contract.FLIGHT_PLANS.qos)
        else:
            group = AgentGroup(f'avoidance_host_{self.index}', '/uam/avoidance',
                               lambda i: i % self.count == self.index, self.settings,
                               self.sync, f'/uam/avoidance/avoidance_host_{self.index}',
                               context=context)
            self.groups['all'] = group
            executor.add_node(group)
        self.get_logger().info(
            f'host {self.index}/{self.count}: '
            f'{"one Node per aircraft" if self.per_aircraft else "one Node"}'
            f', guidance_sync={self.sync}, dim={self.settings["dim"]}')

    def on_plans(self, msg):
        plans = flight_plans_from_msg(msg)
        live = {int(i) for i in plans.ids if i % self.count == self.index}
        for aircraft_id in sorted(live - set(self.groups)):
            name = contract.agent_name(aircraft_id)
            group = AgentGroup('avoidance', name, lambda i, a=aircraft_id: i == a,
                               self.settings, self.sync, name, context=self.context_)
            self.groups[aircraft_id] = group
            self.spin_executor.add_node(group)
        for aircraft_id in [a for a in self.groups if a not in live]:
            group = self.groups.pop(aircraft_id)
            self.spin_executor.remove_node(group)
            group.destroy_node()


def main(args=None):
    rclpy.init(args=args)
    executor = SingleThreadedExecutor()
    host = None
    try:
        host = AvoidanceHost(executor)
        executor.add_node(host)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as exc:
        print(exc, file=sys.stderr)
        return 2
    finally:
        if host is not None:
            for group in host.groups.values():
                executor.remove_node(group)
                group.destroy_node()
            host.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
