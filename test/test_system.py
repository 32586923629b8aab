"""The distributed system end to end: separate processes over real DDS, against the batch runner.

Every test starts the launcher as a user would (``uam run``): recorder, guidance (ours, a
user's, or none), two avoidance host processes and the simulator, each its own OS process.
"""

import json
import pathlib
import re
import subprocess
import sys
import time

from conftest import domain_env
import numpy as np
import pytest

from uam_common.conversions import paths_from_msg, traffic_from_msg

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'

pytestmark = pytest.mark.system


def launch(env, out_dir, *args, timeout=300):
    """Run ``uam run`` to completion; returns the CompletedProcess (output captured)."""
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(SCENARIO), '--out', str(out_dir),
               '--timeout', str(timeout - 30), *args]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f'launcher failed:\n{done.stdout[-6000:]}\n{done.stderr[-3000:]}'
    return done


def batch_run(strategy):
    from uam_sim import batch
    return batch.run(str(SCENARIO), strategy=strategy, out_dir=None, progress=False)


def sorted_trajectories(series):
    order = np.lexsort((series['traj_id'], series['traj_step']))
    return (series['traj_step'][order], series['traj_id'][order],
            np.asarray(series['traj_pos'], dtype=np.float64)[order])


def recorded(path, topic):
    from uam_tools.recording import read_decoded
    return [msg for _topic, _t, msg in read_decoded(path, topics=[topic])]


def assert_bag_holds_every_command(run_dir):
    """Every aircraft-step of the recorded traffic has its recorded command (a lock-step run
    without deadline misses): the bag misses none of the hosts' first messages either.
    """
    def pairs(topic):
        return {(m.step, int(a)) for m in recorded(run_dir, topic) for a in m.aircraft_ids}
    traffic, commanded = pairs('/uam/traffic'), pairs('/uam/commands')
    assert len(traffic) > 1000
    assert commanded == traffic, sorted(traffic ^ commanded)[:10]


@pytest.fixture(scope='module')
def lockstep_runs(tmp_path_factory):
    """One distributed lock-step run per strategy (shared by the tests below)."""
    runs = {}
    for strategy in ('baseline', 'guidance'):
        with domain_env() as env:
            out = tmp_path_factory.mktemp(f'run-{strategy}')
            runs[strategy] = (out, launch(env, out, '--strategy', strategy, '--hosts', '2'))
    return runs


@pytest.mark.parametrize('strategy', ['baseline', 'guidance'])
def test_lockstep_run_equals_batch_runner(lockstep_runs, strategy):
    out, done = lockstep_runs[strategy]
    assert 'recording vs simulator summary: identical' in done.stdout
    distributed = np.load(out / 'timeseries.npz')
    reference = batch_run(strategy)
    d_steps, d_ids, d_pos = sorted_trajectories(distributed)
    r_steps, r_ids, r_pos = sorted_trajectories(reference.timeseries)
    assert len(r_ids) > 1000, 'the scenario must exercise many aircraft-steps'
    np.testing.assert_array_equal(d_steps, r_steps)
    np.testing.assert_array_equal(d_ids, r_ids)
    np.testing.assert_allclose(d_pos, r_pos, rtol=0, atol=1e-6)
    # The recording alone (float64 traffic) gives the batch runner's figures.
    import json
    from_recording = json.loads((out / 'metrics.json').read_text())
    for key in ('average_min_separation_m', 'average_travel_speed_mps', 'trips_completed',
                'energy_per_trip_kwh', 'los_events', 'los_pair_steps'):
        assert from_recording[key] == pytest.approx(reference.metrics[key], rel=1e-9), key
    assert_bag_holds_every_command(out)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['deadline_misses'] == 0


