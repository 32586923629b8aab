"""Message validation: valid messages pass unchanged, every malformation is rejected with its
reason, and random garbage never gets through as anything unsafe nor raises anything else.

One hypothesis test per message type (Traffic, VelocityCommands, FlightPlans, FlightPaths,
GuidanceStatus, Airspace, Participant, the service requests), no DDS.
"""

import array

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from uam_common import validation as v
from uam_common.airspace import Airspace, AirspaceConfig
from uam_common.conversions import (
    airspace_to_msg,
    commands_to_msg,
    flight_plans_to_msg,
    paths_to_msg,
    traffic_to_msg,
)
from uam_interfaces.msg import FlightPlan, GuidanceStatus, Participant
from uam_interfaces.srv import SetRegionCapacity, SetRegionClosed, SubmitFlight

AIRSPACE = Airspace(AirspaceConfig())
V_MAX = 20.0
LIMITS = v.Limits.from_airspace(AIRSPACE, V_MAX, dt_s=1.0)
SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
BAD_FLOATS = st.sampled_from([float('nan'), float('inf'), -float('inf')])
HUGE = st.sampled_from([1e6, -1e6, 1e300, -3.4e8])


@st.composite
def fleet(draw, min_size=0, max_size=12):
    n = draw(st.integers(min_size, max_size))
    ids = np.array(sorted(draw(st.sets(st.integers(0, 5000), min_size=n, max_size=n))),
                   dtype=np.int64)
    low, high = LIMITS.box_min_m, LIMITS.box_max_m
    unit = draw(st.lists(st.tuples(*[st.floats(0, 1)] * 3), min_size=n, max_size=n))
    positions = low + (high - low) * np.array(unit, dtype=float).reshape(n, 3)
    raw = np.array(draw(st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=n, max_size=n)),
                   dtype=float).reshape(n, 3)
    velocities = raw / np.sqrt(3.0) * V_MAX           # |v| <= v_max
    return ids, positions, velocities


@st.composite
def traffic(draw, min_size=0):
    ids, positions, velocities = draw(fleet(min_size=min_size))
    step = draw(st.integers(0, 10_000))
    regions = np.array([draw(st.integers(-1, AIRSPACE.n_regions - 1)) for _ in ids], dtype=int)
    return traffic_to_msg(step, float(step), 1.0, ids, positions, velocities, regions)


def _set(msg, field, values, typecode):
    setattr(msg, field, array.array(typecode, values))
    return msg


TRAFFIC_MUTATIONS = {
    'short positions': (lambda m, d: _set(m, 'positions', list(m.positions)[:-1], 'd'),
                        v.LENGTH_MISMATCH),
    'long velocities': (lambda m, d: _set(m, 'velocities', list(m.velocities) + [0.0], 'd'),
                        v.LENGTH_MISMATCH),
    'short regions': (lambda m, d: _set(m, 'region_ids', list(m.region_ids)[:-1], 'i'),
                      v.LENGTH_MISMATCH),
    'nan position': (lambda m, d: _put(m, 'positions', d, d.draw(BAD_FLOATS)), v.NON_FINITE),
    'nan velocity': (lambda m, d: _put(m, 'velocities', d, d.draw(BAD_FLOATS)), v.NON_FINITE),
    'fast': (lambda m, d: _put(m, 'velocities', d, 1e6), v.SPEED_ABOVE_MAX),
    'far away': (lambda m, d: _put(m, 'positions', d, d.draw(HUGE)), v.OUTSIDE_AIRSPACE),
    'ids twice': (lambda m, d: _set(m, 'aircraft_ids', [m.aircraft_ids[0]] * len(m.aircraft_ids),
                                    'I'), v.DUPLICATE_ID),
    'bad region': (lambda m, d: _set(m, 'region_ids', [10_000] * len(m.region_ids), 'i'),
                   v.UNKNOWN_ID),
    'bad dt': (lambda m, d: setattr(m, 'dt_s', d.draw(st.sampled_from([0.0, -1.0, 2.0]))) or m,
               v.BAD_VALUE),
    'nan dt': (lambda m, d: setattr(m, 'dt_s', float('nan')) or m, v.NON_FINITE),
    'stamp off': (lambda m, d: setattr(m.header.stamp, 'sec', m.header.stamp.sec + 5) or m,
                  v.BAD_VALUE),
    'arrived active': (lambda m, d: _arrive(m, m.aircraft_ids[0]), v.CONFLICT),
}


