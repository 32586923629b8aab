"""Two users on one machine: two ``uam run`` at once in the default environment.

No ROS_DOMAIN_ID is given: each launcher reserves a free DDS domain itself (uam_tools.domains,
the allocator the test fixtures use) and creates its own run directory, so the two runs are
isolated and each equals its solo run (the batch runner, which the distributed lock-step run
equals).
"""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from uam_tools.recording import read_decoded

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'

pytestmark = pytest.mark.system


def sorted_trajectories(series):
    order = np.lexsort((series['traj_id'], series['traj_step']))
    return (series['traj_step'][order], series['traj_id'][order],
            np.asarray(series['traj_pos'], dtype=np.float64)[order])


def test_two_runs_at_once_are_isolated_and_each_equals_its_solo_run(tmp_path):
    from uam_sim import batch
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
    env.update(UAM_ROOT=str(tmp_path), PYTHONUNBUFFERED='1')
    # The same scenario, strategy and seed: the same run directory name when both start in the
    # same second, and messages a cross-talking pair could not tell apart.
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(SCENARIO), '--timeout', '250']
    runs = [subprocess.Popen(command, env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    outputs = []
    try:
        for run in runs:
            outputs.append(run.communicate(timeout=300)[0])
    finally:
        for run in runs:
            if run.poll() is None:
                run.kill()
                run.wait()
    for run, output in zip(runs, outputs):
        assert run.returncode == 0, output[-5000:]
    run_dirs = sorted((tmp_path / 'runs').iterdir())
    assert len(run_dirs) == 2, run_dirs
    names = [d.name for d in run_dirs]
    if names[1] != names[0] + '-2':         # else: the same second, told apart by a suffix
        assert names[0][-16:] != names[1][-16:], names      # different seconds
    infos = [json.loads((d / 'launcher.json').read_text()) for d in run_dirs]
    assert [i['domain_source'] for i in infos] == ['reserved', 'reserved']
    assert infos[0]['domain_id'] != infos[1]['domain_id']
    reference = sorted_trajectories(batch.run(str(SCENARIO), out_dir=None,
                                              progress=False).timeseries)
    for run_dir in run_dirs:
        # Each recording holds its own run's participants only: guidance, two hosts, recorder.
        incarnations = {(m.node, m.incarnation) for _t, _n, m in
                        read_decoded(run_dir, topics=['/uam/participants'])}
        assert len(incarnations) == 4, incarnations
        scenarios = list(read_decoded(run_dir, topics=['/uam/scenario']))
        assert len(scenarios) == 1
        steps, ids, positions = sorted_trajectories(np.load(run_dir / 'timeseries.npz'))
        np.testing.assert_array_equal(steps, reference[0])
        np.testing.assert_array_equal(ids, reference[1])
        np.testing.assert_allclose(positions, reference[2], rtol=0, atol=1e-6)
        summary = json.loads((run_dir / 'summary.json').read_text())
        assert summary['deadline_misses'] == 0
