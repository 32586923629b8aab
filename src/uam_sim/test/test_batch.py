"""Batch runner: run directory contents, CLI with several seeds in parallel, bad scenario."""

import copy
import csv
import json

import numpy as np
import yaml

from uam_sim import batch
from uam_sim.scenario import load_scenario

TINY = {
    'name': 'tiny', 'seed': 2, 'duration_s': 60.0, 'dim': 2, 'strategy': 'baseline',
    'demand': {'inflow': [
        {'origin': {'region': 13, 'spread_m': 100.0}, 'destination': {'region': 7},
         'count': 4, 'departure_s': [0.0, 20.0]},
        {'origin': {'region': 7, 'spread_m': 100.0}, 'destination': {'region': 13},
         'count': 4, 'departure_s': [0.0, 20.0]}]},
}


def write_tiny(tmp_path, **changes):
    data = copy.deepcopy(TINY)
    data.update(changes)
    path = tmp_path / 'tiny.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_run_writes_the_run_directory(tmp_path):
    path = write_tiny(tmp_path)
    result = batch.run(path, out_dir=tmp_path / 'out', progress=False)
    run_dir = tmp_path / 'out' / 'tiny' / 'baseline' / 'seed2'
    assert result.run_dir == run_dir
    metrics = json.loads((run_dir / 'metrics.json').read_text())
    assert metrics['flights_scheduled'] == 8
    assert metrics['steps'] == 60
    assert 'fit' in metrics['mfd']
    with open(run_dir / 'metrics.csv', encoding='utf-8') as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 1 and int(rows[0]['flights_scheduled']) == 8
    series = np.load(run_dir / 'timeseries.npz')
    assert series['region_accumulation'].shape == (60, 19)
    assert series['traj_pos'].shape[1] == 3
    assert len(series['traj_id']) == int(series['active'].sum())
    again = load_scenario(run_dir / 'scenario.yaml')
    assert again.seed == 2 and again.strategy == 'baseline'


def test_main_with_seeds_in_parallel(tmp_path, capsys):
    path = write_tiny(tmp_path)
    out = tmp_path / 'out'
    code = batch.main([str(path), '--strategy', 'guidance', '--seeds', '1', '2', '--jobs', '2',
                       '--out', str(out), '--duration', '40'])
    assert code == 0
    for seed in (1, 2):
        metrics = json.loads((out / 'tiny' / 'guidance' / f'seed{seed}' /
                              'metrics.json').read_text())
        assert metrics['seed'] == seed and metrics['strategy'] == 'guidance'
        assert metrics['steps'] <= 40
    with open(out / 'tiny' / 'guidance' / 'summary.csv', encoding='utf-8') as handle:
        assert [int(r['seed']) for r in csv.DictReader(handle)] == [1, 2]
    assert 'mean' in capsys.readouterr().out


def test_main_reports_a_bad_scenario(tmp_path, capsys):
    path = write_tiny(tmp_path, strategy='teleport')
    assert batch.main([str(path), '--quiet']) == 2
    err = capsys.readouterr().err
    assert str(path) in err and 'strategy' in err


def test_a_failed_seed_is_named_and_the_others_are_written(tmp_path, monkeypatch, capsys):
    path = write_tiny(tmp_path)
    real_run = batch.run

    def failing_on_seed_2(scenario, **kwargs):
        if scenario.seed == 2:
            raise RuntimeError('solver diverged')
        return real_run(scenario, **kwargs)

    monkeypatch.setattr(batch, 'run', failing_on_seed_2)
    out = tmp_path / 'out'
    assert batch.main([str(path), '--seeds', '1', '2', '3', '--out', str(out), '--quiet',
                       '--duration', '20']) == 1
    assert 'tiny/baseline/seed2 failed: RuntimeError: solver diverged' in capsys.readouterr().err
    base = out / 'tiny' / 'baseline'
    assert all((base / f'seed{seed}' / 'metrics.json').is_file() for seed in (1, 3))
    assert not (base / 'seed2').exists()
    with open(base / 'summary.csv', encoding='utf-8') as handle:
        assert [int(r['seed']) for r in csv.DictReader(handle)] == [1, 3]
