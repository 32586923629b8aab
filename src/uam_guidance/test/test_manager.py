"""GuidanceManager: replan triggers and the closure schedule."""

import math

import numpy as np
import pytest

from uam_common.airspace import Airspace, AirspaceConfig
from uam_guidance.manager import Closure, GuidanceManager
from uam_guidance.planner import make_planner


@pytest.fixture
def air():
    return Airspace(AirspaceConfig())


def _manager(air, **kwargs):
    return GuidanceManager(air, make_planner('fast', air), **kwargs)


def test_first_update_plans_from_current_positions(air):
    m = _manager(air)
    m.add_flights([1, 2], air.centres[[13, 16]], air.centres[[7, 10]])
    assert m.update(0.0, np.zeros(0, dtype=int), np.zeros((0, 3))) is None   # nobody airborne
    pos = air.centres[[13, 16]] + [10.0, 0, 0]
    result = m.update(1.0, np.array([1, 2]), pos)
    assert result is not None and set(result.paths) == {1, 2}
    np.testing.assert_array_equal(result.paths[1].waypoints[0], pos[0])
    np.testing.assert_array_equal(result.paths[2].waypoints[-1], air.centres[10])
    assert m.revision == 1
    assert m.update(2.0, np.array([1, 2]), pos) is None
    assert m.revision == 1


def test_period_trigger(air):
    m = _manager(air, replan_period_s=60.0)
    m.add_flights([1], air.centres[[13]], air.centres[[7]])
    assert m.update(0.0, [1], air.centres[[13]]) is not None
    assert m.update(59.0, [1], air.centres[[4]]) is None
    result = m.update(60.0, [1], air.centres[[4]])
    assert result is not None and 'period' in m.replan_reasons
    np.testing.assert_array_equal(result.paths[1].waypoints[0], air.centres[4])
    assert m.revision == 2


def test_new_flights_trigger_and_its_switch(air):
    m = _manager(air, replan_period_s=1000.0)
    m.add_flights([1], air.centres[[13]], air.centres[[7]])
    m.update(0.0, [1], air.centres[[13]])
    m.add_flights([2], air.centres[[16]], air.centres[[10]])
    result = m.update(1.0, [1, 2], air.centres[[13, 16]])
    assert result is not None and 'new flights' in m.replan_reasons
    # A known flight that becomes active later (departure) also gets a path at once.
    m.add_flights([3], air.centres[[12]], air.centres[[18]])
    m.update(2.0, [1, 2], air.centres[[13, 16]])
    assert m.update(3.0, [1, 2], air.centres[[13, 16]]) is None
    result = m.update(4.0, [1, 2, 3], air.centres[[13, 16, 12]])
    assert result is not None and 'aircraft without path' in m.replan_reasons

    off = _manager(Airspace(AirspaceConfig()), replan_period_s=100.0,
                   replan_on_new_flights=False)
    off.add_flights([1], air.centres[[13]], air.centres[[7]])
    off.update(0.0, [1], air.centres[[13]])
    off.add_flights([2], air.centres[[16]], air.centres[[10]])
    assert off.update(1.0, [1, 2], air.centres[[13, 16]]) is None
    assert off.update(100.0, [1, 2], air.centres[[13, 16]]) is not None


def test_request_trigger(air):
    m = _manager(air, replan_period_s=1000.0)
    m.add_flights([1], air.centres[[13]], air.centres[[7]])
    m.update(0.0, [1], air.centres[[13]])
    assert m.update(1.0, [1], air.centres[[13]]) is None
    m.request_replan()
    assert m.update(2.0, [1], air.centres[[13]]) is not None
    assert m.replan_reasons == ['request']
    assert m.update(3.0, [1], air.centres[[13]]) is None


def test_paper_closure_schedule_r0_r1_r4(air):
    closure = Closure(region_ids=(0, 1, 4), start_s=2400.0, end_s=3000.0)
    m = _manager(air, replan_period_s=10000.0, closures=[closure])
    m.add_flights([1], air.centres[[13]], air.centres[[7]])
    first = m.update(0.0, [1], air.centres[[13]])
    assert 0 in first.paths[1].region_ids.tolist()
    assert m.update(2399.0, [1], air.centres[[13]]) is None
    during = m.update(2400.0, [1], air.centres[[13]])
    assert during is not None and 'airspace status' in m.replan_reasons
    assert air.closed_regions[[0, 1, 4]].all()
    assert not {0, 1, 4} & set(during.paths[1].region_ids.tolist())
    assert m.update(2999.0, [1], air.centres[[13]]) is None
    after = m.update(3000.0, [1], air.centres[[13]])
    assert after is not None and not air.closed_regions.any()
    assert 0 in after.paths[1].region_ids.tolist()


