"""GuidanceManager: replan triggers and the closure schedule."""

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