def _put(msg, field, data, value):
    values = list(getattr(msg, field))
    values[data.draw(st.integers(0, len(values) - 1))] = value
    return _set(msg, field, values, 'd')


def _arrive(msg, aircraft_id):
    msg.arrived_ids = array.array('I', [aircraft_id])
    msg.arrived_positions = array.array('d', [0.0, 0.0, 500.0])
    return msg


@SETTINGS
@given(traffic())
def test_valid_traffic_passes_as_its_arrays(msg):
    out = v.check_traffic(msg, LIMITS)
    assert out.step == msg.step
    np.testing.assert_array_equal(out.ids, np.frombuffer(msg.aircraft_ids, dtype=np.uint32))


@SETTINGS
@given(traffic(min_size=2), st.sampled_from(sorted(TRAFFIC_MUTATIONS)), st.data())
def test_malformed_traffic_is_rejected_with_its_reason(msg, mutation, data):
    mutate, reason = TRAFFIC_MUTATIONS[mutation]
    msg = mutate(msg, data)
    with pytest.raises(v.Rejected) as caught:
        v.check_traffic(msg, LIMITS)
    assert caught.value.reason == reason
    assert v.check_message('/uam/traffic', msg, LIMITS).reason == reason


FINITE_OR_NOT = st.floats(allow_nan=True, allow_infinity=True, width=64)


@SETTINGS
@given(st.data())
def test_garbage_traffic_is_rejected_or_safe(data):
    """Random lengths and values: the check returns only consistent, finite, plausible arrays,
    and raises nothing but Rejected.
    """
    from uam_interfaces.msg import Traffic
    msg = Traffic(step=data.draw(st.integers(0, 2**64 - 1)), dt_s=data.draw(FINITE_OR_NOT))
    msg.header.stamp = Time(sec=data.draw(st.integers(0, 2**31 - 1)),
                            nanosec=data.draw(st.integers(0, 2**32 - 1)))
    for field, code, elements in (('aircraft_ids', 'I', st.integers(0, 2**32 - 1)),
                                  ('positions', 'd', FINITE_OR_NOT),
                                  ('velocities', 'd', FINITE_OR_NOT),
                                  ('region_ids', 'i', st.integers(-2**31, 2**31 - 1)),
                                  ('arrived_ids', 'I', st.integers(0, 2**32 - 1)),
                                  ('arrived_positions', 'd', FINITE_OR_NOT)):
        setattr(msg, field, array.array(code, data.draw(st.lists(elements, max_size=9))))
    try:
        out = v.check_traffic(msg, LIMITS)
    except v.Rejected as rejection:
        assert rejection.reason in v.REASONS
        return
    assert out.positions.shape == out.velocities.shape == (len(out.ids), 3)
    assert np.isfinite(out.positions).all() and np.isfinite(out.velocities).all()
    assert (np.linalg.norm(out.velocities, axis=1) <= LIMITS.speed_limit_mps).all()


@st.composite
def commands(draw, min_size=1):
    ids, _positions, velocities = draw(fleet(min_size=min_size))
    excluded = [int(i) for i in ids if draw(st.booleans())]
    return commands_to_msg(draw(st.integers(0, 10_000)), 3.0, '/uam/avoidance/host_0', ids,
                           velocities, excluded)


COMMAND_MUTATIONS = {
    'short velocities': (lambda m, d: _set(m, 'velocities', list(m.velocities)[:-1], 'd'),
                         v.LENGTH_MISMATCH),
    'nan velocity': (lambda m, d: _put(m, 'velocities', d, d.draw(BAD_FLOATS)), v.NON_FINITE),
    '20 m/s too fast': (lambda m, d: _put(m, 'velocities', d, 40.0), v.SPEED_ABOVE_MAX),
    '1e6 m/s': (lambda m, d: _put(m, 'velocities', d, 1e6), v.SPEED_ABOVE_MAX),
    'ids twice': (lambda m, d: _set(m, 'aircraft_ids', [m.aircraft_ids[0]] * 2, 'I')
                  and _set(m, 'velocities', [0.0] * 6, 'd'), v.DUPLICATE_ID),
    'stray excluded': (lambda m, d: _set(m, 'excluded_ids', [99_999], 'I'), v.UNKNOWN_ID),
    'no sender': (lambda m, d: setattr(m, 'sender', d.draw(st.sampled_from(
        ['', 'host', '/a b', '//x']))) or m, v.UNKNOWN_SENDER),
}


