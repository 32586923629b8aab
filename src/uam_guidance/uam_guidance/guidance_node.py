"""ROS 2 centralized route guidance node (thin adapter around ``uam_guidance.manager``).

Subscribes to flight plans and per-step traffic; replans - periodically, on new flights, on
airspace changes and on request - with the planner method chosen by parameter, and publishes
every current path on ``/uam/paths`` (latched snapshot) and one ``/uam/guidance_status`` per
traffic step (lock-step synchronisation). Publishes the airspace and its status on
``/uam/airspace`` (latched). Services under ``/uam/guidance/``: ``set_region_closed`` (whole
regions or triangular sub-cells: dynamic no-fly zones), ``set_region_capacity``, ``replan``.

Trust no message: traffic, flight plans, announcements and service requests are checked
(``uam_common.validation``) and rejected ones counted on /diagnostics. Lock-step protocol: a
repeated traffic step is answered with the acknowledgement published for it (never handled
twice: the manager's state would advance). Announced on /uam/participants as ready once the
planner's kernels are compiled and the simulator's topics are matched. A guidance that starts
in the middle of a run (a restart, first step k > 0) continues the paths revision above k + 1 -
above any revision published before, since a guidance replans at most once per step - so that
the hosts wait for its paths; it takes the flight plans from their latched topic and replans at
the first step it handles; the simulator gives it the active scheduled closures again.
"""

import collections
import dataclasses
import sys
import time

import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
import yaml

from uam_common import contract, validation
from uam_common.airspace import Airspace, AirspaceConfig
from uam_common.conversions import airspace_to_msg, paths_to_msg, time_msg
from uam_common.parameters import (
    airspace_config_from_parameters,
    airspace_specs,
    check_unknown_parameters,
    declare,
    on_change,
    specs_of,
)
from uam_common.participants import Announcer, ROLE_GUIDANCE
from uam_common.rejections import RejectionReporter
from uam_common.shutdown import report_if_stuck
from uam_guidance.manager import GuidanceManager, REPLAN_SCOPES
from uam_guidance.planner import make_planner, PLANNER_METHODS
from uam_interfaces.msg import GuidanceStatus


def _known_planner(method):
    return None if method in PLANNER_METHODS else (f'unknown planner {method!r}; known: '
                                                   f'{", ".join(PLANNER_METHODS)}')


def _planner_params(text):
    """The planner_params YAML as a mapping (ValueError naming what is wrong)."""
    try:
        value = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f'planner_params: not YAML ({exc})') from None
    if not isinstance(value, dict):
        raise ValueError(f'planner_params: expected a YAML mapping, got {text!r}')
    return value


def _yaml_mapping(text):
    try:
        _planner_params(text)
    except ValueError as exc:
        return str(exc).split(': ', 1)[1]
    return None


# name: (default, description, low, high, settable while running, check)
PARAMETERS = specs_of({
    'planner': ('fast', "planner method: 'fast' (the paper's Alg. 1-4), 'exhaustive' (exact, "
                        "small fleets), 'direct' (no guidance: direct routes); settable while "
                        'running (applies from the next replan, which it triggers)',
                None, None, True, _known_planner),
    'replan_period_s': (60.0, 'replan at least this often [s of simulation time]; settable '
                              'while running', 1e-3, None, True),
    'replan_on_new_flights': (True, 'replan when new flights become active; settable while '
                                    'running', None, None, True),
    'planner_params': ('{}', 'extra keyword arguments of the planner as a YAML mapping, e.g. '
                             "'{improvement_passes: 3, allow_closed_origin: true}'; settable "
                             'while running', None, None, True, _yaml_mapping),
    'replan_scope': ('all', "'all' (every active aircraft at every trigger, the paper's) or "
                            "'incremental' (new flights and touched aircraft only)", None, None,
                     False, lambda v: None if v in REPLAN_SCOPES else
                     f'expected one of {", ".join(REPLAN_SCOPES)}, got {v!r}'),
    'affected_by_new_flights': (False, "with 'incremental': also replan the aircraft sharing "
                                       "a cell with a new flight's path; settable while running",
                                None, None, True),
    'keep_tube_commitments': (True, "aircraft out of their destination's layer keep their "
                                    'paths at replans (tube decisions stick)'),
    'prefetch_lead_s': (10.0, 'compute the candidate paths of each periodic replan this long '
                              'before it, from guessed positions [s]; 0 = off', 0.0, 3600.0),
    'asynchronous_replans': (False, 'plan in a worker thread and publish when ready (real '
                                    'time); false plans within the traffic callback (lock-step)'),
    'aircraft_max_speed_mps': (-1.0, 'v_max of the aircraft, for the plausibility checks of the '
                                     'traffic [m/s]; -1 = airspace.max_speed_mps', -1.0, None),
})


