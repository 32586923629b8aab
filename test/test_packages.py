"""The packages show the architecture: every import declared, every dependency pointing down.

Reads each ament_python package's modules as text (ast, nothing is imported) and its
package.xml, so a missing run dependency fails here and not on a user's machine.
"""

import ast
import pathlib
import sys
import xml.etree.ElementTree as ElementTree

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / 'src'

# Each package may import only packages of a lower layer (and never one of its own layer).
LAYERS = {
    'uam_interfaces': 0,
    'uam_common': 1,
    'uam_guidance': 2, 'uam_avoidance': 2,
    'uam_sim': 3,
    'uam_experiments': 4,
    'uam_tools': 5,
}
# Packages whose modules must not import rclpy, directly or through another package.
ROS_FREE = {'uam_experiments'}
# Import name -> the rosdep key a package.xml declares for it.
ROSDEP_KEYS = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
    'networkx': 'python3-networkx', 'numba': 'python3-numba', 'matplotlib': 'python3-matplotlib',
    'mcap': 'python3-mcap', 'mcap_ros2': 'python3-mcap-ros2-support',
    'zstandard': 'python3-zstandard', 'tqdm': 'python3-tqdm', 'rosbags': 'python3-rosbags',
    'foxglove': 'python3-foxglove-sdk', 'cryptography': 'python3-cryptography',
    'dask': 'python3-dask', 'distributed': 'python3-distributed', 'markdown': 'python3-markdown',
    'websockets': 'python3-websockets', 'google': 'python3-protobuf',
}
DEPEND_TAGS = ('depend', 'exec_depend', 'build_export_depend')

PYTHON_PACKAGES = sorted(p.parent.name for p in SRC.glob('*/setup.py'))


def imported_top_modules(package):
    """Top-level module names imported anywhere in a package's modules (not its tests)."""
    names = set()
    for path in (SRC / package / package).rglob('*.py'):
        tree = ast.parse(path.read_text(encoding='utf-8'), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split('.')[0])
    return names


def declared(package):
    root = ElementTree.parse(SRC / package / 'package.xml').getroot()
    return {element.text.strip() for tag in DEPEND_TAGS for element in root.iter(tag)}


def third_party(names, package):
    return {n for n in names if n not in sys.stdlib_module_names and n != package
            and n != '__future__'}


def test_every_python_package_is_in_a_layer():
    assert set(PYTHON_PACKAGES) | {'uam_interfaces'} == set(LAYERS)


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_every_import_is_declared_in_package_xml(package):
    have = declared(package)
    missing = []
    for name in sorted(third_party(imported_top_modules(package), package)):
        key = ROSDEP_KEYS.get(name, name)
        if key not in have:
            missing.append(f'{name} (declare <exec_depend>{key}</exec_depend>)')
    assert not missing, f'{package}/package.xml misses: {", ".join(missing)}'


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_workspace_dependencies_point_down(package):
    own = LAYERS[package]
    workspace = {n for n in imported_top_modules(package) | declared(package) if n in LAYERS}
    upward = sorted(n for n in workspace - {package} if LAYERS[n] >= own)
    assert not upward, (f'{package} (layer {own}) depends on {upward}: a package may depend '
                        'only on lower layers (docs/architecture.md)')


@pytest.mark.parametrize('package', sorted(ROS_FREE))
def test_ros_free_packages_import_no_rclpy(package):
    script = (f'import pkgutil, sys, importlib, {package}\n'
              f'for m in pkgutil.walk_packages({package}.__path__, "{package}."):\n'
              '    importlib.import_module(m.name)\n'
              'print("rclpy" in sys.modules)\n')
    import subprocess
    done = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == 'False', f'importing {package} loads rclpy'


def module_imports(package):
    """{module: modules of the same package it imports}, function-level imports included
    (``from pkg import mod`` counts as importing ``pkg.mod`` when that is a module).
    """
    root = SRC / package
    modules = {'.'.join(p.relative_to(root).with_suffix('').parts).removesuffix('.__init__'): p
               for p in (root / package).rglob('*.py')}
    graph = {name: set() for name in modules}
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'), filename=str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                targets = [f'{node.module}.{alias.name}' for alias in node.names] + [node.module]
            for target in targets:
                if target in modules and target != name and target != package:
                    graph[name].add(target)
    return graph


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_modules_of_a_package_import_each_other_without_a_cycle(package):
    """A module import cycle, even through an import inside a function, means two modules that
    are one job or a job in the wrong module.
    """
    import networkx as nx
    graph = nx.DiGraph([(a, b) for a, targets in module_imports(package).items()
                        for b in targets])
    cycles = list(nx.simple_cycles(graph))
    assert not cycles, cycles[:5]
