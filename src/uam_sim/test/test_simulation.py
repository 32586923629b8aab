"""Simulator core: step order, conservation, determinism, command misses, guidance vs baseline."""

import copy
import pathlib

import numpy as np
import pytest

from uam_sim import batch
from uam_sim.scenario import load_scenario, scenario_from_dict
from uam_sim.simulation import ACTIVE, ARRIVED, InProcessController, SCHEDULED, Simulation

CONFIG = pathlib.Path(__file__).resolve().parents[3] / 'config' / 'scenarios'

SMALL = {
    'seed': 5, 'duration_s': 240.0, 'dim': 2, 'strategy': 'baseline',
    'demand': {'inflow': [
        {'name': f'R{o}_R{d}', 'origin': {'region': o, 'spread_m': 150.0},
         'destination': {'region': d, 'spread_m': 150.0}, 'rate_per_s': 0.08, 'end_s': 120.0}
        for o, d in ((13, 7), (7, 13), (16, 10), (10, 16))]},
}


def small(**changes):
    data = copy.deepcopy(SMALL)
    data.update(changes)
    return scenario_from_dict(data, source='<small>')


def test_conservation_and_arrivals_leave_the_traffic():
    sim = Simulation(small())
    controller = InProcessController(sim.scenario, sim.airspace)
    n = len(sim.flights)
    assert n > 20
    previously_arrived = set()
    while not sim.done:
        traffic = sim.begin_step()
        ids = traffic.ids
        assert np.all(np.diff(ids) > 0)                       # sorted, no duplicates
        assert not set(ids.tolist()) & previously_arrived     # arrived aircraft never return
        assert np.all(sim.status[ids] == ACTIVE)
        if len(traffic.spawned):
            controller.on_spawn(traffic.spawned, sim.flights.origins[traffic.spawned],
                                sim.flights.destinations[traffic.spawned])
        commands, _ = controller.commands(traffic)
        arrived = sim.end_step(ids, commands)
        controller.on_arrivals(arrived)
        assert set(arrived.tolist()) <= set(ids.tolist())
        previously_arrived |= set(arrived.tolist())
        counts = np.bincount(sim.status, minlength=3)
        assert counts.sum() == n
        assert counts[ARRIVED] == len(previously_arrived)
        assert not any(controller.agents.has(i) for i in arrived)
    # Departures ended at 120 s, so by 240 s nothing is still scheduled.
    assert np.count_nonzero(sim.status == SCHEDULED) == 0
    final = np.flatnonzero(sim.status == ARRIVED)
    dist = np.linalg.norm(sim.positions[final] - sim.flights.destinations[final], axis=1)
    assert np.all(dist <= sim.scenario.aircraft.arrival_radius_m)


def test_first_step_spawns_at_origin_with_zero_velocity_and_direct_path():
    scenario = small(demand={'flights': [
        {'origin_m': [-600.0, 0.0, 500.0], 'destination_m': [600.0, 0.0, 500.0],
         'departure_s': 0.0},
        {'origin_m': [0.0, -600.0, 500.0], 'destination_m': [0.0, 600.0, 500.0],
         'departure_s': 2.5}]})
    sim = Simulation(scenario)
    controller = InProcessController(scenario, sim.airspace)
    traffic = sim.begin_step()
    assert traffic.ids.tolist() == [0] and traffic.spawned.tolist() == [0]
    np.testing.assert_array_equal(traffic.positions[0], [-600.0, 0.0, 500.0])
    np.testing.assert_array_equal(traffic.velocities[0], 0.0)
    controller.on_spawn(traffic.spawned, sim.flights.origins[:1], sim.flights.destinations[:1])
    np.testing.assert_array_equal(controller.agents.path(0), [[-600, 0, 500], [600, 0, 500]])
    commands, _ = controller.commands(traffic)
    # Alone: the command is v_max toward the destination; the kinematics follow it exactly.
    np.testing.assert_allclose(commands[0], [20.0, 0.0, 0.0], atol=1e-9)
    sim.end_step(traffic.ids, commands)
    expected_x = -600.0 + 20.0 * 1.0 - 20.0 * (1 - np.exp(-5.0)) / 5.0
    assert sim.positions[0, 0] == pytest.approx(expected_x)
    for _k in (1, 2):
        assert sim.begin_step().ids.tolist() == [0]       # the second flight departs at 2.5 s
        sim.end_step([0], [[20.0, 0.0, 0.0]])
    assert sim.begin_step().ids.tolist() == [0, 1]


