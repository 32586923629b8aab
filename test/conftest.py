"""Workspace-level fixtures: an isolated ROS 2 environment per test for process-level tests."""

import itertools
import os

import pytest

# DDS domain per test: distinct from other test sessions on this machine (pid) and from the
# previous test of this session (counter), so stray processes never cross-talk.
_domains = itertools.count()


@pytest.fixture
def ros_env():
    """Environment for child processes: a fresh ROS_DOMAIN_ID, discovery kept on localhost."""
    domain = 1 + (os.getpid() * 7 + next(_domains)) % 200
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    return env
