"""Checks of every message a node receives: the one place they live (nodes, recorder, tests).

Trust no message. Every subscription callback and service handler of the simulator, guidance
and the avoidance hosts runs the check of its message type here before it touches its state; a
message that fails is rejected whole, counted per topic and reason (``RejectionCounts``), logged
once per kind, and the node goes on. The recorder runs the same stateless checks to keep
malformed messages out of the bag.

API (pure: messages or arrays in, validated arrays out; no rclpy):

- ``Limits``: what is plausible in a run (airspace box with a margin, v_max with a tolerance,
  region count, time step). Build it with ``Limits.from_airspace(airspace, max_speed_mps)``.
- Stateless checks, one per message type; each returns the validated arrays (or nothing) and
  raises ``Rejected(reason, detail)`` on the first problem found:

  =====================================  ==================================================
  ``check_traffic(msg, limits)``         ``uam_interfaces/Traffic`` -> ``TrafficArrays``
  ``check_commands(msg, limits)``        ``VelocityCommands`` -> ``CommandArrays``
  ``check_flight_plans(msg, limits)``    ``FlightPlans`` -> ``FlightPlanArrays``
  ``check_paths(msg, limits)``           ``FlightPaths`` -> ``PathsArrays``
  ``check_guidance_status(msg)``         ``GuidanceStatus`` -> the message
  ``check_airspace(msg, airspace)``      ``Airspace`` (same geometry as ours) -> the message
  ``check_participant(msg)``             ``Participant`` -> the message
  ``check_set_region_closed(req, n)``    ``SetRegionClosed`` request -> (region ids, sub-cells)
  ``check_set_region_capacity(req, n)``  ``SetRegionCapacity`` request -> (region ids, N_cr)
  ``check_submit_flight(req, limits)``   ``SubmitFlight`` request -> (origin, destination, t)
  =====================================  ==================================================

  ``check_message(topic, msg, limits)`` dispatches on a contract topic name and returns None or
  the ``Rejected`` (the form the recorder wants).
- Stateful checks, for a receiver that follows a stream: ``TrafficSequence.admit`` (stale,
  repeated and implausibly far future steps; aircraft left out of consecutive traffic without
  arriving), ``check_status_step`` (guidance acknowledgements), ``CommandOwners.check`` (commands
  only from the host that owns the aircraft, from a sender the ROS graph shows publishing).
- ``RejectionCounts``: counts per (topic, reason); ``add`` says whether a kind is new (log it).

Reasons are short stable codes (``REASONS``), the same in logs, /diagnostics, /uam/metrics and
summary.json.
"""

import dataclasses
import math
import re
from typing import Any, TYPE_CHECKING

import numpy as np

from uam_common.conversions import (
    commands_from_msg,
    flight_plans_from_msg,
    FlightPlanArrays,
    path_arrays_of_msg,
    paths_from_list,
    split_paths,
    traffic_from_msg,
    TrafficArrays,
)

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    from collections.abc import Callable, Collection, Iterable, Sequence, Sized

    import numpy.typing as npt

    from uam_common.airspace import Airspace

# -- reasons -----------------------------------------------------------------------------------

LENGTH_MISMATCH = 'length_mismatch'      # array lengths that do not fit together
NON_FINITE = 'non_finite'                # NaN or inf
DUPLICATE_ID = 'duplicate_id'            # an id twice, or ids out of their required order
UNKNOWN_ID = 'unknown_id'                # an aircraft or region id the receiver cannot know
MISSING_IDS = 'missing_ids'              # aircraft left out of the traffic without arriving
STALE_STEP = 'stale_step'                # a step number older than the receiver's
FUTURE_STEP = 'future_step'              # a step number implausibly far ahead
SPEED_ABOVE_MAX = 'speed_above_max'      # faster than v_max by more than the tolerance
OUTSIDE_AIRSPACE = 'outside_airspace'    # a position far outside the airspace
TOO_FEW_WAYPOINTS = 'too_few_waypoints'  # a path with fewer than 2 waypoints
NOT_OWNER = 'not_owner'                  # commands for aircraft the sender does not host
UNKNOWN_SENDER = 'unknown_sender'        # a sender that is no announced, publishing host
SENDER_MISMATCH = 'sender_mismatch'      # the sender field names another node than the publisher
CONFLICT = 'conflicting_duplicate'       # the same step or id again with other values
BAD_VALUE = 'bad_value'                  # any other value outside its documented range
GEOMETRY_MISMATCH = 'geometry_mismatch'  # an airspace that is not the receiver's

REASONS = (LENGTH_MISMATCH, NON_FINITE, DUPLICATE_ID, UNKNOWN_ID, MISSING_IDS, STALE_STEP,
           FUTURE_STEP, SPEED_ABOVE_MAX, OUTSIDE_AIRSPACE, TOO_FEW_WAYPOINTS, NOT_OWNER,
           UNKNOWN_SENDER, SENDER_MISMATCH, CONFLICT, BAD_VALUE, GEOMETRY_MISMATCH)

# -- plausibility defaults ------------------------------------------------------------------------