@SETTINGS
@given(commands(), st.sampled_from(sorted(COMMAND_MUTATIONS)), st.data())
def test_malformed_commands_are_rejected_with_their_reason(msg, mutation, data):
    assert v.check_commands(msg, LIMITS).step == msg.step        # valid before
    mutate, reason = COMMAND_MUTATIONS[mutation]
    msg = mutate(msg, data)
    with pytest.raises(v.Rejected) as caught:
        v.check_commands(msg, LIMITS)
    assert caught.value.reason == reason


@st.composite
def plans(draw):
    ids, origins, _v = draw(fleet(min_size=1))
    _i, destinations, _v = draw(fleet(min_size=len(ids), max_size=len(ids)))
    departures = [float(draw(st.integers(0, 3600))) for _ in ids]
    return flight_plans_to_msg(0.0, ids, origins, destinations, departures, [6000, 6001])


def _set_value(msg, field, index, value):
    values = list(getattr(msg, field))
    values[index] = value
    return _set(msg, field, values, 'd')


PLAN_MUTATIONS = {
    'nan origin': (lambda m, d: _set_value(m, 'origins', 0, float('nan')), v.NON_FINITE),
    'far destination': (lambda m, d: _set_value(m, 'destinations', 1, 1e7),
                        v.OUTSIDE_AIRSPACE),
    'id twice': (lambda m, d: _set(_set(_set(_set(
        m, 'aircraft_ids', list(m.aircraft_ids) + [m.aircraft_ids[0]], 'I'),
        'origins', list(m.origins) + list(m.origins[:3]), 'd'),
        'destinations', list(m.destinations) + list(m.destinations[:3]), 'd'),
        'departure_times_s', list(m.departure_times_s) + [m.departure_times_s[0]], 'd'),
        v.DUPLICATE_ID),
    'planned and arrived': (lambda m, d: _set(m, 'arrived_ids', [m.aircraft_ids[0]], 'I'),
                            v.CONFLICT),
    'short origins': (lambda m, d: _set(m, 'origins', list(m.origins)[:-1], 'd'),
                      v.LENGTH_MISMATCH),
    'departures missing': (lambda m, d: _set(m, 'departure_times_s',
                                             list(m.departure_times_s)[1:], 'd'),
                           v.LENGTH_MISMATCH),
    'inf departure': (lambda m, d: _set_value(m, 'departure_times_s', 0, float('inf')),
                      v.NON_FINITE),
    'departure before 0': (lambda m, d: _set_value(m, 'departure_times_s', 0, -1.0),
                           v.BAD_VALUE),
}


@SETTINGS
@given(plans(), st.sampled_from(sorted(PLAN_MUTATIONS)), st.data())
def test_malformed_flight_plans_are_rejected_with_their_reason(msg, mutation, data):
    assert len(v.check_flight_plans(msg, LIMITS).ids) == len(msg.aircraft_ids)
    mutate, reason = PLAN_MUTATIONS[mutation]
    with pytest.raises(v.Rejected) as caught:
        v.check_flight_plans(mutate(msg, data), LIMITS)
    assert caught.value.reason == reason


@st.composite
def paths(draw):
    paths = {}
    for aircraft_id in draw(st.sets(st.integers(0, 999), min_size=1, max_size=5)):
        regions = draw(st.lists(st.integers(-1, AIRSPACE.n_regions - 1), max_size=4))
        points = AIRSPACE.centres[np.array([0] * (len(regions) + 2))] + draw(
            st.floats(-300, 300))
        paths[aircraft_id] = (points, np.array(regions, dtype=int))
    return paths_to_msg(5.0, draw(st.integers(1, 50)), 5, 'fast', paths, {7: 'no route'})


_CODES = {'aircraft_ids': 'I', 'waypoint_counts': 'I', 'waypoints': 'd', 'region_ids': 'i'}


