"""A user's guidance node, written from the README's contract alone (test/contract_guidance.py),
swapped in with ``uam run --guidance-cmd`` and taking part in lock-step (``--guidance-sync``):
the hosts wait for its acknowledgements every step and the run has no deadline miss. The
README's example (examples/external_guidance.py) does the same.
"""

import json
import pathlib
import subprocess
import sys

import pytest
from test_nodes_in_process import short_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.system


@pytest.mark.parametrize('guidance', ['test/contract_guidance.py',
                                      'examples/external_guidance.py'])
def test_external_guidance_in_lock_step_has_no_deadline_miss(ros_env, tmp_path, guidance):
    scenario = short_scenario(tmp_path, duration_s=90.0)
    out = tmp_path / 'run'
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(scenario), '--out', str(out),
               '--timeout', '400', '--hosts', '2', '--no-record', '--guidance-sync',
               '--guidance-cmd', f'{sys.executable} {ROOT / guidance}']
    done = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=450)
    log = done.stdout[-6000:] + done.stderr[-3000:]
    assert done.returncode == 0, log
    assert 'guidance_node' not in done.stdout          # ours was never started
    assert done.stdout.count('guidance_sync=True') == 2, log
    during = done.stdout.split('run finished:')[0]     # processes stop after it, guidance too
    assert 'liveliness lost' not in during, log
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['deadline_misses'] == 0, log
    assert summary['steps_at_deadline'] == 0
    assert summary['rejected_total'] == 0, summary['rejected_messages']
    assert summary['trips_completed'] > 0
