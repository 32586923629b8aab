"""Planner interface: path structure, altitudes, methods, bad input."""

import numpy as np
import pytest

from uam_common.airspace import Airspace, AirspaceConfig, LayerConfig
from uam_guidance.planner import make_planner, PlannedPath, PlanResult


@pytest.fixture
def air():
    return Airspace(AirspaceConfig())


def test_unknown_method_and_parameter_named(air):
    with pytest.raises(ValueError, match='known: direct, fast, exhaustive, predictive, '
                                         'exhaustive_predictive'):
        make_planner('astar', air)
    with pytest.raises(ValueError, match='horizon'):
        make_planner('fast', air, horizon=3)


def test_fast_path_structure(air):
    o = np.array([air.centres[13] + [10, 5, 0], air.centres[16] + [-20, 0, 0]])
    d = np.array([air.centres[7] + [0, 30, 0], air.centres[10]])
    result = make_planner('fast', air).plan(np.array([4, 9]), o, d)
    assert isinstance(result, PlanResult) and not result.failures
    assert set(result.paths) == {4, 9}
    for aid, row in ((4, 0), (9, 1)):
        path = result.paths[aid]
        assert isinstance(path, PlannedPath)
        assert path.waypoints.shape == (path.region_ids.size + 2, 3)
        np.testing.assert_array_equal(path.waypoints[0], o[row])
        np.testing.assert_array_equal(path.waypoints[-1], d[row])
        np.testing.assert_allclose(path.waypoints[1:-1], air.centres[path.region_ids])
    np.testing.assert_array_equal(result.paths[4].region_ids, [4, 0, 1])
    assert result.cost_s > 0 and result.plan_ms > 0


def test_same_and_adjacent_region_have_no_intermediate_waypoint(air):
    o = np.array([air.centres[0] + [10, 0, 0], air.centres[0] + [10, 0, 0]])
    d = np.array([air.centres[0] + [-50, 40, 0], air.centres[1]])
    result = make_planner('fast', air).plan(np.array([1, 2]), o, d)
    for aid in (1, 2):
        assert result.paths[aid].waypoints.shape == (2, 3)
        assert result.paths[aid].region_ids.size == 0


def test_adjacent_regions_detour_when_straight_leg_cuts_a_closed_cell(air):
    # R1 and R2 are adjacent; R0 and R8 are the common neighbours. Points near the far corners
    # make the straight leg cut through R0, which is closed.
    air.set_region_closed([0])
    o = air.centres[1] + [-0.4 * 250, -0.45 * 250, 0]
    d = air.centres[2] + [-0.8 * 250, 0.1 * 250, 0]
    assert air.segment_cuts_closed(o[None], d[None])[0]
    path = make_planner('fast', air).plan([0], o[None], d[None]).paths[0]
    assert not air.segment_cuts_closed(path.waypoints[:-1], path.waypoints[1:]).any()


def test_closed_cell_of_another_layer_does_not_cut_a_leg():
    # As above, but in the two-layer network with the hexagon above R0 (R19) closed and R0
    # open: the lower-layer leg crosses open airspace and flies straight.
    air = Airspace(AirspaceConfig.two_layer())
    air.set_region_closed([19])
    o = air.centres[1] + [-0.4 * 250, -0.45 * 250, 0]
    d = air.centres[2] + [-0.8 * 250, 0.1 * 250, 0]
    assert not air.segment_cuts_closed(o[None], d[None])[0]
    assert air.segment_cuts_closed(o[None] + [0, 0, 200], d[None] + [0, 0, 200])[0]
    path = make_planner('fast', air).plan([0], o[None], d[None]).paths[0]
    assert path.waypoints.shape == (2, 3)
    air.set_region_closed([0])
    path = make_planner('fast', air).plan([0], o[None], d[None]).paths[0]
    assert path.waypoints.shape == (3, 3)


def test_altitude_interpolated_within_band():
    air = Airspace(AirspaceConfig(layers=(LayerConfig(500, 400, 600),)))
    o = np.array([[*air.centres[13, :2], 420.0]])
    d = np.array([[*air.centres[7, :2], 580.0]])
    path = make_planner('fast', air).plan([0], o, d).paths[0]
    z = path.waypoints[:, 2]
    assert np.all(np.diff(z) > 0)
    # Evenly spaced waypoints along a straight corridor: z rises linearly with distance.
    np.testing.assert_allclose(z, np.linspace(420, 580, z.size), atol=1e-9)
    flat = Airspace(AirspaceConfig())
    p2 = make_planner('fast', flat).plan([0], np.array([[*flat.centres[13, :2], 500.0]]),
                                         np.array([[*flat.centres[7, :2], 500.0]])).paths[0]
    np.testing.assert_allclose(p2.waypoints[:, 2], 500.0)