def _with(msg, **fields):
    for name, values in fields.items():
        setattr(msg, name, array.array(_CODES[name], values))
    return msg


def _counts_with_first(msg, count):
    return _with(msg, waypoint_counts=[count] + list(msg.waypoint_counts)[1:])


def _first_again(msg):
    """The first path appended once more, every length consistent."""
    first = msg.waypoint_counts[0]
    return _with(msg, aircraft_ids=list(msg.aircraft_ids) + [msg.aircraft_ids[0]],
                 waypoint_counts=list(msg.waypoint_counts) + [first],
                 waypoints=list(msg.waypoints) + list(msg.waypoints)[:3 * first],
                 region_ids=list(msg.region_ids) + list(msg.region_ids)[:first - 2])


PATH_MUTATIONS = {
    'one waypoint': (lambda m, d: _counts_with_first(m, 1), v.TOO_FEW_WAYPOINTS),
    'no waypoint': (lambda m, d: _counts_with_first(m, 0), v.TOO_FEW_WAYPOINTS),
    'a count too many': (lambda m, d: _counts_with_first(m, m.waypoint_counts[0] + 1),
                         v.LENGTH_MISMATCH),
    'a count missing': (lambda m, d: _with(m, waypoint_counts=list(m.waypoint_counts)[1:]),
                        v.LENGTH_MISMATCH),
    'not 3 per point': (lambda m, d: _with(m, waypoints=list(m.waypoints) + [0.0]),
                        v.LENGTH_MISMATCH),
    'nan waypoint': (lambda m, d: _with(m, waypoints=(
        [float('nan')] + list(m.waypoints)[1:])), v.NON_FINITE),
    'far waypoint': (lambda m, d: _with(m, waypoints=(
        list(m.waypoints)[:-1] + [3e8])), v.OUTSIDE_AIRSPACE),
    'region count': (lambda m, d: _with(m, region_ids=list(m.region_ids) + [0]),
                     v.LENGTH_MISMATCH),
    'unknown region': (lambda m, d: _with(m, aircraft_ids=list(m.aircraft_ids) + [1000],
                                          waypoint_counts=list(m.waypoint_counts) + [3],
                                          waypoints=list(m.waypoints) + [0.0, 0.0, 500.0] * 3,
                                          region_ids=list(m.region_ids) + [AIRSPACE.n_regions]),
                       v.UNKNOWN_ID),
    'same aircraft twice': (lambda m, d: _first_again(m), v.DUPLICATE_ID),
    'reasons short': (lambda m, d: setattr(m, 'failure_reasons', []) or m, v.LENGTH_MISMATCH),
    'nan plan time': (lambda m, d: setattr(m, 'plan_ms', float('nan')) or m, v.NON_FINITE),
}


@SETTINGS
@given(paths(), st.sampled_from(sorted(PATH_MUTATIONS)), st.data())
def test_malformed_paths_are_rejected_with_their_reason(msg, mutation, data):
    checked = v.check_paths(msg, LIMITS).paths
    assert sorted(checked) == list(msg.aircraft_ids)
    assert sum(len(w) for w, _r in checked.values()) * 3 == len(msg.waypoints)
    mutate, reason = PATH_MUTATIONS[mutation]
    with pytest.raises(v.Rejected) as caught:
        v.check_paths(mutate(msg, data), LIMITS)
    assert caught.value.reason == reason


def test_paths_round_trip_through_the_flat_layout():
    paths = {9: (np.array([[0.0, 0.0, 500.0], [5.0, 1.0, 500.0]]), np.array([], dtype=int)),
             2: (np.array([[1.0, 2.0, 500.0], [3.0, 4.0, 500.0], [6.0, 7.0, 500.0],
                           [8.0, 9.0, 500.0]]), np.array([4, -1])),
             5: (np.array([[0.0, 1.0, 500.0], [2.0, 3.0, 500.0], [4.0, 5.0, 500.0]]),
                 np.array([7]))}
    msg = paths_to_msg(1.0, 3, 2, 'fast', paths)
    assert list(msg.aircraft_ids) == [2, 5, 9]
    assert list(msg.waypoint_counts) == [4, 3, 2]
    back = v.check_paths(msg, LIMITS).paths
    assert sorted(back) == [2, 5, 9]
    for aircraft_id, (waypoints, regions) in paths.items():
        np.testing.assert_array_equal(back[aircraft_id][0], waypoints)
        np.testing.assert_array_equal(back[aircraft_id][1], regions)
    empty = v.check_paths(paths_to_msg(1.0, 4, 2, 'fast', {}, {3: 'no route'}), LIMITS)
    assert empty.paths == {} and empty.revision == 4


