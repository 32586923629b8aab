"""Speed rule, Alg. 3 cost and the searches (Alg. 4 and exact) on the Alg. 3 cost."""

import itertools
import math

import numpy as np
import pytest

from uam_common.airspace import Airspace, AirspaceConfig
from uam_guidance.cost import (
    column_accumulation,
    joint_cost,
    mean_region_travel_distance_m,
    pass_by_matrix,
)
from uam_guidance.planner import make_planner
from uam_guidance.search import branch_and_bound, greedy_search, improve_choice, priority_order
from uam_guidance.speed_rule import inverse_sigmoid_speed, sigmoid_speed


def test_sigmoid_rule_is_eq_3_and_monotone():
    ncr, vmax = 2.2, 20.0
    n = np.arange(0, 40)
    v = sigmoid_speed(n, ncr, vmax)
    expected = np.exp(-n + ncr) / (1 + np.exp(-n + ncr)) * vmax
    np.testing.assert_allclose(v, expected, rtol=1e-12)
    assert np.all(np.diff(v) < 0)
    assert sigmoid_speed(ncr, ncr, vmax) == pytest.approx(vmax / 2)
    fine = np.linspace(0, 30, 3001)
    assert np.all(np.diff(sigmoid_speed(fine, ncr, vmax)) < 0)
    # The inverse never divides by an underflowing speed and stays finite far past capacity.
    assert np.isfinite(inverse_sigmoid_speed(5000, ncr, vmax))
    np.testing.assert_allclose(inverse_sigmoid_speed(n, ncr, vmax), 1 / v, rtol=1e-12)


def test_mean_region_distance_is_sqrt3_r():
    air = Airspace(AirspaceConfig())
    assert mean_region_travel_distance_m(air) == pytest.approx(math.sqrt(3) * 250.0)


def test_joint_cost_by_hand():
    air = Airspace(AirspaceConfig(critical_accumulation=2.0))
    regions, _ = pass_by_matrix([[0, 1], [0, 2], [3]])
    counts = column_accumulation(regions, air.n_regions)
    assert counts[0, 0] == 2 and counts[0, 3] == 1 and counts[1, 1] == 1 and counts[1, 2] == 1
    length = math.sqrt(3) * 250.0

    def t(n):
        return length * (1 + math.exp(n - 2.0)) / 20.0

    expected = 2 * t(2) + t(1) + 2 * t(1)
    assert joint_cost(air, regions) == pytest.approx(expected)
    # Explicit distances replace L.
    regions2, dist2 = pass_by_matrix([[5]], [[100.0]])
    assert joint_cost(air, regions2, dist2) == pytest.approx(100.0 * (1 + math.exp(-1)) / 20)


def _random_table(rng, n, k_max=4, m_max=5, n_regions=7):
    n_cand = rng.integers(1, k_max + 1, n)
    regions = np.full((n, k_max, m_max), -1, dtype=np.int64)
    dist = np.zeros((n, k_max, m_max))
    for i in range(n):
        for k in range(n_cand[i]):
            m = int(rng.integers(0, m_max + 1))
            regions[i, k, :m] = rng.integers(0, n_regions, m)
            dist[i, k, :m] = rng.uniform(200, 500, m)
    ncr = rng.uniform(0.5, 3.0, n_regions)
    vmax = np.full(n_regions, 20.0)
    return regions, dist, n_cand, ncr, vmax


def _cost(regions, dist, choice, ncr, vmax):
    n = regions.shape[0]
    reg = regions[np.arange(n), choice]
    d = dist[np.arange(n), choice]
    counts = column_accumulation(reg, ncr.size)
    total = 0.0
    for i in range(n):
        for j in range(reg.shape[1]):
            if reg[i, j] >= 0:
                r = reg[i, j]
                total += d[i, j] * (1 + math.exp(counts[j, r] - ncr[r])) / vmax[r]
    return total