def test_missing_command_keeps_the_last_one_and_is_counted():
    scenario = small(demand={'flights': [
        {'origin_m': [-600.0, 0.0, 500.0], 'destination_m': [600.0, 0.0, 500.0]},
        {'origin_m': [0.0, -600.0, 500.0], 'destination_m': [0.0, 600.0, 500.0]}]})
    sim = Simulation(scenario)
    sim.begin_step()
    sim.end_step([0, 1], [[10.0, 0, 0], [0, 10.0, 0]])
    sim.begin_step()
    sim.end_step([0], [[10.0, 0, 0]])                       # aircraft 1 missed its command
    assert sim.command_misses == 1
    np.testing.assert_array_equal(sim.last_commands[1], [0, 10.0, 0])
    assert sim.velocities[1, 1] > 9.9
    sim.begin_step()
    with pytest.raises(ValueError, match='not active'):
        sim.end_step([0, 7], [[0, 0, 0], [0, 0, 0]])


def test_departure_waits_while_origin_is_occupied():
    scenario = small(demand={'departure_clearance_m': 100.0, 'flights': [
        {'origin_m': [0.0, 0.0, 500.0], 'destination_m': [600.0, 0.0, 500.0]},
        {'origin_m': [30.0, 0.0, 500.0], 'destination_m': [-600.0, 0.0, 500.0]}]})
    sim = Simulation(scenario)
    assert sim.begin_step().ids.tolist() == [0]             # 1 waits: 0 is 30 m away
    for _ in range(20):
        sim.end_step(sim.active_ids, np.tile([20.0, 0, 0], (len(sim.active_ids), 1)))
        traffic = sim.begin_step()
        if 1 in traffic.ids:
            break
    assert 1 in traffic.ids
    assert np.linalg.norm(sim.positions[0] - sim.flights.origins[1]) >= 100.0
    assert sim.summary()['mean_departure_delay_s'] > 0


@pytest.mark.parametrize('strategy', ['baseline', 'guidance'])
def test_same_seed_same_run_bit_for_bit(strategy):
    a = batch.run(small(duration_s=120.0), strategy=strategy, out_dir=None, progress=False)
    b = batch.run(small(duration_s=120.0), strategy=strategy, out_dir=None, progress=False)
    for key in ('traj_id', 'traj_pos', 'region_accumulation', 'flight_min_separation_m'):
        assert np.array_equal(a.timeseries[key], b.timeseries[key])
    c = batch.run(small(duration_s=120.0), strategy=strategy, seed=6, out_dir=None,
                  progress=False)
    assert not np.array_equal(a.timeseries['flight_origins_m'],
                              c.timeseries['flight_origins_m'])


def test_guidance_beats_baseline_above_capacity_over_three_seeds():
    scenario = load_scenario(CONFIG / 'plus_2d_over_capacity.yaml')
    figures = {}
    for strategy in ('baseline', 'guidance'):
        runs = [batch.run(scenario, strategy=strategy, seed=seed, out_dir=None,
                          progress=False).metrics for seed in (1, 2, 3)]
        figures[strategy] = {key: np.mean([r[key] for r in runs]) for key in (
            'average_min_separation_m', 'average_travel_speed_mps', 'los_events')}
    assert figures['guidance']['average_min_separation_m'] > \
        figures['baseline']['average_min_separation_m']
    assert figures['guidance']['average_travel_speed_mps'] > \
        figures['baseline']['average_travel_speed_mps']
    assert figures['guidance']['los_events'] < figures['baseline']['los_events']


