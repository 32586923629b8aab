"""ROS 2 simulator node: a thin adapter around ``Simulation`` and ``stepping.StepScheduler``.

Loads a scenario, publishes ``/clock``, the scenario (``/uam/scenario``), flight plans, per-step
traffic, live metrics and RViz/Foxglove markers, and integrates the aircraft with the velocity
commands it receives on ``/uam/commands``. Two modes (``uam_sim.stepping``):

- ``lockstep``: step k is integrated as soon as commands for step k from every active aircraft
  have arrived. While some are missing the traffic of step k is sent again every
  ``resend_period_s`` (receivers answer a repeated step from what they computed), and after
  ``command_deadline_s`` of wall time the step is integrated without them: those aircraft keep
  their last command, each aircraft-step counted as a deadline miss. Results equal the
  in-process batch runner's for the same scenario and seed.
- ``realtime``: the wall clock paces the steps (``dt_s / rate`` wall seconds per step); whatever
  commands arrived by the end of a step are used, the rest are deadline misses.

Start: step 0 goes out once every expected participant has announced itself ready on
``/uam/participants`` (``host_count`` avoidance hosts, guidance with ``expect_guidance``, the
recorder with ``expect_recorder``) and this node's endpoints are matched with theirs.

Trust no message: commands, airspace, participant announcements, diagnostics and SubmitFlight
requests are checked (``uam_common.validation``) before use; commands are taken only for
aircraft of the open step, only from a sender that a host announced and that the ROS graph shows
publishing commands, and only for the aircraft that host owns. Rejections are counted per topic
and reason (every node's, gathered from ``/diagnostics``) in ``/uam/metrics`` and summary.json.

Scheduled no-fly zones of the scenario are applied through guidance's
``/uam/guidance/set_region_closed`` service at the step they start and end (when
``closures_via_service``), before that step's traffic is published, so guidance replans at the
same step as in the batch runner; a guidance that restarts gets the active ones again. At the
end the run's summary is printed and, with ``output_dir``, written as ``summary.json`` (plus
``timeseries.npz``).
"""

import json
import os
import sys
import time

import numpy as np
import rclpy
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
import yaml

from uam_common import contract, sectors, validation
from uam_common.conversions import (
    flight_plans_to_msg,
    metrics_to_msg,
    outline_vertices_m,
    rejections_from_diagnostics,
    serialized_markers,
    time_msg,
    traffic_to_msg,
)
from uam_common.parameters import check_unknown_parameters, declare, on_change, specs_of
from uam_common.rejections import RejectionReporter
from uam_common.shutdown import report_if_stuck
from uam_interfaces.msg import Participant
from uam_interfaces.srv import SetRegionClosed
from uam_sim import metrics
from uam_sim.metrics import closest_pair_m
from uam_sim.scenario import load_scenario
from uam_sim.simulation import ACTIVE, ARRIVED, SCHEDULED, Simulation
from uam_sim.stepping import (
    Announcement,
    ClosureSchedule,
    Integrate,
    is_due,
    LOCKSTEP,
    MODES,
    Readiness,
    Resend,
    ROLE_GUIDANCE,
    run_summary,
    StepScheduler,
    summary_lines,
)