class GuidanceNode(Node):
    """The guidance node (module docstring)."""

    def __init__(self, context=None, parameter_overrides=None):
        super().__init__('guidance', namespace='/uam', context=context,
                         parameter_overrides=parameter_overrides)
        self.specs = dict(PARAMETERS, **airspace_specs(AirspaceConfig(),
                                                       settable_capacity=True))
        values = declare(self, self.specs)
        check_unknown_parameters(self)
        config = airspace_config_from_parameters(values)
        self.airspace = Airspace(config)
        self.method = values['planner']
        planner_params = _planner_params(values['planner_params'])
        self.manager = GuidanceManager(
            self.airspace, make_planner(self.method, self.airspace, **planner_params),
            replan_period_s=float(values['replan_period_s']),
            replan_on_new_flights=bool(values['replan_on_new_flights']),
            replan_scope=str(values['replan_scope']),
            affected_by_new_flights=bool(values['affected_by_new_flights']),
            asynchronous=bool(values['asynchronous_replans']),
            keep_tube_commitments=bool(values['keep_tube_commitments']),
            prefetch_lead_s=float(values['prefetch_lead_s']))
        self.warm_up(self.method, config, planner_params)
        v_max = float(values['aircraft_max_speed_mps'])
        self.limits = validation.Limits.from_airspace(
            self.airspace, v_max if v_max > 0 else config.max_speed_mps)
        self.reporter = RejectionReporter(self)
        self.announcer = Announcer(self, ROLE_GUIDANCE)
        self.plans = {}            # id -> (origin, destination)
        self.arrived = set()       # ids the flight plans report arrived
        self.known = set()         # ids handed to the manager
        self.pending = collections.deque()
        self.sequence = validation.TrafficSequence()
        self.answered = None       # (step, GuidanceStatus) of the latest handled step
        self.blocked_logged = time.monotonic()
        self.handled = 0
        self.last_time_s = 0.0
        self.last_traffic = None   # the latest traffic step handled (a replan's positions)
        self.replanned_step = None  # the latest traffic step a replan was planned from
        self.published_revision = 0
        self.ready = False
        self.airspace_pub = contract.publisher(self, contract.AIRSPACE)
        self.paths_pub = contract.publisher(self, contract.PATHS)
        self.status_pub = contract.publisher(self, contract.GUIDANCE_STATUS)
        self.plans_sub = contract.subscription(self, contract.FLIGHT_PLANS, self.on_plans)
        self.traffic_sub = contract.subscription(self, contract.TRAFFIC, self.on_traffic)
        contract.service(self, contract.SET_REGION_CLOSED, self.on_closed)
        contract.service(self, contract.SET_REGION_CAPACITY, self.on_capacity)
        contract.service(self, contract.REPLAN, self.on_replan)
        self.publish_airspace()
        self.timer = self.create_timer(0.05, self.on_tick,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        on_change(self, self.specs, self.apply_parameters)
        self.get_logger().info(f'guidance: planner {self.method!r}, {self.airspace.n_regions} '
                               f'regions in {self.airspace.n_layers} layer(s)')

    def apply_parameters(self, changes):
        """Carry out a parameter change while running (ValueError: refused, nothing changed)."""
        planner = None
        if 'planner' in changes or 'planner_params' in changes:
            method = changes.get('planner', self.method)
            text = changes.get('planner_params', self.get_parameter('planner_params').value)
            if self.manager.busy():
                raise ValueError('a replan is running: change the planner once it is done')
            planner = make_planner(method, self.airspace, **_planner_params(text))
            if self.manager.replan_scope == 'incremental' and \
                    not getattr(planner, 'supports_background', False):
                raise ValueError(f"planner {method!r} cannot plan with replan_scope "
                                 "'incremental' (it needs 'fast')")
            self.warm_up(method, self.airspace.config, _planner_params(text))
        if planner is not None:
            self.manager.planner, self.method = planner, changes.get('planner', self.method)
            self.manager.request_replan()       # the new planner takes over at once
        for name in ('replan_period_s', 'replan_on_new_flights', 'affected_by_new_flights'):
            if name in changes:
                setattr(self.manager, name, type(getattr(self.manager, name))(changes[name]))
        if 'airspace.critical_accumulation' in changes:
            value = float(changes['airspace.critical_accumulation'])
            if value < 0:               # back to the values derived from the band heights
                derived = Airspace(dataclasses.replace(self.airspace.config,
                                                       critical_accumulation=None))
                for n_cr in np.unique(derived.critical_accumulation):
                    self.airspace.set_critical_accumulation(
                        np.flatnonzero(derived.critical_accumulation == n_cr), n_cr)
            else:
                self.airspace.set_critical_accumulation(np.arange(self.airspace.n_regions),
                                                        value)
            self.publish_airspace()
        self.get_logger().info(f'parameters changed: {changes}')

    @staticmethod
    def warm_up(method, config, planner_params):
        """Plan two aircraft once on a copy of the airspace, so a cold numba cache compiles
        before the run starts instead of making the first steps late.
        """
        airspace = Airspace(config)
        planner = make_planner(method, airspace, **planner_params)
        centres = airspace.centres
        far = int(np.argmax(np.linalg.norm(centres - centres[0], axis=1)))
        planner.plan(np.arange(2), centres[[0, far]], centres[[far, 0]], time_s=0.0)

    def publish_paths(self, result, traffic, valid_from_step=None):
        """Publish a replan's paths: the complete snapshot, with the manager's revision, valid
        from the step given (default: the step whose traffic it was planned from).
        """
        self.replanned_step = int(traffic.step)
        self.published_revision = int(self.manager.revision)
        paths = {i: (p.waypoints, p.region_ids) for i, p in result.paths.items()}
        self.paths_pub.publish(paths_to_msg(
            traffic.time_s, self.published_revision,
            traffic.step if valid_from_step is None else valid_from_step, self.method, paths,
            result.failures, result.plan_ms, result.cost_s, result.status_version))
        if result.failures:
            # One line per replan (the Paths message carries every reason): a boundary case
            # can fail for the same aircraft at every replan.
            reasons = [reason for _id, reason in sorted(result.failures.items())]
            self.get_logger().warning(
                f'revision {self.published_revision}: {len(reasons)} aircraft could not be '
                f'planned: ' + '; '.join(reasons[:3])
                + (f'; and {len(reasons) - 3} more' if len(reasons) > 3 else ''))

    def publish_airspace(self):
        self.airspace_pub.publish(airspace_to_msg(self.airspace, self.last_time_s))

    def on_tick(self):
        if not self.ready and self.plans_sub.get_publisher_count() >= 1 and \
                self.traffic_sub.get_publisher_count() >= 1:
            self.ready = True
            self.announcer.announce(ready=True, traffic_subscriptions=1)
        if self.pending:
            self.try_process()
        if self.pending and time.monotonic() - self.blocked_logged >= 5.0:
            self.blocked_logged = time.monotonic()
            traffic = self.pending[0]
            waiting = [int(i) for i in traffic.ids if int(i) not in self.known
                       and int(i) not in self.plans]
            self.get_logger().warning(
                f'step {traffic.step} waits ({len(self.pending)} pending): flight plans of '
                f'aircraft {waiting[:5]} ({len(waiting)}) not received')

    # -- inputs ------------------------------------------------------------------------------
    def on_plans(self, msg):
        try:
            plans = validation.check_flight_plans(msg, self.limits)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.FLIGHT_PLANS.name, rejection)
            return
        # Keep copies of the plans not yet handed to the manager, and only while the simulator
        # still lists them: a row view would keep the whole message's array alive.
        ids = plans.ids.tolist()
        for k, aircraft_id in enumerate(ids):
            if aircraft_id not in self.known and aircraft_id not in self.plans:
                self.plans[aircraft_id] = (plans.origins[k].copy(), plans.destinations[k].copy())
        listed = set(ids)
        for aircraft_id in [i for i in self.plans if i not in listed]:
            del self.plans[aircraft_id]
        if len(plans.arrived_ids) != len(self.arrived):      # cumulative: only when it grew
            self.arrived.update(plans.arrived_ids.tolist())
        self.try_process()

    def on_traffic(self, msg):
        try:
            traffic = validation.check_traffic(msg, self.limits)
            kind = self.sequence.admit(traffic, time.monotonic())
        except validation.Rejected as rejection:
            self.reporter.reject(contract.TRAFFIC.name, rejection)
            return
        if kind == validation.REPEAT:
            # The simulator sent the step again: an acknowledgement may have been lost.
            if self.answered is not None and self.answered[0] == traffic.step:
                self.status_pub.publish(self.answered[1])
            return
        self.pending.append(traffic)
        self.try_process()

    def try_process(self):
        while self.pending:
            if self.handled == 0:
                # Joining (or starting): no history to keep; only the newest step matters.
                while len(self.pending) > 1:
                    self.pending.popleft()
            traffic = self.pending[0]
            new = [i for i in traffic.ids.tolist() if i not in self.known]
            missing = [i for i in new if i not in self.plans]
            if missing and len(self.pending) > 1 and all(i in self.arrived for i in missing):
                self.pending.popleft()  # a step the run has left: its aircraft arrived since
                continue
            if missing:
                return          # a flight plan is still on its way
            self.pending.popleft()
            self.handle_step(traffic, new)

    def handle_step(self, traffic, new):
        if self.handled == 0 and traffic.step > 0:
            # Joining a run: every revision published before is at most step + 1.
            base = int(traffic.step) + 1
            self.get_logger().warning(f'joining at step {traffic.step}: continuing from paths '
                                      f'revision {base}')
            self.manager.revision = base
            self.published_revision = base
        self.handled += 1
        gone = sorted(self.known.difference(traffic.ids.tolist()))
        if gone:
            self.manager.remove_flights(np.array(gone, dtype=np.int64))
            self.known.difference_update(gone)
        if new:
            self.manager.add_flights(np.array(new, dtype=np.int64),
                                     np.array([self.plans[i][0] for i in new]),
                                     np.array([self.plans[i][1] for i in new]))
            self.known.update(new)
            for aircraft_id in new:
                del self.plans[aircraft_id]         # the manager has it now
        self.last_time_s = traffic.time_s
        version = self.airspace.status_version
        # As in the in-process runner: guidance is consulted only when aircraft are flying.
        result = (self.manager.update(traffic.time_s, traffic.ids, traffic.positions)
                  if len(traffic.ids) else None)
        if self.airspace.status_version != version:    # a scheduled closure started or ended
            self.publish_airspace()
        self.last_traffic = traffic
        if result is not None:
            self.publish_paths(result, traffic)
        status = GuidanceStatus(step=traffic.step, revision=self.published_revision,
                                status_version=int(self.airspace.status_version),
                                replanned=result is not None)
        status.header.stamp = time_msg(traffic.time_s)
        status.header.frame_id = contract.FRAME_ID
        self.answered = (traffic.step, status)
        self.status_pub.publish(status)

    # -- services ----------------------------------------------------------------------------
    def on_closed(self, request, response):
        try:
            regions, subcells = validation.check_set_region_closed(request,
                                                                   self.airspace.n_regions)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.SET_REGION_CLOSED.name, rejection)
            response.success, response.message = False, rejection.detail
            response.status_version = int(self.airspace.status_version)
            return response
        try:
            if subcells:
                for region in regions:
                    self.airspace.set_subcells_closed(region, subcells, bool(request.closed))
            else:
                self.airspace.set_region_closed(regions, bool(request.closed))
        except (ValueError, IndexError) as exc:
            response.success, response.message = False, str(exc)
            response.status_version = int(self.airspace.status_version)
            return response
        what = f'sub-cells {subcells} of ' if subcells else ''
        response.success = True
        response.message = (f'{"closed" if request.closed else "opened"} {what}regions '
                            f'{regions}; replanning at the next step')
        self.get_logger().info(response.message)
        self.publish_airspace()
        response.status_version = int(self.airspace.status_version)
        return response

    def on_capacity(self, request, response):
        try:
            regions, value = validation.check_set_region_capacity(request,
                                                                  self.airspace.n_regions)
        except validation.Rejected as rejection:
            self.reporter.reject(contract.SET_REGION_CAPACITY.name, rejection)
            response.success, response.message = False, rejection.detail
            response.status_version = int(self.airspace.status_version)
            return response
        self.airspace.set_critical_accumulation(regions, value)
        response.success = True
        response.message = (f'N_cr of regions {regions} set to {value}; replanning at the next '
                            'step')
        self.publish_airspace()
        response.status_version = int(self.airspace.status_version)
        return response

    def on_replan(self, request, response):
        """Replan every active aircraft now, from their positions in the latest traffic step
        handled, and publish the paths before answering: the answer carries the revision
        published and the planner's wall time. In lock-step the hosts take the new paths from
        the next step on (its acknowledgement names this revision). Refused, with the reason,
        when no aircraft flies, an asynchronous replan is running, or that step was replanned
        already (at most one replan per step).
        """
        response.revision = int(self.published_revision)
        response.plan_ms = 0.0
        traffic = self.last_traffic
        if traffic is None or not len(traffic.ids):
            response.success = False
            response.message = 'no aircraft in the air: nothing to replan'
            return response
        if self.manager.busy():
            response.success = False
            response.message = ('a replan is running: its paths are published with the next '
                                'step')
            return response
        if self.replanned_step == int(traffic.step):
            # At most one replan per traffic step: the hosts' plausibility check of the
            # acknowledged revisions and a restarted guidance's revisions rely on it.
            response.success = False
            response.message = (f'step {traffic.step} was replanned already (paths revision '
                                f'{self.published_revision}); ask again after the next step')
            return response
        self.manager.request_replan()
        result = self.manager.update(traffic.time_s, traffic.ids, traffic.positions)
        if result is None and self.manager.busy():      # asynchronous: wait for it here
            self.manager.wait()
            result = self.manager.update(traffic.time_s, traffic.ids, traffic.positions)
        if result is None:
            response.success = False
            response.message = 'no aircraft to replan'
            return response
        # The hosts may have answered this step already: the paths apply from the next one.
        self.publish_paths(result, traffic, valid_from_step=int(traffic.step) + 1)
        response.success = True
        response.revision = int(self.published_revision)
        response.plan_ms = float(result.plan_ms)
        response.message = (f'replanned {len(result.paths)} aircraft from step {traffic.step}: '
                            f'paths revision {response.revision}')
        self.get_logger().info(response.message)
        return response


def main(args=None):
    """Run guidance until SIGINT/SIGTERM (exit 0); 2 on bad parameters."""
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        node = GuidanceNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f'guidance_node: {exc}', file=sys.stderr)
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
