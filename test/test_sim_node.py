"""The simulator node in process, the way rclpy tests its own nodes: a Context per test.

A fake avoidance host in the same process answers the traffic with the in-process controller
(the batch runner's guidance-free agents), announced on /uam/participants like a real host. The
node must then give the batch runner's run, survive every malformed input, accept commands only
from the owning host, and recover lost traffic and commands by sending a step again.
"""

import time

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

from uam_common import contract
from uam_common.conversions import commands_to_msg, traffic_from_msg
from uam_interfaces.msg import Participant, Traffic, VelocityCommands
from uam_sim import batch
from uam_sim.demand import generate_flights
from uam_sim.scenario import load_scenario
from uam_sim.simulation import InProcessController

ROOT = __import__('pathlib').Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.system


@pytest.fixture
def context(ros_domain):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def short_scenario(tmp_path):
    data = yaml.safe_load((ROOT / 'config' / 'scenarios' / 'default.yaml').read_text())
    data.update(strategy='baseline', duration_s=80.0)
    for stream in data['demand']['inflow']:
        stream['end_s'] = 40.0
    path = tmp_path / 'short.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


class FakeHost(Node):
    """An avoidance host of ``index`` of ``count`` hosts, computing in process.

    Args:
        drop: called with (kind, step) for 'traffic' and 'commands'; True drops that message
            (a lossy network) - answers to a repeated step come from the cache, never
            recomputed.
    """

    def __init__(self, scenario, context, index=0, count=1, name='fake_host', drop=None):
        super().__init__(name, namespace='/uam/avoidance', context=context)
        self.index, self.count = index, count
        self.flights = generate_flights(scenario)
        from uam_common.airspace import Airspace
        self.controller = InProcessController(scenario, Airspace(scenario.airspace))
        self.known = set()
        self.drop = drop or (lambda kind, step: False)
        self.cache = {}
        self.computed = []
        self.pub = self.create_publisher(VelocityCommands, contract.COMMANDS.name,
                                         contract.COMMANDS.qos)
        self.create_subscription(Traffic, contract.TRAFFIC.name, self.on_traffic,
                                 contract.TRAFFIC.qos)
        announce = self.create_publisher(Participant, contract.PARTICIPANTS.name,
                                         contract.PARTICIPANTS.qos)
        announce.publish(Participant(
            node=self.get_fully_qualified_name(), role=Participant.ROLE_AVOIDANCE,
            incarnation=1 + index, ready=True, host_index=index, host_count=count,
            command_senders=[self.get_fully_qualified_name()], traffic_subscriptions=1))

    def on_traffic(self, msg):
        if self.drop('traffic', msg.step):
            return
        traffic = traffic_from_msg(msg)
        if traffic.step not in self.cache:
            self.controller.on_arrivals(traffic.arrived_ids)
            new = np.array([i for i in traffic.ids.tolist() if i not in self.known], dtype=int)
            if len(new):
                self.controller.on_spawn(new, self.flights.origins[new],
                                         self.flights.destinations[new])
                self.known.update(new.tolist())
            commands, excluded = self.controller.commands(traffic)
            own = traffic.ids % self.count == self.index
            self.cache[traffic.step] = commands_to_msg(
                traffic.step, traffic.time_s, self.get_fully_qualified_name(), traffic.ids[own],
                commands[own], [i for i in excluded if i % self.count == self.index])
            self.computed.append(traffic.step)
        if len(self.cache[traffic.step].aircraft_ids) and not self.drop('commands', msg.step):
            self.pub.publish(self.cache[traffic.step])


def spin_until(executor, done, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return done()


def make_sim(context, scenario_path, **overrides):
    from uam_sim.sim_node import SimNode
    values = {'scenario': str(scenario_path), 'host_count': 1, 'command_deadline_s': 20.0,
              'resend_period_s': 0.3, 'final_drain_s': 0.1, 'progress_period_s': 60.0}
    values.update(overrides)
    return SimNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in values.items()])


def trajectories(series):
    order = np.lexsort((series['traj_id'], series['traj_step']))
    return series['traj_id'][order], np.asarray(series['traj_pos'])[order]