def test_a_path_of_a_user_guidance_with_a_non_region_waypoint_passes():
    from uam_interfaces.msg import FlightPaths
    msg = _with(FlightPaths(revision=1), aircraft_ids=[3], waypoint_counts=[3],
                waypoints=[0, 0, 500, 120, 0, 500, 400, 0, 500], region_ids=[-1])
    assert 3 in v.check_paths(msg, LIMITS).paths


@SETTINGS
@given(st.integers(0, 10_000), st.integers(0, 10_000), st.integers(0, 20_000),
       st.floats(0, 100))
def test_guidance_status_steps_and_revisions(traffic_step, step, revision, gap_s):
    msg = GuidanceStatus(step=step, revision=revision)
    assert v.check_guidance_status(msg) is msg
    try:
        useful = v.check_status_step(step, revision, traffic_step, 50, gap_s)
    except v.Rejected as rejection:
        allowed = v.MAX_STEP_GAP + v.MAX_STEPS_PER_WALL_S * gap_s
        assert (step < traffic_step - v.MAX_STEP_GAP or step - traffic_step > allowed
                or revision > max(50, step + 2) + v.MAX_REVISION_GAP), rejection
        return
    assert useful == (step >= traffic_step)


def test_guidance_status_far_future_stale_and_absurd_revisions_are_rejected():
    with pytest.raises(v.Rejected, match=v.FUTURE_STEP):
        v.check_status_step(10**9, 3, 20, 3)
    with pytest.raises(v.Rejected, match=v.STALE_STEP):
        v.check_status_step(0, 3, 500, 3)
    with pytest.raises(v.Rejected, match=v.BAD_VALUE):
        v.check_status_step(20, 10**6, 20, 3)
    assert v.check_status_step(400, 402, 400, 25)      # a guidance that joined at step 400
    assert v.check_status_step(19, 3, 20, 3) is False        # passed: dropped silently
    assert v.check_status_step(21, 4, 20, 3) is True


AIRSPACE_MUTATIONS = {
    'other rings': (lambda m: setattr(m, 'rings', 3) or m, v.GEOMETRY_MISMATCH),
    'other radius': (lambda m: setattr(m, 'region_radius_m', 300.0) or m, v.GEOMETRY_MISMATCH),
    'region missing': (lambda m: setattr(m, 'regions', list(m.regions)[:-1]) or m,
                       v.LENGTH_MISMATCH),
    'ids shuffled': (lambda m: setattr(m.regions[0], 'id', 5) or m, v.UNKNOWN_ID),
    'moved centre': (lambda m: setattr(m.regions[2].centre, 'x', 1e5) or m,
                     v.GEOMETRY_MISMATCH),
    'nan capacity': (lambda m: setattr(m.regions[1], 'critical_accumulation', float('nan'))
                     or m, v.NON_FINITE),
    'negative capacity': (lambda m: setattr(m.regions[1], 'critical_accumulation', -1.0) or m,
                          v.BAD_VALUE),
    'zero speed': (lambda m: setattr(m.regions[1], 'max_speed_mps', 0.0) or m, v.BAD_VALUE),
    'extra layer': (lambda m: setattr(m, 'layers', list(m.layers) * 2) or m,
                    v.GEOMETRY_MISMATCH),
}


@SETTINGS
@given(st.sampled_from(sorted(AIRSPACE_MUTATIONS)))
def test_malformed_airspace_is_rejected_with_its_reason(mutation):
    msg = airspace_to_msg(AIRSPACE)
    assert v.check_airspace(msg, AIRSPACE) is msg
    mutate, reason = AIRSPACE_MUTATIONS[mutation]
    with pytest.raises(v.Rejected) as caught:
        v.check_airspace(mutate(msg), AIRSPACE)
    assert caught.value.reason == reason


@SETTINGS
@given(st.text(max_size=20), st.integers(0, 255), st.integers(0, 2**32 - 1),
       st.integers(0, 2**32 - 1), st.lists(st.text(max_size=10), max_size=3))