def test_closure_does_not_reopen_foreign_closures_and_subcells(air):
    air.set_region_closed([1])                  # e.g. by the no-fly-zone service
    m = _manager(air, closures=[Closure((0, 1), 10.0, 20.0),
                                Closure((5,), 10.0, 20.0, subcells=(0, 1))])
    m.add_flights([1], air.centres[[13]], air.centres[[16]])
    m.update(10.0, [1], air.centres[[13]])
    assert air.closed_regions[[0, 1]].all() and air.closed_subcells[5, :2].all()
    m.update(20.0, [1], air.centres[[13]])
    assert not air.closed_regions[0] and air.closed_regions[1]
    assert not air.closed_subcells.any()


def test_unknown_active_aircraft_and_failures_do_not_loop(air):
    m = _manager(air)
    m.add_flights([1, 2], air.centres[[13, 16]], np.array([air.centres[7], [9e3, 0, 500]]))
    result = m.update(0.0, [1, 2, 7], air.centres[[13, 16, 10]])
    assert set(result.paths) == {1}
    assert 'aircraft 2' in result.failures[2] and 'no flight plan' in result.failures[7]
    assert m.update(1.0, [1, 2, 7], air.centres[[13, 16, 10]]) is None
    m.remove_flights([1])
    assert 1 not in m.paths


def test_closure_validation(air):
    with pytest.raises(ValueError, match='start_s < end_s'):
        Closure((0,), 10.0, 5.0)
    with pytest.raises(ValueError, match='subcells'):
        Closure((0,), 0.0, 5.0, subcells=(7,))
    with pytest.raises(ValueError, match=r'closures\[0\]: region id 40'):
        _manager(air, closures=[Closure((40,), 0.0, 1.0)])


def _fleet(air, n, seed):
    rng = np.random.default_rng(seed)
    regions = rng.integers(0, air.n_regions, (n, 2))
    regions[:, 1] = np.where(regions[:, 1] == regions[:, 0], (regions[:, 0] + 9) % 19,
                             regions[:, 1])
    return air.centres[regions[:, 0]], air.centres[regions[:, 1]]


def test_incremental_plans_new_flights_against_the_others_paths(air):
    origins, destinations = _fleet(air, 30, 1)
    ids = np.arange(30)
    inc = _manager(air, replan_period_s=1e6, replan_scope='incremental')
    inc.add_flights(ids[:25], origins[:25], destinations[:25])
    first = inc.update(0.0, ids[:25], origins[:25])
    assert len(first.paths) == 25 and first.stats['replan_scope'] == 'all'
    before = {i: inc.paths[i] for i in range(25)}
    inc.add_flights(ids[25:], origins[25:], destinations[25:])
    second = inc.update(1.0, ids, origins)
    assert set(second.paths) == set(range(25, 30))
    assert second.stats['replan_scope'] == 'incremental'
    assert second.stats['background_aircraft'] == 25
    assert all(inc.paths[i] is before[i] for i in range(25))      # kept as they were
    # The new flights see the others: planned alone they may choose differently, and planned
    # against the background their choice is Alg. 4 continued from the first 25.
    from uam_guidance.search import greedy_search, priority_order
    full = make_planner('fast', air)
    table = full._candidate_table(ids, origins, destinations, {})
    order = priority_order(origins, destinations, ids)
    first_25 = [i for i in order if i < 25]
    continued = first_25 + [i for i in order if i >= 25]
    choice, _ = greedy_search(np.array(continued), table['cand_regions'], table['cand_dist'],
                              table['n_cand'], air.critical_accumulation.copy(),
                              air.max_speed_mps)
    for i in range(25, 30):
        cand = full._candidates_of(table, i)[choice[i]]
        np.testing.assert_array_equal(inc.paths[i].region_ids, cand.waypoint_regions)


def test_incremental_status_change_replans_only_the_touched_aircraft(air):
    m = _manager(air, replan_period_s=1e6, replan_scope='incremental')
    # 1: R13 -> R7 across R0; 2: R10 -> R9 nowhere near R0's column.
    m.add_flights([1, 2], air.centres[[13, 10]], air.centres[[7, 9]])
    m.update(0.0, [1, 2], air.centres[[13, 10]])
    assert 0 in m.paths[1].region_ids.tolist()
    kept = m.paths[2]
    air.set_region_closed([0])
    result = m.update(1.0, [1, 2], air.centres[[13, 10]])
    assert 'airspace status' in m.replan_reasons and set(result.paths) == {1}
    assert 0 not in m.paths[1].region_ids.tolist() and m.paths[2] is kept
    # the periodic replan still plans everyone
    m.replan_period_s = 10.0
    assert set(m.update(20.0, [1, 2], air.centres[[13, 10]]).paths) == {1, 2}


