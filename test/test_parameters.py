"""The nodes' parameters as a user meets them: ranges, integers for doubles, misspelt keys, and
changes while running through the standard SetParameters service.

Real nodes: guidance and the simulator in-process (each test its own Context and DDS domain), set
through an rclpy parameter client as ``ros2 param set`` does; guidance as a process for the
command line (``--params-file``, ``-p``).
"""

import pathlib
import subprocess
import time

import pytest
from rcl_interfaces.srv import DescribeParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

from uam_interfaces.srv import Replan
from uam_tools.executables import executable_path

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'
pytestmark = pytest.mark.system


class Client:
    """A parameter client of one node, as ``ros2 param`` uses: the node's own services."""

    def __init__(self, context, executor, target):
        self.node = Node('param_client', context=context)
        self.executor = executor
        executor.add_node(self.node)
        self.set_client = self.node.create_client(SetParameters, f'{target}/set_parameters')
        self.describe_client = self.node.create_client(DescribeParameters,
                                                       f'{target}/describe_parameters')

    def call(self, client, request):
        assert self.spin_until(client.service_is_ready, 60), 'parameter service not found'
        future = client.call_async(request)
        assert self.spin_until(future.done, 120), 'no answer from the parameter service'
        return future.result()

    def spin_until(self, done, timeout_s):
        deadline = time.monotonic() + timeout_s
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def set(self, name, value):
        """(successful, reason) of setting one parameter."""
        request = SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()])
        result = self.call(self.set_client, request).results[0]
        return result.successful, result.reason

    def describe(self, name):
        return self.call(self.describe_client,
                         DescribeParameters.Request(names=[name])).descriptors[0]


@pytest.fixture
def context(ros_domain):
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    rclpy.shutdown(context=context)


def test_guidance_parameters_through_the_set_parameters_service(context):
    from uam_guidance.guidance_node import GuidanceNode
    # An integer for a double, as `-p replan_period_s:=30` gives it.
    guidance = GuidanceNode(context=context,
                            parameter_overrides=[Parameter('replan_period_s', value=30)])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(guidance)
    client = Client(context, executor, '/uam/guidance')
    try:
        assert guidance.get_parameter('replan_period_s').value == 30.0
        assert guidance.manager.replan_period_s == 30.0
        descriptor = client.describe('replan_period_s')
        assert not descriptor.read_only
        assert descriptor.floating_point_range[0].from_value == pytest.approx(1e-3)

        assert client.set('replan_period_s', 20) == (True, '')     # integer for a double
        assert guidance.manager.replan_period_s == 20.0
        ok, reason = client.set('replan_period_s', -5.0)
        assert not ok and 'replan_period_s' in reason and 'range' in reason
        assert guidance.manager.replan_period_s == 20.0

        ok, reason = client.set('planner', 'fastest')
        assert not ok and "unknown planner 'fastest'" in reason and 'exhaustive' in reason
        assert guidance.method == 'fast'
        ok, reason = client.set('planner_params', '{no_such_option: 1}')
        assert not ok and 'no_such_option' in reason
        assert client.set('planner', 'direct') == (True, '')
        assert guidance.method == 'direct' and guidance.manager.planner.name == 'direct'

        version = guidance.airspace.status_version
        assert client.set('airspace.critical_accumulation', 4) == (True, '')
        assert set(guidance.airspace.critical_accumulation.tolist()) == {4.0}
        assert guidance.airspace.status_version > version
        ok, reason = client.set('airspace.critical_accumulation', -3.0)
        assert not ok and 'range' in reason

        replan = client.node.create_client(Replan, '/uam/guidance/replan')
        answer = client.call(replan, Replan.Request())      # no traffic yet: nothing to plan
        assert not answer.success and 'nothing to replan' in answer.message
        assert answer.revision == 0 and answer.plan_ms == 0.0

        ok, reason = client.set('asynchronous_replans', True)
        assert not ok and 'read-only' in reason
        ok, reason = client.set('replan_on_new_flights', 'yes')
        assert not ok and 'type' in reason
    finally:
        executor.shutdown()
        client.node.destroy_node()
        guidance.destroy_node()


def test_sim_parameters_through_the_set_parameters_service(context):
    from uam_sim.sim_node import SimNode
    sim = SimNode(context=context, parameter_overrides=[
        Parameter('scenario', value=str(SCENARIO)), Parameter('rate', value=2),
        Parameter('progress_period_s', value=60)])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    client = Client(context, executor, '/uam/sim')
    try:
        assert sim.p['rate'] == 2.0 and sim.scheduler.step_period_s == sim.sim.dt_s / 2.0
        assert client.set('markers_period_s', 0) == (True, '')     # markers off
        assert sim.p['markers_period_s'] == 0.0
        assert client.set('rate', 4) == (True, '')
        assert sim.scheduler.step_period_s == sim.sim.dt_s / 4.0
        assert client.set('command_deadline_s', 3.5) == (True, '')
        assert sim.scheduler.command_deadline_s == 3.5
        ok, reason = client.set('rate', 0.0)
        assert not ok and 'rate' in reason and 'range' in reason
        assert sim.scheduler.step_period_s == sim.sim.dt_s / 4.0
        ok, reason = client.set('scenario', 'other.yaml')
        assert not ok and 'read-only' in reason
    finally:
        executor.shutdown()
        client.node.destroy_node()
        sim.destroy_node()