# name: (default, description, low, high, settable while running, check)
PARAMETERS = specs_of({
    'scenario': ('', 'path of the scenario YAML (required)'),
    'seed': (-1, "demand seed; -1 = the scenario's", -1, None),
    'strategy': ('', "label of the run ('baseline', 'guidance', ...); empty = the scenario's"),
    'mode': ('lockstep', "'lockstep' (wait for every command, deterministic) or 'realtime' "
                         '(wall clock paces the steps)', None, None, False,
             lambda v: None if v in MODES else f"expected 'lockstep' or 'realtime', got {v!r}"),
    'rate': (1.0, 'realtime mode: simulated seconds per wall second; settable while running',
             1e-6, None, True),
    'command_deadline_s': (10.0, 'lockstep mode: wall seconds to wait for the commands of a '
                                 'step before integrating without the missing ones; settable '
                                 'while running', 1e-3, 1e6, True),
    'resend_period_s': (0.5, 'lockstep mode: send the traffic of a step again this often while '
                             'commands are missing [s]; 0 = never; settable while running',
                        0.0, 1e6, True),
    'host_count': (0, 'avoidance hosts to wait for before step 0 (host_index 0..host_count-1); '
                      'their announced host_count must match; 0 = none awaited', 0, 10000),
    'traffic_split': (sectors.BROADCAST, sectors.TRAFFIC_SPLIT_DESCRIPTION, None, None, False,
                      sectors.check_traffic_split),
    'expect_guidance': (False, 'wait for guidance before step 0: its announcement as ready, or '
                               '(a guidance that does not announce itself) its first paths'),
    'expect_recorder': (False, 'wait for a ready recorder before step 0'),
    'start_timeout_s': (300.0, 'start anyway (with an error) after waiting this long for the '
                               'participants [s]', 0.0, 1e6),
    'command_relays': ('', 'comma-separated node names trusted to forward the commands of '
                           'hosts (e.g. a bridge); empty = none'),
    'closures_via_service': (False, "apply the scenario's scheduled no-fly zones through "
                                    "guidance's set_region_closed service"),
    'closure_timeout_s': (10.0, 'publish the step anyway when set_region_closed has not '
                                'answered after this long [s, wall]; settable while running',
                          0.0, 1e6, True),
    'plan_lookahead_s': (30.0, 'publish flight plans this long before departure [s]', 0.0,
                         1e9),
    'metrics_period_s': (10.0, 'publish /uam/metrics every this many simulated seconds (at '
                               'least every step); settable while running', 0.0, 1e6, True),
    'markers_period_s': (1.0, 'publish /uam/markers every this many simulated seconds; 0 = no '
                              'markers; settable while running', 0.0, 1e6, True),
    'region_markers_period_s': (10.0, 'include the region outlines (coloured by accumulation) '
                                      'in /uam/markers every this many simulated seconds, and '
                                      'whenever a closure changes; settable while running',
                                0.0, 1e6, True),
    'output_dir': ('', 'write summary.json and timeseries.npz here at the end (empty = no)'),
    'progress_period_s': (5.0, 'log a progress line every this many wall seconds; settable '
                               'while running', 0.0, 1e6, True),
    'final_drain_s': (0.5, 'after the last step, wait this long for the last diagnostics and '
                           'let the final messages leave before writing the summary [s, wall]',
                      0.0, 600.0),
})

TICK_S = 0.02                   # wall period of the scheduler's clock [s]
PARTICIPANT_GRACE_S = 2.0       # an announcement's node must show in the ROS graph by then [s]
GRAPH_REFRESH_S = 0.5           # at most one ROS graph query per this long per unknown sender [s]
WAITING, CLOSURES, RUNNING, FINISHING, DONE = 'waiting', 'closures', 'running', 'finishing', \
    'done'