@pytest.mark.parametrize('seed', range(8))
def test_greedy_is_alg4_and_exact_matches_enumeration(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 6))
    regions, dist, n_cand, ncr, vmax = _random_table(rng, n)
    order = rng.permutation(n).astype(np.int64)
    choice, total = greedy_search(order, regions, dist, n_cand, ncr, vmax)
    # Alg. 4 literally: for each aircraft in order, evaluate J of the prefix for each candidate.
    fixed = {}
    for i in order:
        costs = []
        for k in range(n_cand[i]):
            trial = {**fixed, int(i): k}
            rows = sorted(trial)
            costs.append(_cost(regions[rows], dist[rows], np.array([trial[r] for r in rows]),
                               ncr, vmax))
        fixed[int(i)] = int(np.argmin(costs))
    assert [fixed[i] for i in range(n)] == choice.tolist()
    assert total == pytest.approx(_cost(regions, dist, choice, ncr, vmax), rel=1e-9)
    # Exact: branch and bound equals brute-force enumeration.
    best = min(_cost(regions, dist, np.array(c), ncr, vmax)
               for c in itertools.product(*[range(k) for k in n_cand]))
    exact, exact_cost, _, complete = branch_and_bound(order, regions, dist, n_cand, ncr, vmax,
                                                      choice, total, 10 ** 7, True)
    assert complete
    assert exact_cost == pytest.approx(best, rel=1e-9)
    assert _cost(regions, dist, exact, ncr, vmax) == pytest.approx(best, rel=1e-9)
    plain, plain_cost, nodes, _ = branch_and_bound(order, regions, dist, n_cand, ncr, vmax,
                                                   choice, total, 10 ** 7, False)
    assert plain_cost == pytest.approx(best, rel=1e-9)
    assert exact_cost <= total
    # Best-response sweeps never increase J and never beat the exact optimum.
    better, better_cost, _ = improve_choice(order, choice, regions, dist, n_cand, ncr, vmax, 5)
    assert better_cost == pytest.approx(_cost(regions, dist, better, ncr, vmax), rel=1e-9)
    assert better_cost <= total * (1 + 1e-12)
    assert better_cost >= best * (1 - 1e-9)


def test_priority_is_ascending_od_distance_then_id():
    o = np.zeros((4, 3))
    d = np.array([[300.0, 0, 0], [100, 0, 0], [300, 0, 0], [200, 0, 0]])
    np.testing.assert_array_equal(priority_order(o, d, np.array([9, 5, 2, 7])), [1, 3, 2, 0])


def _random_points(air, rng, n):
    pts = []
    while len(pts) < n:
        p = np.c_[rng.uniform(-1100, 1100, (100, 2)), np.full(100, 500.0)]
        pts.extend(p[air.is_inside(p)].tolist())
    return np.array(pts[:n])


@pytest.mark.parametrize('seed', range(12))
def test_exhaustive_never_worse_than_fast(seed):
    air = Airspace(AirspaceConfig())
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 8))
    o, d = _random_points(air, rng, n), _random_points(air, rng, n)
    fast = make_planner('fast', air).plan(np.arange(n), o, d)
    exact = make_planner('exhaustive', air).plan(np.arange(n), o, d)
    assert exact.stats['complete']
    assert exact.cost_s <= fast.cost_s
    assert set(exact.paths) == set(fast.paths) == set(range(n))


def test_exhaustive_and_fast_equal_for_one_aircraft():
    air = Airspace(AirspaceConfig())
    rng = np.random.default_rng(7)
    for _ in range(20):
        o, d = _random_points(air, rng, 1), _random_points(air, rng, 1)
        fast = make_planner('fast', air).plan([0], o, d)
        exact = make_planner('exhaustive', air).plan([0], o, d)
        assert exact.cost_s == fast.cost_s
        np.testing.assert_array_equal(exact.paths[0].waypoints, fast.paths[0].waypoints)


def test_exhaustive_finds_better_than_greedy_somewhere():
    """On congested instances the exact search must sometimes beat Alg. 4 (else it is idle)."""
    air = Airspace(AirspaceConfig())
    rng = np.random.default_rng(3)
    better = 0
    for _ in range(25):
        n = 8
        o, d = _random_points(air, rng, n), _random_points(air, rng, n)
        fast = make_planner('fast', air).plan(np.arange(n), o, d)
        exact = make_planner('exhaustive', air).plan(np.arange(n), o, d)
        better += exact.cost_s < fast.cost_s * (1 - 1e-9)
    assert better >= 1
