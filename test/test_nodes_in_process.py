"""Every node of the system in one process (a Context per run, rclpy's test style), fed random
malformed messages of every kind on every topic and service while it runs.

The simulator, guidance and two avoidance hosts (the real node classes, with the parameters the
launcher gives them) run lock-step on one executor; an injector node sends cases of
``malformed.CASES`` drawn by hypothesis. Nothing may get in: the run equals the batch runner bit
for bit, no node raises, and every injected kind is counted (node, topic, reason) in the
simulator's summary.
"""

import pathlib
import random
import time

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import malformed
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

from uam_common.airspace import Airspace

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.system


def short_scenario(directory, strategy='guidance', duration_s=90.0):
    data = yaml.safe_load((ROOT / 'config' / 'scenarios' / 'default.yaml').read_text())
    data.update(strategy=strategy, duration_s=duration_s)
    for stream in data['demand']['inflow']:
        stream['end_s'] = 45.0
    path = pathlib.Path(directory) / f'short-{strategy}.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def node_parameters(scenario_path, out_dir, hosts=2):
    """{node name: [Parameter]} as the launcher writes them for ``uam run``."""
    from uam_sim.scenario import load_scenario
    from uam_tools import launcher
    args = launcher.build_parser().parse_args(['--hosts', str(hosts), '--no-record'])
    scenario = load_scenario(scenario_path)
    args.guidance_sync = scenario.uses_guidance
    params = launcher.node_parameters(scenario, args, out_dir, str(scenario_path))
    return {name: [Parameter(k, value=v) for k, v in entry['ros__parameters'].items()]
            for name, entry in params.items()}


class System:
    """Simulator, guidance and hosts as in-process nodes on one executor."""

    def __init__(self, context, scenario_path, out_dir, hosts=2):
        from uam_avoidance.avoidance_host import AvoidanceHost
        from uam_guidance.guidance_node import GuidanceNode
        from uam_sim.sim_node import SimNode
        params = node_parameters(scenario_path, out_dir, hosts)
        self.executor = SingleThreadedExecutor(context=context)
        self.nodes = [GuidanceNode(context=context, parameter_overrides=params['/uam/guidance'])]
        for index in range(hosts):
            self.nodes.append(AvoidanceHost(self.executor, context=context,
                                            parameter_overrides=params[f'/avoidance_host_{index}'],
                                            name=f'avoidance_host_{index}'))
        overrides = [p for p in params['/uam/sim'] if p.name != 'output_dir'] + [
            Parameter('final_drain_s', value=1.5), Parameter('progress_period_s', value=60.0)]
        self.sim = SimNode(context=context, parameter_overrides=overrides)
        self.nodes.append(self.sim)
        for node in self.nodes:
            self.executor.add_node(node)

    def spin_until(self, done, timeout_s):
        deadline = time.monotonic() + timeout_s
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def close(self):
        self.executor.shutdown()
        for node in self.nodes:
            for group in getattr(node, 'groups', {}).values():
                group.destroy_node()
            node.destroy_node()


def trajectories(series):
    order = np.lexsort((series['traj_id'], series['traj_step']))
    return series['traj_id'][order], np.asarray(series['traj_pos'])[order]


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    from uam_sim import batch
    path = short_scenario(tmp_path_factory.mktemp('scenario'))
    return path, batch.run(str(path), out_dir=None, progress=False)


@settings(max_examples=2, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(cases=st.lists(st.sampled_from(malformed.CASES), min_size=40, max_size=80),
       rng=st.randoms(use_true_random=False))
def test_every_node_survives_malformed_messages_and_still_equals_the_batch_runner(
        ros_domain, tmp_path, reference, cases, rng):
    scenario_path, batch_result = reference
    cases = list(malformed.CASES) + cases            # every kind at least once
    rng.shuffle(cases)
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    system = None
    try:
        system = System(context, scenario_path, tmp_path)
        injector = malformed.Injector(Node('injector', context=context), malformed.Context(
            Airspace(system.sim.sim.airspace.config), host_count=2))
        system.executor.add_node(injector.node)
        sim = system.sim
        assert system.spin_until(lambda: sim.sim.step_index >= 3, 120), 'the run did not start'
        pending = list(cases)
        while pending and not sim.finished.done():
            if injector.inject(pending[0], random.Random(rng.random())):
                pending.pop(0)
            system.spin_until(lambda: False, 0.01)
        assert not pending, 'the run ended before every case was injected'
        assert system.spin_until(sim.finished.done, 120), 'the run did not finish'
        summary = sim.summary
    finally:
        if system is not None:
            system.close()
        rclpy.try_shutdown(context=context)
    ids, pos = trajectories(sim.sim.metrics.timeseries())
    r_ids, r_pos = trajectories(batch_result.timeseries)
    np.testing.assert_array_equal(ids, r_ids)
    np.testing.assert_array_equal(pos, r_pos)
    assert summary['deadline_misses'] == 0
    counted = {(row['topic'], row['reason']) for row in summary['rejected_messages']}
    for name, topic, reason in injector.sent:
        assert any(t == topic and (reason is None or r == reason) for t, r in counted), \
            (name, sorted(counted))
    assert summary['rejected_total'] >= len(injector.sent)
    refused = [(name, answer) for name, answer in injector.answers
               if answer is None or getattr(answer, 'success', getattr(answer, 'accepted', 0))]
    assert not refused, refused
