"""``uam batch --scheduler``: the seeds of a sweep on a Dask distributed cluster give the same
run directories as the local process pool (bit for bit, but for the wall-clock figures).

The cluster is a local one of two worker processes started here (as ``dask scheduler`` plus
two ``dask worker`` on a cluster, or dask-jobqueue's batch jobs), on the loopback address.
"""

import csv
import json
import socket
import subprocess
import sys

import numpy as np
import pytest
import yaml

# A short two-way flow with guidance: every part of a run, in a few seconds.
TINY = {
    'name': 'tiny', 'seed': 2, 'duration_s': 150.0, 'dim': 2, 'strategy': 'guidance',
    'demand': {'inflow': [
        {'origin': {'region': 13, 'spread_m': 100.0}, 'destination': {'region': 7},
         'count': 4, 'departure_s': [0.0, 20.0]},
        {'origin': {'region': 7, 'spread_m': 100.0}, 'destination': {'region': 13},
         'count': 4, 'departure_s': [0.0, 20.0]}]},
}
# Figures that measure this machine's clock, not the run.
WALL_CLOCK = {'wall_s', 'steps_per_wall_s', 'plan_ms_total'}


# Generous connection timeouts: the machine may be loaded by other tests.
PATIENT = {'distributed.comm.timeouts.connect': '120s', 'distributed.comm.timeouts.tcp': '120s'}


@pytest.fixture
def cluster():
    import dask
    from distributed import LocalCluster
    with dask.config.set(PATIENT), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host='127.0.0.1',
                         dashboard_address='127.0.0.1:0') as local:
        yield local


def batch(env, scenario, out, *options):
    env = {**env, 'DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT': '120s'}
    done = subprocess.run([sys.executable, '-m', 'uam_tools.cli', 'batch', str(scenario),
                           '--seeds', '1', '2', '--out', str(out), '--quiet', *options],
                          capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stderr
    return out / 'tiny' / 'guidance'


def without_wall_clock(row):
    return {k: v for k, v in row.items() if k not in WALL_CLOCK}


def summary(base):
    with open(base / 'summary.csv', encoding='utf-8') as handle:
        return [without_wall_clock(row) for row in csv.DictReader(handle)]


def test_a_sweep_on_a_dask_cluster_equals_the_local_pool(tmp_path, cluster, ros_env):
    scenario = tmp_path / 'tiny.yaml'
    scenario.write_text(yaml.safe_dump(TINY))
    on_cluster = batch(ros_env, scenario, tmp_path / 'dask', '--scheduler',
                       cluster.scheduler_address)
    local = batch(ros_env, scenario, tmp_path / 'local', '--jobs', '2')
    assert [int(row['seed']) for row in summary(on_cluster)] == [1, 2]
    assert summary(on_cluster) == summary(local)
    for seed in (1, 2):
        a, b = on_cluster / f'seed{seed}', local / f'seed{seed}'
        metrics_a = json.loads((a / 'metrics.json').read_text())
        metrics_b = json.loads((b / 'metrics.json').read_text())
        assert metrics_a['seed'] == seed and metrics_a['trips_completed'] > 0
        assert without_wall_clock(metrics_a) == without_wall_clock(metrics_b)
        assert (a / 'scenario.yaml').read_text() == (b / 'scenario.yaml').read_text()
        with np.load(a / 'timeseries.npz') as series_a, np.load(b / 'timeseries.npz') as series_b:
            assert sorted(series_a.files) == sorted(series_b.files)
            for name in series_a.files:
                x, y = series_a[name], series_b[name]
                assert x.dtype == y.dtype and x.shape == y.shape, name
                assert x.tobytes() == y.tobytes(), name


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path, ros_env):
    scenario = tmp_path / 'tiny.yaml'
    scenario.write_text(yaml.safe_dump(TINY))
    with socket.socket() as probe:          # a port nobody listens on
        probe.bind(('127.0.0.1', 0))
        port = probe.getsockname()[1]
    done = subprocess.run([sys.executable, '-m', 'uam_tools.cli', 'batch', str(scenario),
                           '--quiet', '--out', str(tmp_path / 'out'),
                           '--scheduler', f'tcp://127.0.0.1:{port}'],
                          capture_output=True, text=True, timeout=600,
                          env={**ros_env, 'DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT': '3s'})
    assert done.returncode == 2
    assert f'scheduler tcp://127.0.0.1:{port}' in done.stderr