@pytest.mark.parametrize('strategy', ['baseline', 'guidance'])
def test_traffic_split_into_sectors_equals_the_broadcast_run(lockstep_runs, tmp_path, strategy):
    """Each host takes only its sector's traffic and halo, commands the aircraft in its
    sector and passes agents on at the border (/uam/handover): the same trajectories, bit for
    bit, as the broadcast run, with aircraft handed over in both directions. Baseline: the
    agents fly their direct routes, from flight plans every host keeps.
    """
    with domain_env() as env:
        done = launch(env, tmp_path, '--strategy', strategy, '--hosts', '2',
                      '--traffic-split', 'sectors')
    assert 'recording vs simulator summary: identical' in done.stdout
    broadcast, _done = lockstep_runs[strategy]
    s_steps, s_ids, s_pos = sorted_trajectories(np.load(tmp_path / 'timeseries.npz'))
    b_steps, b_ids, b_pos = sorted_trajectories(np.load(broadcast / 'timeseries.npz'))
    np.testing.assert_array_equal(s_steps, b_steps)
    np.testing.assert_array_equal(s_ids, b_ids)
    np.testing.assert_array_equal(s_pos, b_pos)
    handovers = recorded(tmp_path, '/uam/handover')
    summary = json.loads((tmp_path / 'summary.json').read_text())
    # one hand-over per host and step (most of them empty; again for a step sent again)
    assert len({(m.host_index, m.step) for m in handovers}) == 2 * summary['steps'], (
        len(handovers), summary['steps'])
    moved = {(m.host_index, a.aircraft_id) for m in handovers for a in m.agents}
    assert len(moved) > 10 and {h for h, _a in moved} == {0, 1}, moved
    commanders = {m.sender for m in recorded(tmp_path, '/uam/commands')}
    assert len(commanders) == 2
    assert_bag_holds_every_command(tmp_path)
    assert summary['deadline_misses'] == 0 and summary['rejected_total'] == 0


def test_guidance_changes_the_trajectories(lockstep_runs):
    """Guard against a vacuous equality: the guided run really followed guidance's paths."""
    base = sorted_trajectories(np.load(lockstep_runs['baseline'][0] / 'timeseries.npz'))
    guided = sorted_trajectories(np.load(lockstep_runs['guidance'][0] / 'timeseries.npz'))
    assert len(base[0]) != len(guided[0]) or not np.allclose(base[2], guided[2])
    paths = recorded(lockstep_runs['guidance'][0], '/uam/paths')
    assert paths and paths[-1].method == 'fast'
    assert any(len(msg.region_ids) > 0 for msg in paths)


def test_recording_is_read_by_rosbags_with_the_published_counts(lockstep_runs):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    out, done = lockstep_runs['guidance']
    line = re.search(r'recorder: wrote (\d+) messages to \S+ \((.*)\)', done.stdout)
    assert line, done.stdout[-2000:]
    printed = {t: int(n) for t, n in re.findall(r'(/[\w/]+): (\d+)', line.group(2))}
    counts = {}
    # The run directory is a rosbag2 bag: rosbags opens it as one.
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _timestamp, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)       # every message decodes
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts == printed
    assert sum(counts.values()) == int(line.group(1))
    for topic in ('/clock', '/uam/scenario', '/uam/flight_plans', '/uam/traffic', '/uam/paths',
                  '/uam/guidance_status', '/uam/commands', '/uam/metrics', '/uam/markers',
                  '/uam/airspace'):
        assert counts.get(topic, 0) > 0, topic
    import json
    summary = json.loads((out / 'summary.json').read_text())
    # one traffic message per step (and per re-send of a late step), plus the state after the
    # last step
    assert counts['/uam/traffic'] == summary['steps'] + 1 + summary['traffic_resends']
    assert counts['/clock'] == summary['steps'] + 1