def test_incremental_needs_a_background_planner(air):
    with pytest.raises(ValueError, match='incremental'):
        GuidanceManager(air, make_planner('exhaustive', air), replan_scope='incremental')
    with pytest.raises(ValueError, match='replan_scope'):
        GuidanceManager(air, make_planner('fast', air), replan_scope='some')


def test_asynchronous_update_never_waits_and_applies_the_plan_a_step_later(air):
    import threading
    origins, destinations = _fleet(air, 20, 2)
    ids = np.arange(20)
    sync = _manager(Airspace(AirspaceConfig()), replan_period_s=1e6)
    sync.add_flights(ids, origins, destinations)
    expected = sync.update(0.0, ids, origins)
    planner = make_planner('fast', air)
    m = GuidanceManager(air, planner, replan_period_s=1e6, asynchronous=True)
    gate = threading.Event()
    plan = planner.plan

    def slow_plan(*args, **kwargs):
        gate.wait(10.0)                     # a plan that takes as long as the test wants
        return plan(*args, **kwargs)

    planner.plan = slow_plan
    m.add_flights(ids, origins, destinations)
    assert m.update(0.0, ids, origins) is None and m.busy()
    assert m.update(1.0, ids, origins + 5.0) is None           # still planning: no new job
    m.remove_flights([3])                                      # arrived meanwhile
    gate.set()
    assert m.wait(10.0)
    result = m.update(2.0, ids[ids != 3], origins[ids != 3])
    assert result is not None and not m.busy() and m.revision == 1
    assert 3 not in result.paths and 3 not in m.paths
    for i in set(range(20)) - {3}:                            # planned from the step-0 state
        np.testing.assert_array_equal(result.paths[i].waypoints, expected.paths[i].waypoints)
    m.close()


def test_asynchronous_plan_sees_a_consistent_status_snapshot(air):
    snap = air.snapshot()
    air.set_region_closed([0])
    assert air.closed_regions[0] and not snap.closed_regions[0]
    assert snap.status_version == air.status_version - 1
    assert snap.centres is air.centres                      # geometry shared


def test_a_running_asynchronous_replan_does_not_hold_the_process_up():
    """A process (e.g. the guidance node on SIGTERM) exits at once while a replan runs."""
    import subprocess
    import sys
    import time
    code = """
import time
import math

import numpy as np
from uam_common.airspace import Airspace, AirspaceConfig
from uam_guidance.manager import GuidanceManager
from uam_guidance.planner import make_planner
air = Airspace(AirspaceConfig())
planner = make_planner('fast', air)
m = GuidanceManager(air, planner, asynchronous=True)
planner.plan = lambda *a, **k: time.sleep(60)
m.add_flights([1], air.centres[[13]], air.centres[[7]])
m.update(0.0, [1], air.centres[[13]])
assert m.busy()
print('planning', flush=True)
"""
    started = time.monotonic()
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'planning' in done.stdout
    assert time.monotonic() - started < 50       # not the 60 s of the plan


@pytest.mark.parametrize('keep', [True, False])
def test_aircraft_committed_to_a_tube_keeps_its_path(keep):
    """An aircraft caught climbing in the R10-R29 tube (destination in the lower layer) keeps
    its path at the next replan, as background; without the option it is replanned and sent
    back to the lower end (the tube end of its destination's layer).
    """
    air = Airspace(AirspaceConfig.two_layer())
    m = GuidanceManager(air, make_planner('fast', air), keep_tube_commitments=keep)
    # A plans from R10 to R16 (lower layer); B is on its way through the lower layer.
    origin = np.array([*air.centres[10, :2], 400.0])
    m.add_flights([1, 2], np.array([origin, air.centres[13]]),
                  np.array([[*air.centres[16, :2], 400.0], air.centres[7]]))
    m.update(0.0, np.array([1, 2]), np.array([origin, air.centres[13]]))
    before = m.paths[1]
    # A is now between the bands inside the tube (as if its path had climbed there).
    in_tube = np.array([*air.centres[10, :2] + [5.0, 0.0], 500.0])
    m.add_flights([3], air.centres[[13]], air.centres[[7]])      # a departure: replan all
    result = m.update(1.0, np.array([1, 2, 3]), np.array([in_tube, air.centres[4],
                                                          air.centres[13]]))
    assert result is not None
    if keep:
        assert 1 not in result.paths and m.paths[1] is before
        assert result.stats['committed_aircraft'] == 1
        assert result.stats['background_aircraft'] == 1
        assert {2, 3} <= set(result.paths)
    else:
        assert 1 in result.paths and result.stats['committed_aircraft'] == 0
        # planned from the tube end whose layer is the destination's: back down first
        np.testing.assert_allclose(result.paths[1].waypoints[1, 2], 400.0)
        assert result.paths[1].region_ids[0] == 10