SPEED_TOLERANCE = 0.01          # relative: speeds up to v_max (1 + this) are plausible
OUTSIDE_MARGIN_M = 1000.0       # positions up to this far outside the airspace box are plausible
MAX_STEP_GAP = 100              # a stream may skip this many steps (lost messages) ...
MAX_STEPS_PER_WALL_S = 1000.0   # ... plus this many per wall second since its last message
MAX_REVISION_GAP = 10           # an ack's revision may exceed its bounds by at most this
MAX_CRITICAL_ACCUMULATION = 1e6  # N_cr above this [aircraft] is not a capacity but an error
ROLES = (0, 1, 2, 3)            # Participant.ROLE_*
ROLE_AVOIDANCE = 2
_NODE_NAME = re.compile(r'^(/[A-Za-z_][A-Za-z0-9_]*)+$')
_AGENT_NAME = re.compile(r'^/uam/aircraft/a(\d+)(/[A-Za-z_][A-Za-z0-9_]*)?$')


class Rejected(ValueError):  # noqa: N818 (a verdict, not an error of the caller)
    """A message failed a check.

    Attributes:
        reason: one of ``REASONS`` (stable, for counting).
        detail: what was wrong, for the log line.
    """

    def __init__(self, reason: str, detail: str):
        super().__init__(f'{reason}: {detail}')
        self.reason = reason
        self.detail = detail


@dataclasses.dataclass(frozen=True)
class Limits:
    """What is plausible in one run.

    Attributes:
        box_min_m, box_max_m: (3,) corners of the airspace's bounding box [m].
        margin_m: positions up to this far outside the box are plausible [m].
        max_speed_mps: v_max [m/s].
        speed_tolerance: relative tolerance on v_max [-].
        n_regions: number of regions (valid region ids 0..n-1, and -1 outside).
        dt_s: the run's time step [s], or None when the receiver does not know it.
    """

    box_min_m: np.ndarray
    box_max_m: np.ndarray
    max_speed_mps: float
    n_regions: int
    margin_m: float = OUTSIDE_MARGIN_M
    speed_tolerance: float = SPEED_TOLERANCE
    dt_s: float | None = None

    @staticmethod
    def from_airspace(airspace: 'Airspace', max_speed_mps: float, dt_s: float | None = None,
                      margin_m: float = OUTSIDE_MARGIN_M,
                      speed_tolerance: float = SPEED_TOLERANCE) -> 'Limits':
        """Limits of a run in ``airspace`` (a ``uam_common.airspace.Airspace``).

        Args:
            airspace: the run's airspace (its hexagons and layer bands give the box).
            max_speed_mps: v_max of the aircraft [m/s].
            dt_s: the time step [s], if the receiver knows it.
            margin_m: plausibility margin around the box [m].
            speed_tolerance: relative tolerance on v_max.
        """
        centres = np.asarray(airspace.centres, dtype=float)
        radius = float(airspace.region_radius_m)
        low = np.array([centres[:, 0].min() - radius, centres[:, 1].min() - radius,
                        float(np.min(airspace.layer_z_min_m))])
        high = np.array([centres[:, 0].max() + radius, centres[:, 1].max() + radius,
                         float(np.max(airspace.layer_z_max_m))])
        return Limits(box_min_m=low, box_max_m=high, max_speed_mps=float(max_speed_mps),
                      n_regions=int(airspace.n_regions), margin_m=float(margin_m),
                      speed_tolerance=float(speed_tolerance), dt_s=dt_s)

    @property
    def speed_limit_mps(self) -> float:
        """The highest plausible speed [m/s]."""
        return self.max_speed_mps * (1.0 + self.speed_tolerance)

    def check_positions(self, positions: np.ndarray, what: str) -> None:
        """Raise Rejected unless every (N, 3) row is finite and near the airspace [m]."""
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        if not np.isfinite(positions).all():
            row = int(np.flatnonzero(~np.isfinite(positions).all(axis=1))[0])
            raise Rejected(NON_FINITE, f'{what}[{row}] = {positions[row].tolist()}')
        outside = ((positions < self.box_min_m - self.margin_m)
                   | (positions > self.box_max_m + self.margin_m)).any(axis=1)
        if outside.any():
            row = int(np.flatnonzero(outside)[0])
            raise Rejected(OUTSIDE_AIRSPACE, f'{what}[{row}] = {positions[row].tolist()} m is '
                                             f'more than {self.margin_m:g} m outside the '
                                             'airspace')

    def check_speeds(self, velocities: np.ndarray, what: str) -> None:
        """Raise Rejected unless every (N, 3) row is finite and at most the speed limit [m/s]."""
        velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
        if not np.isfinite(velocities).all():
            row = int(np.flatnonzero(~np.isfinite(velocities).all(axis=1))[0])
            raise Rejected(NON_FINITE, f'{what}[{row}] = {velocities[row].tolist()}')
        speed = np.sqrt(np.einsum('ij,ij->i', velocities, velocities))
        fast = speed > self.speed_limit_mps
        if fast.any():
            row = int(np.flatnonzero(fast)[0])
            raise Rejected(SPEED_ABOVE_MAX, f'{what}[{row}]: {speed[row]:.6g} m/s above v_max '
                                            f'{self.max_speed_mps:g} m/s')


def _length(name: str, values: 'Sized', expected: int) -> None:
    if len(values) != expected:
        raise Rejected(LENGTH_MISMATCH, f'{name} has {len(values)} values, expected {expected}')


