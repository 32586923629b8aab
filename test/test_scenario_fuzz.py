"""Bad scenarios: every key of the schema fuzzed (hypothesis), and the cases found by hand.

Each input must give one clear error line (a ScenarioError naming the file and the key; exit 2
from ``uam run`` and ``uam batch``) or a scenario that runs right: finite, within its cost
limits, and a simulation that steps without an exception and keeps every aircraft finite and
within its speed bound. Never a traceback, never NaN, infinity or an absurd value accepted
silently, never hours of computing without a word.
"""

import copy
import math
import pathlib
import subprocess
import sys

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest
import yaml

from uam_sim.scenario import (
    estimate_run_cost,
    Limits,
    load_scenario,
    Scenario,
    scenario_from_dict,
    ScenarioError,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]
SOURCE = 'fuzz.yaml'

# Every key of the schema, each set to a valid value (2D; a 3D twin below).
FULL_2D = {
    'name': 'fuzz', 'description': 'every key', 'seed': 3, 'dt_s': 1.0, 'duration_s': 120.0,
    'dim': 2, 'strategy': 'guidance', 'stop_when_all_arrived': True,
    'record_trajectories': True, 'energy_model': 'safadi',
    'airspace': {'rings': 2, 'region_radius_m': 250.0, 'critical_accumulation': 8.0,
                 'max_speed_mps': 20.0,
                 'layers': [{'z_m': 500.0, 'z_min_m': 500.0, 'z_max_m': 500.0}]},
    'aircraft': {'safety_radius_m': 50.0, 'detection_radius_m': 200.0, 'max_speed_mps': 20.0,
                 'time_horizon_s': 5.0, 'max_neighbors': 16, 'control_gain_per_s': 5.0,
                 'arrival_radius_m': 50.0, 'waypoint_capture_radius_m': 100.0},
    'guidance': {'planner': 'fast', 'replan_period_s': 60.0, 'replan_on_new_flights': True,
                 'planner_params': {'max_candidates': 4, 'improvement_passes': 0}},
    'demand': {
        'min_spawn_separation_m': 100.0, 'departure_clearance_m': 100.0,
        'inflow': [
            {'name': 'rate', 'origin': {'region': 13, 'spread_m': 100.0},
             'destination': {'region': 7, 'spread_m': 100.0}, 'rate_per_s': 0.05,
             'start_s': 0.0, 'end_s': 60.0, 'min_trip_m': 100.0},
            {'name': 'profile', 'origin': {'regions': [16, 17]},
             'destination': {'regions': 'all', 'layer': 0},
             'profile': [[0.0, 0.0], [30.0, 0.05], [60.0, 0.0]]},
            {'name': 'count', 'origin': {'point_m': [800.0, -400.0, 500.0]},
             'destination': {'point_m': [-800.0, 400.0, 500.0]}, 'count': 3,
             'departure_s': [0.0, 20.0]}],
        'flights': [{'origin_m': [0.0, -800.0, 500.0], 'destination_m': [0.0, 800.0, 500.0],
                     'departure_s': 5.0}]},
    'closures': [{'regions': [0], 'start_s': 30.0, 'end_s': 90.0, 'subcells': [0, 1]}],
    'measurement': {'centre_m': [0.0, 0.0], 'radius_m': 400.0},
    'metrics': {'window_s': 60.0},
    'limits': {'max_aircraft_steps': 2.0e7, 'max_steps': 1.0e6, 'max_flights': 2.0e5},
}
FULL_3D = copy.deepcopy(FULL_2D)
FULL_3D.update(dim=3, strategy='exhaustive')
FULL_3D['airspace'].update(layers=[{'z_m': 400.0, 'z_min_m': 350.0, 'z_max_m': 450.0},
                                   {'z_m': 600.0, 'z_min_m': 550.0, 'z_max_m': 650.0}],
                           tubes=[[10, 29]])
FULL_3D['guidance']['planner_params'] = {'max_nodes': 1000, 'prune': True}
FULL_3D['demand']['inflow'][0]['origin']['z_m'] = 420.0
FULL_3D['demand']['inflow'][2]['origin']['point_m'] = [800.0, -400.0, 400.0]
FULL_3D['demand']['inflow'][2]['destination']['point_m'] = [-800.0, 400.0, 600.0]
FULL_3D['demand']['flights'][0].update(origin_m=[0.0, -800.0, 380.0],
                                       destination_m=[0.0, 800.0, 620.0])