def test_scheduled_no_fly_zone_empties_the_closed_regions():
    scenario = load_scenario(CONFIG / 'no_fly_zone.yaml')
    data = scenario.to_dict()
    data['duration_s'] = 600.0
    data['demand']['inflow'][0]['end_s'] = 600.0
    data['closures'] = [{'regions': [0, 1, 4], 'start_s': 250.0, 'end_s': 600.0}]
    result = batch.run(scenario_from_dict(data, source='<nfz>'), out_dir=None, progress=False)
    series = result.timeseries
    closed = series['region_accumulation'][:, [0, 1, 4]].sum(axis=1)
    time_s = series['time_s']
    before = closed[(time_s >= 100) & (time_s < 250)].mean()
    during = closed[(time_s >= 330) & (time_s < 600)].mean()
    assert before > 0.5
    assert during < 0.1 * before


@pytest.mark.parametrize('n_due', [5, 300])
def test_clearance_conflicts_equals_the_sequential_rule(n_due):
    """Vectorised departure clearance == checking the due flights one by one against the
    active aircraft and the ones cleared before them (small sets brute force, large ones via
    k-d tree pairs).
    """
    from uam_sim.simulation import clearance_conflicts
    rng = np.random.default_rng(n_due)
    occupied = np.c_[rng.uniform(0, 3000, (60, 2)), np.full(60, 500.0)]
    origins = np.c_[rng.uniform(0, 3000, (n_due, 2)), np.full(n_due, 500.0)]
    origins[1::2] = origins[::2][:len(origins[1::2])] + [30.0, 0.0, 0.0]   # due-due conflicts
    clearance = 100.0
    expected, cleared = [], occupied
    for origin in origins:
        offset = cleared - origin
        wait = bool(np.min(np.einsum('ij,ij->i', offset, offset)) < clearance ** 2)
        expected.append(wait)
        if not wait:
            cleared = np.vstack([cleared, origin])
    got = clearance_conflicts(occupied, origins, clearance)
    np.testing.assert_array_equal(got, expected)
    assert 0 < got.sum() < n_due
    # Nobody airborne: of two departures 30 m apart the first goes, the second waits.
    np.testing.assert_array_equal(clearance_conflicts(np.zeros((0, 3)), origins[:2], 100.0),
                                  [False, True])


@pytest.mark.parametrize('charges', [True, False])
def test_waiting_aircraft_pay_the_hover_power_for_their_departure_delay(charges):
    from uam_sim import energy
    scenario = small(energy_charges_waiting=charges,
                     demand={'departure_clearance_m': 100.0, 'flights': [
                         {'origin_m': [0.0, 0.0, 500.0], 'destination_m': [600.0, 0.0, 500.0]},
                         {'origin_m': [30.0, 0.0, 500.0],
                          'destination_m': [-600.0, 0.0, 500.0]}]})
    sim = Simulation(scenario)
    controller = InProcessController(sim.scenario, sim.airspace)
    while not sim.done:
        sim.step(controller)
    delay = sim.activation_time_s - sim.flights.departure_s
    assert delay[0] == 0.0 and delay[1] > 0
    series = sim.metrics.timeseries()
    np.testing.assert_allclose(series['flight_waiting_s'], delay)
    assert series['waiting'].sum() == delay[1]
    # The same flights without the term: the difference is P_V for every second waited.
    reference = Simulation(small(energy_charges_waiting=False,
                                 demand=scenario.to_dict()['demand']))
    controller = InProcessController(reference.scenario, reference.airspace)
    while not reference.done:
        reference.step(controller)
    extra = sim.metrics.energy_kwh - reference.metrics.energy_kwh
    expected = delay * energy.safadi_vertical_power_w() / 3.6e6 if charges else 0 * delay
    np.testing.assert_allclose(extra, expected, atol=1e-15)
    assert sim.summary()['energy_charges_waiting'] is charges


def test_completion_window_counts_arrivals_of_the_plateau_without_stopping_early():
    scenario = small(stop_when_all_arrived=False, metrics={'completion_window_s': [60.0, 200.0]})
    run = batch.run(scenario, out_dir=None, progress=False)
    arrivals = run.timeseries['flight_arrival_time_s']
    expected = np.count_nonzero((arrivals > 60.0) & (arrivals <= 200.0))
    assert run.metrics['sim_time_s'] == 240.0                  # ran its whole duration
    assert run.metrics['trips_completed_in_window'] == expected > 0
    assert run.metrics['window_trip_completion_rate_per_s'] == pytest.approx(expected / 140.0)