def test_participants_are_rejected_unless_well_formed(node, role, index, count, senders):
    msg = Participant(node=node, role=role, host_index=index, host_count=count,
                      command_senders=senders)
    try:
        v.check_participant(msg)
    except v.Rejected as rejection:
        assert rejection.reason == v.BAD_VALUE
        return
    assert node.startswith('/') and role in v.ROLES
    if role == Participant.ROLE_AVOIDANCE:
        assert index < count and all(s.startswith('/') for s in senders)


@SETTINGS
@given(st.lists(st.integers(-5, 40), max_size=5), st.lists(st.integers(0, 9), max_size=4),
       st.floats(allow_nan=True, allow_infinity=True))
def test_service_requests_are_rejected_unless_valid(regions, subcells, capacity):
    n = AIRSPACE.n_regions
    closed = SetRegionClosed.Request(region_ids=regions, closed=True, subcells=subcells)
    good_regions = bool(regions) and all(0 <= r < n for r in regions) and \
        len(set(regions)) == len(regions)
    good_subcells = all(s <= 5 for s in subcells) and len(set(subcells)) == len(subcells)
    if good_regions and good_subcells:
        assert v.check_set_region_closed(closed, n) == (regions, subcells)
    else:
        with pytest.raises(v.Rejected):
            v.check_set_region_closed(closed, n)
    request = SetRegionCapacity.Request(region_ids=regions, critical_accumulation=capacity)
    if good_regions and np.isfinite(capacity) and 0 <= capacity <= v.MAX_CRITICAL_ACCUMULATION:
        assert v.check_set_region_capacity(request, n) == (regions, capacity)
    else:
        with pytest.raises(v.Rejected):
            v.check_set_region_capacity(request, n)


@SETTINGS
@given(st.tuples(*[FINITE_OR_NOT] * 3), st.tuples(*[FINITE_OR_NOT] * 3),
       st.integers(0, 3), st.integers(0, 2**32 - 1))
def test_submitted_flights_are_rejected_unless_plausible(origin, destination, aircraft_id,
                                                         nanosec):
    plan = FlightPlan(aircraft_id=aircraft_id, origin=Point(x=origin[0], y=origin[1],
                                                            z=origin[2]),
                      destination=Point(x=destination[0], y=destination[1], z=destination[2]),
                      departure_time=Time(sec=10, nanosec=nanosec))
    try:
        o, d, departure_s = v.check_submit_flight(SubmitFlight.Request(plan=plan), LIMITS)
    except v.Rejected as rejection:
        assert rejection.reason in v.REASONS
        return
    assert aircraft_id == 0 and nanosec < 10**9
    assert np.isfinite(o).all() and np.isfinite(d).all() and np.linalg.norm(d - o) >= 1.0
    assert departure_s >= 10.0


# -- stateful checks --------------------------------------------------------------------------

def _traffic(step, ids, arrived=()):
    ids = np.array(ids, dtype=np.int64)
    positions = np.column_stack([ids * 10.0, ids * 0.0, ids * 0.0 + 500.0])
    msg = traffic_to_msg(step, float(step), 1.0, ids, positions, positions * 0.0,
                         ids * 0, list(arrived), np.zeros((len(arrived), 3)) + 500.0)
    return v.check_traffic(msg, LIMITS)


def test_traffic_sequence_new_repeat_stale_future_missing():
    seq = v.TrafficSequence()
    assert seq.admit(_traffic(5, [1, 2, 3]), 0.0) == v.NEW
    assert seq.admit(_traffic(5, [1, 2, 3]), 0.1) == v.REPEAT
    with pytest.raises(v.Rejected, match=v.CONFLICT):
        seq.admit(_traffic(5, [1, 2]), 0.1)                  # step 5 again, but other content
    with pytest.raises(v.Rejected, match=v.STALE_STEP):
        seq.admit(_traffic(4, [1, 2, 3]), 0.2)
    with pytest.raises(v.Rejected, match=v.MISSING_IDS):
        seq.admit(_traffic(6, [1, 3]), 0.2)                  # 2 left out without arriving
    with pytest.raises(v.Rejected, match=v.UNKNOWN_ID):
        seq.admit(_traffic(6, [1, 2, 3], arrived=[9]), 0.2)
    with pytest.raises(v.Rejected, match=v.FUTURE_STEP):
        seq.admit(_traffic(10**9, [1, 2, 3]), 0.2)
    assert seq.admit(_traffic(6, [1, 3, 4], arrived=[2]), 0.3) == v.NEW
    assert seq.admit(_traffic(9, [4]), 0.4) == v.NEW          # steps lost: no missing check
    assert seq.admit(_traffic(9 + v.MAX_STEP_GAP + 1000, [4]), 2.0) == v.NEW  # was stopped 1.6 s