def _unique(ids: np.ndarray, what: str, ascending: bool = False) -> None:
    if ascending:
        if len(ids) > 1 and not (np.diff(ids) > 0).all():
            raise Rejected(DUPLICATE_ID, f'{what} not strictly ascending')
    elif len(np.unique(ids)) != len(ids):
        raise Rejected(DUPLICATE_ID, f'{what} holds an id twice')


def _finite_time(stamp: Any, what: str) -> float:
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if not 0 <= nanosec < 1_000_000_000:
        raise Rejected(BAD_VALUE, f'{what}.nanosec = {nanosec} outside [0, 1e9)')
    return sec + nanosec * 1e-9


# -- stateless checks per message type ------------------------------------------------------------

def check_traffic(msg: Any, limits: Limits) -> TrafficArrays:
    """Check a Traffic message (contract: ids ascending, 3 values per aircraft, SI, ENU).

    Checks: array lengths, finite positions and velocities near the airspace, speeds up to
    v_max, ids strictly ascending, region ids in range, arrived aircraft not also active, dt_s
    (positive, and equal to the run's when ``limits.dt_s`` is known), stamp = step dt.

    Returns:
        The traffic as arrays (``conversions.TrafficArrays``).
    """
    n = len(msg.aircraft_ids)
    _length('positions', msg.positions, 3 * n)
    _length('velocities', msg.velocities, 3 * n)
    _length('region_ids', msg.region_ids, n)
    _length('arrived_positions', msg.arrived_positions, 3 * len(msg.arrived_ids))
    dt_s = float(msg.dt_s)
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise Rejected(NON_FINITE if not math.isfinite(dt_s) else BAD_VALUE,
                       f'dt_s = {dt_s!r}, expected a time step > 0 [s]')
    if limits.dt_s is not None and abs(dt_s - limits.dt_s) > 1e-9 * limits.dt_s:
        raise Rejected(BAD_VALUE, f'dt_s = {dt_s!r}, the run steps {limits.dt_s!r} s')
    time_s = _finite_time(msg.header.stamp, 'header.stamp')
    if abs(time_s - int(msg.step) * dt_s) > 1e-6 * max(1.0, time_s):
        raise Rejected(BAD_VALUE, f'stamp {time_s!r} s is not step {int(msg.step)} x dt '
                                  f'{dt_s!r} s')
    traffic = traffic_from_msg(msg)
    _unique(traffic.ids, 'aircraft_ids', ascending=True)
    limits.check_positions(traffic.positions, 'positions')
    limits.check_speeds(traffic.velocities, 'velocities')
    regions = traffic.regions
    if len(regions) and ((regions < -1) | (regions >= limits.n_regions)).any():
        bad = int(regions[(regions < -1) | (regions >= limits.n_regions)][0])
        raise Rejected(UNKNOWN_ID, f'region id {bad} outside -1..{limits.n_regions - 1}')
    arrived = traffic.arrived_ids if traffic.arrived_ids is not None else np.zeros(0, np.int64)
    _unique(arrived, 'arrived_ids')
    if len(arrived) and len(traffic.ids):
        # ids are ascending: membership by binary search (cheap for 1000s of aircraft)
        slot = np.minimum(np.searchsorted(traffic.ids, arrived), len(traffic.ids) - 1)
        both = arrived[traffic.ids[slot] == arrived]
        if len(both):
            raise Rejected(CONFLICT, f'aircraft {both[:5].tolist()} both active and arrived')
    if traffic.arrived_positions is not None:
        limits.check_positions(traffic.arrived_positions, 'arrived_positions')
    return traffic


@dataclasses.dataclass(frozen=True)
class CommandArrays:
    """A validated VelocityCommands message.

    Attributes:
        step: the traffic step the commands answer.
        sender: the node name the message gives.
        ids: (M,) int64 aircraft ids.
        velocities: (M, 3) commanded velocities [m/s].
        excluded: (K,) int64 ids the sender could not command (a subset of ids).
    """

    step: int
    sender: str
    ids: np.ndarray
    velocities: np.ndarray
    excluded: np.ndarray


def check_commands(msg: Any, limits: Limits) -> CommandArrays:
    """Check a VelocityCommands message: lengths, finite speeds up to v_max, unique ids,
    excluded ids among the commanded ones, a sender name.
    """
    n = len(msg.aircraft_ids)
    _length('velocities', msg.velocities, 3 * n)
    if not _NODE_NAME.match(str(msg.sender)):
        raise Rejected(UNKNOWN_SENDER, f'sender {str(msg.sender)[:80]!r} is not a node name')
    _time = _finite_time(msg.header.stamp, 'header.stamp')
    step, ids, velocities, excluded = commands_from_msg(msg)
    _unique(ids, 'aircraft_ids')
    limits.check_speeds(velocities, 'velocities')
    _unique(excluded, 'excluded_ids')
    stray = np.setdiff1d(excluded, ids)
    if len(stray):
        raise Rejected(UNKNOWN_ID, f'excluded ids {stray[:5].tolist()} have no command row')
    return CommandArrays(step=step, sender=str(msg.sender), ids=ids, velocities=velocities,
                         excluded=excluded)


