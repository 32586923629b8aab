"""scripts/setup.sh stops at once, naming what is missing, on a machine it cannot build on."""

import os
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SETUP = ROOT / 'scripts' / 'setup.sh'


def tool_dir(tmp_path, tools):
    """A PATH holding only the named tools (symlinks to the real ones)."""
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    for name, target in tools.items():
        (bin_dir / name).symlink_to(target)
    return bin_dir


def run_setup(tmp_path, path, **env):
    full = {'PATH': str(path), 'HOME': str(tmp_path), 'UAM_VENV': str(tmp_path / 'venv'), **env}
    return subprocess.run(['/bin/bash', str(SETUP)], env=full, capture_output=True, text=True,
                          timeout=60)


def real(name):
    found = shutil.which(name)
    if found is None:
        pytest.skip(f'{name} is not on this machine')
    return found


def test_unsupported_python_is_refused(tmp_path):
    fake = tmp_path / 'python3.9'
    fake.write_text('#!/bin/sh\necho 3.9\n')
    fake.chmod(0o755)
    done = run_setup(tmp_path, os.environ['PATH'], UAM_PYTHON=str(fake))
    assert done.returncode != 0
    assert 'Python 3.9 is not supported' in done.stderr
    assert 'UAM_PYTHON' in done.stderr
    assert not (tmp_path / 'venv').exists()


def test_missing_cmake_is_named_with_how_to_get_it(tmp_path):
    path = tool_dir(tmp_path, {'python3': sys.executable, 'cc': real('cc'), 'c++': real('c++')})
    done = run_setup(tmp_path, path)
    assert done.returncode != 0
    assert 'cmake not found' in done.stderr and 'apt-get install cmake' in done.stderr
    assert not (tmp_path / 'venv').exists()


def test_missing_c_compiler_is_named_with_how_to_get_it(tmp_path):
    path = tool_dir(tmp_path, {'python3': sys.executable, 'cmake': real('cmake')})
    done = run_setup(tmp_path, path)
    assert done.returncode != 0
    assert 'no C compiler' in done.stderr and 'build-essential' in done.stderr


def test_second_run_with_nothing_changed_builds_nothing():
    done = subprocess.run(['/bin/bash', str(SETUP)], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, UAM_SETUP_QUIET='0'))
    assert done.returncode == 0, done.stderr
    again = subprocess.run(['/bin/bash', str(SETUP)], capture_output=True, text=True, timeout=120,
                           env=dict(os.environ, UAM_SETUP_QUIET='0'))
    assert again.returncode == 0, again.stderr
    assert 'colcon build: up to date' in again.stderr
    assert 'installing' not in again.stderr
