"""Real processes over DDS, started as a user would start them, and ros2-run-style lookup."""

import os
import subprocess
import sys

import pytest

from uam_tools.executables import executable_path, ExecutableNotFound

EXECUTABLES = [
    ('uam_sim', 'sim_node'), ('uam_tools', 'recorder'), ('uam_tools', 'replay'),
    ('uam_tools', 'uam'),
    ('uam_tools', 'smoke_talker'), ('uam_tools', 'smoke_listener'),
    ('uam_guidance', 'guidance_node'), ('uam_avoidance', 'avoidance_host'),
]


@pytest.mark.parametrize('package,executable', EXECUTABLES)
def test_executable_found_like_ros2_run(package, executable):
    path = executable_path(package, executable)
    assert path.endswith(os.path.join('lib', package, executable))
    assert os.access(path, os.X_OK)


def test_missing_executable_names_what_exists():
    with pytest.raises(ExecutableNotFound, match='smoke_talker'):
        executable_path('uam_tools', 'no_such_node')
    with pytest.raises(ExecutableNotFound, match='not in the ament index'):
        executable_path('no_such_package', 'x')


@pytest.mark.system
def test_publisher_and_subscriber_processes_exchange_traffic(ros_env):
    talker = subprocess.Popen([executable_path('uam_tools', 'smoke_talker'), '--aircraft', '1000',
                               '--period', '0.05'], env=ros_env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT)
    try:
        listener = subprocess.run([executable_path('uam_tools', 'smoke_listener'), '--count', '5',
                                   '--timeout', '60'], env=ros_env, capture_output=True,
                                  text=True, timeout=90)
    finally:
        talker.terminate()
        talker.wait(timeout=10)
    assert listener.returncode == 0, listener.stdout + listener.stderr
    assert listener.stdout.count('1000 aircraft ok') == 5


@pytest.mark.system
def test_listener_fails_without_talker(ros_env):
    listener = subprocess.run([executable_path('uam_tools', 'smoke_listener'), '--count', '1',
                               '--timeout', '2'], env=ros_env, capture_output=True, text=True,
                              timeout=60)
    assert listener.returncode == 1
    assert 'timed out' in listener.stderr


def test_uam_cli_lists_commands():
    out = subprocess.run([sys.executable, '-m', 'uam_tools.cli', '--help'], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0
    for command in ('run', 'batch', 'report', 'replay'):
        assert command in out.stdout


def test_ros_params_file_is_accepted_by_rcl():
    import pathlib

    import rclpy
    from rclpy.context import Context
    path = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'ros_params.yaml'
    context = Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context)
    try:
        from rclpy.node import Node
        node = Node('guidance', namespace='/uam', context=context)
        assert node.declare_parameter('planner', 'x').value == 'fast'
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_sim_node_without_scenario_fails_clearly(ros_env):
    done = subprocess.run([executable_path('uam_sim', 'sim_node')], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert 'parameter "scenario"' in done.stderr


def test_launcher_rejects_a_bad_scenario_before_starting_anything(tmp_path, ros_env):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: bad\nseed: 1\ndt_s: 1.0\nduration_s: 10\ndim: 2\n'
                   'strategy: teleport\ndemand: {inflow: []}\n')
    done = subprocess.run([sys.executable, '-m', 'uam_tools.cli', 'run', str(bad), '--out',
                           str(tmp_path / 'run')], env=ros_env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2
    assert 'bad.yaml' in done.stderr and 'strategy' in done.stderr
    assert not (tmp_path / 'run').exists()