def test_a_sectors_traffic_may_gain_and_lose_aircraft_at_its_borders():
    seq = v.TrafficSequence(partial=True)
    assert seq.admit(_traffic(5, [1, 2, 3]), 0.0) == v.NEW
    assert seq.admit(_traffic(6, [1, 3, 7]), 0.1) == v.NEW      # 2 left, 7 came in
    assert seq.admit(_traffic(7, [3], arrived=[9]), 0.2) == v.NEW   # an arrival elsewhere
    with pytest.raises(v.Rejected, match=v.STALE_STEP):
        seq.admit(_traffic(6, [1, 3, 7]), 0.3)
    with pytest.raises(v.Rejected, match=v.CONFLICT):
        seq.admit(_traffic(7, [3, 4]), 0.3)


def _handover(agents, step=4, host_index=1, host_count=2):
    from uam_common.conversions import handover_to_msg
    return handover_to_msg(step, float(step), host_index, host_count, agents)


def test_handover_checks_the_sender_and_every_path():
    path = np.array([[0.0, 0.0, 500.0], [300.0, 0.0, 500.0], [600.0, 10.0, 500.0]])
    checked = v.check_handover(_handover({7: (path, 3), 2: (path[1:], 0)}), LIMITS, 2)
    assert checked.step == 4 and checked.host_index == 1
    assert sorted(checked.agents) == [2, 7]
    np.testing.assert_array_equal(checked.agents[7][0], path)
    assert checked.agents[7][1] == 3 and checked.agents[2][1] == 0
    with pytest.raises(v.Rejected, match=v.BAD_VALUE):
        v.check_handover(_handover({7: (path, 3)}, host_count=3), LIMITS, 2)
    with pytest.raises(v.Rejected, match=v.BAD_VALUE):
        v.check_handover(_handover({7: (path, 3)}, host_index=2), LIMITS, 2)
    nan = path.copy()
    nan[1, 0] = float('nan')
    with pytest.raises(v.Rejected, match=v.NON_FINITE):
        v.check_handover(_handover({7: (nan, 3)}), LIMITS, 2)
    single = _handover({7: (path[:2], 3)})
    single.agents[0].waypoints = array.array('d', path[0].tolist())
    single.agents[0].region_ids = array.array('i', [])
    with pytest.raises(v.Rejected, match=v.TOO_FEW_WAYPOINTS):
        v.check_handover(single, LIMITS, 2)
    far = path + [1e7, 0.0, 0.0]
    with pytest.raises(v.Rejected):
        v.check_handover(_handover({7: (far, 3)}), LIMITS, 2)


def test_command_owners_by_sector_take_the_owner_of_each_aircrafts_position():
    owners = v.CommandOwners()
    _announce(owners, '/h0', 0, 2, ['/uam/avoidance/h0'])
    _announce(owners, '/h1', 1, 2, ['/uam/avoidance/h1'])
    live = {'/uam/avoidance/h0', '/uam/avoidance/h1'}
    west = {3: 0, 4: 0, 5: 1}

    def host_of(ids):
        return np.array([west.get(int(i), -1) for i in ids])
    assert owners.check('/uam/avoidance/h0', np.array([3, 4]), live, host_of=host_of)
    with pytest.raises(v.Rejected, match=v.NOT_OWNER):
        owners.check('/uam/avoidance/h0', np.array([3, 5]), live, host_of=host_of)
    with pytest.raises(v.Rejected, match=v.NOT_OWNER):       # not in the open step
        owners.check('/uam/avoidance/h1', np.array([8]), live, host_of=host_of)


