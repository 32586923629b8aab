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
acknowledged step k (``/uam/guidance_status``) and its paths and airspace status of that
acknowledgement have arrived. That reproduces the batch runner's order (replan at step k applies
to step k's commands). When guidance's liveliness is lost the agents fly their last paths until
it is back. A step that comes again (the simulator re-sends late steps) is answered with the
commands computed for it; a newer step replaces an older one still waiting.

Every message is checked (``uam_common.validation``) before it touches an agent; rejected ones
are counted on /diagnostics. The host announces itself on /uam/participants (its index, the
host count, the node names its commands come from) once its kernels are compiled and its
subscriptions see the simulator; a host started in the middle of a run (a restart) takes the
latched flight plans and paths and fast-forwards each path to the leg nearest the aircraft.
"""

import sys
import time

import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from uam_avoidance.agents import AvoidanceAgents
from uam_avoidance.orca import OrcaParams
from uam_common import contract, validation
from uam_common.airspace import Airspace, AirspaceConfig
from uam_common.conversions import apply_airspace_status, commands_to_msg, handover_to_msg
from uam_common.parameters import (
    airspace_config_from_parameters,
    airspace_specs,
    check_unknown_parameters,
    dataclass_from_parameters,
    dataclass_parameters,
    declare,
    Spec,
    specs_of,
)
from uam_common.participants import Announcer, ROLE_AVOIDANCE
from uam_common.rejections import RejectionReporter
from uam_common.sectors import (
    BROADCAST,
    check_traffic_split,
    SECTORS,
    Sectors,
    TRAFFIC_SPLIT_DESCRIPTION,
)
from uam_common.shutdown import report_if_stuck

ORCA_DESCRIPTIONS = {
    'orca.safety_radius_m': 'safety radius r_s; a loss of separation is a distance < 2 r_s [m]',
    'orca.detection_radius_m': 'detection radius r_d: neighbours seen within it [m]',
    'orca.max_speed_mps': 'maximum speed v_max [m/s]',
    'orca.time_horizon_s': 'ORCA time horizon tau [s]',
    'orca.max_neighbors': 'at most this many nearest neighbours per agent',
    'orca.time_step_s': 'simulation time step (used for already-colliding pairs) [s]',
    'orca.symmetry_breaking_rad': 'deterministic id-based rotation of the preferred velocity '
                                  'that breaks exact symmetry (see docs/orca.md) [rad]',
    'orca.goal_tie_break': 'infeasible programs: among the velocities of minimal penetration, '
                           'the one nearest the preferred velocity (off: the reference '
                           "fallback's answer; docs/orca.md)",
    'orca.altitude_band': '3D: the layer band as hard bounds on the vertical velocity',
    'orca.geofence': 'closed cells as hard half-planes on the velocity',
}


_WARMED = set()     # ORCA dimensions whose kernels this process has run once


class AgentGroup(Node):
    """One rclpy Node serving the agents of the aircraft ``select(ids)`` picks (``select`` takes
    an int64 array of ids and returns a bool array of the same shape; it also takes one id).

    Every message is checked (``uam_common.validation``) before it touches an agent; rejected
    ones are counted by the host's ``reporter``. Lock-step protocol (docs/distributed.md): a
    repeated traffic step is answered with the commands computed for it before (recomputing
    would advance the agents' targets twice); a newer step replaces a pending older one (the
    simulator has moved on); with ``guidance_sync`` a step waits for guidance's acknowledgement
    unless guidance's liveliness is lost, then the agents fly their last paths.

    The host's parameters live on the host's own node (``AvoidanceHost``), which passes them in
    ``settings``; this Node declares none. It reads no clock either (it works by traffic step),
    so it keeps ``use_sim_time`` off: with one Node per aircraft, sim time would add a /clock
    subscription per aircraft.
    """

    def __init__(self, name, namespace, select, settings, guidance_sync, reporter, context=None,
                 on_change=None, split=None):
        super().__init__(name, namespace=namespace, context=context)
        self.select = select
        # With the traffic split into sectors: (Sectors, host index). The group then owns the
        # aircraft in its sector at each step, takes its sector's traffic, and passes agents on
        # to the next owner on /uam/handover (docs/distributed.md, "Spatial split").
        self.split = split
        self.sender = self.get_fully_qualified_name()
        self.guidance_sync = guidance_sync
        self.reporter = reporter
        self.on_change = on_change or (lambda: None)
        # The agents' own copy of the airspace: closed regions and sub-cells are hard limits
        # for them, kept in line with guidance's through /uam/airspace.
        self.airspace = Airspace(settings['airspace'])
        self.airspace_version = 0
        self.limits = validation.Limits.from_airspace(self.airspace,
                                                      settings['orca'].max_speed_mps)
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
        self.acks = {}                  # step -> (paths revision, airspace status version)
        self.sequence = validation.TrafficSequence(partial=split is not None)
        self.pending = None             # the traffic waiting to be computed (the latest only)
        self.answered = None            # (step, VelocityCommands) computed last
        self.steps_done = 0
        self.joining = False            # the first step we compute is not the run's first
        self.guidance_alive = False     # guidance's status publisher alive (liveliness)
        self.guidance_seen = False
        self.guidance_paths = {}        # split: id -> (waypoints, revision), every aircraft's
        self.handovers = {}             # split: step -> {host index: {id: (waypoints, revision)}}
        self.handed_over = None         # split: (step, Handover) published last
        self.publisher = contract.publisher(self, contract.COMMANDS)
        traffic_topic = contract.TRAFFIC
        if split is not None:
            traffic_topic = contract.sector_traffic(split[1])
            self.handover_pub = contract.publisher(self, contract.HANDOVER)
            contract.subscription(self, contract.HANDOVER, self.on_handover)
        self.traffic_sub = contract.subscription(self, traffic_topic, self.on_traffic)
        self.plans_sub = contract.subscription(self, contract.FLIGHT_PLANS, self.on_plans)
        self.paths_sub = contract.subscription(self, contract.PATHS, self.on_paths)
        contract.subscription(self, contract.AIRSPACE, self.on_airspace)
        self.status_sub = None
        if guidance_sync:
            self.status_sub = contract.subscription(
                self, contract.GUIDANCE_STATUS, self.on_status,
                event_callbacks=SubscriptionEventCallbacks(liveliness=self.on_liveliness))

    @staticmethod
    def warm_up(settings):
        """Compile (or load from numba's cache) the ORCA kernels before subscribing, so the
        first traffic step is not answered late.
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

    def matched(self, expect_paths=False, recorder=False):
        """Our subscriptions and publishers see the simulator (and guidance when we wait for its
        acknowledgements or, ``expect_paths``, for its paths); split, the hand-overs reach every
        host (this one included: DDS matches our own subscription). ``recorder``: one more
        subscription on each publisher, the recorder's, so that the bag holds our first
        messages too (the count cannot tell whose it is; a bound, not a proof).
        """
        extra = int(recorder)
        return (self.traffic_sub.get_publisher_count() >= 1
                and self.plans_sub.get_publisher_count() >= 1
                and self.publisher.get_subscription_count() >= 1 + extra
                and (self.split is None
                     or self.handover_pub.get_subscription_count() >= self.split[0].count + extra)
                and (self.status_sub is None or self.status_sub.get_publisher_count() >= 1)
                and (not expect_paths or self.paths_sub.get_publisher_count() >= 1))

    def on_plans(self, msg):
        try:
            plans = validation.check_flight_plans(msg, self.limits)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.FLIGHT_PLANS.name, rejection)
            return
        # Copies, once per flight (a plan never changes): a row view would keep the whole
        # message's array alive for as long as the flight.
        # Split: any flight may enter the sector, so every plan is kept (until it arrives).
        mine = (np.ones(len(plans.ids), dtype=bool) if self.split is not None
                else self.select(plans.ids))
        for k in np.flatnonzero(mine).tolist():
            aircraft_id = int(plans.ids[k])
            if aircraft_id not in self.plans and aircraft_id not in self.done:
                self.plans[aircraft_id] = (plans.origins[k].copy(), plans.destinations[k].copy())
        self.try_process()

    def on_paths(self, msg):
        try:
            paths = validation.check_paths(msg, self.limits)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.PATHS.name, rejection)
            return
        ids = np.fromiter(paths.paths, dtype=np.int64, count=len(paths.paths))
        if self.split is not None:
            # Every aircraft's path is kept: it may enter the sector later. The agents held now
            # (the sector's aircraft) take theirs at once, as with the broadcast.
            for aircraft_id in ids.tolist():
                if aircraft_id not in self.done:
                    self.guidance_paths[aircraft_id] = (paths.paths[aircraft_id][0],
                                                        paths.revision)
            own = [a for a in ids.tolist() if self.agents.has(a)]
        else:
            own = [a for a in ids[np.asarray(self.select(ids), dtype=bool)].tolist()
                   if a not in self.done]
        # A fresh target index (waypoint 1): the agent advances it past every waypoint already
        # behind it at its next command, so a restarted host fast-forwards.
        self.agents.set_paths(own, [paths.paths[a][0] for a in own], paths.revision)
        if paths.revision > self.paths_revision:
            self.paths_revision = paths.revision
            self.on_change()
        self.try_process()

    def on_status(self, msg):
        try:
            validation.check_guidance_status(msg)
            step, ack = int(msg.step), (int(msg.revision), int(msg.status_version))
            known = max([self.paths_revision] + [a[0] for a in self.acks.values()])
            if not validation.check_status_step(step, ack[0], self.sequence.step, known,
                                                time.monotonic() - self.sequence.wall_s):
                return
            if step in self.acks and self.acks[step] != ack:
                raise validation.Rejected(validation.CONFLICT, f'a second acknowledgement of '
                                          f'step {step}: {ack}, first {self.acks[step]}')
        except validation.Rejected as rejection:
            self.reporter.reject(contract.GUIDANCE_STATUS.name, rejection)
            return
        self.acks[step] = ack
        self.try_process()

    def on_handover(self, msg):
        try:
            handover = validation.check_handover(msg, self.limits, self.split[0].count)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.HANDOVER.name, rejection)
            return
        if handover.host_index == self.split[1]:
            return                      # our own, as DDS delivers it to us too
        if self.sequence.step is not None and handover.step < self.sequence.step:
            return                      # of a step we have passed (a re-send)
        self.handovers.setdefault(handover.step, {})[handover.host_index] = handover.agents
        self.try_process()

    def on_liveliness(self, info):
        alive = info.alive_count > 0
        if alive == self.guidance_alive:
            return
        self.guidance_alive = alive
        if alive:
            if self.guidance_seen:
                self.get_logger().warning('guidance is back: waiting for its acknowledgements '
                                          'again')
            self.guidance_seen = True
        else:
            self.get_logger().warning('guidance is gone (liveliness lost): the agents fly '
                                      'their last paths until it is back')
        self.try_process()

    def on_airspace(self, msg):
        try:
            validation.check_airspace(msg, self.airspace)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.AIRSPACE.name, rejection)
            return
        apply_airspace_status(self.airspace, msg)
        # The latest version, not the highest: a restarted guidance counts from 0 again.
        self.airspace_version = int(msg.status_version)
        self.try_process()

    def on_traffic(self, msg):
        first = self.sequence.step is None
        try:
            traffic = validation.check_traffic(msg, self.limits)
            kind = self.sequence.admit(traffic, time.monotonic())
        except validation.Rejected as rejection:
            self.reporter.reject(contract.TRAFFIC.name, rejection)
            return
        if kind == validation.REPEAT:
            # The simulator sent the step again: its commands (or ours) were late or lost.
            if self.handed_over is not None and self.handed_over[0] == traffic.step:
                self.handover_pub.publish(self.handed_over[1])
            if self.answered is not None and self.answered[0] == traffic.step:
                self._publish(self.answered[1])
            return
        if first and traffic.step > 0:
            self.joining = True         # started (or restarted) in the middle of a run
        self.pending = traffic          # a newer step makes an older pending one moot
        self.try_process()

    def _guidance_gone(self):
        return self.guidance_seen and not self.guidance_alive

    def _ready(self, traffic, own_ids):
        if self.guidance_sync and not self._guidance_gone():
            ack = self.acks.get(traffic.step)
            if ack is None or self.paths_revision < ack[0] or self.airspace_version < ack[1]:
                return False
        if self.split is not None:
            if len(self.handovers.get(traffic.step, {})) < self.split[0].count - 1:
                return False        # another host's hand-over of this step is on its way
            handed = self._handed(traffic.step)
            for aircraft_id in own_ids.tolist():
                if not (self.agents.has(aircraft_id) or aircraft_id in handed
                        or aircraft_id in self.guidance_paths or aircraft_id in self.plans):
                    return False
            return True
        for aircraft_id in own_ids:
            if not self.agents.has(int(aircraft_id)) and int(aircraft_id) not in self.plans:
                return False        # its flight plan is still on its way
        return True

    def try_process(self):
        traffic = self.pending
        if traffic is None:
            return
        if self.split is not None:
            own = self.split[0].sector_of(traffic.positions) == self.split[1]
            own_ids = traffic.ids[own]
            self.hand_over(traffic, own_ids)
        else:
            own = np.asarray(self.select(traffic.ids), dtype=bool)
            own_ids = traffic.ids[own]
        if not self._ready(traffic, own_ids):
            return
        self.pending = None
        self.compute(traffic, own_ids)

    def hand_over(self, traffic, own_ids):
        """Split: once per step, pass on every agent whose aircraft left the sector (its
        remaining path from the waypoint before its target, so the new owner's target is the
        same waypoint) and forget it; publish the (possibly empty) Handover.
        """
        if self.handed_over is not None and self.handed_over[0] == traffic.step:
            return
        present = set(own_ids.tolist())
        leaving = {}
        for aircraft_id in self.agents.ids.tolist():
            if aircraft_id in present:
                continue
            path = self.agents.path(aircraft_id)
            leaving[aircraft_id] = (path[self.agents.target_index(aircraft_id) - 1:],
                                    self.agents.revision(aircraft_id))
            self.agents.remove(aircraft_id)
        sectors, index = self.split
        msg = handover_to_msg(traffic.step, traffic.time_s, index, sectors.count, leaving)
        self.handed_over = (traffic.step, msg)
        self.handover_pub.publish(msg)

    def _handed(self, step):
        """{aircraft id: (waypoints, revision)} handed over to anyone at ``step``."""
        handed = {}
        for agents in self.handovers.get(step, {}).values():
            handed.update(agents)
        return handed

    def take_over(self, traffic, own_ids):
        """Split: an agent for every aircraft of the sector that has none - the hand-over of
        this step from its previous owner (unless guidance has a newer path for it since), else
        its guidance path, else its direct route.
        """
        handed = self._handed(traffic.step)
        for aircraft_id in own_ids.tolist():
            if self.agents.has(aircraft_id):
                continue
            guided = self.guidance_paths.get(aircraft_id)
            if aircraft_id in handed and (guided is None or guided[1] <= handed[aircraft_id][1]):
                self.agents.set_path(aircraft_id, *handed[aircraft_id])
            elif guided is not None:
                self.agents.set_path(aircraft_id, *guided)
        for step in [s for s in self.handovers if s <= traffic.step]:
            del self.handovers[step]

    def fast_forward(self, traffic, own_ids):
        """Joining a run: each aircraft's path (from the latched /uam/paths, or its direct
        route) starts where the aircraft is now, at the leg nearest to its position, instead of
        at the waypoint where it was planned.
        """
        moved = 0
        rows = {int(i): r for r, i in enumerate(traffic.ids.tolist())}
        for aircraft_id in own_ids.tolist():
            if not self.agents.has(aircraft_id):
                continue
            path = self.agents.path(aircraft_id)
            leg = _nearest_leg(path, traffic.positions[rows[aircraft_id]])
            if leg > 1:
                self.agents.set_path(aircraft_id, path[leg - 1:],
                                     self.agents.revision(aircraft_id))
                moved += 1
        self.get_logger().warning(
            f'joining the run at step {traffic.step}: {len(own_ids)} aircraft, '
            f'{sum(self.agents.has(int(i)) for i in own_ids)} with paths of revision '
            f'{self.paths_revision} ({moved} fast-forwarded), the others on their direct routes')

    def compute(self, traffic, own_ids):
        if self.split is not None:
            self.take_over(traffic, own_ids)
        if self.joining:
            self.joining = False
            self.fast_forward(traffic, own_ids)
        present = {int(i) for i in own_ids}
        if self.split is not None:
            # Aircraft leave the sector without arriving: only the reported arrivals are done.
            arrived = (traffic.arrived_ids.tolist() if traffic.arrived_ids is not None else [])
            for aircraft_id in arrived:
                self.plans.pop(aircraft_id, None)
                self.guidance_paths.pop(aircraft_id, None)
                self.done.add(aircraft_id)
        else:
            for aircraft_id in self.flying - present:    # arrived: it left the traffic
                if self.agents.has(aircraft_id):
                    self.agents.remove(aircraft_id)
                self.plans.pop(aircraft_id, None)
                self.done.add(aircraft_id)
        self.flying = present
        # No guidance path yet: their direct routes, in one batch (one by one, a host's first
        # traffic of 2 500 aircraft took 0.6 s and missed its deadline).
        new = [int(a) for a in own_ids if not self.agents.has(int(a))]
        if new:
            self.agents.set_paths(new, [np.vstack(self.plans[a]) for a in new], 0)
        if len(own_ids):
            velocities, excluded = self.agents.commands(own_ids, traffic.ids, traffic.positions,
                                                        traffic.velocities)
            for aircraft_id, reason in excluded.items():
                self.get_logger().warning(f'{contract.agent_name(aircraft_id)}: {reason}')
        else:
            velocities, excluded = np.zeros((0, 3)), {}
        # Every row, excluded ones included, exactly as the in-process runner passes them on.
        msg = commands_to_msg(traffic.step, traffic.time_s, self.sender, own_ids, velocities,
                              excluded)
        self.answered = (traffic.step, msg)
        self._publish(msg)
        for step in [s for s in self.acks if s <= traffic.step]:
            del self.acks[step]
        self.steps_done += 1

    def _publish(self, msg):
        if len(msg.aircraft_ids):       # a step without own aircraft needs no answer
            self.publisher.publish(msg)


