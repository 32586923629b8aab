"""Network faults between network namespaces: one avoidance host in its own namespace.

The launcher, the simulator, guidance, the recorder and host 0 run in namespace a; host 1 runs
in namespace b (``uam run --prefix avoid1='ip netns exec ...'``), joined to a by a link that
can lose, delay or cut packets (``netns.NetnsLink``). DDS crosses it over UDP with discovery on
the subnet. Lock-step must equal the batch runner on a clean link and under 5 % loss + 50 ms
delay; a cut of the link is ridden out and reported.
"""

import json
import pathlib
import subprocess
import sys
import threading
import time

from netns import available, dds_environment, NetnsLink
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'

pytestmark = [pytest.mark.system,
              pytest.mark.skipif(bool(available()), reason=available() or 'ok')]


def sorted_trajectories(series):
    order = np.lexsort((series['traj_id'], series['traj_step']))
    return (series['traj_step'][order], series['traj_id'][order],
            np.asarray(series['traj_pos'], dtype=np.float64)[order])


@pytest.fixture
def link(ros_domain):
    with NetnsLink(ros_domain) as made:
        yield made


def batch_reference(duration_s=None):
    from uam_sim import batch
    return sorted_trajectories(batch.run(str(SCENARIO), out_dir=None, progress=False,
                                         duration_s=duration_s).timeseries)


def start(link, env, out_dir, *args, scenario=SCENARIO):
    """``uam run`` in namespace a with host 1 in namespace b."""
    prefix = ' '.join(link.prefix('b'))
    command = link.prefix('a') + [sys.executable, '-m', 'uam_tools.cli', 'run', str(scenario),
                                  '--out', str(out_dir), '--prefix', f'avoid1={prefix}', *args]
    return subprocess.Popen(command, env=dds_environment(env), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def finish(launcher, timeout_s):
    try:
        output, _ = launcher.communicate(timeout=timeout_s)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.communicate()
    return output


def assert_equals_batch(out_dir, reference):
    steps, ids, positions = sorted_trajectories(np.load(out_dir / 'timeseries.npz'))
    np.testing.assert_array_equal(steps, reference[0])
    np.testing.assert_array_equal(ids, reference[1])
    np.testing.assert_allclose(positions, reference[2], rtol=0, atol=1e-6)


def host_1_ran_in_b(out_dir):
    """Host 1 started (the link counters say its traffic crossed the link)."""
    return 'host 1/2' in (out_dir / 'logs' / 'avoid1.log').read_text()


def run_across(link, ros_env, out_dir, loss, delay_s, duration_s=None):
    link.set(loss=loss, delay_s=delay_s)
    extra = [] if duration_s is None else ['--duration', str(duration_s)]
    launcher = start(link, ros_env, out_dir, '--timeout', '800', *extra)
    output = finish(launcher, 850)
    assert launcher.returncode == 0, output[-5000:]
    assert host_1_ran_in_b(out_dir)
    counters = link.counters()
    assert counters['forwarded'] > 500, counters        # the link carried the host's traffic
    if loss:
        assert counters['dropped'] > 0.02 * counters['forwarded'], counters
    summary = json.loads((out_dir / 'summary.json').read_text())
    assert summary['deadline_misses'] == 0
    assert_equals_batch(out_dir, batch_reference(duration_s))


def test_lockstep_across_namespaces_equals_the_batch_runner(ros_env, link, tmp_path):
    run_across(link, ros_env, tmp_path, loss=0.0, delay_s=0.0)


def test_lockstep_under_loss_and_delay_equals_the_batch_runner(ros_env, link, tmp_path):
    """5 % of the frames lost each way, 50 ms added each way: the first 60 steps."""
    run_across(link, ros_env, tmp_path, loss=0.05, delay_s=0.05, duration_s=60.0)


@pytest.mark.scale
def test_a_whole_run_under_loss_and_delay_equals_the_batch_runner(ros_env, link, tmp_path):
    run_across(link, ros_env, tmp_path, loss=0.05, delay_s=0.05)


class Steps:
    """Follows the simulator's log (the launcher's output) for the step it is at."""

    def __init__(self, proc):
        self.lines = []
        self._thread = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self._thread.start()

    def _read(self, stream):
        for line in stream:
            self.lines.append(line)

    def wait_for(self, needle, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(needle in line for line in self.lines):
                return True
            time.sleep(0.1)
        return False


@pytest.mark.scale
@pytest.mark.parametrize('cut_s', [10.0, 60.0])
def test_a_cut_link_is_ridden_out_and_reported(ros_env, link, tmp_path, cut_s):
    """The link to host 1 cut for 10 s and for 60 s in the middle of a lock-step run."""
    deadline_s = 5.0
    launcher = start(link, ros_env, tmp_path, '--timeout', '900', '--deadline', str(deadline_s),
                     scenario=ROOT / 'config' / 'scenarios' / 'plus_2d.yaml')
    steps = Steps(launcher)
    try:
        assert steps.wait_for('steps/s', 180), ''.join(steps.lines)[-4000:]
        link.set(cut=True)
        time.sleep(cut_s)
        link.set()
        launcher.wait(timeout=900)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    output = ''.join(steps.lines)
    assert launcher.returncode == 0, output[-5000:]
    summary = json.loads((tmp_path / 'summary.json').read_text())
    # Ridden out: at most one deadline per deadline period of the cut (plus the step in
    # flight), then host 1 answers again, to the end of the run. (The run is no longer the
    # batch runner's: host 1's aircraft flew on their last commands meanwhile.)
    assert 0 < summary['steps_at_deadline'] <= cut_s / deadline_s + 2, summary
    assert summary['trips_completed'] > 0.9 * summary['flights_scheduled'], summary
    from uam_tools.outages import read_heard
    heard = read_heard(tmp_path, host_count=2)
    last_traffic_ns = max(heard.traffic_ns.values())
    assert heard.spoke_ns['avoid1'][-1] > last_traffic_ns - 5e9, 'host 1 never came back'
    # Reported: the simulator names the steps it integrated without host 1's aircraft.
    assert 'deadline passed without commands' in output
    report = (tmp_path / 'report.md').read_text()
    assert 'Deadline misses' in report