def keep_airborne_scenario(aircraft, strategy='baseline', rate_per_s=0.08, **keep):
    """SMALL over 400 s with a closed-loop demand of ``aircraft`` besides its streams."""
    demand = copy.deepcopy(SMALL['demand'])
    for stream in demand['inflow']:
        stream['rate_per_s'] = rate_per_s
    return small(strategy=strategy, duration_s=400.0,
                 demand={**demand, 'keep_airborne': {'aircraft': aircraft, **keep}})


def run_counting_the_fleet(scenario):
    """(simulation after the run, airborne + waiting aircraft after each step's departures)."""
    sim = Simulation(scenario)
    controller = InProcessController(scenario, sim.airspace)
    fleet = []
    while not sim.done:
        traffic = sim.begin_step()
        fleet.append(len(traffic.ids) + len(sim._waiting))
        if len(traffic.spawned):
            controller.on_spawn(traffic.spawned, sim.flights.origins[traffic.spawned],
                                sim.flights.destinations[traffic.spawned])
        commands, _ = controller.commands(traffic)
        controller.on_arrivals(sim.end_step(traffic.ids, commands))
    return sim, np.array(fleet)


@pytest.mark.parametrize('strategy', ['baseline', 'guidance'])
def test_keep_airborne_alone_holds_the_fleet_at_its_size(strategy):
    scenario = keep_airborne_scenario(12, strategy, rate_per_s=0.0)
    sim, fleet = run_counting_the_fleet(scenario)
    assert np.all(fleet == 12), fleet
    assert sim.step_index == scenario.n_steps          # the fleet never runs dry
    assert sim.n_arrived > 12 and len(sim.flights) == 12 + sim.n_arrived
    # Every refill is a trip of one of the streams: inside the airspace, a stream's index.
    assert np.all(sim.airspace.is_inside(sim.flights.origins))
    assert np.all(sim.airspace.is_inside(sim.flights.destinations))
    assert set(sim.flights.stream.tolist()) <= set(range(4))
    assert len(set(sim.flights.stream.tolist())) == 4   # equal weights: every stream drawn
    trips = np.linalg.norm(sim.flights.destinations - sim.flights.origins, axis=1)
    assert trips.min() > sim.scenario.aircraft.arrival_radius_m


def test_keep_airborne_tops_up_the_scheduled_demand_and_leaves_it_unchanged():
    plain = Simulation(small(duration_s=400.0))
    sim, fleet = run_counting_the_fleet(keep_airborne_scenario(6, streams=['R13_R7']))
    scheduled = len(plain.flights)
    np.testing.assert_array_equal(sim.flights.origins[:scheduled], plain.flights.origins)
    np.testing.assert_array_equal(sim.flights.departure_s[:scheduled],
                                  plain.flights.departure_s)
    assert np.all(fleet >= 6)
    refills = sim.flights.stream[scheduled:]
    assert len(refills) > 0 and set(refills.tolist()) == {0}   # only the named stream
    again, _ = run_counting_the_fleet(keep_airborne_scenario(6, streams=['R13_R7']))
    np.testing.assert_array_equal(again.flights.origins, sim.flights.origins)   # same seed


def test_keep_airborne_errors_name_the_key():
    from uam_sim.scenario import estimate_run_cost, ScenarioError
    with pytest.raises(ScenarioError, match=r'demand\.keep_airborne\.streams: expected names '
                       r'of demand\.inflow streams .*got \'nowhere\''):
        keep_airborne_scenario(5, streams=['nowhere'])
    with pytest.raises(ScenarioError, match=r'demand\.keep_airborne\.aircraft'):
        keep_airborne_scenario(0)
    with pytest.raises(ScenarioError, match=r'demand\.keep_airborne\.aircrafts'):
        keep_airborne_scenario(5, aircrafts=3)
    # The cost estimate counts the fleet for the whole run.
    cost = estimate_run_cost(keep_airborne_scenario(500, rate_per_s=0.0))
    assert cost.aircraft_steps >= 500 * 400