def test_replay_republishes_the_same_traffic(lockstep_runs, ros_env, tmp_path):
    from uam_tools.executables import executable_path
    from uam_tools.recording import read_messages
    source = lockstep_runs['baseline'][0]
    copy = tmp_path / 'replayed'
    recorder = subprocess.Popen(
        [executable_path('uam_tools', 'recorder'), '--ros-args', '-p', f'output:={copy}',
         '-p', 'topics:=["/uam/traffic"]'], env=ros_env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    try:
        time.sleep(2.0)
        replay = subprocess.run([executable_path('uam_tools', 'replay'), str(source), '--rate',
                                 '5', '--topics', '/uam/traffic', '--wait-subscribers', '10',
                                 '--start-delay', '1'],
                                env=ros_env, capture_output=True, text=True, timeout=120)
        assert replay.returncode == 0, replay.stdout + replay.stderr
        time.sleep(1.0)
    finally:
        recorder.send_signal(2)
        recorder_output, _ = recorder.communicate(timeout=30)
    original = [data for _t, _ty, _l, data in read_messages(source, topics=['/uam/traffic'])]
    again = [data for _t, _ty, _l, data in read_messages(copy, topics=['/uam/traffic'])]
    assert len(original) > 100
    if again != original:
        from rclpy.serialization import deserialize_message

        from uam_common.conversions import traffic_from_msg
        from uam_interfaces.msg import Traffic
        steps = [[traffic_from_msg(deserialize_message(d, Traffic)).step for d in data]
                 for data in (original, again)]
        assert steps[1] == steps[0], (len(original), len(again), recorder_output[-3000:])
    assert again == original


def test_external_guidance_drives_the_run_without_ours(ros_env, tmp_path):
    done = launch(ros_env, tmp_path, '--strategy', 'guidance', '--guidance-cmd',
                  f'{sys.executable} {ROOT / "examples" / "external_guidance.py"}')
    assert 'guidance_node' not in done.stdout          # ours was never started
    assert 'example guidance: detour' in done.stdout
    import json
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['trips_completed'] == summary['flights_scheduled'] > 10
    paths = recorded(tmp_path, '/uam/paths')
    assert paths and all(msg.method == 'example-detour' for msg in paths)
    # The aircraft flew the user's detours: they pass nearer the detour waypoint (120 m to
    # the right of the straight line's midpoint) than the midpoint of their direct route.
    # Avoidance manoeuvres may push single aircraft off (this run is not lock-step), so the
    # check is over the fleet.
    last = paths_from_msg(paths[-1])
    series = np.load(tmp_path / 'timeseries.npz')
    to_detour, detoured = [], []
    for aircraft_id, (waypoints, _regions) in last.items():
        track = series['traj_pos'][series['traj_id'] == aircraft_id][:, :2]
        midpoint = (waypoints[0, :2] + waypoints[-1, :2]) / 2
        near_detour = np.linalg.norm(track - waypoints[1, :2], axis=1).min()
        near_midpoint = np.linalg.norm(track - midpoint, axis=1).min()
        to_detour.append(near_detour)
        detoured.append(near_detour < near_midpoint)
    assert len(detoured) > 10
    assert np.mean(detoured) >= 0.8, (np.mean(detoured), to_detour)
    assert np.median(to_detour) < 60.0, to_detour


def test_closing_a_region_through_the_service(ros_env, tmp_path):
    """Close the centre region mid-run: after the replan that follows, nobody enters it."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from uam_common import contract
    from uam_interfaces.msg import Traffic
    from uam_interfaces.srv import SetRegionClosed

    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(SCENARIO), '--out', str(tmp_path),
               '--mode', 'realtime', '--rate', '10', '--timeout', '200']
    launcher = subprocess.Popen(command, env=ros_env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = Node('test_client', context=context)
    steps = []
    node.create_subscription(Traffic, contract.TRAFFIC.name, lambda m: steps.append(m.step),
                             contract.TRAFFIC.qos)
    client = node.create_client(SetRegionClosed, '/uam/guidance/set_region_closed')
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 120
        while (not steps or steps[-1] < 40) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert steps and steps[-1] >= 40, 'the run did not start'
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(SetRegionClosed.Request(region_ids=[0], closed=True))
        executor.spin_until_future_complete(future, timeout_sec=10)
        response = future.result()
        assert response is not None and response.success, response
        closed_at_step = steps[-1]
        # Submitting flights during the run: one inside the airspace, one outside it.
        from geometry_msgs.msg import Point

        from uam_interfaces.msg import FlightPlan
        from uam_interfaces.srv import SubmitFlight
        submit = node.create_client(SubmitFlight, '/uam/sim/submit_flight')
        assert submit.wait_for_service(timeout_sec=10)
        answers = []
        for destination in (Point(x=-800.0, y=400.0, z=500.0), Point(x=9000.0, y=0.0, z=500.0)):
            plan = FlightPlan(origin=Point(x=800.0, y=-400.0, z=500.0), destination=destination)
            future = submit.call_async(SubmitFlight.Request(plan=plan))
            executor.spin_until_future_complete(future, timeout_sec=10)
            answers.append(future.result())
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    output, _ = launcher.communicate(timeout=300)
    assert launcher.returncode == 0, output[-4000:]
    good, outside = answers
    assert good.accepted, good.message
    assert not outside.accepted and '9000.0' in outside.message and 'outside' in outside.message
    import json
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert good.aircraft_id == summary['flights_scheduled'] - 1
    assert summary['trips_completed'] == summary['flights_scheduled']   # the submitted one too

    from uam_common.conversions import time_s_of
    airspace = recorded(tmp_path, '/uam/airspace')
    closing = [m for m in airspace if m.regions[0].closed]
    assert closing, 'guidance never published R0 closed'
    # guidance's last handled step when the service closed R0
    handled_step = round(time_s_of(closing[0].header.stamp) / 1.0)
    assert handled_step >= closed_at_step - 5
    paths = recorded(tmp_path, '/uam/paths')
    # Real time plans asynchronously: the first paths after the closure may have been planned
    # on the status before it. The ones planned on it say so.
    replans = [m for m in paths if m.status_version >= closing[0].status_version]
    assert replans, 'no replan after the closure'
    assert replans[0].valid_from_step > handled_step
    replan = replans[0]
    traffic = {m.step: traffic_from_msg(m) for m in recorded(tmp_path, '/uam/traffic')}
    # Guidance plans from the traffic of a step at or before valid_from_step, so an aircraft
    # that was in R0 at any step in between may still start its route there (and leave).
    inside_at_replan = set()
    for step in range(handled_step, replan.valid_from_step + 1):
        if step in traffic:
            now = traffic[step]
            inside_at_replan |= set(now.ids[now.regions == 0].tolist())
    for aircraft_id, (_waypoints, regions) in paths_from_msg(replan).items():
        route = regions.tolist()
        if aircraft_id in inside_at_replan:     # may only leave: R0 first, never again
            route = route[1:] if route[:1] == [0] else route
        assert 0 not in route, (
            f'aircraft {aircraft_id} still routed through R0: {regions}; planned for step '
            f'{replan.valid_from_step} (closure handled at {handled_step}); its regions: '
            + str({k: traffic[k].regions[traffic[k].ids == aircraft_id].tolist()
                   for k in range(handled_step - 3, replan.valid_from_step + 4) if k in traffic}))
    entered = set()
    for step in sorted(traffic):
        if step <= replan.valid_from_step:
            continue
        now = traffic[step]
        entered |= set(now.ids[now.regions == 0].tolist()) - inside_at_replan
    assert not entered, f'aircraft {sorted(entered)} entered R0 after the replan'
    assert airspace[-1].regions[0].closed


@pytest.mark.parametrize('scenario,args', [
    ('uniform_od_20.yaml', ['--strategy', 'guidance', '--agents-per-node', '1']),
    ('plus_3d_100.yaml', ['--strategy', 'guidance', '--duration', '400', '--hosts', '3']),
    ('test/scenarios/default_keep_airborne.yaml', ['--strategy', 'guidance']),
])
def test_other_hostings_and_3d_equal_the_batch_runner(ros_env, tmp_path, scenario, args):
    """One rclpy Node per aircraft, a 3D band with three hosts, flights added during the run
    (closed-loop demand): still the batch result.
    """
    path = ROOT / scenario if '/' in scenario else ROOT / 'config' / 'scenarios' / scenario
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(path), '--out', str(tmp_path),
               '--timeout', '250', *args]
    done = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-5000:]
    from uam_sim import batch
    duration = float(args[args.index('--duration') + 1]) if '--duration' in args else None
    reference = batch.run(str(path), strategy='guidance', out_dir=None, progress=False,
                          duration_s=duration)
    d_steps, d_ids, d_pos = sorted_trajectories(np.load(tmp_path / 'timeseries.npz'))
    r_steps, r_ids, r_pos = sorted_trajectories(reference.timeseries)
    assert len(r_ids) > 200
    np.testing.assert_array_equal(d_ids, r_ids)
    np.testing.assert_array_equal(d_steps, r_steps)
    np.testing.assert_allclose(d_pos, r_pos, rtol=0, atol=1e-6)
    if 'plus_3d' in scenario:
        assert np.ptp(r_pos[:, 2]) > 20.0, 'a 3D run must use the altitude band'
    if 'keep_airborne' in scenario:       # refills flew, beyond the drawn schedule
        from uam_sim.demand import generate_flights
        from uam_sim.scenario import load_scenario
        drawn = len(generate_flights(load_scenario(path)))
        summary = json.loads((tmp_path / 'summary.json').read_text())
        assert summary['flights_scheduled'] > drawn + 8, (summary['flights_scheduled'], drawn)


def test_ctrl_c_stops_every_process_and_keeps_a_complete_recording(ros_env, tmp_path):
    import signal

    from uam_tools.recording import recording_info
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(SCENARIO), '--out', str(tmp_path),
               '--mode', 'realtime', '--rate', '1']
    launcher = subprocess.Popen(command, env=ros_env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
    lines = []
    deadline = time.monotonic() + 120
    for line in launcher.stdout:          # wait until the simulation is stepping
        lines.append(line)
        if 'steps/s' in line or time.monotonic() > deadline:
            break
    children = [int(p) for p in pathlib.Path(f'/proc/{launcher.pid}/task/{launcher.pid}/children')
                .read_text().split()]
    assert len(children) >= 5, ''.join(lines)    # recorder, guidance, 2 hosts, sim
    launcher.send_signal(signal.SIGINT)
    output, _ = launcher.communicate(timeout=60)
    assert launcher.returncode == 1, output[-3000:]      # interrupted: not a finished run
    assert 'interrupted' in output
    for pid in children:
        assert not pathlib.Path(f'/proc/{pid}').exists() or \
            'Z' in pathlib.Path(f'/proc/{pid}/stat').read_text().split()[2], f'{pid} still runs'
    info = recording_info(tmp_path)
    assert info.complete and info.topics['/uam/traffic'].message_count > 0


def test_scheduled_no_fly_zone_is_applied_through_the_service_as_in_batch(ros_env, tmp_path):
    """The simulator closes R0 at t = 40 s through guidance's service: same run as in-process,
    and after the replan at the closing step no aircraft enters R0 until it reopens.
    """
    path = ROOT / 'test' / 'scenarios' / 'default_with_closure.yaml'
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(path), '--out', str(tmp_path),
               '--timeout', '250']
    done = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-5000:]
    assert 't = 40 s: closing regions [0]' in done.stdout
    assert 't = 140 s: opening regions [0]' in done.stdout
    from uam_sim import batch
    reference = batch.run(str(path), out_dir=None, progress=False)
    d = sorted_trajectories(np.load(tmp_path / 'timeseries.npz'))
    r = sorted_trajectories(reference.timeseries)
    np.testing.assert_array_equal(d[1], r[1])
    np.testing.assert_allclose(d[2], r[2], rtol=0, atol=1e-6)
    traffic = {m.step: traffic_from_msg(m) for m in recorded(tmp_path, '/uam/traffic')}
    inside_at_close = set(traffic[40].ids[traffic[40].regions == 0].tolist())
    entered = set()
    for step in range(41, 140):
        if step in traffic:
            now = traffic[step]
            entered |= set(now.ids[now.regions == 0].tolist()) - inside_at_close
    assert not entered, f'aircraft {sorted(entered)} entered R0 while it was closed'
    # and R0 is used again once it reopens, or at least before it closed (not vacuous)
    used_before = set().union(*(set(traffic[s].ids[traffic[s].regions == 0].tolist())
                                for s in range(0, 40) if s in traffic))
    assert used_before, 'R0 was never used before closing: the test would prove nothing'
