"""The ORCA kernels never run stale code after an edit of a module they compile in.

orca_kernels.solve_constraints (the programs of solve_agent) compiles the linear programs of
orca_lp in. A copy of uam_avoidance is run in a fresh interpreter (kernels compiled and cached
in the copy), orca_lp.EPS is edited in the copy (orca_kernels.py untouched), and the run
repeated: the command must change. With numba's plain ``cache=True`` the second run loads the
old kernel and prints the old command. (Only the programs are compiled in the copy, not the
whole agent kernel: the constraints come from this interpreter's kernels.)
"""

import os
import pathlib
import shutil
import subprocess
import sys

from numba.core.dispatcher import Dispatcher
import numpy as np
import pytest

import uam_avoidance
from uam_avoidance import neighbours, orca_kernels, orca_lp
from uam_avoidance.orca import OrcaParams
from uam_common import numba_cache
from uam_common.numba_cache import dependency_files
from uam_guidance import search, speed_rule

PROGRAMS = """
import numpy as np
import uam_avoidance.orca_kernels as kernels
assert kernels.__file__.startswith({root!r}), kernels.__file__
points, normals = np.array({points!r}), np.array({normals!r})
cmd, _feasible = kernels.solve_constraints(3, points, normals, {n_hard}, {v_max!r},
                                           np.array({preferred!r}), True)
print(repr(cmd.tolist()))
"""


def squeezed_constraints():
    """Planes of an agent squeezed between two opposed neighbours: infeasible, so the 3D
    fallback works on plane pairs.
    """
    params = OrcaParams()
    nb_pos = np.array([[0, 60, 500], [0, -60, 510], [80, 5, 490]], dtype=float)
    nb_vel = np.array([[0, -20, 0], [0, 20, 0], [-20, 0, 2]], dtype=float)
    points, normals, n_hard = orca_kernels.constraints_one(
        3, 0, np.array([0, 0, 500.0]), np.zeros(3), np.array([1, 2, 3], dtype=np.int64), nb_pos,
        nb_vel, params.safety_radius_m, params.detection_radius_m, params.max_speed_mps,
        params.time_horizon_s, params.time_step_s, params.max_neighbors, False, 0.0, 0.0,
        np.zeros((0, 3)))
    _cmd, feasible = orca_kernels.solve_constraints(3, points, normals, n_hard,
                                                    params.max_speed_mps,
                                                    np.array([20.0, 0.0, 3.0]), True)
    assert not feasible
    return points, normals, n_hard, params.max_speed_mps


def test_editing_orca_lp_recompiles_the_orca_kernels(tmp_path):
    src = pathlib.Path(os.path.realpath(uam_avoidance.__file__)).parent
    pkg = tmp_path / 'uam_avoidance'
    shutil.copytree(src, pkg, ignore=shutil.ignore_patterns('__pycache__', '*.pyc'))
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(tmp_path)] + [p for p in sys.path if p])
    points, normals, n_hard, v_max = squeezed_constraints()
    program = PROGRAMS.format(root=str(tmp_path), points=points.tolist(),
                              normals=normals.tolist(), n_hard=int(n_hard), v_max=float(v_max),
                              preferred=[20.0, 0.0, 3.0])

    def run():
        done = subprocess.run([sys.executable, '-c', program],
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
