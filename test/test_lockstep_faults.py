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

from conftest import domain_env, scenario_variant
import numpy as np
import pytest
from run_nodes import Nodes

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
    path = scenario_variant(tmp_path, duration_s=100.0, demand_end_s=60.0)
    nodes = Nodes(ros_env, tmp_path, path, hosts=2, record=True,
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
    print(f'{relay_log.strip().splitlines()[-1]}; {summary["traffic_resends"]} steps sent again, '
          f'{summary["duplicate_commands"]} duplicate answers, {summary["rejected_total"]} '
          f'rejected', file=sys.stderr)
    assert summary['traffic_resends'] >= 10
    assert summary['deadline_misses'] == 0
    assert_equals_batch(tmp_path, path=path)
    assert all(code == 0 for code in codes.values()), codes
    # The recording holds the re-sent steps and the repeated answers; the report takes each
    # step once and gives the simulator's figures.
    from uam_tools import report
    recorded, _series, _scenario = report.metrics_from_recording(tmp_path / 'run.mcap')
    assert recorded['traffic_messages'] == summary['steps'] + 1
    for key in ('average_min_separation_m', 'average_travel_speed_mps', 'trips_completed',
                'energy_per_trip_kwh', 'los_events', 'excluded_agent_steps'):
        assert recorded[key] == pytest.approx(summary[key], rel=1e-9), key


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


def test_malformed_messages_of_every_kind_into_a_real_run(ros_env, tmp_path):
    """``uam run`` (recorder, guidance, two hosts, simulator: separate processes) while this
    test's node injects every case of ``malformed.CASES`` three times: the run completes, equal
    to the batch runner, and every injected kind is counted in summary.json.
    """
    import random

    import malformed
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from uam_common import contract
    from uam_common.airspace import Airspace
    from uam_interfaces.msg import Traffic
    from uam_sim.scenario import load_scenario

    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(SCENARIO), '--out',
               str(tmp_path), '--timeout', '250', '--no-report']
    launcher = subprocess.Popen(command, env=ros_env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = Node('injector', context=context)
    steps = []
    node.create_subscription(Traffic, contract.TRAFFIC.name, lambda m: steps.append(m.step),
                             contract.TRAFFIC.qos)
    injector = malformed.Injector(node, malformed.Context(
        Airspace(load_scenario(SCENARIO).airspace)))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    rng = random.Random(11)
    pending = list(malformed.CASES) * 3
    rng.shuffle(pending)
    try:
        deadline = time.monotonic() + 120
        while (not steps or steps[-1] < 5) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert steps, 'the run did not start'
        # The hosts' agents subscribe from /uam/avoidance/avoidance_host_K; the host process's
        # own node /avoidance_host_K counts their rejections.
        subscribers = ['/uam/sim', '/uam/guidance', '/uam/avoidance/avoidance_host_0',
                       '/uam/avoidance/avoidance_host_1']
        while not injector.matched(subscribers) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert injector.matched(subscribers), 'the injector never matched every subscriber'
        while pending and time.monotonic() < deadline + 60:
            if injector.inject(pending[0], rng):
                pending.pop(0)
            executor.spin_once(timeout_sec=0.02)
        for _ in range(50):                          # let the service answers come in
            executor.spin_once(timeout_sec=0.02)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    output, _ = launcher.communicate(timeout=300)
    assert launcher.returncode == 0, output[-5000:]
    assert not pending
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['deadline_misses'] == 0
    assert_equals_batch(tmp_path)
    counted = {(row['topic'], row['reason']) for row in summary['rejected_messages']}
    for name, topic, reason in injector.sent:
        assert any(t == topic and (reason is None or r == reason) for t, r in counted), \
            (name, sorted(counted))
    nodes = {row['node'] for row in summary['rejected_messages']}
    print(f'injected {len(injector.sent)} messages of {len({n for n, _t, _r in injector.sent})} '
          f'kinds; {summary["rejected_total"]} rejections counted by {len(nodes)} nodes',
          file=sys.stderr)
    counters = {'/uam/sim', '/uam/guidance', '/avoidance_host_0', '/avoidance_host_1'}
    assert counters <= nodes, (summary['rejected_messages'],
                                    summary.get('participant_restarts'), output[-5000:])
    assert not [a for _n, a in injector.answers
                if getattr(a, 'success', getattr(a, 'accepted', False))]
    assert 'Traceback' not in output


def wait_for_step(nodes, step, timeout_s=120):
    """Wait until the simulator's progress lines pass ``step``."""
    import re
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = re.findall(r'step (\d+)/\d+', nodes.log('sim'))
        if found and int(found[-1]) >= step:
            return int(found[-1])
        time.sleep(0.05)
    raise AssertionError(f'the run did not reach step {step}:\n{nodes.log("sim")[-3000:]}')


def test_a_host_killed_mid_run_is_replaced_and_rejoins(ros_env, tmp_path):
    """Kill -9 of avoidance host 1; a new host 1 started in its place gets the current step
    again (re-sent), rebuilds its agents from the latched flight plans and paths, and the run
    completes with every aircraft arrived and a bounded number of missed steps.
    """
    path = scenario_variant(tmp_path, duration_s=600.0, demand_end_s=300.0)
    nodes = Nodes(ros_env, tmp_path / 'run', path, hosts=2,
                  sim={'command_deadline_s': 2.0, 'progress_period_s': 0.05})
    try:
        nodes.start_all()
        killed_at = wait_for_step(nodes, 150)
        nodes.latest('host1').kill()                      # SIGKILL: no goodbye
        assert nodes.latest('host1').wait(timeout=10) == -signal.SIGKILL
        assert nodes.wait_for_log('sim', 'deadline passed', 30)
        nodes.start('host1')
        status = nodes.wait_sim(600)
    finally:
        codes = nodes.stop()
    assert status == 0, nodes.log('sim')[-4000:]
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['participant_restarts'] == {'avoidance host': 1}
    assert summary['trips_completed'] == summary['flights_scheduled'] > 50
    assert 0 < summary['steps_at_deadline'] <= 10, summary['steps_at_deadline']
    rejoined = nodes.log('host1')
    assert 'joining the run at step' in rejoined
    joined_at = int(rejoined.split('joining the run at step ')[1].split(':')[0])
    assert joined_at > killed_at
    assert 'restarted (new incarnation)' in nodes.log('sim')
    assert codes['host0'] == 0 and codes['guidance'] == 0 and codes['host1#1'] == 0, codes


def test_guidance_killed_mid_run_agents_fly_their_paths_then_a_new_one_replans(
        ros_env, tmp_path):
    """Kill -9 of guidance with guidance_sync: the hosts see its liveliness lost and fly the
    last paths (no step waits for it); a new guidance joins, continues the paths revision from
    the hosts' announcements, takes the latched flight plans and replans; the hosts wait for it
    again. No deadline miss; the trips end.
    """
    from uam_tools.recording import read_decoded
    # The run may go on past 900 s until the last flight departed and arrived (it stops
    # then): how long the last departures wait at a busy origin depends on every plan, and
    # one CI run still had 10 of 241 on the ground at 900 s.
    path = scenario_variant(tmp_path, duration_s=1500.0, demand_end_s=700.0)
    nodes = Nodes(ros_env, tmp_path / 'run', path, hosts=2, record=True,
                  sim={'progress_period_s': 0.05})
    try:
        nodes.start_all()
        wait_for_step(nodes, 100)
        nodes.latest('guidance').kill()
        assert nodes.latest('guidance').wait(timeout=10) == -signal.SIGKILL
        assert nodes.wait_for_log('host0', 'guidance is gone', 20)
        gone_at = wait_for_step(nodes, 0)
        nodes.start('guidance')
        assert nodes.wait_for_log('guidance', 'continuing from paths revision', 120), \
            nodes.log('guidance')[-3000:]
        status = nodes.wait_sim(600)
    finally:
        codes = nodes.stop()
    assert status == 0, nodes.log('sim')[-4000:]
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['deadline_misses'] == 0
    # Not the batch run any more (the agents flew without guidance for a while): most, not
    # necessarily all, trips end within the duration.
    assert summary['flights_departed'] == summary['flights_scheduled'] > 100
    assert summary['trips_completed'] >= 0.95 * summary['flights_scheduled']
    assert summary['participant_restarts'] == {'guidance': 1}
    assert 'guidance is back' in nodes.log('host0') and 'guidance is back' in nodes.log('host1')
    paths = [(msg.revision, msg.valid_from_step) for _t, _l, msg in
             read_decoded(tmp_path / 'run' / 'run.mcap', topics=['/uam/paths'])]
    revisions = [r for r, _s in paths]
    assert revisions == sorted(set(revisions)), revisions      # continued, never reused
    after = [s for _r, s in paths if s > gone_at]
    assert after, 'the new guidance never replanned'
    assert codes['host0'] == 0 and codes['host1'] == 0 and codes['guidance#1'] == 0, codes