def _announce(owners, node, index, count, senders, incarnation=1):
    return owners.announce(Participant(node=node, role=Participant.ROLE_AVOIDANCE,
                                       incarnation=incarnation, host_index=index,
                                       host_count=count, command_senders=senders))


def test_command_owners_accept_only_the_owning_publishing_host():
    owners = v.CommandOwners(relays=['/relay'])
    _announce(owners, '/h0', 0, 2, ['/uam/avoidance/h0'])
    _announce(owners, '/h1', 1, 2, ['/uam/avoidance/h1'])
    live = {'/uam/avoidance/h0', '/uam/avoidance/h1'}
    assert owners.check('/uam/avoidance/h0', np.array([0, 2, 4]), live).host_index == 0
    with pytest.raises(v.Rejected, match=v.NOT_OWNER):
        owners.check('/uam/avoidance/h0', np.array([0, 3]), live)
    with pytest.raises(v.Rejected, match=v.UNKNOWN_SENDER):
        owners.check('/intruder', np.array([0]), live | {'/intruder'})    # not announced
    with pytest.raises(v.Rejected, match=v.UNKNOWN_SENDER):
        owners.check('/uam/avoidance/h0', np.array([0]), {'/uam/avoidance/h1'})   # not in graph
    # where the middleware names the publisher (newer rclpy), it must be the sender or a relay
    with pytest.raises(v.Rejected, match=v.SENDER_MISMATCH):
        owners.check('/uam/avoidance/h0', np.array([0]), live, publisher_node='/intruder')
    assert owners.check('/uam/avoidance/h0', np.array([0]), live, publisher_node='/relay')
    assert owners.check('/uam/avoidance/h0', np.array([0]), {'/relay'})   # relayed (graph)
    # a restarted host replaces its predecessor's senders
    _announce(owners, '/h0', 0, 2, ['/uam/avoidance/h0b'], incarnation=2)
    with pytest.raises(v.Rejected, match=v.UNKNOWN_SENDER):
        owners.check('/uam/avoidance/h0', np.array([0]), live)
    # one Node per aircraft: a sender named after an aircraft commands that aircraft only
    _announce(owners, '/h1', 1, 2, ['/uam/aircraft/a3/avoidance', '/uam/aircraft/a5/avoidance'])
    agents = {'/uam/aircraft/a3/avoidance', '/uam/aircraft/a5/avoidance'}
    assert owners.check('/uam/aircraft/a3/avoidance', np.array([3]), agents)
    with pytest.raises(v.Rejected, match=v.NOT_OWNER):
        owners.check('/uam/aircraft/a3/avoidance', np.array([3, 5]), agents)


def test_rejection_counts_say_when_a_kind_is_new():
    counts = v.RejectionCounts()
    assert counts.add('/uam/traffic', v.NON_FINITE)
    assert not counts.add('/uam/traffic', v.NON_FINITE)
    assert counts.add('/uam/commands', v.NON_FINITE)
    assert counts.total == 3
    assert counts.as_dict() == {'/uam/commands': {v.NON_FINITE: 1},
                                '/uam/traffic': {v.NON_FINITE: 2}}


def test_reported_rejections_keep_a_restarted_nodes_earlier_counts():
    reported = v.ReportedRejections()
    reported.update('/h0', [('/uam/traffic', v.NON_FINITE, 2), ('/uam/paths', v.NON_FINITE, 1)])
    reported.update('/h0', [('/uam/traffic', v.NON_FINITE, 3), ('/uam/paths', v.NON_FINITE, 1)])
    assert reported.rows('/h0') == [('/uam/paths', v.NON_FINITE, 1),
                                    ('/uam/traffic', v.NON_FINITE, 3)]
    reported.update('/h0', [])                       # restarted: its heartbeat starts from zero
    reported.update('/h0', [('/uam/traffic', v.STALE_STEP, 1)])
    assert reported.rows('/h0') == [('/uam/paths', v.NON_FINITE, 1),
                                    ('/uam/traffic', v.NON_FINITE, 3),
                                    ('/uam/traffic', v.STALE_STEP, 1)]
    reported.update('/h1', [('/uam/traffic', v.NON_FINITE, 1)])
    assert reported.nodes() == ['/h0', '/h1']
    assert reported.rows('/h1') == [('/uam/traffic', v.NON_FINITE, 1)]