def key_paths(node, prefix=()):
    """Every path (tuple of keys and list indices) in a nested dict/list, leaves and inner."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    for key, value in items:
        path = prefix + (key,)
        out.append(path)
        out.extend(key_paths(value, path))
    return out


PATHS = sorted(set(key_paths(FULL_2D)) | set(key_paths(FULL_3D)), key=repr)

NUMBERS = st.one_of(
    st.integers(min_value=-10 ** 20, max_value=10 ** 20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 2, 5, 19, 2000, 10 ** 9, 10 ** 12, 10 ** 400, 0.0, -0.0, 1e-7,
                     1e-6, 0.5, 1e9, 1e300, -1e300, math.nan, math.inf, -math.inf]))
VALUES = st.one_of(
    st.none(), st.booleans(), NUMBERS, st.text(max_size=12),
    st.sampled_from(['fast', 'direct', 'exhaustive', 'baseline', 'all', 'zeng2019', '../x',
                     '', 'two_layer']),
    st.lists(NUMBERS, max_size=4), st.lists(st.lists(NUMBERS, max_size=3), max_size=3),
    st.dictionaries(st.sampled_from(['region', 'regions', 'point_m', 'z_m', 'x', 'spread_m']),
                    NUMBERS, max_size=2))


def mutate(base, path, action, value):
    data = copy.deepcopy(base)
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    if action == 'delete':
        if isinstance(parent, dict):
            del parent[last]
        else:
            parent.pop(last)
    elif action == 'unknown' and isinstance(parent, dict):
        parent[f'{last}_typo'] = value
    else:
        parent[last] = value
    return data


def assert_one_clear_line(error):
    message = str(error)
    assert message.startswith(f'{SOURCE}: '), message
    assert '\n' not in message and len(message) < 600, message
    assert 'Traceback' not in message


def numbers_in(node):
    if isinstance(node, dict):
        for value in node.values():
            yield from numbers_in(value)
    elif isinstance(node, (list, tuple)):
        for value in node:
            yield from numbers_in(value)
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield node


def assert_runs_right(scenario: Scenario, steps=15):
    """An accepted scenario: finite, within its limits, and it steps right in-process."""
    from uam_sim.simulation import InProcessController, Simulation
    assert all(math.isfinite(float(x)) for x in numbers_in(scenario.to_dict()))
    cost = estimate_run_cost(scenario)
    limits = scenario.limits
    assert cost.steps <= limits.max_steps and cost.flights <= limits.max_flights
    assert cost.aircraft_steps <= limits.max_aircraft_steps
    if cost.flights > 3000:
        return          # within the limits, but too many flights to draw in a unit test
    sim = Simulation(scenario)
    controller = InProcessController(scenario, sim.airspace)
    v_max = scenario.aircraft.orca.max_speed_mps
    for _ in range(steps):
        if sim.done:
            break
        sim.step(controller)
        assert np.isfinite(sim.positions).all()
        speeds = np.linalg.norm(sim.velocities, axis=1)
        assert (speeds <= v_max * (1 + 1e-6) + 1e-9).all(), speeds.max()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(base=st.sampled_from([FULL_2D, FULL_3D]), path=st.sampled_from(PATHS),
       action=st.sampled_from(['replace', 'replace', 'replace', 'delete', 'unknown']),
       value=VALUES)
def test_every_key_fuzzed_gives_one_clear_error_or_a_right_run(base, path, action, value):
    try:
        data = mutate(base, path, action, value)
    except (KeyError, IndexError, TypeError):
        return          # the path does not exist in this base
    try:
        scenario = scenario_from_dict(data, source=SOURCE)
    except ScenarioError as error:
        assert_one_clear_line(error)
        return
    assert_runs_right(scenario)


def test_both_full_scenarios_are_valid_and_run():
    for base in (FULL_2D, FULL_3D):
        assert_runs_right(scenario_from_dict(copy.deepcopy(base), source=SOURCE), steps=40)


def with_value(path, value, base=FULL_2D):
    return mutate(base, path, 'replace', value)


# 180 000 flights of about two minutes each: within max_flights, about 2e7 aircraft-steps.
HOURS = mutate(mutate(with_value(('duration_s',), 3600.0), ('demand', 'inflow', 0, 'rate_per_s'),
                      'replace', 50.0), ('demand', 'inflow', 0, 'end_s'), 'replace', 3600.0)

# The cases found by hand: each must be refused with one line naming the key.
REFUSED = [
    ('nan rate in a profile', with_value(('demand', 'inflow', 1, 'profile', 1, 1), math.nan),
     'demand.inflow[1].profile[1]'),
    ('inf rate in a profile', with_value(('demand', 'inflow', 1, 'profile', 1, 1), math.inf),
     'demand.inflow[1].profile[1]'),
    ('infinite profile time', with_value(('demand', 'inflow', 1, 'profile', 2, 0), math.inf),
     'demand.inflow[1].profile[2]'),
    ('dt_s 1e-7', with_value(('dt_s',), 1e-7), 'dt_s'),
    ('rings 2000', with_value(('airspace', 'rings'), 2000), 'airspace.rings'),
    ('unknown planner_params key', with_value(('guidance', 'planner_params'), {'speed': 3}),
     'guidance.planner_params.speed'),
    ('max_speed 1e300', with_value(('aircraft', 'max_speed_mps'), 1e300),
     'aircraft.max_speed_mps'),
    ('max_neighbors 1e12', with_value(('aircraft', 'max_neighbors'), 10 ** 12),
     'aircraft.max_neighbors'),
    ('count 1e9', with_value(('demand', 'inflow', 2, 'count'), 10 ** 9), 'flights'),
    ('origin = destination', with_value(('demand', 'inflow', 2, 'destination', 'point_m'),
                                        [800.0, -400.0, 500.0]), 'demand.inflow[2].destination'),
    ('explicit flight origin = destination',
     with_value(('demand', 'flights', 0, 'destination_m'), [0.0, -800.0, 500.0]),
     'demand.flights[0].destination_m'),
    ('region_radius 1e-6', with_value(('airspace', 'region_radius_m'), 1e-6),
     'airspace.region_radius_m'),
    ('a week of 1 ms steps', mutate(with_value(('dt_s',), 1e-3), ('duration_s',), 'replace',
                                    604800.0), 'limits.max_steps'),
    ('hours of aircraft-steps', HOURS, 'limits.max_aircraft_steps'),
    ('a name that escapes the run directory', with_value(('name',), '../../etc'), 'name'),
    ('huge integer for a float', with_value(('duration_s',), 10 ** 400), 'duration_s'),
    ('closure of no region', with_value(('closures', 0, 'regions'), []), 'closures[0].regions'),
    ('negative prefetch lead', with_value(('guidance', 'prefetch_lead_s'), -1.0),
     'guidance.prefetch_lead_s'),
    ('min_trip longer than any trip', with_value(('demand', 'inflow', 0, 'min_trip_m'), 9e5),
     'demand.inflow[0].min_trip_m'),
]


@pytest.mark.parametrize('data,key', [(d, k) for _n, d, k in REFUSED],
                         ids=[n for n, _d, _k in REFUSED])
def test_cases_found_by_hand_are_refused_with_one_line(data, key):
    with pytest.raises(ScenarioError) as caught:
        scenario_from_dict(data, source=SOURCE)
    assert_one_clear_line(caught.value)
    assert key in str(caught.value), str(caught.value)


def test_a_duplicate_yaml_key_is_refused(tmp_path):
    path = tmp_path / 'dup.yaml'
    text = yaml.safe_dump(FULL_2D, sort_keys=False)
    path.write_text(text.replace('seed: 3\n', 'seed: 3\nseed: 4\n'))
    with pytest.raises(ScenarioError, match=r"line \d+: duplicate key 'seed'"):
        load_scenario(path)


def test_the_cost_limit_can_be_raised_by_the_scenario():
    data = copy.deepcopy(HOURS)
    with pytest.raises(ScenarioError, match='max_aircraft_steps'):
        scenario_from_dict(data, source=SOURCE)
    data['limits'] = {'max_aircraft_steps': 1e12, 'max_flights': 1e12}
    scenario = scenario_from_dict(data, source=SOURCE)
    assert estimate_run_cost(scenario).aircraft_steps > 2e7


def test_every_shipped_scenario_is_within_its_limits():
    # load_scenario refuses a scenario beyond its limits; the default limits bound every
    # shipped scenario (none raises them), the city included.
    for path in sorted((ROOT / 'config' / 'scenarios').glob('*.yaml')):
        assert 'limits' not in yaml.safe_load(path.read_text()), path.name
        cost = estimate_run_cost(load_scenario(path))
        assert 0 < cost.aircraft_steps <= Limits().max_aircraft_steps, (path.name, cost)
        assert 0 < cost.flights <= Limits().max_flights, (path.name, cost)


@pytest.mark.parametrize('command', ['run', 'batch'])
@pytest.mark.parametrize('name,text', [
    ('nan-rate', yaml.safe_dump(with_value(('demand', 'inflow', 1, 'profile', 1, 1), math.nan))),
    ('duplicate', yaml.safe_dump(FULL_2D, sort_keys=False).replace('seed: 3\n',
                                                                    'seed: 3\nseed: 4\n')),
    ('hours', yaml.safe_dump(HOURS)),
])
def test_the_commands_exit_2_with_one_line(tmp_path, ros_env, command, name, text):
    path = tmp_path / f'{name}.yaml'
    path.write_text(text)
    done = subprocess.run([sys.executable, '-m', 'uam_tools.cli', command, str(path), '--out',
                           str(tmp_path / 'out')], env=ros_env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and str(path) in lines[0], done.stderr
    assert 'Traceback' not in done.stdout + done.stderr
    assert not (tmp_path / 'out').exists()
