"""The live ROS graph of a running system against the contract tables (uam_common.contract).

The simulator, guidance and two avoidance hosts run lock-step in one process (the real node
classes with the launcher's parameters, as in test_nodes_in_process); a probe node reads the
graph as ``ros2 topic info -v`` / ``ros2 service list -t`` do and compares names, types and the
QoS that discovery carries (reliability, durability, liveliness lease) with the tables. The
same run answers a Replan request: the answer names the revision that reached /uam/paths.
"""

import pathlib
import re

import pytest
import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy
from test_nodes_in_process import short_scenario, System

from uam_common import contract
from uam_interfaces.msg import FlightPaths
from uam_interfaces.srv import Replan
from uam_tools.domains import reserved_domain

pytestmark = pytest.mark.system

# Services every rclpy node offers under its own name (parameters, type descriptions).
NODE_SERVICES = {'describe_parameters', 'get_parameter_types', 'get_parameters',
                 'list_parameters', 'set_parameters', 'set_parameters_atomically',
                 'get_type_description'}

# The nodes a contract role stands for ('any' and 'every node': anyone).
ROLES = {'sim': lambda node: node == '/uam/sim',
         'guidance': lambda node: node == '/uam/guidance',
         'avoidance': lambda node: node.startswith(('/uam/avoidance/', '/uam/aircraft/'))}


@pytest.fixture(scope='module')
def running(tmp_path_factory):
    """(system, probe node) of a run that is past its first steps with aircraft in the air."""
    directory = tmp_path_factory.mktemp('graph')
    scenario = short_scenario(directory, duration_s=240.0)
    with reserved_domain() as domain_id:
        context = Context()
        rclpy.init(context=context, domain_id=domain_id)
        system = None
        try:
            system = System(context, scenario, directory)
            probe = rclpy.create_node('contract_probe', context=context)
            system.executor.add_node(probe)
            system.nodes.append(probe)
            guidance = system.nodes[0]
            assert system.spin_until(
                lambda: system.sim.sim.step_index >= 3 and guidance.last_traffic is not None
                and len(guidance.last_traffic.ids) > 0, 300), 'the run did not start'
            yield system, probe
        finally:
            if system is not None:
                system.close()
            rclpy.shutdown(context=context)


def _qos_matches(info, qos):
    return info.qos_profile.reliability == qos.reliability and \
        info.qos_profile.durability == qos.durability


def test_live_topics_services_and_qos_equal_the_contract(running):
    system, probe = running
    # The run is a broadcast one: the split's topics have no publisher in it.
    names = {t.name for t in contract.TOPICS if t not in contract.SPLIT_ONLY_TOPICS}
    assert system.spin_until(lambda: names <= dict(probe.get_topic_names_and_types()).keys(),
                             60), 'contract topics missing from the graph'
    topics = dict(probe.get_topic_names_and_types())
    for topic in contract.TOPICS:
        if topic in contract.SPLIT_ONLY_TOPICS:
            continue
        assert topics[topic.name] == [topic.type_name], topic.name
        publishers = probe.get_publishers_info_by_topic(topic.name)
        assert publishers, f'{topic.name}: no publisher'
        for info in publishers:
            assert _qos_matches(info, topic.qos), (topic.name, info.node_name, info.qos_profile)
            node = f'{info.node_namespace.rstrip("/")}/{info.node_name}'
            assert ROLES.get(topic.publisher, lambda _n: True)(node), (topic.name, node)
        for info in probe.get_subscriptions_info_by_topic(topic.name):
            if topic is contract.CLOCK_TOPIC:
                # rclpy's own time source subscribes best effort: compatible with the contract.
                assert info.qos_profile.durability == DurabilityPolicy.VOLATILE
                continue
            assert _qos_matches(info, topic.subscription_qos), (topic.name, info.node_name)
    status = contract.GUIDANCE_STATUS
    lease = Duration(seconds=contract.GUIDANCE_LEASE_S)
    assert all(info.qos_profile.liveliness_lease_duration == lease
               for info in probe.get_publishers_info_by_topic(status.name))
    watchers = probe.get_subscriptions_info_by_topic(status.name)
    assert len(watchers) == 2 and all(
        info.qos_profile.liveliness_lease_duration == status.subscription_qos
        .liveliness_lease_duration for info in watchers)
    # Nothing of ours outside the table.
    ours = {n for n in topics if n.startswith('/uam/')}
    assert ours <= names, ours - names

    services = dict(probe.get_service_names_and_types())
    for entry in contract.SERVICES:
        assert services.get(entry.name) == [entry.type_name], entry.name
    extra = {n for n in services if n.startswith('/uam/')
             and n.rsplit('/', 1)[1] not in NODE_SERVICES} - {s.name for s in contract.SERVICES}
    assert not extra


def test_replan_answers_the_revision_it_published(running):
    system, probe = running
    guidance = system.nodes[0]
    received = []
    probe.create_subscription(FlightPaths, contract.PATHS.name, received.append,
                              contract.PATHS.subscription_qos)
    client = probe.create_client(Replan, contract.REPLAN.name)
    assert system.spin_until(client.service_is_ready, 60)
    refusals = []
    for _attempt in range(10):
        assert system.spin_until(lambda: len(guidance.last_traffic.ids) > 0, 60)
        before = guidance.published_revision
        step = guidance.last_traffic.step
        future = client.call_async(Replan.Request())
        assert system.spin_until(future.done, 120), 'no answer from replan'
        answer = future.result()
        if answer.success:
            break
        # The step was replanned by a trigger already (at most one replan per step).
        assert 'replanned already' in answer.message, answer.message
        assert answer.revision <= guidance.published_revision and answer.plan_ms == 0.0
        refusals.append(answer.message)
        if not system.spin_until(lambda s=step: guidance.last_traffic.step > s, 60):
            break                       # the run is over: fail with the refusals
    assert answer.success, refusals
    assert answer.revision > before
    assert answer.plan_ms > 0.0
    assert system.spin_until(lambda: any(m.revision == answer.revision for m in received), 60)
    published = next(m for m in received if m.revision == answer.revision)
    assert published.plan_ms == answer.plan_ms
    assert published.valid_from_step >= step + 1
    # The next acknowledgements name it (or a later replan's).
    assert system.spin_until(lambda: guidance.answered is not None
                             and guidance.answered[0] > step + 1, 120)
    assert guidance.answered[1].revision >= answer.revision
    # Twice within one step (no spinning between: no traffic step in between): one replan.
    assert system.spin_until(lambda: len(guidance.last_traffic.ids) > 0, 60)
    first = guidance.on_replan(Replan.Request(), Replan.Response())
    second = guidance.on_replan(Replan.Request(), Replan.Response())
    assert not second.success and 'replanned already' in second.message
    assert second.revision == guidance.published_revision
    assert first.revision <= second.revision


def test_readme_tables_list_every_topic_and_service_of_the_contract():
    readme = (pathlib.Path(__file__).resolve().parents[1] / 'README.md').read_text()
    rows = dict(re.findall(r'^\| `(/[^`]+)` \| `([^`]+)`', readme, flags=re.MULTILINE))
    for entry in (*contract.TOPICS, *contract.SERVICES):
        package, _kind, name = entry.type_name.split('/')
        assert rows.get(entry.name) == f'{package}/{name}', entry.name
    assert set(rows) == {e.name for e in (*contract.TOPICS, *contract.SERVICES)}