class SimNode(Node):
    """The simulator node (module docstring)."""

    def __init__(self, context=None, parameter_overrides=None):
        super().__init__('sim', namespace='/uam', context=context,
                         parameter_overrides=parameter_overrides)
        self.p = declare(self, PARAMETERS)
        check_unknown_parameters(self)
        if not self.p['scenario']:
            raise ValueError('parameter "scenario" (a scenario YAML path) is required')
        scenario = load_scenario(self.p['scenario'])
        self.sim = Simulation(scenario, seed=None if self.p['seed'] < 0 else self.p['seed'],
                              strategy=self.p['strategy'] or None)
        self.scenario = self.sim.scenario
        metrics.warm_up()        # before the start: real time has no 0.4 s in its first step
        self.scheduler = StepScheduler(
            self.p['mode'], command_deadline_s=float(self.p['command_deadline_s']),
            resend_period_s=float(self.p['resend_period_s']),
            step_period_s=self.sim.dt_s / float(self.p['rate']))
        self.readiness = Readiness(int(self.p['host_count']), bool(self.p['expect_guidance']),
                                   bool(self.p['expect_recorder']))
        relays = [r.strip() for r in self.p['command_relays'].split(',') if r.strip()]
        self.owners = validation.CommandOwners(relays=relays)
        self.limits = validation.Limits.from_airspace(
            self.sim.airspace, self.scenario.aircraft.orca.max_speed_mps, dt_s=self.sim.dt_s)
        self.reporter = RejectionReporter(self)
        self.others_rejected = validation.ReportedRejections()   # from /diagnostics
        # The regions' outlines for /uam/markers (static), built before the start: at city
        # scale building them took a real-time first step's time.
        airspace = self.sim.airspace
        self._region_outline_m = outline_vertices_m(
            airspace.hexagon_vertices(r) for r in range(airspace.n_regions))
        self._regions_closed_sent = None   # closed regions of the outlines last sent
        self.unverified = {}            # node -> (announcement, wall time first seen)

        self.clock_pub = contract.publisher(self, contract.CLOCK_TOPIC)
        self.scenario_pub = contract.publisher(self, contract.SCENARIO)
        self.plans_pub = contract.publisher(self, contract.FLIGHT_PLANS)
        self.traffic_pub = contract.publisher(self, contract.TRAFFIC)
        self.sectors = None
        self.sector_pubs = []
        self.sector_msgs = []           # this step's sector messages, sent again as they were
        if self.p['traffic_split'] == sectors.SECTORS:
            if int(self.p['host_count']) < 1:
                raise ValueError("traffic_split 'sectors' needs host_count >= 1")
            self.sectors = sectors.Sectors.of_airspace(
                self.sim.airspace, int(self.p['host_count']),
                self.scenario.aircraft.orca.detection_radius_m)
            self.sector_pubs = [contract.publisher(self, contract.sector_traffic(k))
                                for k in range(self.sectors.count)]
        self.metrics_pub = contract.publisher(self, contract.METRICS)
        self.markers_pub = contract.publisher(self, contract.MARKERS)
        self.commands_sub = contract.subscription(self, contract.COMMANDS, self.on_commands)
        contract.subscription(self, contract.AIRSPACE, self.on_airspace)
        contract.subscription(self, contract.PARTICIPANTS, self.on_participant)
        contract.subscription(self, contract.DIAGNOSTICS, self.on_diagnostics)
        self.paths_sub = (contract.subscription(self, contract.PATHS, self.on_paths)
                          if self.p['expect_guidance'] else None)
        self.closure_client = (contract.client(self, contract.SET_REGION_CLOSED)
                               if self.p['closures_via_service'] else None)
        contract.service(self, contract.SUBMIT_FLIGHT, self.on_submit)
        self.closed_regions = np.zeros(self.sim.airspace.n_regions, dtype=bool)
        self.closures = ClosureSchedule(self.scenario.closures)
        self.closure_queue = []         # requests of this step not yet answered
        self.closure_generation = 0
        self.closure_started = 0.0

        self.scenario_pub.publish(String(data=yaml.safe_dump(self.scenario.to_dict(),
                                                             sort_keys=False)))
        self.plans_published = 0
        self.publish_plans()
        self.state = WAITING
        self.traffic = None             # simulation.Traffic of the open step
        self.traffic_msg = None         # its message, sent again as it was
        self.step_latencies_ms = []     # traffic published -> last command of the step in
        self.last_arrived = np.zeros(0, dtype=np.int64)
        self.command_publishers = set()
        self.graph_refreshed = -1e9
        self.waiting_since = time.monotonic()
        self.waiting_logged = self.waiting_since
        self.wall_started = None
        self.last_progress = time.monotonic()
        self.finish_at = None
        self.summary = None
        self.finished = Future()
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.tick_timer = self.create_timer(TICK_S, self.on_tick, clock=self.steady)
        self.get_logger().info(
            f'scenario {self.scenario.name!r} seed {self.sim.seed} strategy '
            f'{self.sim.strategy!r}: {len(self.sim.flights)} flights, {self.scenario.n_steps} '
            f'steps of {self.sim.dt_s} s, mode {self.p["mode"]}')
        on_change(self, PARAMETERS, self.apply_parameters)

    def apply_parameters(self, changes):
        """Carry out a parameter change while running: the scheduler's periods take effect
        from the next step they govern, the publication periods from the next step.
        """
        if 'rate' in changes:
            self.scheduler.step_period_s = self.sim.dt_s / float(changes['rate'])
        if 'command_deadline_s' in changes:
            self.scheduler.command_deadline_s = float(changes['command_deadline_s'])
        if 'resend_period_s' in changes:
            self.scheduler.resend_period_s = float(changes['resend_period_s'])
        self.p.update(changes)
        self.get_logger().info(f'parameters changed: {changes}')

    # -- inputs ----------------------------------------------------------------------------------
    def on_submit(self, request, response):
        """A new flight during the run; it departs at the next step (or at its time)."""
        name = contract.SUBMIT_FLIGHT.name
        try:
            origin, destination, departure_s = validation.check_submit_flight(request,
                                                                              self.limits)
            new_id = self.sim.submit_flight(origin, destination,
                                            departure_s if departure_s > 0 else None)
        except validation.Rejected as rejection:
            self.reporter.reject(name, rejection)
            response.accepted, response.message = False, f'flight refused: {rejection.detail}'
            return response
        except ValueError as exc:
            self.reporter.reject(name, validation.Rejected(validation.OUTSIDE_AIRSPACE, str(exc)))
            response.accepted, response.message = False, f'flight refused: {exc}'
            return response
        response.accepted = True
        response.aircraft_id = int(new_id)
        response.message = (f'aircraft {new_id} departs at t = '
                            f'{self.sim.flights.departure_s[new_id]:.0f} s')
        self.get_logger().info(f'submitted flight: {response.message}')
        return response

    def on_participant(self, msg):
        try:
            validation.check_participant(msg)
            if msg.role == Participant.ROLE_AVOIDANCE and self.readiness.host_count and \
                    int(msg.host_count) != self.readiness.host_count:
                raise validation.Rejected(validation.BAD_VALUE, f'{msg.node}: host_count '
                                          f'{msg.host_count}, this run has '
                                          f'{self.readiness.host_count} hosts')
        except validation.Rejected as rejection:
            self.reporter.reject(contract.PARTICIPANTS.name, rejection)
            return
        previous = self.unverified.get(str(msg.node))
        self.unverified[str(msg.node)] = (msg, previous[1] if previous else time.monotonic())
        self.verify_participants()

    def verify_participants(self, final=False):
        """Take the announcements whose node the ROS graph shows; refuse those whose node has
        not appeared within PARTICIPANT_GRACE_S, or by the end of the run (``final``):
        someone announcing in another node's name.
        """
        if not self.unverified:
            return
        nodes = {_fqn(ns, name) for name, ns in self.get_node_names_and_namespaces()}
        now = time.monotonic()
        for node, (msg, first_seen) in list(self.unverified.items()):
            if node in nodes:
                del self.unverified[node]
                self.take_participant(msg)
            elif final or now - first_seen > PARTICIPANT_GRACE_S:
                del self.unverified[node]
                self.reporter.reject(contract.PARTICIPANTS.name, validation.Rejected(
                    validation.UNKNOWN_SENDER, f'{node} announced itself but is no node of the '
                    f'ROS graph after {PARTICIPANT_GRACE_S:g} s'))

    def take_participant(self, msg):
        announcement = Announcement(
            node=str(msg.node), role=int(msg.role), incarnation=int(msg.incarnation),
            ready=bool(msg.ready), host_index=int(msg.host_index),
            host_count=int(msg.host_count), traffic_subscriptions=int(msg.traffic_subscriptions),
            command_senders=tuple(str(s) for s in msg.command_senders))
        restarted = self.readiness.announce(announcement)
        self.owners.announce(msg)
        self.graph_refreshed = -1e9         # new senders: look at the graph again
        if restarted:
            self.get_logger().warning(f'{msg.node} restarted (new incarnation); it rejoins at '
                                      f'step {self.sim.step_index}')
            if msg.role == ROLE_GUIDANCE:
                self.closures.resend_active()

    def on_paths(self, msg):
        """Only before step 0: the first valid paths of a guidance that does not announce."""
        try:
            validation.check_paths(msg, self.limits)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.PATHS.name, rejection)
            return
        self.readiness.paths_seen = True

    def on_diagnostics(self, msg):
        try:
            reports = rejections_from_diagnostics(msg)
        except (AttributeError, TypeError, ValueError) as exc:
            self.reporter.reject(contract.DIAGNOSTICS.name,
                                 validation.Rejected(validation.BAD_VALUE, str(exc)))
            return
        for node, rows in reports.items():
            if node != self.reporter.name:
                self.others_rejected.update(node, rows)

    def on_airspace(self, msg):
        try:
            validation.check_airspace(msg, self.sim.airspace)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.AIRSPACE.name, rejection)
            return
        self.closed_regions = np.array([bool(r.closed) or any(r.closed_subcells)
                                        for r in msg.regions], dtype=bool)

    def _publisher_node(self, info):
        """The node that published a message, where the middleware says (newer rclpy)."""
        gid = info.get('publisher_gid') if isinstance(info, dict) else None
        if gid is None:
            return None
        wanted = bytes(gid.get('data', b'') if isinstance(gid, dict) else gid)
        for endpoint in self.get_publishers_info_by_topic(contract.COMMANDS.name):
            if bytes(endpoint.endpoint_gid)[:len(wanted)] == wanted:
                return _fqn(endpoint.node_namespace, endpoint.node_name)
        return ''

    def _refresh_command_publishers(self, sender):
        now = time.monotonic()
        if sender in self.command_publishers or now - self.graph_refreshed < GRAPH_REFRESH_S:
            return
        self.graph_refreshed = now
        self.command_publishers = {
            _fqn(e.node_namespace, e.node_name)
            for e in self.get_publishers_info_by_topic(contract.COMMANDS.name)}

    def on_commands(self, msg, info=None):
        if not len(msg.aircraft_ids) and not len(msg.excluded_ids) and not len(msg.velocities):
            return          # nothing commanded (a host without aircraft in a step): no effect
        try:
            commands = validation.check_commands(msg, self.limits)
            self._refresh_command_publishers(commands.sender)
            self.owners.check(commands.sender, commands.ids, self.command_publishers,
                              self._publisher_node(info),
                              host_of=None if self.sectors is None else self._sector_of_ids)
            actions = self.scheduler.commands(commands.step, commands.ids, commands.velocities,
                                              commands.excluded, time.monotonic())
        except validation.Rejected as rejection:
            self.reporter.reject(contract.COMMANDS.name, rejection)
            return
        self.carry_out(actions)

    def _sector_of_ids(self, ids):
        """The sector (= owning host) of each aircraft at the open step; -1 for aircraft not in
        it (their commands are refused as another host's).
        """
        ids = np.asarray(ids, dtype=np.int64)
        if self.traffic is None or not len(self.traffic.ids):
            return np.full(ids.shape, -1, dtype=np.int64)
        row = np.minimum(np.searchsorted(self.traffic.ids, ids), len(self.traffic.ids) - 1)
        known = self.traffic.ids[row] == ids
        return np.where(known, self.sectors.sector_of(self.traffic.positions[row]), -1)

    # -- the clock -------------------------------------------------------------------------------
    def on_tick(self):
        now = time.monotonic()
        self.verify_participants()
        if self.state == WAITING:
            self.try_start(now)
        elif self.state == CLOSURES:
            self.advance_closures(now)
        elif self.state == RUNNING:
            self.carry_out(self.scheduler.tick(now))
        elif self.state == FINISHING and now >= self.finish_at:
            self.write_summary()

    def try_start(self, now):
        have_traffic = self.traffic_pub.get_subscription_count()
        have_commands = self.commands_sub.get_publisher_count()
        waited = now - self.waiting_since
        unmatched_sectors = [k for k, pub in enumerate(self.sector_pubs)
                             if pub.get_subscription_count() < 1]
        if not self.readiness.complete(have_traffic, have_commands) or unmatched_sectors:
            if waited < self.p['start_timeout_s']:
                if now - self.waiting_logged >= 10.0:
                    self.waiting_logged = now
                    self.get_logger().info(f'waiting {waited:.0f} s for: '
                                           f'{self._waiting_for(have_traffic, have_commands)}'
                                           + (f', subscribers of sectors {unmatched_sectors}'
                                              if unmatched_sectors else ''))
                return
            self.get_logger().error(
                f'starting after {waited:.0f} s without: '
                f'{self._waiting_for(have_traffic, have_commands)}; expect deadline misses')
        self.wall_started = now
        if self.paths_sub is not None:      # it served the start only
            self.destroy_subscription(self.paths_sub)
            self.paths_sub = None
        self.begin()

    def _waiting_for(self, have_traffic, have_commands):
        missing = self.readiness.missing()
        if have_traffic < self.readiness.traffic_subscriptions:
            missing.append(f'traffic subscriptions ({have_traffic} of '
                           f'{self.readiness.traffic_subscriptions} matched)')
        if have_commands < self.readiness.command_senders:
            missing.append(f'command publishers ({have_commands} of '
                           f'{self.readiness.command_senders} matched)')
        return ', '.join(missing) or 'nothing'

    # -- one step --------------------------------------------------------------------------------
    def begin(self):
        if self.sim.done:
            self.complete()
            return
        self.traffic = self.sim.begin_step()
        self.closure_queue = self.closure_requests(self.traffic.time_s)
        if self.closure_queue:
            self.state = CLOSURES
            self.closure_generation += 1
            self.closure_started = time.monotonic()
            self.advance_closures(self.closure_started)
        else:
            self.publish_step()

    def closure_requests(self, time_s):
        """SetRegionClosed requests for the scheduled closures that start or end at this step
        (and every active one again after guidance restarted).
        """
        if self.closure_client is None:
            return []
        requests = []
        for change in self.closures.changes(time_s):
            self.get_logger().info(f't = {time_s:.0f} s: '
                                   f'{"closing" if change.closed else "opening"} regions '
                                   f'{list(change.region_ids)}'
                                   + (' (again, for the restarted guidance)' if change.again
                                      else ''))
            requests.append(SetRegionClosed.Request(region_ids=list(change.region_ids),
                                                    closed=change.closed,
                                                    subcells=list(change.subcells)))
        return requests

    def advance_closures(self, now):
        """Send this step's closure requests once guidance serves them; publish the step when
        every one is answered or after closure_timeout_s.
        """
        pending = [r for r in self.closure_queue if not isinstance(r, Future)]
        if pending and self.closure_client.service_is_ready():
            generation = self.closure_generation
            for request in pending:
                future = self.closure_client.call_async(request)
                future.add_done_callback(
                    lambda f, g=generation: self.on_closure_done(f, g))
                self.closure_queue[self.closure_queue.index(request)] = future
        if all(isinstance(r, Future) and r.done() for r in self.closure_queue):
            self.closure_queue = []
            self.publish_step()
        elif now - self.closure_started >= self.p['closure_timeout_s']:
            self.get_logger().error(
                f'step {self.traffic.step}: guidance did not answer set_region_closed within '
                f'{self.p["closure_timeout_s"]:g} s; publishing the step without it (a restarted '
                'guidance gets the active closures again)')
            self.closure_queue = []
            self.closures.resend_active()
            self.publish_step()

    def on_closure_done(self, future, generation):
        response = future.result()
        if response is not None and not response.success:
            self.get_logger().error(f'set_region_closed refused: {response.message}')
        if generation == self.closure_generation and self.state == CLOSURES:
            self.advance_closures(time.monotonic())

    def publish_step(self):
        traffic = self.traffic
        self.state = RUNNING
        self.clock_pub.publish(Clock(clock=time_msg(traffic.time_s)))
        self.publish_plans()
        arrived = self.last_arrived
        self.traffic_msg = traffic_to_msg(
            traffic.step, traffic.time_s, self.sim.dt_s, traffic.ids, traffic.positions,
            traffic.velocities, traffic.region_ids, arrived, self.sim.positions[arrived])
        self.traffic_pub.publish(self.traffic_msg)
        self.publish_sectors(traffic, arrived)
        self.carry_out(self.scheduler.open(traffic.step, traffic.ids, time.monotonic()))

    def publish_sectors(self, traffic, arrived):
        """With the traffic split: each sector's aircraft and halo on its own topic."""
        self.sector_msgs = []
        arrived_positions = self.sim.positions[arrived]
        for sector, pub in enumerate(self.sector_pubs):
            rows = self.sectors.rows_for(sector, traffic.positions)
            msg = traffic_to_msg(
                traffic.step, traffic.time_s, self.sim.dt_s, traffic.ids[rows],
                traffic.positions[rows], traffic.velocities[rows], traffic.region_ids[rows],
                arrived, arrived_positions)
            self.sector_msgs.append(msg)
            pub.publish(msg)

    def carry_out(self, actions):
        for action in actions:
            if isinstance(action, Resend):
                self.resend(action)
            elif isinstance(action, Integrate):
                self.integrate(action)

    def resend(self, action):
        if action.attempt == 1 or action.attempt % 10 == 0:
            self.get_logger().info(
                f'step {action.step}: commands of {len(action.missing)} aircraft late (e.g. '
                f'{action.missing[:5].tolist()}); traffic sent again (attempt {action.attempt})')
        self.traffic_pub.publish(self.traffic_msg)
        for pub, msg in zip(self.sector_pubs, self.sector_msgs):
            pub.publish(msg)

    def integrate(self, action):
        traffic = self.traffic
        if len(action.missing):
            self.get_logger().warning(
                f'step {action.step}: deadline passed without commands for '
                f'{len(action.missing)} aircraft (e.g. {action.missing[:5].tolist()}); they keep '
                'their last command')
        if action.latency_s is not None and len(traffic.ids):
            self.step_latencies_ms.append(action.latency_s * 1e3)
        self.last_arrived = self.sim.end_step(action.ids, action.velocities,
                                              excluded_count=action.excluded_count)
        self.traffic = None
        self.after_step(traffic)
        # Lock-step: the markers after the next traffic, so that the hosts compute meanwhile
        # (at 10 000 aircraft they were about 50 ms of each step's critical path). Real time:
        # before it, so that the simulator is free to take the commands as they come (the
        # step's end is fixed; a busy simulator only delays them).
        lockstep = self.scheduler.mode == LOCKSTEP
        if not lockstep:
            self.publish_markers(traffic)
        self.begin()
        if lockstep:
            self.publish_markers(traffic)

    # -- outputs ---------------------------------------------------------------------------------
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
        if self._due(self.p['metrics_period_s']):
            self.metrics_pub.publish(self.metrics_msg(traffic))
        now = time.monotonic()
        if now - self.last_progress >= self.p['progress_period_s']:
            self.last_progress = now
            elapsed = now - self.wall_started
            self.get_logger().info(
                f'step {traffic.step + 1}/{self.scenario.n_steps} (t = {step_time + dt:.0f} s): '
                f'{len(traffic.ids)} active, {self.sim.n_arrived} arrived, '
                f'{self.sim.step_index / max(elapsed, 1e-9):.1f} steps/s, '
                f'{self.sim.command_misses} deadline misses')

    def publish_markers(self, traffic):
        """The markers of an integrated step, when due (the step index is already the next
        step's: the one after ``traffic``).
        """
        if self.p['markers_period_s'] > 0 and self._due(self.p['markers_period_s']) and \
                len(traffic.ids):
            closed = self.closed_regions.tobytes()
            with_regions = closed != self._regions_closed_sent or \
                self._due(max(self.p['region_markers_period_s'], self.p['markers_period_s']))
            self._regions_closed_sent = closed
            regions = None
            if with_regions:
                airspace = self.sim.airspace
                valid = traffic.region_ids[traffic.region_ids >= 0]
                accumulation = np.bincount(valid, minlength=airspace.n_regions)
                loads = accumulation / (2.0 * np.maximum(airspace.critical_accumulation, 1e-9))
                regions = (self._region_outline_m, loads, self.closed_regions,
                           2 * max(self.p['region_markers_period_s'], self.p['markers_period_s']))
            # Serialised from the arrays: as messages, 10 000 aircraft points and 36 000
            # outline points and colours took rclpy tens to hundreds of ms per step.
            self.markers_pub.publish(serialized_markers(
                traffic.time_s, traffic.positions,
                2.0 * self.scenario.aircraft.orca.safety_radius_m,
                2 * self.p['markers_period_s'], regions))

    def _due(self, period_s):
        return is_due(self.sim.step_index, period_s, self.sim.dt_s)

    def rejections(self):
        """[(node, topic, reason, count)] of this node and every node reporting on /diagnostics."""
        rows = [(self.reporter.name, t, r, n) for t, r, n in self.reporter.counts.items()]
        for node in self.others_rejected.nodes():
            rows += [(node, t, r, n) for t, r, n in self.others_rejected.rows(node)]
        return rows

    def metrics_msg(self, traffic):
        status = self.sim.status
        counts = [np.count_nonzero(status == code) for code in (SCHEDULED, ACTIVE, ARRIVED)]
        return metrics_to_msg(
            self.sim.time_s, self.sim.step_index, counts,
            self.sim.summary(wall_s=time.monotonic() - self.wall_started),
            self.sim.command_misses, closest_pair_m(traffic.positions),
            self.scheduler.resends, self.rejections())

    def complete(self):
        """The last step is integrated: publish the final state, then drain and summarise."""
        self.state = FINISHING
        final = self.sim.traffic()      # the state after the last step, for reports
        self.scheduler.finish(final.step)
        self.clock_pub.publish(Clock(clock=time_msg(final.time_s)))
        arrived = self.last_arrived
        self.traffic_pub.publish(traffic_to_msg(
            final.step, final.time_s, self.sim.dt_s, final.ids, final.positions,
            final.velocities, final.region_ids, arrived, self.sim.positions[arrived]))
        self.wall_s = time.monotonic() - self.wall_started
        self.metrics_pub.publish(self.metrics_msg(final))
        self.finish_at = time.monotonic() + float(self.p['final_drain_s'])

    def write_summary(self):
        self.state = DONE
        self.tick_timer.cancel()
        self.verify_participants(final=True)
        summary = run_summary(self.sim.summary(wall_s=self.wall_s), self.p['mode'],
                              self.sim.command_misses, self.step_latencies_ms, self.scheduler,
                              self.readiness.restarts, self.rejections())
        lines = summary_lines(summary)
        self.get_logger().info('run finished:\n' + '\n'.join(lines))
        if self.p['output_dir']:
            os.makedirs(self.p['output_dir'], exist_ok=True)
            with open(os.path.join(self.p['output_dir'], 'summary.json'), 'w') as out:
                json.dump(summary, out, indent=2, default=float)
            np.savez_compressed(os.path.join(self.p['output_dir'], 'timeseries.npz'),
                                **self.sim.metrics.timeseries())
        self.summary = summary
        self.finished.set_result(summary)