def check_flight_plans(msg: Any, limits: Limits) -> FlightPlanArrays:
    """Check FlightPlans: unique ids, finite origins and destinations near the airspace and
    apart, departure times >= 0, no id both planned and arrived.
    """
    n = len(msg.aircraft_ids)
    _length('origins', msg.origins, 3 * n)
    _length('destinations', msg.destinations, 3 * n)
    _length('departure_times_s', msg.departure_times_s, n)
    _finite_time(msg.header.stamp, 'header.stamp')
    plans = flight_plans_from_msg(msg)
    _unique(plans.ids, 'aircraft_ids')
    limits.check_positions(plans.origins, 'origins')
    limits.check_positions(plans.destinations, 'destinations')
    if not np.isfinite(plans.departure_s).all():
        raise Rejected(NON_FINITE, 'departure_times_s holds NaN or inf')
    if (plans.departure_s < 0).any():
        raise Rejected(BAD_VALUE, 'a departure time before 0 s')
    _unique(plans.arrived_ids, 'arrived_ids')
    both = np.intersect1d(plans.arrived_ids, plans.ids)
    if len(both):
        raise Rejected(CONFLICT, f'aircraft {both[:5].tolist()} both planned and arrived')
    return plans


@dataclasses.dataclass(frozen=True)
class PathsArrays:
    """A validated FlightPaths snapshot.

    Attributes:
        revision: guidance's revision of the snapshot.
        valid_from_step: first traffic step the paths apply to.
        paths: {aircraft id: (waypoints (m >= 2, 3) [m], region ids (m - 2,))}.
    """

    revision: int
    valid_from_step: int
    paths: dict


def check_paths(msg: Any, limits: Limits) -> PathsArrays:
    """Check FlightPaths: one waypoint count per aircraft id, each >= 2, 3 values per waypoint
    and one region id (or -1) per intermediate waypoint in all; finite waypoints near the
    airspace; unique aircraft ids; one reason per failed id. A snapshot with any bad path is
    rejected whole (its sender is broken).
    """
    _finite_time(msg.header.stamp, 'header.stamp')
    _length('failure_reasons', msg.failure_reasons, len(msg.failed_ids))
    _length('waypoint_counts', msg.waypoint_counts, len(msg.aircraft_ids))
    counts = np.frombuffer(msg.waypoint_counts, dtype=np.uint32).astype(np.int64)
    short = np.flatnonzero(counts < 2)
    if short.size:
        raise Rejected(TOO_FEW_WAYPOINTS, f'path of aircraft {msg.aircraft_ids[short[0]]}: '
                                          f'{counts[short[0]]} waypoint(s), at least 2 needed')
    # The flat arrays' lengths hold before anything is split along the counts.
    _length('waypoints', msg.waypoints, 3 * int(counts.sum()))
    _length('region_ids', msg.region_ids, int((counts - 2).sum()))
    ids, counts, waypoints, regions = path_arrays_of_msg(msg)
    _unique(ids, 'aircraft_ids')
    paths = _checked_path_values(ids, counts, waypoints, regions, limits)
    for name in ('plan_ms', 'cost_s'):
        if not math.isfinite(float(getattr(msg, name))):
            raise Rejected(NON_FINITE, f'{name} = {getattr(msg, name)!r}')
    return PathsArrays(revision=int(msg.revision), valid_from_step=int(msg.valid_from_step),
                       paths=paths)