def _nearest_leg(path, position):
    """Index i >= 1 of the leg (w_{i-1}, w_i) of a (m, 3) path nearest to a position [m]."""
    start, end = path[:-1], path[1:]
    offset = end - start
    length2 = np.maximum(np.einsum('ij,ij->i', offset, offset), 1e-12)
    t = np.clip(np.einsum('ij,ij->i', position - start, offset) / length2, 0.0, 1.0)
    nearest = start + t[:, None] * offset
    gap = np.einsum('ij,ij->i', nearest - position, nearest - position)
    return int(np.argmin(gap)) + 1


# name: (default, description, low, high)
PARAMETERS = specs_of({
    'dim': (2, 'ORCA dimension: 2 = in the horizontal plane (v_z = 0), 3 = with altitude bands',
            2, 3),
    'waypoint_capture_radius_m': (100.0, 'advance to the next waypoint within this distance [m]',
                                  1e-3, None),
    'arrival_radius_m': (50.0, 'an aircraft within this distance of its destination arrives [m]',
                         1e-3, None),
    'control_gain_per_s': (5.0, 'velocity tracking gain l of the aircraft [1/s] (the agents '
                                'correct the altitude band for the velocity lag)', 1e-3, None),
    'host_index': (0, 'this host serves the aircraft with id % host_count == host_index', 0,
                   9999),
    'host_count': (1, 'number of avoidance host processes sharing the fleet', 1, 10000),
    'agents_per_node': (0, 'hosting granularity: 0 = all agents of this host behind one Node; '
                           '1 = one rclpy Node per aircraft, /uam/aircraft/a<id>', 0, 1),
    'guidance_sync': (True, 'lock-step: wait for guidance to acknowledge each step '
                            '(/uam/guidance_status); false for a guidance node that does not '
                            'publish it, or for the baseline'),
    'traffic_split': (BROADCAST, TRAFFIC_SPLIT_DESCRIPTION, None, None, False,
                      check_traffic_split),
    'expect_paths': (False, 'announce ready only once a guidance publishing /uam/paths is '
                            'matched (its latched paths then reach the agents before step 0)'),
    'expect_recorder': (False, 'announce ready only once our publishers are matched with a '
                               'recorder too (its bag then holds our first commands), or after '
                               'recorder_wait_s without it'),
    'recorder_wait_s': (10.0, 'with expect_recorder: announce ready without the recorder after '
                              'this long (a host restarted while the recorder is down) [s]',
                        0.0, 3600.0),
})