def test_two_layer_path_climbs_through_a_tube():
    air = Airspace(AirspaceConfig.two_layer())
    o = np.array([[*air.centres[13, :2], 400.0]])
    d = np.array([[*air.centres[7, :2], 600.0]])
    path = make_planner('fast', air).plan([3], o, d).paths[3]
    regions = path.region_ids.tolist()
    assert (10 in regions and 29 in regions) or (16 in regions and 35 in regions)
    z = path.waypoints[1:-1, 2]
    layer = air.region_layer[path.region_ids]
    np.testing.assert_allclose(z[layer == 0], 400.0)
    np.testing.assert_allclose(z[layer == 1], 600.0)


def test_direct_baseline(air):
    o = np.array([air.centres[13], [5000.0, 0, 500]])
    d = np.array([air.centres[7], air.centres[0]])
    result = make_planner('direct', air).plan(np.array([0, 1]), o, d)
    np.testing.assert_array_equal(result.paths[0].waypoints, [o[0], d[0]])
    assert 1 in result.failures and 'aircraft 1' in result.failures[1]
    assert result.cost_s > 0


@pytest.mark.parametrize('method', ['fast', 'exhaustive', 'predictive'])
def test_bad_input_excluded_and_named_others_planned(method, air):
    air.set_region_closed([0])
    air.set_subcells_closed(2, [3])
    good_o, good_d = air.centres[13] + [5, 5, 0], air.centres[7] + [5, 5, 0]
    cases = {
        10: ([3000.0, 0.0, 500.0], good_d, 'origin (3000.0, 0.0, 500.0) m is outside'),
        11: (good_o, [0.0, 0.0, 800.0], 'destination (0.0, 0.0, 800.0) m is outside'),
        12: (air.centres[0] + [10, 0, 0], good_d, 'closed region R0'),
        13: (good_o, air.centres[0], 'closed region R0'),
        14: (air.centres[2] + [-60, 0, 0], good_d, 'closed sub-cell 3 of region R2'),
        15: ([np.nan, 0.0, 500.0], good_d, 'not a finite point'),
    }
    ids = [1, 2] + list(cases)
    origins = [good_o, air.centres[10]] + [c[0] for c in cases.values()]
    dests = [good_d, air.centres[16]] + [c[1] for c in cases.values()]
    result = make_planner(method, air).plan(np.array(ids), np.array(origins), np.array(dests))
    assert set(result.paths) == {1, 2}
    assert set(result.failures) == set(cases)
    for aid, (_, _, text) in cases.items():
        assert f'aircraft {aid}' in result.failures[aid]
        assert text in result.failures[aid], result.failures[aid]


def test_no_open_path_and_duplicates_reported(air):
    air.set_region_closed([1, 2, 3, 4, 5, 6])
    o = np.array([air.centres[0], air.centres[10], air.centres[7]])
    d = np.array([air.centres[13], air.centres[16], air.centres[13]])
    result = make_planner('fast', air).plan(np.array([5, 6, 5]), o, d)
    assert 'no open path' in result.failures[5] and 'aircraft 5' in result.failures[5]
    assert set(result.paths) == {6}
    with pytest.raises(ValueError, match='shape'):
        make_planner('fast', air).plan(np.array([1, 2]), o, d)


def test_allow_closed_origin_routes_the_aircraft_out(air):
    air.set_region_closed([0, 1, 4])
    o = np.array([air.centres[0] + [20, 0, 0]])
    d = np.array([air.centres[7]])
    strict = make_planner('fast', air).plan([0], o, d)
    assert 0 in strict.failures
    lenient = make_planner('fast', air, allow_closed_origin=True).plan([0], o, d)
    path = lenient.paths[0]
    assert not {0, 1, 4} & set(path.region_ids.tolist())


def test_empty_fleet(air):
    result = make_planner('fast', air).plan(np.zeros(0, dtype=int), np.zeros((0, 3)),
                                            np.zeros((0, 3)))
    assert result.paths == {} and result.failures == {} and result.cost_s == 0.0


def test_cache_reused_until_status_changes(air):
    planner = make_planner('fast', air)
    o, d = air.centres[[13, 12]], air.centres[[7, 8]]
    first = planner.plan(np.array([0, 1]), o, d)
    second = planner.plan(np.array([0, 1]), o + [3, 0, 0], d)
    assert first.stats['cache_misses'] == 2 and second.stats['cache_hits'] == 2
    air.set_region_closed([0])
    third = planner.plan(np.array([0, 1]), o, d)
    assert third.stats['cache_misses'] == 2
    assert 0 not in third.paths[0].region_ids.tolist()