def test_bad_values_at_start_are_clear_errors(context):
    from uam_guidance.guidance_node import GuidanceNode
    from uam_sim.sim_node import SimNode
    cases = [(GuidanceNode, [Parameter('replan_period_s', value=0.0)],
              'replan_period_s: 0.0 is outside its range [0.001, inf]'),
             (GuidanceNode, [Parameter('replan_period_s', value='often')],
              "replan_period_s: expected a double, got a string 'often'"),
             (GuidanceNode, [Parameter('replan_perod_s', value=30.0)],
              "'replan_perod_s' in -p or the node's constructor (did you mean "
              "'replan_period_s'?)"),
             (SimNode, [Parameter('scenario', value=str(SCENARIO)),
                        Parameter('mode', value='fast')], "expected 'lockstep' or 'realtime'"),
             (SimNode, [Parameter('scenario', value=str(SCENARIO)),
                        Parameter('host_count', value=-1)], 'host_count: -1 is outside')]
    for cls, overrides, message in cases:
        with pytest.raises(ValueError) as error:
            cls(context=context, parameter_overrides=overrides)
        assert message in str(error.value)


def test_avoidance_host_reports_a_bad_value_as_an_exit(context):
    from uam_avoidance.avoidance_host import AvoidanceHost
    executor = SingleThreadedExecutor(context=context)
    with pytest.raises(SystemExit, match=r'orca.max_speed_mps: -1.0 is outside its range'):
        AvoidanceHost(executor, context=context,
                      parameter_overrides=[Parameter('orca.max_speed_mps', value=-1.0)])
    executor.shutdown()


def run_guidance(ros_env, *ros_args):
    return subprocess.run([executable_path('uam_guidance', 'guidance_node'), '--ros-args',
                           *ros_args], env=ros_env, capture_output=True, text=True, timeout=180)


def test_misspelt_key_in_a_params_file_is_named_with_its_file(ros_env, tmp_path):
    params = yaml.safe_load((ROOT / 'config' / 'ros_params.yaml').read_text())
    params['/uam/guidance']['ros__parameters']['replan_periode_s'] = 30
    params['/**'] = {'ros__parameters': {'meant_for_another_node': 1}}
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(params))
    done = run_guidance(ros_env, '--params-file', str(path))
    assert done.returncode == 2, done.stdout + done.stderr
    assert f"'replan_periode_s' in {path}" in done.stderr
    assert "did you mean 'replan_period_s'" in done.stderr
    assert 'meant_for_another_node' not in done.stderr        # a wildcard section's key
    assert 'Traceback' not in done.stderr


def test_out_of_range_value_on_the_command_line_is_a_clear_error(ros_env):
    done = run_guidance(ros_env, '-p', 'replan_period_s:=-30')
    assert done.returncode == 2, done.stdout + done.stderr
    assert 'replan_period_s: -30.0 is outside its range' in done.stderr
    assert 'Traceback' not in done.stderr


def test_the_shipped_params_file_names_only_declared_parameters():
    from uam_avoidance.avoidance_host import ORCA_DESCRIPTIONS
    from uam_avoidance.avoidance_host import PARAMETERS as HOST
    from uam_common.parameters import AIRSPACE_DESCRIPTIONS
    from uam_guidance.guidance_node import PARAMETERS as GUIDANCE
    from uam_sim.sim_node import PARAMETERS as SIM
    common = {'use_sim_time'}
    declared = {'/uam/guidance': set(GUIDANCE) | set(AIRSPACE_DESCRIPTIONS) | common,
                '/uam/sim': set(SIM) | common,
                '/avoidance_host': set(HOST) | set(ORCA_DESCRIPTIONS) | set(AIRSPACE_DESCRIPTIONS)
                | common}
    params = yaml.safe_load((ROOT / 'config' / 'ros_params.yaml').read_text())
    for node, names in declared.items():
        assert set(params[node]['ros__parameters']) <= names, node


def test_integer_for_a_double_on_the_command_line_is_taken(ros_env):
    # The misspelt key stops the node after every declared parameter was read: so the integer
    # for the double got through, and the message names only the misspelling.
    done = run_guidance(ros_env, '-p', 'replan_period_s:=30', '-p', 'planner:=direct',
                        '-p', 'replan_perod_s:=30')
    assert done.returncode == 2, done.stdout + done.stderr
    assert "'replan_perod_s' in -p or the node's constructor" in done.stderr
    assert 'expected a double' not in done.stderr and 'Traceback' not in done.stderr



def test_misspelt_key_in_a_nested_section_is_named_with_its_file(ros_env, tmp_path):
    path = tmp_path / 'nested.yaml'
    path.write_text('/uam:\n  guidance:\n    ros__parameters:\n      planner: direct\n'
                    '      airspace:\n        ring: 2\n')
    done = run_guidance(ros_env, '--params-file', str(path))
    assert done.returncode == 2, done.stdout + done.stderr
    assert f"'airspace.ring' in {path} (did you mean 'airspace.rings'?)" in done.stderr
