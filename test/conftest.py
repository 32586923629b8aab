"""Workspace-level fixtures: an isolated ROS 2 environment per test for process-level tests.

Every DDS domain a test uses comes from one allocator (``uam_tools.domains``): reserved for the
test's lifetime, free of other participants, shared with ROS's own domain_coordinator scheme,
so concurrent test sessions and runs on this machine never cross-talk.
"""

import contextlib
import os
import pathlib

import pytest
import yaml

from uam_tools.domains import reserved_domain


def environment_for(domain_id):
    """Environment for child processes on ``domain_id``, discovery kept on localhost."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')


@contextlib.contextmanager
def domain_env():
    """A reserved domain and the environment on it, for fixtures wider than one test."""
    with reserved_domain() as domain_id:
        yield environment_for(domain_id)


@pytest.fixture
def ros_domain():
    """A DDS domain id reserved for this test."""
    with reserved_domain() as domain_id:
        yield domain_id


@pytest.fixture
def ros_env(ros_domain):
    """Environment for child processes: the test's own ROS_DOMAIN_ID, discovery on localhost."""
    return environment_for(ros_domain)


DEFAULT_SCENARIO = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'scenarios' / \
    'default.yaml'


def scenario_variant(directory, duration_s, demand_end_s):
    """The default scenario with other durations (longer: time to kill and restart a process
    mid-run; shorter: a quicker test). Returns the path of the variant written in directory.
    """
    data = yaml.safe_load(DEFAULT_SCENARIO.read_text())
    data['duration_s'] = duration_s
    for stream in data['demand']['inflow']:
        stream['end_s'] = demand_end_s
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f'default-{duration_s:.0f}s.yaml'
    path.write_text(yaml.safe_dump(data))
    return path
