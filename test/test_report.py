"""Run reports: who guided the run, and what the figures show (without processes)."""

import pathlib

import numpy as np
import pytest

from uam_sim.scenario import load_scenario
from uam_tools import report

ROOT = pathlib.Path(__file__).resolve().parents[1]


def timeseries(z_of_aircraft, steps=20, n_regions=19):
    """Straight tracks west to east, one per aircraft, at the given altitudes [m]."""
    ids, step_of, positions = [], [], []
    for aircraft, z in enumerate(z_of_aircraft):
        for step in range(steps):
            ids.append(aircraft)
            step_of.append(step)
            positions.append((-500.0 + 50.0 * step, 100.0 * aircraft, z + step))
    rng = np.random.default_rng(0)
    return {'traj_id': np.array(ids), 'traj_step': np.array(step_of),
            'traj_pos': np.array(positions), 'time_s': np.arange(steps, dtype=float),
            'region_accumulation': rng.integers(0, 4, size=(steps, n_regions))}


@pytest.mark.parametrize(('custom_data', 'methods', 'label'), [
    ({}, ['fast', 'fast'], 'guidance'),
    ({'uam.guidance': 'ours'}, ['fast'], 'guidance'),
    ({'uam.guidance': 'external'}, ['example-detour', 'example-detour'],
     'external guidance: example-detour'),
    ({'uam.guidance': 'external'}, [], 'external guidance'),
])
def test_a_run_guided_by_an_external_node_is_labelled_so(custom_data, methods, label):
    assert report.guidance_label('guidance', custom_data, methods) == label


def test_trajectories_are_coloured_by_altitude_when_altitudes_differ(tmp_path):
    scenario = load_scenario(str(ROOT / 'config' / 'scenarios' / 'two_layer.yaml'))
    note = report.plot_trajectories(timeseries([400.0, 600.0, 450.0]), scenario,
                                    tmp_path / 't.png')
    assert note == 'colour = altitude' and (tmp_path / 't.png').stat().st_size > 10_000


def test_trajectories_of_a_2d_run_say_their_one_altitude(tmp_path):
    scenario = load_scenario(str(ROOT / 'config' / 'scenarios' / 'default.yaml'))
    series = timeseries([500.0, 500.0])
    series['traj_pos'][:, 2] = 500.0
    assert report.plot_trajectories(series, scenario, tmp_path / 't.png') == \
        'all at altitude 500 m'


def test_accumulation_ticks_are_region_ids(tmp_path):
    scenario = load_scenario(str(ROOT / 'config' / 'scenarios' / 'two_layer.yaml'))
    ticks = report.plot_accumulation(timeseries([500.0], n_regions=38), scenario,
                                     tmp_path / 'a.png')
    assert ticks and all(t.is_integer() and 0 <= t <= 37 for t in ticks)
