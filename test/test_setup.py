"""scripts/setup.sh stops at once, naming what is missing, on a machine it cannot build on."""

import os
import pathlib
import re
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


def run_phase(tmp_path, command):
    """``phase`` of scripts/setup_phases.sh as setup.sh runs it; returns (result, log text)."""
    log = tmp_path / 'log' / 'setup.log'
    phases = ROOT / 'scripts' / 'setup_phases.sh'
    script = f'set -euo pipefail; setup_log={log}; source {phases}; phase "install demo" {command}'

    done = subprocess.run(['/bin/bash', '-c', script], capture_output=True, text=True, timeout=60)
    return done, log.read_text() if log.exists() else ''


def test_a_phase_prints_one_line_with_its_time_and_keeps_its_output_in_the_log(tmp_path):
    done, log = run_phase(tmp_path, "sh -c 'echo Collecting numpy; echo Downloading 1 MB >&2'")
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert lines[0] == '[setup] install demo ...'
    assert re.fullmatch(r'\[setup\] install demo: done in \d+ s', lines[1]), lines
    assert len(lines) == 2 and done.stdout == ''
    assert 'Collecting numpy' in log and 'Downloading 1 MB' in log


def test_a_failing_phase_shows_the_end_of_its_log_and_keeps_its_status(tmp_path):
    done, log = run_phase(tmp_path, "sh -c 'echo error: no matching distribution; exit 3'")
    assert done.returncode == 3
    assert re.search(r'\[setup\] install demo FAILED after \d+ s; the end of .*setup\.log:',
                     done.stderr), done.stderr
    assert 'error: no matching distribution' in done.stderr
    assert 'error: no matching distribution' in log