def test_origin_inside_a_tube_completes_the_vertical_move():
    air = Airspace(AirspaceConfig.two_layer())
    o = np.array([[*air.centres[10, :2] + [5.0, -3.0], 520.0],
                  [*air.centres[16, :2], 430.0],
                  [*air.centres[0, :2], 500.0]])          # between bands, not in a tube
    d = np.array([air.centres[26], air.centres[14], air.centres[20]])
    result = make_planner('fast', air).plan(np.array([1, 2, 3]), o, d)
    assert set(result.paths) == {1, 2} and 'in no layer band' in result.failures[3]
    up = result.paths[1]
    np.testing.assert_allclose(up.waypoints[1], [*o[0, :2], 600.0])
    assert up.region_ids[0] == 29 and 29 not in up.region_ids[1:].tolist()
    down = result.paths[2]
    np.testing.assert_allclose(down.waypoints[1], [*o[1, :2], 400.0])
    assert down.region_ids[0] == 16
    assert down.waypoints.shape[0] == down.region_ids.size + 2


def test_two_layer_prediction_arrives_through_tubes():
    from uam_guidance.prediction import predict_trajectories
    air = Airspace(AirspaceConfig.two_layer())
    o = air.centres[[13, 7, 12]]
    d = air.centres[[26, 32, 19 + 18]]
    result = make_planner('fast', air).plan(np.arange(3), o, d)
    pred = predict_trajectories(air, [result.paths[i].waypoints for i in range(3)])
    assert pred.arrived.all()


def _scattered_ods(air, n, seed):
    """OD pairs of n aircraft between distinct ring-2 regions, off the centroids [m]."""
    rng = np.random.default_rng(seed)
    ring2 = np.arange(7, 19)
    o_reg = rng.choice(ring2, n, replace=False)
    d_reg = np.array([(r - 7 + 6) % 12 + 7 for r in o_reg])       # the opposite end
    jitter = np.c_[rng.uniform(-60, 60, (n, 2)), np.zeros(n)]
    return air.centres[o_reg] + jitter, air.centres[d_reg] - jitter


@pytest.mark.parametrize('n_cr', [None, 10.0])
def test_exhaustive_predictive_is_the_alg2_optimum_by_brute_force(n_cr):
    import itertools

    from uam_guidance.prediction import predict_trajectories
    air = Airspace(AirspaceConfig(critical_accumulation=n_cr))
    ids = np.arange(4)
    o, d = _scattered_ods(air, 4, seed=7)
    planner = make_planner('exhaustive_predictive', air)
    result = planner.plan(ids, o, d)
    assert result.stats['complete'] and not result.failures
    # Every joint choice of the candidates, each scored by the 4D prediction.
    table = planner._candidate_table(ids, o, d, {})
    lists = [[planner._waypoints(o[row][None], d[row][None], c.waypoints,
                                 c.waypoint_regions)[0]
              for c in planner._candidates_of(table, i)] for i, row in enumerate(table['rows'])]
    costs = [predict_trajectories(air, [lists[i][k] for i, k in enumerate(choice)]).total_cost_s
             for choice in itertools.product(*[range(len(c)) for c in lists])]
    assert len(costs) > 20                            # a real search, not a single candidate
    assert result.stats['predicted_cost_s'] == pytest.approx(min(costs), rel=1e-12)
    chosen = predict_trajectories(air, [result.paths[i].waypoints for i in ids]).total_cost_s
    assert chosen == pytest.approx(min(costs), rel=1e-12)
    # At most every leaf and the two starting points; with a mild speed rule (N_cr = 10) the
    # free-flow bound cuts nearly every subtree.
    assert result.stats['evaluations'] <= len(costs) + 2
    if n_cr is not None:
        assert result.stats['evaluations'] < len(costs) / 4
    fast = make_planner('fast', air).plan(ids, o, d)
    assert predict_trajectories(air, [fast.paths[i].waypoints for i in ids]).total_cost_s \
        >= min(costs) - 1e-9


def test_exhaustive_predictive_budget_returns_the_best_incumbent(air):
    from uam_guidance.prediction import predict_trajectories
    ids = np.arange(5)
    o, d = _scattered_ods(air, 5, seed=3)
    result = make_planner('exhaustive_predictive', air, max_evaluations=2).plan(ids, o, d)
    assert not result.stats['complete'] and result.stats['evaluations'] == 2
    fast = make_planner('fast', air).plan(ids, o, d)
    fast_cost = predict_trajectories(air, [fast.paths[i].waypoints for i in ids]).total_cost_s
    assert result.stats['predicted_cost_s'] <= fast_cost + 1e-9