def assert_equals_batch(sim, scenario_path):
    reference = batch.run(str(scenario_path), out_dir=None, progress=False)
    ids, pos = trajectories(sim.sim.metrics.timeseries())
    r_ids, r_pos = trajectories(reference.timeseries)
    assert len(r_ids) > 300
    np.testing.assert_array_equal(ids, r_ids)
    np.testing.assert_array_equal(pos, r_pos)


def run(context, sim, *nodes, timeout_s=120):
    executor = SingleThreadedExecutor(context=context)
    for node in (sim, *nodes):
        executor.add_node(node)
    try:
        assert spin_until(executor, sim.finished.done, timeout_s), 'the run did not finish'
    finally:
        executor.shutdown()
        for node in (sim, *nodes):
            node.destroy_node()
    return sim.summary


def test_node_equals_the_batch_runner_with_an_in_process_host(context, short_scenario):
    sim = make_sim(context, short_scenario)
    host = FakeHost(load_scenario(short_scenario), context)
    summary = run(context, sim, host)
    assert summary['deadline_misses'] == 0
    assert summary['rejected_total'] == 0
    assert host.computed == sorted(set(host.computed))       # each step computed once
    assert_equals_batch(sim, short_scenario)


def test_lost_traffic_and_commands_are_sent_again_and_answered_from_the_cache(
        context, short_scenario):
    rng = np.random.default_rng(3)
    lost = []

    def drop(kind, step):
        if rng.random() < 0.3:
            lost.append((kind, step))
            return True
        return False
    sim = make_sim(context, short_scenario)
    host = FakeHost(load_scenario(short_scenario), context, drop=drop)
    summary = run(context, sim, host)
    assert {kind for kind, _ in lost} == {'traffic', 'commands'}
    assert summary['traffic_resends'] > 0
    assert summary['deadline_misses'] == 0
    assert host.computed == sorted(set(host.computed))       # never recomputed
    assert_equals_batch(sim, short_scenario)


def test_region_outlines_go_out_at_their_own_period_the_aircraft_every_step(
        context, short_scenario):
    from visualization_msgs.msg import MarkerArray
    sim = make_sim(context, short_scenario, markers_period_s=1.0, region_markers_period_s=10.0)
    host = FakeHost(load_scenario(short_scenario), context)
    watcher = Node('markers_watcher', context=context)
    received = []        # (time [s], marker namespaces)
    watcher.create_subscription(
        MarkerArray, contract.MARKERS.name,
        lambda m: received.append((m.markers[0].header.stamp.sec,
                                   [marker.ns for marker in m.markers])),
        contract.MARKERS.qos)
    run(context, sim, host, watcher)
    assert len(received) > 30
    assert all(names[0] == 'aircraft' for _t, names in received)
    # The first message carries the outlines, then every 10 simulated seconds; in between the
    # aircraft alone, so the outlines (15 times the aircraft's cost at city scale) go out a
    # tenth as often.
    assert received[0][1] == ['aircraft', 'regions']
    later = [t for t, names in received[1:] if 'regions' in names]
    assert len(later) >= 3 and set(np.diff(later).tolist()) == {10}, later
    assert len(later) <= len(received) // 10 + 1


def test_waiting_for_the_end_of_the_run_adds_nothing_per_callback(context):
    """The simulator's main loop (``spin_until_done``) must not grow with the callbacks it runs:
    rclpy's own spin_until_future_complete adds a callback to the future per executed callback
    (ros2/rclpy#1371), a linear RSS growth over a long run.
    """
    from rclpy.task import Future

    from uam_sim.sim_node import spin_until_done
    node = Node('ticker', context=context)
    future = Future()
    ticks = []

    def tick():
        ticks.append(1)
        if len(ticks) == 300:
            # Still waiting after 299 callbacks: nothing may have been registered on it.
            ticks.append(len(future._callbacks))
            future.set_result(None)

    node.create_timer(0.001, tick)
    try:
        spin_until_done(node, future, SingleThreadedExecutor(context=context))
    finally:
        node.destroy_node()
    assert future.done()
    assert ticks[-1] == 0, f'{ticks[-1]} callbacks accumulated on the future in 299 ticks'
