"""The ORCA kernels never run stale code after an edit of a module they compile in.

orca_kernels.solve_agent compiles the linear programs of orca_lp in. A copy of uam_avoidance
is run in a fresh interpreter (kernels compiled and cached in the copy), orca_lp.EPS is edited
in the copy (orca_kernels.py untouched), and the run repeated: the command must change. With
numba's plain ``cache=True`` the second run loads the old kernel and prints the old command.
"""

import os
import pathlib
import shutil
import subprocess
import sys

from numba.core.dispatcher import Dispatcher
import pytest

import uam_avoidance
from uam_avoidance import neighbours, orca_kernels, orca_lp
from uam_common import numba_cache
from uam_common.numba_cache import dependency_files
from uam_guidance import search, speed_rule

SQUEEZED = """
import numpy as np
import uam_avoidance.orca_kernels as kernels
from uam_avoidance.orca import orca_velocity, OrcaParams
assert kernels.__file__.startswith({root!r}), kernels.__file__
# squeezed between two opposed neighbours: infeasible, the 3D fallback works on plane pairs
cmd = orca_velocity(0, [0, 0, 500], [0, 0, 0], [20, 0, 3], [1, 2, 3],
                    [[0, 60, 500], [0, -60, 510], [80, 5, 490]],
                    [[0, -20, 0], [0, 20, 0], [-20, 0, 2]], OrcaParams(), dim=3)
print(repr(cmd.tolist()))
"""


def test_editing_orca_lp_recompiles_the_orca_kernels(tmp_path):
    src = pathlib.Path(os.path.realpath(uam_avoidance.__file__)).parent
    pkg = tmp_path / 'uam_avoidance'
    shutil.copytree(src, pkg, ignore=shutil.ignore_patterns('__pycache__', '*.pyc'))
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(tmp_path)] + [p for p in sys.path if p])

    def run():
        done = subprocess.run([sys.executable, '-c', SQUEEZED.format(root=str(tmp_path))],
                              env=env, cwd=tmp_path, capture_output=True, text=True,
                              timeout=600)
        assert done.returncode == 0, done.stderr
        return done.stdout.strip()

    before = run()
    lp = pkg / 'orca_lp.py'
    text = lp.read_text()
    assert text.count('\nEPS = 1e-5\n') == 1
    # every pair of constraints now counts as parallel: the programs give up on plane pairs
    lp.write_text(text.replace('\nEPS = 1e-5\n', '\nEPS = 10.0\n'))
    after = run()
    assert after != before


def test_orca_kernels_depend_on_the_lp_and_the_grid():
    names = {name for name, _ in dependency_files('uam_avoidance.orca_kernels')}
    assert {'uam_avoidance.orca_kernels', 'uam_avoidance.orca_lp',
            'uam_avoidance.neighbours'} <= names


@pytest.mark.parametrize('module', [orca_kernels, orca_lp, neighbours, search, speed_rule])
def test_every_kernel_has_the_dependency_keyed_cache(module):
    kernels = [v for v in vars(module).values() if isinstance(v, Dispatcher)]
    assert kernels
    for kernel in kernels:
        assert isinstance(kernel._cache, numba_cache._DependencyKeyedCache), kernel
