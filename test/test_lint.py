"""Lint and type check as tests, the way ROS packages carry ament_flake8 / ament_pep257 tests.

ruff with the workspace's ruff.toml (ament_flake8's and ament_pep257's settings) over every
Python file; mypy (mypy.ini) over every module of the packages that imports no ROS client
library or message package - the algorithm modules, found from their imports, so a new module
is checked without anyone listing it.
"""

import ast
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROS_IMPORTS = {'rclpy', 'rcl_interfaces', 'rosgraph_msgs', 'builtin_interfaces',
               'geometry_msgs', 'std_msgs', 'visualization_msgs', 'uam_interfaces'}


def _tool(name):
    path = shutil.which(name) or str(pathlib.Path(sys.executable).with_name(name))
    if not pathlib.Path(path).exists():
        pytest.fail(f'{name} is not installed (requirements/python.txt pins it; '
                    'run scripts/setup.sh)')
    return path


def ros_free_modules():
    """Package modules (not tests, not setup.py) that import no ROS library."""
    modules = []
    paths = [p for package in sorted((ROOT / 'src').glob('*/*/'))
             if package.name == package.parent.name          # src/<pkg>/<pkg>/ and below
             for p in sorted(package.rglob('*.py'))]
    for path in paths:
        imported = set()
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                imported.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                imported.add(node.module.split('.')[0])
        if not imported & ROS_IMPORTS:
            modules.append(path)
    return modules


def test_ruff_finds_nothing():
    done = subprocess.run([_tool('ruff'), 'check', '--no-cache', '--output-format', 'concise',
                           '.'], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f'ruff check:\n{done.stdout[-6000:]}{done.stderr[-2000:]}'


def test_algorithm_modules_type_check():
    modules = ros_free_modules()
    assert any(p.name == 'airspace.py' for p in modules), 'the module scan found no modules'
    assert not any(p.name.endswith('_node.py') for p in modules), 'a ROS node was classed ROS-free'
    done = subprocess.run([_tool('mypy'), '--no-incremental', '--config-file', 'mypy.ini',
                           *[str(p.relative_to(ROOT)) for p in modules]], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f'mypy:\n{done.stdout[-6000:]}{done.stderr[-2000:]}'
