"""Scenario files: every shipped file loads; bad input names the file, the key and the need."""

import copy
import pathlib

import pytest
import yaml

from uam_sim.scenario import load_scenario, scenario_from_dict, ScenarioError, with_overrides

CONFIG = pathlib.Path(__file__).resolve().parents[3] / 'config' / 'scenarios'
FILES = sorted(CONFIG.glob('*.yaml'))

MINIMAL = {
    'seed': 4, 'duration_s': 100.0, 'dim': 2,
    'demand': {'inflow': [
        {'name': 'a', 'origin': {'region': 13}, 'destination': {'region': 7},
         'rate_per_s': 0.1},
        {'name': 'b', 'origin': {'region': 7}, 'destination': {'region': 13},
         'rate_per_s': 0.1}]},
}


def test_shipped_scenarios_exist():
    names = {p.stem for p in FILES}
    for geometry in ('plus', 'hash', 'star'):
        for band in ('2d', '3d_100', '3d_200'):
            assert f'{geometry}_{band}' in names
    for name in ('default', 'uniform_od_20', 'directional_od_20', 'two_layer', 'no_fly_zone',
                 'plus_2d_near_critical'):
        assert name in names


@pytest.mark.parametrize('path', FILES, ids=[p.stem for p in FILES])
def test_shipped_scenario_loads(path):
    scenario = load_scenario(path)
    assert scenario.name == path.stem
    assert isinstance(scenario.seed, int)
    assert scenario.source == str(path)


def test_band_geometry_of_shipped_files():
    assert load_scenario(CONFIG / 'plus_3d_100.yaml').airspace.layers[0].z_min_m == 450.0
    assert load_scenario(CONFIG / 'star_3d_200.yaml').airspace.layers[0].z_max_m == 600.0
    two = load_scenario(CONFIG / 'two_layer.yaml')
    assert two.airspace.tubes == ((10, 29), (16, 35))
    nfz = load_scenario(CONFIG / 'no_fly_zone.yaml')
    assert nfz.closures[0].region_ids == (0, 1, 4)
    assert (nfz.closures[0].start_s, nfz.closures[0].end_s) == (2400.0, 3000.0)


def test_minimal_defaults():
    scenario = scenario_from_dict(copy.deepcopy(MINIMAL), source='<minimal>')
    assert scenario.strategy == 'guidance'
    assert scenario.dt_s == 1.0
    assert scenario.aircraft.orca.safety_radius_m == 50.0
    assert scenario.aircraft.control_gain_per_s == 5.0
    assert scenario.energy_model == 'safadi'
    assert scenario.n_steps == 100


def broken(path_keys, value, delete=False):
    data = copy.deepcopy(MINIMAL)
    node = data
    for key in path_keys[:-1]:
        node = node[key]
    if delete:
        del node[path_keys[-1]]
    else:
        node[path_keys[-1]] = value
    return data


@pytest.mark.parametrize('keys, value, delete, where, expected', [
    (['seed'], None, True, 'seed', 'missing required key'),
    (['dt_s'], 'fast', False, 'dt_s', 'finite number'),
    (['seed'], 1.5, False, 'seed', 'integer'),
    (['strategy'], 'magic', False, 'strategy', "'baseline', 'guidance', 'exhaustive'"),
    (['aircraft'], {'safety_radius_m': -5.0}, False, 'aircraft.safety_radius_m', '> 0'),
    (['measurement'], {'radius_m': -1.0}, False, 'measurement.radius_m', '> 0'),
    (['demand', 'inflow', 1, 'rate_per_s'], -0.2, False, 'demand.inflow[1].rate_per_s', '>= 0'),
    (['demand', 'inflow', 0, 'origin'], {'region': 99}, False, 'demand.inflow[0].origin.region',
     'inside the airspace'),
    (['demand', 'inflow', 1, 'destination'], {'point_m': [5000.0, 0.0, 500.0]}, False,
     'demand.inflow[1].destination.point_m', 'inside the airspace'),
    (['demand', 'inflow', 0, 'origin'], None, True, 'demand.inflow[0].origin', 'missing'),
    (['dim'], 4, False, 'dim', 'one of 2, 3'),
    (['durration_s'], 5.0, False, 'durration_s', 'a known key'),
    (['demand', 'inflow', 0, 'profile'], [[0, 0.1]], False, 'demand.inflow[0]',
     'exactly one of rate_per_s, profile, count'),
    (['airspace'], {'layers': [{'z_m': 500.0, 'z_min_m': 450.0, 'z_max_m': 550.0}]}, False,
     'dim', 'dim 2 flies one flat layer'),
    (['closures'], [{'regions': [0, 40], 'start_s': 10.0, 'end_s': 20.0}], False,
     'closures[0].regions', 'region ids in 0..18'),
    (['metrics'], {'completion_window_s': [50.0, 20.0]}, False,
     'metrics.completion_window_s', '0 <= t0 < t1 <= duration_s'),
    (['metrics'], {'completion_window_s': [0.0, 1e6]}, False,
     'metrics.completion_window_s', '0 <= t0 < t1 <= duration_s'),
    (['energy_charges_waiting'], 'yes', False, 'energy_charges_waiting', 'true or false'),
    (['energy_model'], 'magic', False, 'energy_model', "'safadi_pv_throughout'"),
])
def test_bad_input_names_file_key_and_expectation(tmp_path, keys, value, delete, where,
                                                  expected):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(broken(keys, value, delete)))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(str(path))
    assert f': {where}:' in message
    assert expected in message


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('seed: [1,\n')
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(bad)
    bad.write_text('- 1\n- 2\n')
    with pytest.raises(ScenarioError, match='expected a mapping'):
        load_scenario(bad)


def test_overrides_revalidate():
    scenario = scenario_from_dict(copy.deepcopy(MINIMAL), source='<minimal>')
    changed = with_overrides(scenario, {'strategy': 'baseline', 'seed': 3,
                                        'guidance.replan_period_s': 30.0,
                                        'demand.inflow.1.rate_per_s': 0.3, 'dim': None})
    assert changed.strategy == 'baseline' and changed.seed == 3
    assert changed.guidance.replan_period_s == 30.0
    assert changed.demand.inflow[1].profile[0][1] == 0.3
    assert scenario.strategy == 'guidance' and scenario.seed == 4     # original untouched
    with pytest.raises(ScenarioError, match='<minimal>: strategy: expected one of'):
        with_overrides(scenario, {'strategy': 'nope'})
    assert scenario_from_dict(changed.to_dict(), source='<minimal>') == changed
