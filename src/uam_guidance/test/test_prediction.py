"""4D trajectory prediction (Alg. 2)."""

import numpy as np
import pytest

from uam_common.airspace import Airspace, AirspaceConfig
from uam_guidance.planner import make_planner
from uam_guidance.prediction import predict_trajectories


def _random_points(air, rng, n):
    pts = []
    while len(pts) < n:
        p = np.c_[rng.uniform(-1100, 1100, (100, 2)), np.full(100, 500.0)]
        pts.extend(p[air.is_inside(p)].tolist())
    return np.array(pts[:n])


@pytest.mark.parametrize('seed, n, ncr', [(0, 12, None), (1, 60, 10.0), (2, 60, 10.0)])
def test_conserves_aircraft_and_reaches_every_destination(seed, n, ncr):
    # With the Table 2 N_cr (2.2 aircraft per region) eq. 3 nearly stops dense traffic
    # (V = 20 m/s * 4e-5 at 13 aircraft), so the larger fleets get a larger N_cr.
    air = Airspace(AirspaceConfig(critical_accumulation=ncr))
    rng = np.random.default_rng(seed)
    o, d = _random_points(air, rng, n), _random_points(air, rng, n)
    plan = make_planner('fast', air).plan(np.arange(n), o, d)
    paths = [plan.paths[i].waypoints for i in range(n)]
    result = predict_trajectories(air, paths, time_step_s=1.0, horizon_s=20000.0,
                                  record_positions=True)
    assert result.arrived.all() and np.isfinite(result.arrival_time_s).all()
    np.testing.assert_allclose(result.positions[-1], d)
    arrived_before = np.array([(result.arrival_time_s < t).sum() for t in result.times_s])
    # Every aircraft is either flying (and then in exactly one region) or arrived.
    np.testing.assert_array_equal(result.n_active + arrived_before, n)
    np.testing.assert_array_equal(result.accumulation.sum(axis=1), result.n_active)
    assert result.total_cost_s == pytest.approx(result.travel_time_s.sum())


def test_single_aircraft_free_flow_time_is_length_over_speed():
    air = Airspace(AirspaceConfig(critical_accumulation=50.0))
    path = np.array([air.centres[13], air.centres[4], air.centres[3], air.centres[10]])
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    speed = 20.0 / (1 + np.exp(1 - 50.0))
    for dt in (1.0, 0.5, 3.0):
        result = predict_trajectories(air, [path], time_step_s=dt)
        assert result.arrival_time_s[0] == pytest.approx(length / speed, rel=1e-9)


def test_congestion_slows_aircraft_down():
    air = Airspace(AirspaceConfig())
    path = np.array([air.centres[13], air.centres[4], air.centres[0], air.centres[1],
                     air.centres[7]])
    alone = predict_trajectories(air, [path]).arrival_time_s[0]
    crowd = predict_trajectories(air, [path] * 8).arrival_time_s
    assert np.all(crowd > alone)


def test_horizon_gives_finite_estimate_for_unarrived():
    air = Airspace(AirspaceConfig())
    path = np.array([air.centres[13], air.centres[7]])
    result = predict_trajectories(air, [path] * 30, horizon_s=20.0)
    assert not result.arrived.any()
    assert np.all(result.travel_time_s > 20.0) and np.all(np.isfinite(result.travel_time_s))


def test_bad_paths_rejected():
    air = Airspace(AirspaceConfig())
    with pytest.raises(ValueError, match='path 1'):
        predict_trajectories(air, [np.zeros((2, 3)), np.zeros((1, 3))])


def test_predictive_planner_runs_and_is_consistent():
    air = Airspace(AirspaceConfig())
    rng = np.random.default_rng(5)
    n = 5
    o, d = _random_points(air, rng, n), _random_points(air, rng, n)
    result = make_planner('predictive', air, horizon_s=5000.0).plan(np.arange(n), o, d)
    assert set(result.paths) == set(range(n))
    again = predict_trajectories(air, [result.paths[i].waypoints for i in range(n)],
                                 horizon_s=5000.0)
    assert result.stats['predicted_cost_s'] == pytest.approx(again.total_cost_s, rel=1e-9)
