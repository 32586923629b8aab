"""Process faults of a real ``uam run``: the launcher killed or signalled, a host, guidance or
the recorder killed, a host stopped (SIGSTOP). Every test drives the real launcher and its
processes over DDS on the test's own domain.
"""

import contextlib
import json
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

from conftest import scenario_variant
import numpy as np
import pytest

from uam_tools.processes import process_state

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'

pytestmark = pytest.mark.system


def start(env, out_dir, *args, scenario=SCENARIO):
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(scenario), '--out',
               str(out_dir), *args]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


class Output:
    """Reads a process's output in a thread, so the test can wait for lines."""

    def __init__(self, proc):
        self.lines = []
        self._thread = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self._thread.start()

    def _read(self, stream):
        for line in stream:
            self.lines.append(line)

    @property
    def text(self):
        return ''.join(self.lines)

    def wait_for(self, needle, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if needle in self.text:
                return True
            time.sleep(0.1)
        return False

    def join(self, timeout_s=30):
        self._thread.join(timeout_s)


def children(pid):
    """{pid: command line} of the children of ``pid``."""
    out = {}
    for task in pathlib.Path(f'/proc/{pid}/task').iterdir():
        for child in (task / 'children').read_text().split():
            try:
                out[int(child)] = pathlib.Path(f'/proc/{child}/cmdline').read_bytes().replace(
                    b'\0', b' ').decode()
            except OSError:
                pass
    return out


def child_pid(pid, needle):
    matches = [c for c, command in children(pid).items() if needle in command]
    assert len(matches) == 1, (needle, children(pid))
    return matches[0]


def running(pid):
    state = process_state(pid)
    return state is not None and state != 'Z'


@contextlib.contextmanager
def traffic_steps(domain_id):
    """A list that fills with the step numbers of /uam/traffic as they are published."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from uam_common import contract
    from uam_interfaces.msg import Traffic
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node('fault_test_watcher', context=context)
    steps = []
    node.create_subscription(Traffic, contract.TRAFFIC.name, lambda m: steps.append(m.step),
                             contract.TRAFFIC.qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.05)
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        yield steps
    finally:
        stop.set()
        thread.join(5)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def wait_step(steps, step, output, timeout_s=120):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if steps and steps[-1] >= step:
            return
        time.sleep(0.02)
    raise AssertionError(f'the run never reached step {step} (last {steps[-1:]}):\n'
                         + output.text[-5000:])


def wait_flushed_traffic(run_dir, output, timeout_s=60):
    """Until the recorder's first file holds some /uam/traffic (it flushes every second)."""
    from uam_tools.recording import read_decoded
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for path in sorted(run_dir.glob('*.mcap'))[:1]:
            try:
                if next(iter(read_decoded(path, topics=['/uam/traffic'],
                                          allow_incomplete=True)), None) is not None:
                    return
            except Exception:       # a file being written: try again
                pass
        time.sleep(0.2)
    raise AssertionError('no /uam/traffic on disk after 60 s:\n' + output.text[-3000:])


def finish(launcher, output, timeout_s=240):
    try:
        launcher.wait(timeout=timeout_s)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    output.join()
    return launcher.returncode


# ------------------------------------------------------------------ the launcher itself


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL])
def test_a_signalled_launcher_leaves_no_process_behind(ros_env, tmp_path, sig):
    from uam_tools.recording import recording_info
    launcher = start(ros_env, tmp_path, '--mode', 'realtime', '--rate', '1')
    output = Output(launcher)
    try:
        assert output.wait_for('steps/s', 120), output.text[-3000:]
        kids = children(launcher.pid)
        assert len(kids) >= 6, kids      # recorder, guidance, 2 hosts, sim, watchdog
        launcher.send_signal(sig)
        code = launcher.wait(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    gone = time.monotonic()
    while any(running(p) for p in kids) and time.monotonic() - gone < 20:
        time.sleep(0.1)
    left = {p: c for p, c in kids.items() if running(p)}
    for pid in left:                     # never leave them to the next test
        os.killpg(pid, signal.SIGKILL)
    assert not left, f'still running after {sig.name} of the launcher: {left}'
    output.join()
    if sig == signal.SIGKILL:
        assert code == -signal.SIGKILL
    else:
        assert code == 1, output.text[-3000:]
        assert f'interrupted by {sig.name}' in output.text
    # Every node stopped cleanly: the recorder closed the bag (SIGTERM from the kernel when
    # the launcher was killed), the hosts and guidance exited without a traceback.
    info = recording_info(tmp_path)
    assert info.complete and info.topics['/uam/traffic'].message_count > 0
    logs = {p.stem: p.read_text() for p in (tmp_path / 'logs').glob('*.log')}
    if sig != signal.SIGKILL:            # else the logs end with the launcher that wrote them
        assert 'recorder: wrote' in logs['recorder']
    for name, text in logs.items():
        assert 'Traceback' not in text, (name, text[-2000:])


# ------------------------------------------------------------------ an avoidance host


def sorted_trajectories(series):
    order = np.lexsort((series['traj_id'], series['traj_step']))
    return (series['traj_step'][order], series['traj_id'][order],
            np.asarray(series['traj_pos'], dtype=np.float64)[order])


def test_a_killed_host_is_restarted_and_the_run_equals_the_batch_runner(ros_env, tmp_path):
    """Kill -9 of a host in lock-step: restarted at once, the simulator holds the open step
    until it answers, so nothing is lost: the run is still the batch runner's, bit for bit.
    """
    from uam_sim import batch
    domain = int(ros_env['ROS_DOMAIN_ID'])
    with traffic_steps(domain) as steps:
        launcher = start(ros_env, tmp_path, '--timeout', '200')
        output = Output(launcher)
        wait_step(steps, 30, output)
        os.kill(child_pid(launcher.pid, 'avoidance_host_0'), signal.SIGKILL)
        killed_at = steps[-1]
        code = finish(launcher, output)
    assert code == 0, output.text[-5000:]
    info = json.loads((tmp_path / 'launcher.json').read_text())
    (outage,) = info['outages']
    assert outage['process'] == 'avoid0' and outage['signal'] == 'SIGKILL'
    assert outage['new_pid'] and outage['down_s'] < 2.0
    assert outage['back_after_s'] is not None and outage['back_after_s'] < 30.0, outage
    assert outage['steps'] >= 1 and killed_at - 1 <= outage['first_step'] <= killed_at + 3
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['deadline_misses'] == 0
    assert summary['trips_completed'] == summary['flights_scheduled']
    reference = batch.run(str(SCENARIO), out_dir=None, progress=False)
    d_steps, d_ids, d_pos = sorted_trajectories(np.load(tmp_path / 'timeseries.npz'))
    r_steps, r_ids, r_pos = sorted_trajectories(reference.timeseries)
    np.testing.assert_array_equal(d_steps, r_steps)
    np.testing.assert_array_equal(d_ids, r_ids)
    np.testing.assert_allclose(d_pos, r_pos, rtol=0, atol=1e-6)
    report = (tmp_path / 'report.md').read_text()
    assert '## Process faults' in report and '| avoid0 |' in report
    assert 'outage: avoid0 killed by SIGKILL' in output.text


def test_with_restart_never_a_killed_host_stops_the_run(ros_env, tmp_path):
    domain = int(ros_env['ROS_DOMAIN_ID'])
    with traffic_steps(domain) as steps:
        launcher = start(ros_env, tmp_path, '--restart', 'never', '--timeout', '200')
        output = Output(launcher)
        wait_step(steps, 20, output)
        kids = children(launcher.pid)
        os.kill(child_pid(launcher.pid, 'avoidance_host_1'), signal.SIGKILL)
        code = finish(launcher, output)
    assert code == 1
    assert 'avoid1 killed by SIGKILL and was not restarted (--restart never)' in output.text
    info = json.loads((tmp_path / 'launcher.json').read_text())
    assert info['outcome'] == 'failed' and info['outages'][0]['new_pid'] is None
    assert info['exit_codes']['avoid1'] == -signal.SIGKILL
    assert not [p for p in kids if running(p)]


def test_a_stopped_host_is_reported_and_the_run_completes(ros_env, tmp_path):
    """SIGSTOP of a host for 20 s: a warning, bounded misses, the run completes."""
    domain = int(ros_env['ROS_DOMAIN_ID'])
    with traffic_steps(domain) as steps:
        launcher = start(ros_env, tmp_path, '--deadline', '5', '--timeout', '150')
        output = Output(launcher)
        wait_step(steps, 30, output)
        host = child_pid(launcher.pid, 'avoidance_host_1')
        os.kill(host, signal.SIGSTOP)
        try:
            assert output.wait_for('avoid1 (pid', 10)
            time.sleep(20.0)
        finally:
            os.kill(host, signal.SIGCONT)
        code = finish(launcher, output)
    assert 'is stopped (state T' in output.text and 'resumed after being stopped' in output.text
    info = json.loads((tmp_path / 'launcher.json').read_text())
    (stall,) = info['stalls']
    assert stall['process'] == 'avoid1' and stall['stopped_s'] >= 19.0
    assert code == 0, output.text[-5000:]
    assert stall['steps'] >= 1 and stall['back_after_s'] is not None, stall
    # Bounded: at a 5 s deadline, 20 s stopped cost at most five steps at the deadline.
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['steps_at_deadline'] <= 5, summary
    assert summary['trips_completed'] == summary['flights_scheduled']


# ------------------------------------------------------------------ guidance and the recorder


def test_a_killed_guidance_is_restarted_and_replans(ros_env, tmp_path):
    """Kill -9 of guidance: the agents fly their last paths, guidance comes back and plans on
    from the latched paths (its revisions continue), the run completes.
    """
    from uam_tools.recording import read_decoded
    domain = int(ros_env['ROS_DOMAIN_ID'])
    # Demand until t = 700 s: guidance, killed at step 300, is back while flights still
    # depart, so the new guidance must plan them; the run stops when the last one arrives.
    scenario = scenario_variant(tmp_path / 'scenario', duration_s=1500.0, demand_end_s=700.0)
    with traffic_steps(domain) as steps:
        launcher = start(ros_env, tmp_path, '--timeout', '300', scenario=scenario)
        output = Output(launcher)
        wait_step(steps, 300, output)        # guidance has planned the first flights
        os.kill(child_pid(launcher.pid, 'guidance_node'), signal.SIGKILL)
        killed_ns = time.time_ns()
        code = finish(launcher, output)
    assert code == 0, output.text[-5000:]
    info = json.loads((tmp_path / 'launcher.json').read_text())
    (outage,) = info['outages']
    assert outage['process'] == 'guidance' and outage['new_pid']
    assert outage['back_after_s'] is not None and outage['back_after_s'] < 30.0, outage
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['trips_completed'] == summary['flights_scheduled'], summary
    assert summary['steps_at_deadline'] <= 2, summary
    paths = [(t, msg.revision) for _topic, t, msg in read_decoded(tmp_path,
                                                                 topics=['/uam/paths'])]
    before = [r for t, r in paths if t < killed_ns]
    after = [r for t, r in paths if t > killed_ns + outage['down_s'] * 1e9]
    assert before and after, paths
    assert min(after) > max(before), 'the restarted guidance did not continue the revisions'


def test_a_killed_recorder_is_restarted_and_continues_the_bag(ros_env, tmp_path):
    """The bag keeps everything up to the last second before the kill, the restarted recorder
    continues it in a new file; the steps that went by meanwhile are the reported outage.
    """
    from uam_tools.recording import read_decoded, recording_info
    domain = int(ros_env['ROS_DOMAIN_ID'])
    # A run that outlasts the restart many times over (about 900 steps): lock-step does not
    # wait for the recorder, and a short scenario can end before the new recorder has subscribed.
    scenario = scenario_variant(tmp_path / 'scenario', duration_s=1500.0, demand_end_s=700.0)
    with traffic_steps(domain) as steps:
        launcher = start(ros_env, tmp_path, '--timeout', '300', scenario=scenario)
        output = Output(launcher)
        wait_step(steps, 150, output)
        wait_flushed_traffic(tmp_path, output)   # plus_2d's first steps take milliseconds
        os.kill(child_pid(launcher.pid, 'uam_tools/recorder'), signal.SIGKILL)
        killed_ns = time.time_ns()
        code = finish(launcher, output)
    assert code == 0, output.text[-5000:]
    files = sorted(tmp_path.glob('*.mcap'))
    assert len(files) >= 2 and all(f.stat().st_size > 0 for f in files)
    assert recording_info(tmp_path).complete        # closed by the restarted recorder
    logged = {}
    for _topic, log_ns, msg in read_decoded(tmp_path, topics=['/uam/traffic']):
        logged.setdefault(msg.step, log_ns)
    summary = json.loads((tmp_path / 'summary.json').read_text())
    gap = sorted(set(range(summary['steps'] + 1)) - set(logged))
    assert gap and gap == list(range(gap[0], gap[0] + len(gap))), gap     # one gap
    # What the killed recorder had flushed is in the first file (its loss bound, at most the
    # last flush period, is test_bags' business); the steps before the gap are all there.
    assert gap[0] > 0 and all(step in logged for step in range(gap[0]))
    assert logged[gap[0] - 1] < killed_ns
    assert max(logged) == summary['steps']          # recorded to the end after the restart
    (outage,) = json.loads((tmp_path / 'launcher.json').read_text())['outages']
    assert outage['process'] == 'recorder' and outage['new_pid']
    assert (outage['first_step'], outage['missed_steps'], outage['last_step']) == \
        (gap[0], len(gap), gap[-1])
    assert '| recorder |' in (tmp_path / 'report.md').read_text()