def _fqn(namespace, name):
    """Fully qualified node name from a namespace and a name."""
    return f'{namespace.rstrip("/")}/{name}'


def spin_until_done(node, future, executor=None):
    """Execute the node's callbacks until ``future`` is done (or the context shuts down).

    Not ``rclpy.spin_until_future_complete``: in this rclpy (Jazzy 7.1) its loop adds one
    wake-up callback to the future per callback it executes (ros2/rclpy#1371, fixed upstream by
    #1374), so the simulator grew with every scheduler tick (50 per second) and message: +77 MB/h
    in the 1 h soak at 2 000 aircraft, +15 MB/h with this loop, which is its own record of the
    run (docs/reliability.md).
    ``spin_once`` adds nothing to the future.
    """
    executor = executor or SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while node.context.ok() and not future.done():
            executor.spin_once(timeout_sec=0.5)
    finally:
        executor.remove_node(node)


def main(args=None):
    """Run the simulator until its run is complete; 0 also on SIGINT/SIGTERM, 2 on bad input."""
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        node = SimNode()
        spin_until_done(node, node.finished)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        if node is not None and not node.context.ok():
            pass                        # a callback's publish hit the shutdown: see below
        else:
            print(f'sim_node: {exc}', file=sys.stderr)
            status = 2
    except Exception:
        # A signal that shuts the context down while a callback publishes surfaces as RCLError
        # ('publisher's context is invalid'): that is a shutdown too; anything else is a bug.
        if node is None or node.context.ok():
            raise
    finally:
        report_if_stuck()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