def test_single_layer_aircraft_are_never_committed(air):
    m = _manager(air)
    m.add_flights([1], air.centres[[13]], air.centres[[7]])
    m.update(0.0, [1], air.centres[[13]])
    m.add_flights([2], air.centres[[16]], air.centres[[10]])
    result = m.update(1.0, [1, 2], air.centres[[4, 16]])
    assert set(result.paths) == {1, 2} and result.stats['committed_aircraft'] == 0


def _straight_fleet(air, n=40, speed_mps=15.0, seed=3):
    """Flights between region centres at least 1.6 km apart, flown straight at speed_mps:
    (ids, origins, destinations, positions(t)).
    """
    rng = np.random.default_rng(seed)
    origins, destinations = [], []
    while len(origins) < n:
        a, b = rng.choice(air.n_regions, 2, replace=False)
        if np.linalg.norm(air.centres[a] - air.centres[b]) >= 1600.0:
            origins.append(air.centres[a])
            destinations.append(air.centres[b])
    o, d = np.array(origins), np.array(destinations)
    unit = (d - o) / np.linalg.norm(d - o, axis=1)[:, None]
    return np.arange(n), o, d, lambda t: o + unit * speed_mps * t


def _fly(manager, ids, positions, first_s, last_s, asynchronous=False):
    """Update every second from first_s to last_s; the replans' results (asynchronous: after
    waiting for each).
    """
    results = []
    for t in range(int(first_s), int(last_s) + 1):
        if asynchronous:
            manager.wait()
        result = manager.update(float(t), ids, positions(t))
        if result is not None:
            results.append(result)
    return results


@pytest.mark.parametrize('asynchronous', [False, True])
def test_prefetch_leaves_the_periodic_replan_nothing_to_compute_and_no_path_changed(asynchronous):
    # Straight flight at constant speed: the guess (position + velocity x time left) is exact,
    # so the periodic replan finds every pair cached; the paths equal those without prefetch.
    air = Airspace(AirspaceConfig(rings=7))
    ids, o, d, positions = _straight_fleet(air)
    runs = {}
    for lead in (0.0, 10.0):
        air = Airspace(AirspaceConfig(rings=7))
        m = GuidanceManager(air, make_planner('fast', air), prefetch_lead_s=lead,
                            asynchronous=asynchronous)
        m.add_flights(ids, o, d)
        _fly(m, ids, positions, 0, 49, asynchronous)
        assert m.prefetched_pairs == 0                 # nothing before the window
        results = _fly(m, ids, positions, 50, 62, asynchronous)
        periodic = [r for r in results if r.stats['time_s'] == 60.0]
        assert len(periodic) == 1, [r.stats['time_s'] for r in results]
        runs[lead] = (m, periodic[0])
        m.close()
    off, on = runs[0.0][1], runs[10.0][1]
    assert off.stats['cache_misses'] >= 20         # the aircraft moved on: new pairs
    assert on.stats['cache_misses'] == 0
    assert runs[10.0][0].prefetched_pairs >= off.stats['cache_misses']
    assert set(on.paths) == set(off.paths) == set(ids.tolist())
    for i in ids.tolist():
        np.testing.assert_array_equal(on.paths[i].waypoints, off.paths[i].waypoints)
        np.testing.assert_array_equal(on.paths[i].region_ids, off.paths[i].region_ids)
    assert on.cost_s == off.cost_s


def test_prefetch_spreads_its_work_over_the_lead_and_guesses_each_aircraft_once():
    air = Airspace(AirspaceConfig(rings=7))
    ids, o, d, positions = _straight_fleet(air)
    m = GuidanceManager(air, make_planner('fast', air), prefetch_lead_s=10.0,
                        replan_on_new_flights=False)
    m.add_flights(ids, o, d)
    m.update(0.0, ids, positions(0))
    computed = []
    for t in range(1, 60):
        before = m.planner.cache.prefetched
        m.update(float(t), ids, positions(t))
        computed.append(m.planner.cache.prefetched - before)
    assert not any(computed[:49])                  # t = 1..49: outside the lead
    assert sum(1 for c in computed[49:] if c) >= 5  # t = 50..59: shares, not one batch
    assert m._prefetched.contains(ids).all()


def test_prefetch_lead_is_validated(air):
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match='prefetch_lead_s'):
            _manager(air, prefetch_lead_s=bad)
