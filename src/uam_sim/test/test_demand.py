"""Demand: reproducible schedules, Poisson counts, spawn separation, places inside."""

import copy
import dataclasses

import numpy as np
import pytest

from uam_common.airspace import Airspace
from uam_sim.demand import _EndpointSampler, cumulative_rate, generate_flights, poisson_departures
from uam_sim.scenario import scenario_from_dict

BASE = {
    'seed': 11, 'duration_s': 600.0, 'dim': 3,
    'airspace': {'layers': [{'z_m': 500.0, 'z_min_m': 450.0, 'z_max_m': 550.0}]},
    'demand': {'inflow': [
        {'name': 'ramp', 'origin': {'region': 13, 'spread_m': 150.0},
         'destination': {'region': 7, 'spread_m': 150.0},
         'profile': [[0, 0.0], [300, 0.4], [600, 0.0]]},
        {'name': 'burst', 'origin': {'region': 16, 'spread_m': 200.0},
         'destination': {'region': 10, 'spread_m': 200.0}, 'count': 8, 'departure_s': 30.0},
        {'name': 'uniform', 'origin': {'regions': 'all', 'spread_m': 216.0},
         'destination': {'regions': 'all', 'spread_m': 216.0}, 'count': 30,
         'departure_s': [0.0, 500.0], 'min_trip_m': 800.0}],
        'flights': [{'origin_m': [0.0, 0.0, 500.0], 'destination_m': [433.0, 0.0, 460.0],
                     'departure_s': 30.0}]},
}


def scenario(**changes):
    data = copy.deepcopy(BASE)
    data.update(changes)
    return scenario_from_dict(data, source='<demand>')


def test_same_seed_same_schedule_bit_for_bit():
    a = generate_flights(scenario())
    b = generate_flights(scenario())
    for field in ('ids', 'origins', 'destinations', 'departure_s', 'stream'):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    c = generate_flights(scenario(), seed=12)
    assert not np.array_equal(a.origins[:10], c.origins[:10])


def test_schedule_shape_order_and_places():
    s = scenario()
    flights = generate_flights(s)
    airspace = Airspace(s.airspace)
    assert np.array_equal(flights.ids, np.arange(len(flights)))
    assert np.all(np.diff(flights.departure_s) >= 0)
    assert airspace.is_inside(flights.origins).all()
    assert airspace.is_inside(flights.destinations).all()
    assert np.all((flights.origins[:, 2] >= 450) & (flights.origins[:, 2] <= 550))
    assert np.count_nonzero(flights.stream == 1) == 8
    assert np.count_nonzero(flights.stream == 2) == 30
    explicit = np.flatnonzero(flights.stream == -1)
    assert len(explicit) == 1
    assert np.array_equal(flights.destinations[explicit[0]], [433.0, 0.0, 460.0])
    # Ties at t = 30 s: the burst (stream 1) before the explicit flight.
    at_30 = np.flatnonzero(flights.departure_s == 30.0)
    assert list(flights.stream[at_30]) == [1] * 8 + [-1]
    uniform = flights.stream == 2
    trips = np.linalg.norm(flights.destinations[uniform] - flights.origins[uniform], axis=1)
    assert np.all(trips >= 800.0)


@pytest.mark.parametrize('spread_m', [216.0, 400.0])
def test_sampled_places_are_those_contains_point_accepts(spread_m, monkeypatch):
    """Spread within a hexagon's inscribed disc: the points are accepted without a lookup;
    wider: the lookup rejects the tries that leave the airspace. Either way every point drawn
    is one the airspace contains.
    """
    s = scenario()
    airspace = Airspace(s.airspace)
    endpoint = dataclasses.replace(s.demand.inflow[2].origin, spread_m=spread_m)
    lookups = []
    real = airspace.contains_point

    def counted(x, y, z):
        lookups.append(real(x, y, z))
        return lookups[-1]

    monkeypatch.setattr(airspace, 'contains_point', counted)
    sampler = _EndpointSampler(endpoint, airspace, s.dim)
    rng = np.random.default_rng(5)
    points = np.array([sampler.sample(rng) for _ in range(2000)])
    monkeypatch.undo()
    assert airspace.is_inside(points).all()
    assert np.all((points[:, 2] >= 450) & (points[:, 2] <= 550))
    if spread_m <= airspace.deep_inside_m:
        assert lookups == []
    else:
        assert lookups.count(False) > 0 and lookups.count(True) > 0


def test_simultaneous_departures_are_spread_apart():
    flights = generate_flights(scenario())
    burst = flights.origins[flights.stream == 1]
    gaps = np.linalg.norm(burst[:, None] - burst[None], axis=2)[np.triu_indices(8, 1)]
    assert gaps.min() >= 100.0      # 2 r_s


def test_cumulative_rate_and_poisson_mean():
    profile = ((0.0, 0.0), (300.0, 0.4), (600.0, 0.0))
    assert cumulative_rate(profile, np.array([600.0]))[0] == pytest.approx(120.0)
    assert cumulative_rate(profile, np.array([150.0]))[0] == pytest.approx(0.5 * 150 * 0.2)
    counts = [len(poisson_departures(profile, np.random.default_rng(s))) for s in range(200)]
    # Poisson(120): the mean of 200 draws is within 4 standard errors (sqrt(120/200) = 0.77).
    assert abs(np.mean(counts) - 120.0) < 4 * 0.775
    times = np.concatenate([poisson_departures(profile, np.random.default_rng(s))
                            for s in range(50)])
    # Triangular rate: Lambda(150) / Lambda(600) = 15 / 120 of the departures before 150 s.
    assert abs(np.mean(times < 150.0) - 0.125) < 0.02
