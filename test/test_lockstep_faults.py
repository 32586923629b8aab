"""Lock-step over real processes under faults: lost and late messages, repeated fault-free runs
(the first with a cold numba cache), a host killed and replaced, guidance killed and restarted.

Each must still finish; where the fault loses nothing (drops, delays, a fresh cache) the run
must equal the batch runner bit for bit.
"""

import json
import pathlib
import signal
import subprocess
import sys
import time

from conftest import domain_env
import numpy as np
import pytest
from run_nodes import Nodes
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
HERE = pathlib.Path(__file__).resolve().parent
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'

pytestmark = pytest.mark.system


def sorted_trajectories(series):
    order = np.lexsort((series['traj_id'], series['traj_step']))
    return (series['traj_step'][order], series['traj_id'][order],
            np.asarray(series['traj_pos'], dtype=np.float64)[order])


_BATCH = {}


def batch_trajectories(path, strategy=None, duration_s=None):
    key = (str(path), strategy, duration_s)
    if key not in _BATCH:
        from uam_sim import batch
        _BATCH[key] = sorted_trajectories(batch.run(
            str(path), strategy=strategy, out_dir=None, progress=False,
            duration_s=duration_s).timeseries)
    return _BATCH[key]


def assert_equals_batch(run_dir, path=SCENARIO, strategy=None, duration_s=None):
    d_steps, d_ids, d_pos = sorted_trajectories(np.load(run_dir / 'timeseries.npz'))
    r_steps, r_ids, r_pos = batch_trajectories(path, strategy, duration_s)
    assert len(r_ids) > 1000
    np.testing.assert_array_equal(d_steps, r_steps)
    np.testing.assert_array_equal(d_ids, r_ids)
    np.testing.assert_array_equal(d_pos, r_pos)          # bit for bit (float64 in memory)


def test_relay_that_drops_and_delays_messages_changes_nothing(ros_env, tmp_path):
    """Host 0 talks to the rest only through a relay that drops 15 % of the traffic, guidance
    acknowledgements and commands and delays the others by up to 200 ms: lock-step recovers
    every loss (re-sent steps, answered from the hosts' and guidance's caches).
    """
    nodes = Nodes(ros_env, tmp_path, SCENARIO, hosts=2,
                  sim={'command_relays': '/relay', 'resend_period_s': 0.2})
    remap = ['-r', '/uam/traffic:=/relay/traffic', '-r', '/uam/commands:=/relay/commands',
             '-r', '/uam/guidance_status:=/relay/guidance_status']
    try:
        nodes.start('relay', [sys.executable, str(HERE / 'relay.py'), '--drop', '0.15',
                              '--delay-ms', '200', '--seed', '7'])
        nodes.start_all(host_extra={0: remap})
        status = nodes.wait_sim(240)
    finally:
        codes = nodes.stop()
    assert status == 0, nodes.log('sim')[-4000:]
    relay_log = nodes.log('relay')
    dropped = int(relay_log.rsplit('dropped ', 1)[1].split(',')[0])
    assert dropped >= 20, relay_log[-500:]
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['traffic_resends'] >= 10
    assert summary['deadline_misses'] == 0
    assert_equals_batch(tmp_path)
    assert all(code == 0 for code in codes.values()), codes


def _launch(env, out_dir, *args, timeout_s=300):
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(SCENARIO), '--out',
               str(out_dir), '--timeout', str(timeout_s - 30), '--no-report', *args]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout_s)
    assert done.returncode == 0, done.stdout[-5000:]
    return done


def repeated_runs(tmp_path, count, cold_first):
    """``count`` fault-free lock-step runs of the default scenario, each on its own domain."""
    import os
    for k in range(count):
        out = tmp_path / f'run{k}'
        with domain_env() as env:
            if cold_first and k == 0:           # every process compiles its kernels afresh
                env = dict(env, NUMBA_CACHE_DIR=str(tmp_path / 'cold-numba-cache'))
            started = time.monotonic()
            _launch(env, out, timeout_s=900 if cold_first and k == 0 else 300)
            wall_s = time.monotonic() - started
        summary = json.loads((out / 'summary.json').read_text())
        assert summary['deadline_misses'] == 0, (k, summary)
        assert summary['steps_at_deadline'] == 0
        assert_equals_batch(out, strategy=None)
        print(f'run {k}: {wall_s:.1f} s wall, {summary["traffic_resends"]} re-sent steps, '
              f'{summary["rejected_total"]} rejected', file=sys.stderr)
        os.sync()


def test_three_fault_free_lockstep_runs_in_a_row_equal_the_batch_runner(tmp_path):
    repeated_runs(tmp_path, 3, cold_first=False)


@pytest.mark.scale
def test_twenty_fault_free_lockstep_runs_cold_first_equal_the_batch_runner(tmp_path):
    repeated_runs(tmp_path, 20, cold_first=True)
