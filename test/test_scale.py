"""Long scale runs, kept out of the default run (./uam test -m scale).

The paper-sized ramped "+" intersection through the distributed system, lock-step with two
avoidance hosts and the recorder, against the in-process batch runner: the same trajectories
for hundreds of aircraft over the whole ramp, and no deadline miss.
"""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.scale, pytest.mark.system]


@pytest.mark.parametrize('scenario', ['plus_2d.yaml', 'plus_3d_200.yaml'])
def test_paper_scale_lockstep_run_equals_batch_runner(ros_env, tmp_path, scenario):
    path = ROOT / 'config' / 'scenarios' / scenario
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(path), '--out', str(tmp_path),
               '--hosts', '2', '--timeout', '1700', '--no-report']
    done = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout[-5000:]
    from uam_sim import batch
    reference = batch.run(str(path), out_dir=None, progress=False)
    distributed = np.load(tmp_path / 'timeseries.npz')
    for key in ('traj_step', 'traj_id'):
        order_d = np.lexsort((distributed['traj_id'], distributed['traj_step']))
        order_r = np.lexsort((reference.timeseries['traj_id'],
                              reference.timeseries['traj_step']))
        np.testing.assert_array_equal(distributed[key][order_d],
                                      reference.timeseries[key][order_r])
    np.testing.assert_allclose(distributed['traj_pos'][order_d].astype(float),
                               reference.timeseries['traj_pos'][order_r].astype(float),
                               rtol=0, atol=1e-6)
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['deadline_misses'] == 0
    assert summary['flights_scheduled'] > 300
    assert summary['trips_completed'] == reference.metrics['trips_completed']


def _city_scenario(n_aircraft, duration_s):
    """config/scenarios/city.yaml (rings 22, two layers, tubes) with its streams scaled to
    n_aircraft and a periodic replan within the run.
    """
    import yaml
    data = yaml.safe_load((ROOT / 'config' / 'scenarios' / 'city.yaml').read_text())
    counts = [s for s in data['demand']['inflow'] if 'count' in s]
    total = sum(s['count'] for s in counts)
    for stream in counts:
        stream['count'] = int(round(stream['count'] * n_aircraft / total))
    for stream in data['demand']['inflow']:
        if 'rate_per_s' in stream:
            stream['rate_per_s'] *= n_aircraft / total
    data.update(name=f'city_{n_aircraft}', duration_s=float(duration_s),
                record_trajectories=True)
    data['guidance']['replan_period_s'] = 30.0
    return data


@pytest.mark.parametrize('strategy', ['guidance'])
def test_city_scale_lockstep_run_equals_batch_runner(ros_env, tmp_path, strategy):
    """2 000 aircraft on the city airspace (3 038 regions), guidance with incremental replans
    on the sustaining departures and a periodic replan of all: lock-step over DDS with two
    avoidance hosts == the batch runner, bit for bit.
    """
    import yaml
    data = _city_scenario(2000, 45.0)
    path = tmp_path / 'city_2000.yaml'
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / 'run'
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(path), '--out', str(out),
               '--hosts', '2', '--strategy', strategy, '--timeout', '1700', '--no-report']
    done = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout[-5000:]
    from uam_sim import batch
    reference = batch.run(str(path), strategy=strategy, out_dir=None, progress=False)
    distributed = np.load(out / 'timeseries.npz')
    order_d = np.lexsort((distributed['traj_id'], distributed['traj_step']))
    order_r = np.lexsort((reference.timeseries['traj_id'], reference.timeseries['traj_step']))
    for key in ('traj_step', 'traj_id'):
        np.testing.assert_array_equal(distributed[key][order_d],
                                      reference.timeseries[key][order_r])
    np.testing.assert_allclose(distributed['traj_pos'][order_d].astype(float),
                               reference.timeseries['traj_pos'][order_r].astype(float),
                               rtol=0, atol=1e-6)
    assert len(order_r) > 2000 * 40
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['deadline_misses'] == 0
    assert summary['flights_scheduled'] > 2000