# Lower bounds as the scenario schema's (uam_sim.scenario); OrcaParams checks the rest.
ORCA_RANGES = {'orca.safety_radius_m': (1e-3, None), 'orca.detection_radius_m': (1e-3, None),
               'orca.max_speed_mps': (1e-3, None), 'orca.time_horizon_s': (1e-3, None),
               'orca.max_neighbors': (1, None), 'orca.time_step_s': (1e-3, None),
               'orca.symmetry_breaking_rad': (0.0, None)}


class AvoidanceHost(Node):
    """The host process's own node: parameters, the per-aircraft Nodes when asked, the host's
    announcement on /uam/participants and its rejected-message counts on /diagnostics.
    """

    def __init__(self, executor, context=None, parameter_overrides=None,
                 name='avoidance_host'):
        super().__init__(name, context=context, parameter_overrides=parameter_overrides)
        orca = {name: Spec(default, ORCA_DESCRIPTIONS.get(name, name),
                           *ORCA_RANGES.get(name, (None, None)))
                for name, default in dataclass_parameters(OrcaParams(), 'orca').items()}
        try:
            values = declare(self, dict(PARAMETERS, **orca, **airspace_specs(AirspaceConfig())))
            check_unknown_parameters(self)
        except ValueError as exc:
            raise SystemExit(f'avoidance_host: {exc}') from None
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
        self.expect_paths = bool(get('expect_paths'))
        self.expect_recorder = bool(get('expect_recorder'))
        self.recorder_wait_s = float(get('recorder_wait_s'))
        self.matched_since = None       # steady time [s] the groups were matched, recorder aside
        self.per_aircraft = int(get('agents_per_node')) == 1
        self.split = None
        if get('traffic_split') == SECTORS:
            if self.per_aircraft:
                raise SystemExit("avoidance_host: traffic_split 'sectors' needs "
                                 'agents_per_node 0 (one Node per host)')
            self.split = (Sectors.of_airspace(Airspace(self.settings['airspace']), self.count,
                                              self.settings['orca'].detection_radius_m),
                          self.index)
        self.reporter = RejectionReporter(self)
        self.announcer = Announcer(self, ROLE_AVOIDANCE)
        self.groups = {}
        self.plans_seen = False
        self.ready = False
        limits_airspace = Airspace(self.settings['airspace'])
        self.limits = validation.Limits.from_airspace(limits_airspace,
                                                      self.settings['orca'].max_speed_mps)
        if self.per_aircraft:
            # One Node per aircraft, created when its flight plan appears, removed on arrival.
            contract.subscription(self, contract.FLIGHT_PLANS, self.on_plans)
        else:
            group = AgentGroup(f'avoidance_host_{self.index}', '/uam/avoidance',
                               lambda ids: ids % self.count == self.index, self.settings,
                               self.sync, self.reporter, context=context,
                               on_change=self.announce, split=self.split)
            self.groups['all'] = group
            executor.add_node(group)
        self.ready_timer = self.create_timer(
            0.05, self.check_ready, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'host {self.index}/{self.count}: '
            f'{"one Node per aircraft" if self.per_aircraft else "one Node"}'
            f', guidance_sync={self.sync}, dim={self.settings["dim"]}')

    def check_ready(self):
        """Ready once every agent Node is matched with the simulator (and guidance, the other
        hosts' hand-overs, the recorder when expected); with one Node per aircraft, once the
        flight plans are in and their Nodes exist.
        """
        if self.per_aircraft and not self.plans_seen:
            return
        groups = self.groups.values()
        if not all(group.matched(self.expect_paths) for group in groups):
            self.matched_since = None
            return
        if self.expect_recorder and not all(group.matched(self.expect_paths, recorder=True)
                                            for group in groups):
            now = time.monotonic()
            if self.matched_since is None:
                self.matched_since = now
            if now - self.matched_since < self.recorder_wait_s:
                return
            self.get_logger().warning(
                f'no recorder matched after {self.recorder_wait_s:g} s: ready without it (the '
                f'bag may miss the first commands of this host)')
        self.ready = True
        self.ready_timer.cancel()
        self.announce()

    def announce(self):
        groups = list(self.groups.values())
        self.announcer.announce(
            ready=self.ready, host_index=self.index, host_count=self.count,
            command_senders=[g.sender for g in groups],
            # Split: the sector topic is subscribed, which the simulator checks itself.
            traffic_subscriptions=0 if self.split is not None else len(groups),
            paths_revision=max([0] + [max(g.paths_revision, 0) for g in groups]))

    def on_plans(self, msg):
        try:
            plans = validation.check_flight_plans(msg, self.limits)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.FLIGHT_PLANS.name, rejection)
            return
        self.plans_seen = True
        live = {int(i) for i in plans.ids if i % self.count == self.index}
        for aircraft_id in sorted(live - set(self.groups)):
            group = AgentGroup('avoidance', contract.agent_name(aircraft_id),
                               lambda ids, a=aircraft_id: ids == a, self.settings, self.sync,
                               self.reporter, context=self.context_, on_change=self.announce)
            self.groups[aircraft_id] = group
            self.spin_executor.add_node(group)
        for aircraft_id in [a for a in self.groups if a not in live]:
            group = self.groups.pop(aircraft_id)
            self.spin_executor.remove_node(group)
            group.destroy_node()
        if self.ready:
            self.announce()


def main(args=None):
    """Run the host until SIGINT/SIGTERM (exit 0); 2 on bad parameters."""
    rclpy.init(args=args)
    executor = SingleThreadedExecutor()
    host = None
    status = 0
    try:
        host = AvoidanceHost(executor)
        executor.add_node(host)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as exc:
        print(exc, file=sys.stderr)
        status = 2
    except Exception:
        # A signal that shuts the context down while a callback publishes surfaces as RCLError
        # ('publisher's context is invalid'): that is a shutdown too; anything else is a bug.
        if host is None or host.context.ok():
            raise
    finally:
        report_if_stuck()
        if host is not None:
            for group in host.groups.values():
                executor.remove_node(group)
                group.destroy_node()
            host.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