def _checked_path_values(ids: np.ndarray, counts: np.ndarray, waypoints: np.ndarray,
                         regions: np.ndarray, limits: Limits
                         ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """{aircraft_id: (waypoints (m, 3), region_ids)} of paths whose lengths are consistent,
    once every waypoint is plausible and every region id known (all at once; the path at fault
    is looked for only when the whole is).
    """
    paths = split_paths(ids, counts, waypoints, regions)
    if not paths:
        return paths
    try:
        limits.check_positions(waypoints, 'waypoints')
    except Rejected:
        for aircraft_id, (rows, _regions) in paths.items():
            limits.check_positions(rows, f'waypoints of aircraft {aircraft_id}')
        raise
    if ((regions < -1) | (regions >= limits.n_regions)).any():
        for aircraft_id, (_rows, known) in paths.items():
            if ((known < -1) | (known >= limits.n_regions)).any():
                raise Rejected(UNKNOWN_ID, f'path of aircraft {aircraft_id}: region ids '
                                           f'{known.tolist()[:8]} outside '
                                           f'-1..{limits.n_regions - 1}')
    return paths


def _checked_path_list(path_msgs: 'Sequence[Any]', limits: Limits
                       ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """``_checked_path_values`` of FlightPath messages (a Handover's agents), each first checked
    for 3 values per waypoint, >= 2 waypoints and one region id per intermediate one.
    """
    ids = np.fromiter((p.aircraft_id for p in path_msgs), dtype=np.int64, count=len(path_msgs))
    _unique(ids, 'agents[].aircraft_id')
    for aircraft_id, path in zip(ids.tolist(), path_msgs):
        what = f'path of aircraft {aircraft_id}'
        if len(path.waypoints) % 3:
            raise Rejected(LENGTH_MISMATCH, f'{what}: {len(path.waypoints)} waypoint values, '
                                            'not 3 per waypoint')
        count = len(path.waypoints) // 3
        if count < 2:
            raise Rejected(TOO_FEW_WAYPOINTS, f'{what}: {count} waypoint(s), at least 2 needed')
        _length(f'{what}: region_ids', path.region_ids, count - 2)
    paths = paths_from_list(path_msgs)
    if not paths:
        return paths
    rows = [w for w, _r in paths.values()]
    return _checked_path_values(
        ids, np.fromiter((len(w) for w in rows), dtype=np.int64, count=len(rows)),
        np.concatenate(rows), np.concatenate([r for _w, r in paths.values()]), limits)


@dataclasses.dataclass(frozen=True)
class HandoverArrays:
    """A validated Handover message: ``agents`` is {aircraft_id: (waypoints (m, 3) [m],
    revision)}.
    """

    step: int
    host_index: int
    agents: dict


def check_handover(msg: Any, limits: Limits, host_count: int) -> HandoverArrays:
    """Check a Handover: the sender is one of the run's ``host_count`` hosts, the run's host
    count, a finite stamp, and every path as ``check_paths`` checks them.
    """
    _finite_time(msg.header.stamp, 'header.stamp')
    if int(msg.host_count) != int(host_count) or not 0 <= int(msg.host_index) < host_count:
        raise Rejected(BAD_VALUE, f'host {msg.host_index} of {msg.host_count}; this run has '
                                  f'{host_count} hosts')
    paths = _checked_path_list(msg.agents, limits)
    revisions = {int(p.aircraft_id): int(p.revision) for p in msg.agents}
    return HandoverArrays(step=int(msg.step), host_index=int(msg.host_index),
                          agents={a: (w, revisions[a]) for a, (w, _r) in paths.items()})


def check_guidance_status(msg: Any) -> Any:
    """Check a GuidanceStatus on its own (its step is checked against the stream by
    ``check_status_step``).
    """
    _finite_time(msg.header.stamp, 'header.stamp')
    return msg


def check_airspace(msg: Any, airspace: 'Airspace') -> Any:
    """Check an Airspace message against the receiver's own ``Airspace``: same geometry
    (rings, radius, layers, region ids 0..R-1 in order, centres), finite capacities >= 0, speeds
    > 0, six sub-cell flags per region, tubes between existing regions.
    """
    _finite_time(msg.header.stamp, 'header.stamp')
    config = airspace.config
    if int(msg.rings) != int(config.rings) or not math.isclose(
            float(msg.region_radius_m), float(config.region_radius_m), rel_tol=1e-9):
        raise Rejected(GEOMETRY_MISMATCH, f'rings {msg.rings}, radius {msg.region_radius_m!r} m; '
                                          f'ours {config.rings}, {config.region_radius_m} m')
    if len(msg.layers) != airspace.n_layers:
        raise Rejected(GEOMETRY_MISMATCH, f'{len(msg.layers)} layers, ours {airspace.n_layers}')
    _length('regions', msg.regions, airspace.n_regions)
    for r, region in enumerate(msg.regions):
        if int(region.id) != r:
            raise Rejected(UNKNOWN_ID, f'regions[{r}].id = {region.id}, expected {r}')
        centre = np.array([region.centre.x, region.centre.y, region.centre.z], dtype=float)
        if not np.isfinite(centre).all() or np.abs(centre - airspace.centres[r]).max() > 1e-3:
            raise Rejected(GEOMETRY_MISMATCH, f'region {r} centre {centre.tolist()} m is not ours')
        n_cr = float(region.critical_accumulation)
        if not math.isfinite(n_cr):
            raise Rejected(NON_FINITE, f'region {r} critical_accumulation = {n_cr!r}')
        if not 0 <= n_cr <= MAX_CRITICAL_ACCUMULATION:
            raise Rejected(BAD_VALUE, f'region {r} critical_accumulation = {n_cr!r}')
        speed = float(region.max_speed_mps)
        if not (math.isfinite(speed) and speed > 0):
            raise Rejected(BAD_VALUE, f'region {r} max_speed_mps = {speed!r}')
        _length(f'regions[{r}].closed_subcells', region.closed_subcells, 6)
    for t, tube in enumerate(msg.tubes):
        for rid in (int(tube.region_a), int(tube.region_b)):
            if not 0 <= rid < airspace.n_regions:
                raise Rejected(UNKNOWN_ID, f'tubes[{t}] region {rid} does not exist')
    return msg


def check_participant(msg: Any) -> Any:
    """Check a Participant announcement: a node name, a known role, an avoidance host's index
    below its count, node names as command senders.
    """
    if not _NODE_NAME.match(str(msg.node)):
        raise Rejected(BAD_VALUE, f'node {str(msg.node)[:80]!r} is not a node name')
    if int(msg.role) not in ROLES:
        raise Rejected(BAD_VALUE, f'role {msg.role} unknown')
    if int(msg.role) == ROLE_AVOIDANCE:
        if not 0 <= int(msg.host_index) < int(msg.host_count):
            raise Rejected(BAD_VALUE, f'host_index {msg.host_index} not in [0, host_count '
                                      f'{msg.host_count})')
        for name in msg.command_senders:
            if not _NODE_NAME.match(str(name)):
                raise Rejected(BAD_VALUE, f'command sender {str(name)[:80]!r} is not a node name')
    return msg


def _region_ids(values: 'Iterable[int]', n_regions: int) -> list[int]:
    ids = [int(r) for r in values]
    if not ids:
        raise Rejected(BAD_VALUE, 'no region_ids given')
    bad = [r for r in ids if not 0 <= r < n_regions]
    if bad:
        raise Rejected(UNKNOWN_ID, f'region ids {bad[:5]} outside 0..{n_regions - 1}')
    if len(set(ids)) != len(ids):
        raise Rejected(DUPLICATE_ID, 'a region id twice')
    return ids


def check_set_region_closed(request: Any, n_regions: int) -> tuple[list[int], list[int]]:
    """Check a SetRegionClosed request: existing, distinct regions; sub-cells 0..5.

    Returns:
        (region ids, sub-cells; empty = whole regions).
    """
    regions = _region_ids(request.region_ids, n_regions)
    subcells = [int(s) for s in request.subcells]
    if any(not 0 <= s <= 5 for s in subcells) or len(set(subcells)) != len(subcells):
        raise Rejected(BAD_VALUE, f'subcells {subcells[:8]}: expected distinct values in 0..5')
    return regions, subcells


def check_set_region_capacity(request: Any, n_regions: int) -> tuple[list[int], float]:
    """Check a SetRegionCapacity request: existing, distinct regions; 0 <= N_cr <= 1e6, finite.

    Returns:
        (region ids, N_cr [aircraft]).
    """
    regions = _region_ids(request.region_ids, n_regions)
    value = float(request.critical_accumulation)
    if not math.isfinite(value):
        raise Rejected(NON_FINITE, f'critical_accumulation = {value!r}')
    if not 0 <= value <= MAX_CRITICAL_ACCUMULATION:
        raise Rejected(BAD_VALUE, f'critical_accumulation = {value!r}, expected 0..'
                                  f'{MAX_CRITICAL_ACCUMULATION:g} aircraft')
    return regions, value


def check_submit_flight(request: Any, limits: Limits) -> tuple[np.ndarray, np.ndarray, float]:
    """Check a SubmitFlight request: aircraft_id 0 (the simulator assigns ids), finite origin
    and destination near the airspace and at least 1 m apart, departure time >= 0.

    Returns:
        (origin (3,), destination (3,) [m], departure time [s]; 0 = at the next step).
    """
    plan = request.plan
    if int(plan.aircraft_id) != 0:
        raise Rejected(BAD_VALUE, f'aircraft_id {plan.aircraft_id}: ids are assigned by the '
                                  'simulator; submit with aircraft_id 0')
    origin = np.array([plan.origin.x, plan.origin.y, plan.origin.z], dtype=float)
    destination = np.array([plan.destination.x, plan.destination.y, plan.destination.z],
                           dtype=float)
    limits.check_positions(origin, 'origin')
    limits.check_positions(destination, 'destination')
    if np.linalg.norm(destination - origin) < 1.0:
        raise Rejected(BAD_VALUE, 'origin and destination are the same point')
    return origin, destination, _finite_time(plan.departure_time, 'departure_time')


# -- stateful checks ------------------------------------------------------------------------------

NEW, REPEAT = 'new', 'repeat'


class TrafficSequence:
    """The traffic stream as one receiver sees it: which step is new, repeated or implausible.

    The simulator publishes steps in order and sends a step again when its commands are late
    (lock-step); a receiver answers a repeat from what it computed before. ``admit`` classifies
    a checked traffic message and, for a new step, takes it as the receiver's latest.

    Args:
        max_step_gap: steps a receiver may have missed (lost messages) without suspicion.
        max_steps_per_wall_s: further steps allowed per wall second since the latest message
            (a receiver that was stopped sees a large jump).
        partial: the stream is one sector's part of the traffic (``uam_common.sectors``):
            aircraft come and go across its borders, so the next step is not checked for
            aircraft left out or arrivals of aircraft it did not hold.
    """

    def __init__(self, max_step_gap: int = MAX_STEP_GAP,
                 max_steps_per_wall_s: float = MAX_STEPS_PER_WALL_S, partial: bool = False):
        self.partial = bool(partial)
        self.max_step_gap = int(max_step_gap)
        self.max_steps_per_wall_s = float(max_steps_per_wall_s)
        self.step: int | None = None
        self.ids = np.zeros(0, dtype=np.int64)
        self.positions = np.zeros((0, 3))
        self.wall_s = 0.0

    def admit(self, traffic: TrafficArrays, wall_s: float) -> str:
        """Classify ``traffic`` (already through ``check_traffic``).

        Args:
            traffic: the message's arrays.
            wall_s: receive time, monotonic wall clock [s].

        Returns:
            NEW (taken as the latest step) or REPEAT (the latest step again, same content).

        Raises:
            Rejected: CONFLICT (the latest step again with other aircraft or positions),
                STALE_STEP (older than the latest), FUTURE_STEP (implausibly far
                ahead), MISSING_IDS (the next step leaves out aircraft that neither arrived nor
                stayed), UNKNOWN_ID (the next step reports arrivals of aircraft that were not
                active).
        """
        step = int(traffic.step)
        if self.step is not None:
            if step == self.step:
                if not (np.array_equal(traffic.ids, self.ids)
                        and np.array_equal(traffic.positions, self.positions)):
                    raise Rejected(CONFLICT, f'step {step} again with other aircraft or '
                                             'positions')
                return REPEAT
            if step < self.step:
                raise Rejected(STALE_STEP, f'step {step} after step {self.step}')
            allowed = self.max_step_gap + self.max_steps_per_wall_s * max(
                0.0, wall_s - self.wall_s)
            if step - self.step > allowed:
                raise Rejected(FUTURE_STEP, f'step {step} after step {self.step}: more than '
                                            f'{allowed:.0f} steps ahead')
            if step == self.step + 1 and not self.partial:
                arrived = (traffic.arrived_ids if traffic.arrived_ids is not None
                           else np.zeros(0, dtype=np.int64))
                # Every id list here is unique (check_traffic): no sorting to find it out.
                missing = np.setdiff1d(np.setdiff1d(self.ids, traffic.ids, assume_unique=True),
                                       arrived, assume_unique=True)
                if len(missing):
                    raise Rejected(MISSING_IDS, f'step {step} leaves out aircraft '
                                                f'{missing[:5].tolist()} that did not arrive')
                phantom = np.setdiff1d(arrived, self.ids, assume_unique=True)
                if len(phantom):
                    raise Rejected(UNKNOWN_ID, f'step {step} reports arrivals of aircraft '
                                               f'{phantom[:5].tolist()} that were not active')
        self.step = step
        self.ids = np.asarray(traffic.ids, dtype=np.int64).copy()
        self.positions = np.asarray(traffic.positions, dtype=float).copy()
        self.wall_s = float(wall_s)
        return NEW


def check_status_step(step: int, revision: int, latest_traffic_step: int | None,
                      latest_revision: int, wall_gap_s: float = 0.0) -> bool:
    """Check a guidance acknowledgement against the receiver's traffic and paths.

    Args:
        step: the acknowledged step.
        revision: the paths revision it names.
        latest_traffic_step: the receiver's latest traffic step (None before the first).
        latest_revision: the highest revision the receiver holds or was told of.
        wall_gap_s: wall seconds since the receiver's latest traffic.

    Returns:
        True if the acknowledgement may still be needed; False for one of a step the receiver
        has passed already (a host without own aircraft in a step moves on without it: such an
        acknowledgement is part of the protocol and is dropped without counting).

    Raises:
        Rejected: STALE_STEP (more than MAX_STEP_GAP steps old), FUTURE_STEP (implausibly
            far ahead), BAD_VALUE (a revision above both the highest known and step + 2, by
            more than MAX_REVISION_GAP).
    """
    # Guidance replans at most once per step, and one joining a run continues above step + 1:
    # a revision beyond both bounds is no revision guidance can have made.
    if revision > max(latest_revision, step + 2) + MAX_REVISION_GAP:
        raise Rejected(BAD_VALUE, f'revision {revision} at step {step}, the latest known is '
                                  f'{latest_revision}')
    if latest_traffic_step is None:
        return True
    if step < latest_traffic_step - MAX_STEP_GAP:
        raise Rejected(STALE_STEP, f'acknowledgement of step {step} after traffic step '
                                   f'{latest_traffic_step}')
    allowed = MAX_STEP_GAP + MAX_STEPS_PER_WALL_S * max(0.0, wall_gap_s)
    if step - latest_traffic_step > allowed:
        raise Rejected(FUTURE_STEP, f'acknowledgement of step {step}, traffic is at step '
                                    f'{latest_traffic_step}')
    return step >= latest_traffic_step


@dataclasses.dataclass(frozen=True)
class Owner:
    """An avoidance host's ownership: aircraft with id % host_count == host_index.

    Attributes:
        node: the host's announcing node.
        host_index, host_count: the ownership rule.
        incarnation: the announcing process's random id (a restart announces a new one).
    """

    node: str
    host_index: int
    host_count: int
    incarnation: int


class CommandOwners:
    """Which sender may command which aircraft, from the hosts' announcements.

    A host announces (``Participant``) its index, the host count and the node names it sends
    commands from; a sender named ``/uam/aircraft/a<i>`` (one Node per aircraft) may command
    aircraft i only. ``check`` also asks the caller for the ROS graph's view: the sender (or a
    trusted relay) must be a node currently publishing on the commands topic; where the
    middleware names the publishing node of a message (the publisher GID of newer rclpy), that
    node must be the sender or a trusted relay.

    Args:
        relays: fully qualified names of nodes trusted to forward other nodes' commands.
    """

    def __init__(self, relays: 'Iterable[str]' = ()) -> None:
        self.relays = frozenset(str(r) for r in relays)
        self.by_sender: dict[str, Owner] = {}
        self.by_index: dict[int, Owner] = {}

    def announce(self, msg: Any) -> bool:
        """Take a (checked) Participant announcement; returns True if it changed the table."""
        if int(msg.role) != ROLE_AVOIDANCE:
            return False
        owner = Owner(str(msg.node), int(msg.host_index), int(msg.host_count),
                      int(msg.incarnation))
        senders = {str(s) for s in msg.command_senders}
        previous = self.by_index.get(owner.host_index)
        changed = previous != owner or {s for s, o in self.by_sender.items()
                                        if o == owner} != senders
        if previous is not None and previous != owner:     # a restarted host replaces it
            for sender in [s for s, o in self.by_sender.items() if o == previous]:
                del self.by_sender[sender]
        for sender in [s for s, o in self.by_sender.items() if o == owner and s not in senders]:
            del self.by_sender[sender]
        for sender in senders:
            self.by_sender[sender] = owner
        self.by_index[owner.host_index] = owner
        return changed

    def check(self, sender: str, ids: np.ndarray, publishing_nodes: 'Collection[str]',
              publisher_node: str | None = None,
              host_of: 'Callable[[np.ndarray], npt.ArrayLike] | None' = None) -> Owner:
        """Raise Rejected unless ``sender`` may command every aircraft of ``ids``.

        Args:
            sender: the message's sender field.
            ids: (M,) aircraft ids it commands.
            publishing_nodes: fully qualified names of the nodes the ROS graph shows publishing
                on the commands topic.
            publisher_node: the node that published this very message, when the middleware
                says (None when it does not).
            host_of: with the traffic split into sectors, a function of the (M,) ids giving
                the host that owns each at the commands' step (its sector); by default host
                i owns the ids with id % host_count == i.

        Returns:
            The owning host.
        """
        relayed = bool(self.relays & set(publishing_nodes))
        if publisher_node is not None:
            if publisher_node != sender and publisher_node not in self.relays:
                raise Rejected(SENDER_MISMATCH, f'sender {sender!r} but published by '
                                                f'{publisher_node!r}')
        elif sender not in publishing_nodes and not relayed:
            raise Rejected(UNKNOWN_SENDER, f'{sender!r} does not publish commands (ROS graph)')
        owner = self.by_sender.get(sender)
        if owner is None:
            raise Rejected(UNKNOWN_SENDER, f'{sender!r} is not a command sender any host '
                                           'announced')
        ids = np.asarray(ids, dtype=np.int64)
        hosts = ids % owner.host_count if host_of is None else np.asarray(host_of(ids))
        foreign = ids[hosts != owner.host_index]
        agent = _AGENT_NAME.match(sender)
        if agent is not None:
            foreign = np.union1d(foreign, ids[ids != int(agent.group(1))])
        if len(foreign):
            raise Rejected(NOT_OWNER, f'{sender!r} commands aircraft {foreign[:5].tolist()} of '
                                      f'another host')
        return owner


class RejectionCounts:
    """Rejected messages counted per (topic, reason)."""

    def __init__(self) -> None:
        self.counts: dict[tuple[str, str], int] = {}

    def add(self, topic: str, reason: str) -> bool:
        """Count one rejection; returns True the first time this (topic, reason) occurs."""
        key = (str(topic), str(reason))
        self.counts[key] = self.counts.get(key, 0) + 1
        return self.counts[key] == 1

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def items(self) -> list[tuple[str, str, int]]:
        """[(topic, reason, count)] sorted by topic and reason."""
        return [(t, r, n) for (t, r), n in sorted(self.counts.items())]

    def as_dict(self) -> dict:
        """{topic: {reason: count}}."""
        out: dict[str, dict[str, int]] = {}
        for topic, reason, count in self.items():
            out.setdefault(topic, {})[reason] = count
        return out


class ReportedRejections:
    """Every node's rejection counts as it reports them (cumulative per node), kept across a
    node's restart: a restarted node counts from zero again, so when any of its counts goes
    down the counts it had reported before are banked and added to the new ones.
    """

    def __init__(self) -> None:
        self.latest: dict[str, dict[tuple[str, str], int]] = {}
        self.banked: dict[str, dict[tuple[str, str], int]] = {}

    def update(self, node: str, rows: 'Iterable[tuple[str, str, int]]') -> None:
        """A node's report: [(topic, reason, count)], its counts since it started."""
        new = {(str(t), str(r)): int(n) for t, r, n in rows}
        old = self.latest.get(node, {})
        if any(new.get(key, 0) < count for key, count in old.items()):
            bank = self.banked.setdefault(node, {})
            for key, count in old.items():
                bank[key] = bank.get(key, 0) + count
        self.latest[node] = new

    def rows(self, node: str) -> list[tuple[str, str, int]]:
        """[(topic, reason, count)] of one node over all its lives, sorted."""
        total = dict(self.banked.get(node, {}))
        for key, count in self.latest.get(node, {}).items():
            total[key] = total.get(key, 0) + count
        return [(t, r, n) for (t, r), n in sorted(total.items()) if n > 0]

    def nodes(self) -> list[str]:
        return sorted(self.latest)


def check_message(topic: str, msg: Any, limits: Limits, airspace: 'Airspace | None' = None
                  ) -> Rejected | None:
    """The stateless check of a contract topic's message (the recorder's entry point).

    Args:
        topic: the contract topic name, e.g. '/uam/traffic'.
        msg: the deserialized message.
        limits: the run's Limits.
        airspace: the run's Airspace, for '/uam/airspace' (skipped when None).

    Returns:
        None when the message passes (or its topic has no check), else the Rejected.
    """
    checks = {
        '/uam/traffic': lambda: check_traffic(msg, limits),
        '/uam/commands': lambda: check_commands(msg, limits),
        '/uam/flight_plans': lambda: check_flight_plans(msg, limits),
        '/uam/paths': lambda: check_paths(msg, limits),
        '/uam/guidance_status': lambda: check_guidance_status(msg),
        '/uam/participants': lambda: check_participant(msg),
        # the recorder does not know the host count: the message's own, checked for the rest
        '/uam/handover': lambda: check_handover(msg, limits, max(1, int(msg.host_count))),
    }
    if airspace is not None:
        checks['/uam/airspace'] = lambda: check_airspace(msg, airspace)
    check = checks.get(topic)
    if check is None:
        return None
    try:
        check()
    except Rejected as rejection:
        return rejection
    return None
