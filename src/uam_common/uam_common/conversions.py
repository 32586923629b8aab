"""Conversions between uam_interfaces messages and numpy arrays: the one place they live.

Flat primitive arrays are filled from ``array.array`` (rclpy stores them that way, so no per-
element conversion happens) and read back with ``np.frombuffer`` (no copy). Positions and
velocities are (N, 3) float64 arrays in the ENU frame ``airspace`` [m, m/s].
"""

import array
import dataclasses
import struct

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point
import numpy as np
from rclpy.serialization import serialize_message
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from uam_common.contract import FRAME_ID
from uam_interfaces.msg import (
    FlightPath,
    FlightPaths,
    FlightPlans,
    Handover,
    Metrics,
    Traffic,
    VelocityCommands,
)


def _f64(values):
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).ravel().tobytes())


def _u32(values):
    return array.array('I', np.ascontiguousarray(values, dtype=np.uint32).ravel().tobytes())


def _i32(values):
    return array.array('i', np.ascontiguousarray(values, dtype=np.int32).ravel().tobytes())


def time_msg(time_s):
    """builtin_interfaces/Time of a simulation time [s] (nanosecond-exact for k * dt)."""
    ns = int(round(time_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def time_s_of(stamp):
    """Seconds of a builtin_interfaces/Time."""
    return stamp.sec + stamp.nanosec * 1e-9


@dataclasses.dataclass
class TrafficArrays:
    """One traffic step as arrays."""

    step: int
    time_s: float
    dt_s: float
    ids: np.ndarray          # (N,) int64
    positions: np.ndarray    # (N, 3) [m]
    velocities: np.ndarray   # (N, 3) [m/s]
    regions: np.ndarray      # (N,) int64, -1 outside
    arrived_ids: np.ndarray | None = None        # (K,) int64: arrived during the previous step
    arrived_positions: np.ndarray | None = None  # (K, 3) [m]


def traffic_to_msg(step, time_s, dt_s, ids, positions, velocities, regions, arrived_ids=(),
                   arrived_positions=()):
    msg = Traffic()
    msg.header.frame_id = FRAME_ID
    msg.header.stamp = time_msg(time_s)
    msg.step = int(step)
    msg.dt_s = float(dt_s)
    msg.aircraft_ids = _u32(ids)
    msg.positions = _f64(positions)
    msg.velocities = _f64(velocities)
    msg.region_ids = _i32(regions)
    msg.arrived_ids = _u32(np.asarray(arrived_ids, dtype=np.int64))
    msg.arrived_positions = _f64(np.asarray(arrived_positions, dtype=np.float64).reshape(-1, 3))
    return msg


def traffic_from_msg(msg):
    n = len(msg.aircraft_ids)
    return TrafficArrays(
        step=int(msg.step), time_s=time_s_of(msg.header.stamp), dt_s=float(msg.dt_s),
        ids=np.frombuffer(msg.aircraft_ids, dtype=np.uint32).astype(np.int64),
        positions=np.frombuffer(msg.positions, dtype=np.float64).reshape(n, 3),
        velocities=np.frombuffer(msg.velocities, dtype=np.float64).reshape(n, 3),
        regions=np.frombuffer(msg.region_ids, dtype=np.int32).astype(np.int64),
        arrived_ids=np.frombuffer(msg.arrived_ids, dtype=np.uint32).astype(np.int64),
        arrived_positions=np.frombuffer(msg.arrived_positions, dtype=np.float64).reshape(-1, 3))


def commands_to_msg(step, time_s, sender, ids, velocities, excluded_ids=()):
    msg = VelocityCommands()
    msg.header.frame_id = FRAME_ID
    msg.header.stamp = time_msg(time_s)
    msg.step = int(step)
    msg.sender = sender
    msg.aircraft_ids = _u32(ids)
    msg.velocities = _f64(velocities)
    msg.excluded_ids = _u32(np.asarray(list(excluded_ids), dtype=np.int64))
    return msg


def commands_from_msg(msg):
    """Returns (step, ids (M,) int64, velocities (M, 3) [m/s], excluded ids (K,) int64)."""
    n = len(msg.aircraft_ids)
    return (int(msg.step), np.frombuffer(msg.aircraft_ids, dtype=np.uint32).astype(np.int64),
            np.frombuffer(msg.velocities, dtype=np.float64).reshape(n, 3),
            np.frombuffer(msg.excluded_ids, dtype=np.uint32).astype(np.int64))


def point(xyz):
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def xyz(p):
    return np.array([p.x, p.y, p.z], dtype=np.float64)


@dataclasses.dataclass
class FlightPlanArrays:
    ids: np.ndarray             # (N,) int64
    origins: np.ndarray         # (N, 3) [m]
    destinations: np.ndarray    # (N, 3) [m]
    departure_s: np.ndarray     # (N,) [s]
    arrived_ids: np.ndarray     # (K,) int64


def flight_plans_to_msg(time_s, ids, origins, destinations, departure_s, arrived_ids=()):
    msg = FlightPlans()
    msg.header.frame_id = FRAME_ID
    msg.header.stamp = time_msg(time_s)
    msg.aircraft_ids = _u32(np.asarray(ids, dtype=np.int64))
    msg.origins = _f64(np.asarray(origins, dtype=np.float64).reshape(-1, 3))
    msg.destinations = _f64(np.asarray(destinations, dtype=np.float64).reshape(-1, 3))
    msg.departure_times_s = _f64(departure_s)
    msg.arrived_ids = _u32(np.asarray(list(arrived_ids), dtype=np.int64))
    return msg


def flight_plans_from_msg(msg):
    """FlightPlanArrays of a FlightPlans (``validation.check_flight_plans`` checks the lengths
    first; here a mismatch raises numpy's ValueError).
    """
    n = len(msg.aircraft_ids)
    return FlightPlanArrays(
        ids=np.frombuffer(msg.aircraft_ids, dtype=np.uint32).astype(np.int64),
        origins=np.frombuffer(msg.origins, dtype=np.float64).reshape(n, 3),
        destinations=np.frombuffer(msg.destinations, dtype=np.float64).reshape(n, 3),
        departure_s=np.frombuffer(msg.departure_times_s, dtype=np.float64),
        arrived_ids=np.frombuffer(msg.arrived_ids, dtype=np.uint32).astype(np.int64))


def paths_to_msg(time_s, revision, valid_from_step, method, paths, failures=None, plan_ms=0.0,
                 cost_s=0.0, status_version=0):
    """FlightPaths from {aircraft_id: (waypoints (m+2, 3) [m], region_ids (m,))} and failures,
    the paths in the order of their ids.

    ``status_version`` is the airspace status the plan saw (an asynchronous replan published
    after a closure may still be planned on the status before it).
    """
    msg = FlightPaths()
    msg.header.frame_id = FRAME_ID
    msg.header.stamp = time_msg(time_s)
    msg.revision = int(revision)
    msg.valid_from_step = int(valid_from_step)
    msg.method = method
    msg.plan_ms = float(plan_ms)
    msg.cost_s = float(cost_s)
    msg.status_version = int(status_version)
    ids = sorted(paths)
    msg.aircraft_ids = _u32(np.array(ids, dtype=np.int64))
    if ids:
        waypoints = [np.asarray(paths[i][0], dtype=np.float64).reshape(-1, 3) for i in ids]
        msg.waypoint_counts = _u32(np.fromiter((len(w) for w in waypoints), dtype=np.int64,
                                               count=len(ids)))
        msg.waypoints = _f64(np.concatenate(waypoints))
        msg.region_ids = _i32(np.concatenate([np.asarray(paths[i][1], dtype=np.int64).ravel()
                                              for i in ids]))
    failures = failures or {}
    msg.failed_ids = _u32(np.array(sorted(failures), dtype=np.int64))
    msg.failure_reasons = [failures[i] for i in sorted(failures)]
    return msg


def path_arrays_of_msg(msg):
    """The flat arrays of a FlightPaths: (aircraft ids (n,) int64, waypoint counts (n,) int64,
    waypoints (sum counts, 3) [m], region ids (sum(counts - 2),) int64), as sent (unchecked:
    ``validation.check_paths`` checks the lengths before anything splits them).
    """
    return (np.frombuffer(msg.aircraft_ids, dtype=np.uint32).astype(np.int64),
            np.frombuffer(msg.waypoint_counts, dtype=np.uint32).astype(np.int64),
            np.frombuffer(msg.waypoints, dtype=np.float64).reshape(-1, 3),
            np.frombuffer(msg.region_ids, dtype=np.int32).astype(np.int64))


def split_paths(ids, counts, waypoints, region_ids):
    """{aircraft_id: (waypoints (m, 3) [m], region_ids (m - 2,))} of the flat arrays of
    ``path_arrays_of_msg`` (lengths already consistent).
    """
    ends = np.cumsum(counts).tolist()
    region_ends = np.cumsum(counts - 2).tolist()
    # Slices (views), not np.split: a tenth of its time for 10 000 paths.
    return {aircraft_id: (waypoints[end - count:end],
                          region_ids[region_end - count + 2:region_end])
            for aircraft_id, count, end, region_end
            in zip(ids.tolist(), counts.tolist(), ends, region_ends)}


def paths_from_msg(msg):
    """Returns {aircraft_id: (waypoints (m+2, 3) [m], region_ids (m,) int64)} of a FlightPaths
    whose lengths are consistent (``validation.check_paths``).
    """
    return split_paths(*path_arrays_of_msg(msg))


def paths_from_list(path_msgs):
    """{aircraft_id: (waypoints (m+2, 3) [m], region_ids (m,) int64)} of FlightPath messages
    (a Handover's agents).
    """
    out = {}
    for path in path_msgs:
        waypoints = np.frombuffer(path.waypoints, dtype=np.float64).reshape(-1, 3)
        out[int(path.aircraft_id)] = (waypoints,
                                      np.frombuffer(path.region_ids, dtype=np.int32)
                                      .astype(np.int64))
    return out


def handover_to_msg(step, time_s, host_index, host_count, agents):
    """uam_interfaces/Handover of {aircraft_id: (waypoints (m, 3) [m], revision)}: each agent's
    remaining path, its target at waypoint 1 (region ids -1: agents read none).
    """
    msg = Handover()
    msg.header.frame_id = FRAME_ID
    msg.header.stamp = time_msg(time_s)
    msg.step = int(step)
    msg.host_index = int(host_index)
    msg.host_count = int(host_count)
    for aircraft_id in sorted(agents):
        waypoints, revision = agents[aircraft_id]
        path = FlightPath(aircraft_id=int(aircraft_id), revision=int(revision))
        path.waypoints = _f64(waypoints)
        path.region_ids = _i32(np.full(len(waypoints) - 2, -1))
        msg.agents.append(path)
    return msg


def airspace_to_msg(airspace, time_s=0.0):
    """uam_interfaces/Airspace of an ``uam_common.airspace.Airspace`` and its current status."""
    from uam_interfaces.msg import Airspace as AirspaceMsg
    from uam_interfaces.msg import Layer, Region, Tube
    config = airspace.config
    msg = AirspaceMsg()
    msg.header.frame_id = FRAME_ID
    msg.header.stamp = time_msg(time_s)
    msg.status_version = int(airspace.status_version)
    msg.region_radius_m = float(config.region_radius_m)
    msg.rings = int(config.rings)
    msg.layers = [Layer(z_m=float(layer.z_m), z_min_m=float(layer.z_min_m),
                        z_max_m=float(layer.z_max_m)) for layer in config.layers]
    closed = airspace.closed_regions
    subcells = airspace.closed_subcells
    n_cr = airspace.critical_accumulation
    msg.regions = [Region(id=int(r), layer=int(airspace.region_layer[r]),
                          centre=point(airspace.centres[r]),
                          critical_accumulation=float(n_cr[r]),
                          max_speed_mps=float(config.max_speed_mps), closed=bool(closed[r]),
                          closed_subcells=[bool(s) for s in subcells[r]])
                   for r in range(airspace.n_regions)]
    msg.tubes = [Tube(region_a=int(a), region_b=int(b)) for a, b in config.tubes]
    return msg


def apply_airspace_status(airspace, msg):
    """Bring an Airspace's closures and N_cr in line with an Airspace message (same geometry).

    Returns:
        True if anything changed.
    """
    before = airspace.status_version
    for region in msg.regions:
        r = int(region.id)
        if not 0 <= r < airspace.n_regions:
            continue
        if bool(airspace.closed_regions[r]) != bool(region.closed):
            airspace.set_region_closed([r], bool(region.closed))
        wanted = [bool(c) for c in region.closed_subcells]
        have = [bool(c) for c in airspace.closed_subcells[r]]
        for s, (w, h) in enumerate(zip(wanted, have)):
            if w != h:
                airspace.set_subcells_closed(r, [s], w)
        if float(airspace.critical_accumulation[r]) != float(region.critical_accumulation):
            airspace.set_critical_accumulation([r], float(region.critical_accumulation))
    return airspace.status_version != before


# -- rejected messages on /diagnostics ------------------------------------------------------------

DIAGNOSTICS_SUFFIX = ': message validation'
REJECTED_TOTAL_KEY = 'rejected_total'
REJECTED_KEY_PREFIX = 'rejected '


def rejections_to_diagnostics(node_name, counts, stamp_s=None):
    """diagnostic_msgs/DiagnosticArray of one node's rejected messages.

    One DiagnosticStatus named ``'<node>: message validation'`` (hardware_id = the node), level
    OK when nothing was rejected and WARN otherwise, values ``rejected_total`` and one
    ``'rejected <topic> <reason>'`` per kind with its count.

    Args:
        node_name: the node's fully qualified name.
        counts: [(topic, reason, count)] (``validation.RejectionCounts.items()``).
        stamp_s: header stamp [s] (None = zero).
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    total = sum(int(n) for _t, _r, n in counts)
    status = DiagnosticStatus(
        level=DiagnosticStatus.OK if total == 0 else DiagnosticStatus.WARN,
        name=f'{node_name}{DIAGNOSTICS_SUFFIX}', hardware_id=node_name,
        message='no message rejected' if total == 0 else f'{total} messages rejected')
    status.values = [KeyValue(key=REJECTED_TOTAL_KEY, value=str(total))] + [
        KeyValue(key=f'{REJECTED_KEY_PREFIX}{topic} {reason}', value=str(int(count)))
        for topic, reason, count in counts]
    msg = DiagnosticArray(status=[status])
    if stamp_s is not None:
        msg.header.stamp = time_msg(stamp_s)
    return msg


def rejections_from_diagnostics(msg):
    """{node: [(topic, reason, count)]} from the message-validation statuses of a
    DiagnosticArray; other statuses and malformed entries are left out.
    """
    out = {}
    for status in msg.status:
        if not status.name.endswith(DIAGNOSTICS_SUFFIX):
            continue
        node = status.name[:-len(DIAGNOSTICS_SUFFIX)]
        rows = []
        for value in status.values:
            if not value.key.startswith(REJECTED_KEY_PREFIX):
                continue
            parts = value.key[len(REJECTED_KEY_PREFIX):].split(' ')
            if len(parts) != 2 or not value.value.isdigit():
                continue
            rows.append((parts[0], parts[1], int(value.value)))
        out[node] = rows
    return out


# -- live metrics and markers ------------------------------------------------------------------
def metrics_to_msg(time_s, step, counts, summary, deadline_misses, min_separation_m,
                   traffic_resends, rejection_rows):
    """uam_interfaces/Metrics of one step.

    Args:
        counts: (scheduled, active, arrived) aircraft.
        summary: ``Metrics.summary()``-style dict; a missing or None value is sent as NaN.
        min_separation_m: the closest pair of this step [m] (inf below two aircraft).
        rejection_rows: [(node, topic, reason, count)] of the rejected messages so far.
    """
    msg = Metrics()
    msg.header.stamp = time_msg(time_s)
    msg.header.frame_id = FRAME_ID
    msg.step = int(step)
    msg.n_scheduled, msg.n_active, msg.n_arrived = (int(c) for c in counts)

    def num(key):
        value = summary.get(key)
        return float('nan') if value is None else float(value)
    msg.avg_min_separation_m = num('average_min_separation_m')
    msg.avg_travel_speed_mps = num('average_travel_speed_mps')
    msg.trip_completion_rate_per_s = num('trip_completion_rate_per_s')
    msg.energy_per_trip_kwh = num('energy_per_trip_kwh')
    msg.steps_per_wall_s = num('steps_per_wall_s')
    msg.los_events = int(summary.get('los_events', 0))
    msg.deadline_misses = int(deadline_misses)
    msg.min_separation_m = float(min_separation_m)
    msg.traffic_resends = int(traffic_resends)
    msg.rejected_nodes = [str(r[0]) for r in rejection_rows]
    msg.rejected_topics = [str(r[1]) for r in rejection_rows]
    msg.rejected_reasons = [str(r[2]) for r in rejection_rows]
    msg.rejected_counts = [int(r[3]) for r in rejection_rows]
    msg.rejected_total = int(sum(r[3] for r in rejection_rows))
    return msg


def _lifetime(seconds):
    return Duration(sec=int(max(1, seconds)))


def aircraft_marker(time_s, positions, diameter_m, lifetime_s):
    """The aircraft as one SPHERE_LIST marker (namespace 'aircraft'), ``positions`` (N, 3) [m]."""
    marker = Marker(ns='aircraft', id=0, type=Marker.SPHERE_LIST, action=Marker.ADD)
    marker.header.stamp, marker.header.frame_id = time_msg(time_s), FRAME_ID
    marker.scale.x = marker.scale.y = marker.scale.z = float(diameter_m)
    marker.pose.orientation.w = 1.0
    marker.color = ColorRGBA(r=0.1, g=0.4, b=1.0, a=0.9)
    marker.lifetime = _lifetime(lifetime_s)
    marker.points = [Point(x=x, y=y, z=z)
                     for x, y, z in np.asarray(positions, dtype=np.float64).tolist()]
    return marker


# Elements no message of ours holds (ASCII patterns read as float64 x, y, z and float32 r, g,
# b, a): where they lie in a serialisation with one of each is where the real elements go.
_POINT_SENTINEL = struct.pack('<3d', *struct.unpack('<3d', b'uam-atm:aircraft-spheres'))
_COLOUR_SENTINEL = struct.pack('<4f', *struct.unpack('<4f', b'uam-atm:colours!'))
_COUNT_GAPS: dict[str, list[int]] = {}   # template name -> count-to-data bytes per sequence


def _count_gaps(name, build, sentinels):
    """Per spliced sequence of ``build(k)`` (each holding k sentinels), the distance from its
    count to its first element: 4, or 8 when CDR pads the count to align float64 data. Found
    once per template by serialising it with one and with two of each (the padding bytes are
    whatever the buffer held, so only the counts 1 and 2 tell where the count is).
    """
    if name not in _COUNT_GAPS:
        one, two = serialize_message(build(1)), serialize_message(build(2))
        gaps, at_one, at_two = [], 0, 0
        for sentinel in sentinels:
            at_one, at_two = one.find(sentinel, at_one), two.find(sentinel, at_two)
            fits = [gap for gap in (4, 8)
                    if min(at_one, at_two) >= gap
                    and one[at_one - gap:at_one - gap + 4] == struct.pack('<I', 1)
                    and two[at_two - gap:at_two - gap + 4] == struct.pack('<I', 2)]
            if len(fits) != 1:
                raise RuntimeError(f'{name}: the layout of a spliced sequence is not what it '
                                   f'should be (count gaps {fits})')
            gaps.append(fits[0])
            at_one, at_two = at_one + len(sentinel), at_two + 2 * len(sentinel)
        _COUNT_GAPS[name] = gaps
    return _COUNT_GAPS[name]


def _splice(name, build, sequences):
    """The CDR bytes of the message ``build`` describes with its one-sentinel sequences
    replaced by ``sequences``: [(sentinel, element count, element bytes)], in message order.
    Every element's size is a multiple of 8 bytes, so what follows keeps its alignment.
    """
    gaps = _count_gaps(name, build, [sentinel for sentinel, _, _ in sequences])
    data = serialize_message(build(1))
    pieces, at = [], 0
    for (sentinel, count, elements), gap in zip(sequences, gaps):
        found = data.find(sentinel, at)
        pieces += [data[at:found - gap], struct.pack('<I', count),
                   data[found - gap + 4:found], elements]
        at = found + len(sentinel)
    pieces.append(data[at:])
    return b''.join(pieces)


def serialized_markers(time_s, positions, diameter_m, lifetime_s, regions=None):
    """The CDR bytes of the simulator's ``/uam/markers``, for ``Publisher.publish`` (which
    takes serialised bytes): ``MarkerArray(markers=[aircraft_marker(...)])``, with
    ``region_outlines_marker(...)`` after it when ``regions`` is given. They decode to exactly
    what rclpy's serialisation of those messages decodes to.

    A Marker's points and colours are sequences of nested messages: building and serialising
    10 000 aircraft points and 36 000 outline points and colours in rclpy costs tens to
    hundreds of ms. Here rclpy serialises the markers with one sentinel element per sequence
    and the elements are written in its place from numpy (24 bytes per point, x, y, z
    float64; 16 per colour, r, g, b, a float32; little-endian, as the encapsulation says).

    Args:
        time_s, diameter_m, lifetime_s: as ``aircraft_marker``.
        positions: (N, 3) aircraft positions, N >= 1 [m].
        regions: None, or (outline points (P, 3) [m] in ``outline_points`` order, loads (R,),
            closed (R,) bool, lifetime [s]) as ``region_outlines_marker`` takes them.
    """
    aircraft = np.ascontiguousarray(positions, dtype='<f8').reshape(-1, 3)
    if len(aircraft) == 0:
        raise ValueError('serialized_markers needs at least one aircraft')
    sentinel_point = [struct.unpack('<3d', _POINT_SENTINEL)]
    sequences = [(_POINT_SENTINEL, len(aircraft), aircraft.tobytes())]
    if regions is None:
        def build(k):
            return MarkerArray(markers=[aircraft_marker(time_s, np.array(sentinel_point * k),
                                                        diameter_m, lifetime_s)])
        return _splice('aircraft', build, sequences)
    outline, loads, closed, regions_lifetime_s = regions
    outline = np.ascontiguousarray(outline, dtype='<f8').reshape(-1, 3)
    per_region = len(outline) // max(1, len(loads))
    colours = np.repeat(region_colours(loads, closed), per_region, axis=0).astype('<f4')
    colour = ColorRGBA(**dict(zip('rgba', struct.unpack('<4f', _COLOUR_SENTINEL))))

    def build(k):
        outlines = region_outlines_marker(time_s, [point(sentinel_point[0])] * k, [0.0],
                                          [False], regions_lifetime_s)
        outlines.colors = [colour] * k
        return MarkerArray(markers=[aircraft_marker(time_s, np.array(sentinel_point * k),
                                                    diameter_m, lifetime_s), outlines])
    sequences += [(_POINT_SENTINEL, len(outline), outline.tobytes()),
                  (_COLOUR_SENTINEL, len(colours), colours.tobytes())]
    return _splice('aircraft+regions', build, sequences)


def outline_vertices_m(polygons):
    """LINE_LIST points of closed polygons as a (P, 3) array [m]: for each (V, 3) vertex array,
    its V edges as point pairs. Made once per airspace: the geometry never changes.
    """
    pairs = [np.stack([vertices, np.roll(vertices, -1, axis=0)], axis=1).reshape(-1, 3)
             for vertices in (np.asarray(v, dtype=float) for v in polygons)]
    return np.concatenate(pairs) if pairs else np.zeros((0, 3))


def outline_points(polygons):
    """``outline_vertices_m`` as geometry_msgs/Point messages."""
    return [point(v) for v in outline_vertices_m(polygons)]


def region_outlines_marker(time_s, points, loads, closed, lifetime_s):
    """The region outlines as one LINE_LIST marker (namespace 'regions'): ``points`` from
    ``outline_points`` (the same number per region), coloured green to red by ``loads`` (R,) in
    [0, 1], and red where ``closed`` (R,) bool.
    """
    marker = Marker(ns='regions', id=1, type=Marker.LINE_LIST, action=Marker.ADD)
    marker.header.stamp, marker.header.frame_id = time_msg(time_s), FRAME_ID
    marker.scale.x = 8.0
    marker.pose.orientation.w = 1.0
    marker.lifetime = _lifetime(lifetime_s)
    marker.points = points
    colours = [ColorRGBA(r=r, g=g, b=b, a=a)
               for r, g, b, a in region_colours(loads, closed).tolist()]
    per_region = len(points) // max(1, len(colours))
    marker.colors = [c for c in colours for _ in range(per_region)]
    return marker


def region_colours(loads, closed):
    """(R, 4) float64 r, g, b, a of the region outlines: green to red by ``loads`` (R,) clipped
    to [0, 1], red where ``closed`` (R,) bool.
    """
    loads = np.clip(np.asarray(loads, dtype=np.float64), 0.0, 1.0)
    colours = np.stack([loads, 1.0 - 0.6 * loads, np.full_like(loads, 0.2),
                        np.full_like(loads, 0.8)], axis=1)
    colours[np.asarray(closed, dtype=bool)] = (1.0, 0.0, 0.0, 1.0)
    return colours
