"""numba kernels never run stale code (uam_common.numba_cache).

A copy of the package is placed first on the path of a fresh interpreter; the kernel is run
(compiled and cached in the copy), then a constant of a module it imports is edited in the
copy and the kernel run again from the cache directory: the result must follow the edit.
With numba's plain ``cache=True`` the second run loads the stale kernel (the kernel's own file
did not change) and prints the old result.
"""

import os
import pathlib
import shutil
import subprocess
import sys

from uam_common.numba_cache import dependency_files, source_fingerprint
import uam_guidance


def copy_package(package, dest: pathlib.Path) -> pathlib.Path:
    """Copy an imported package's source directory (no caches) under ``dest``; return it."""
    src = pathlib.Path(os.path.realpath(package.__file__)).parent
    out = dest / src.name
    shutil.copytree(src, out, ignore=shutil.ignore_patterns('__pycache__', '*.pyc'))
    return out


def run_in_copy(root: pathlib.Path, code: str) -> str:
    """Run ``code`` in a new interpreter with ``root`` first on the module path; its stdout."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(root)] + [p for p in sys.path if p])
    env.pop('NUMBA_DISABLE_JIT', None)
    done = subprocess.run([sys.executable, '-c', code], env=env, cwd=root, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def edit(path: pathlib.Path, old: str, new: str):
    text = path.read_text()
    assert text.count(old) == 1, f'{old!r} not found once in {path}'
    path.write_text(text.replace(old, new))


GREEDY = """
import numpy as np
import uam_guidance.search as search
assert search.__file__.startswith({root!r}), search.__file__
# five aircraft, one candidate each, all through region 0 (N_cr = 0): N - N_cr reaches 5
regions = np.zeros((5, 1, 1), dtype=np.int64)
dist = np.full((5, 1, 1), 100.0)
choice, cost = search.greedy_search(np.arange(5), regions, dist, np.ones(5, dtype=np.int64),
                                    np.zeros(1), np.full(1, 20.0))
print(repr(cost))
"""


def test_editing_an_imported_constant_recompiles_the_kernel(tmp_path):
    """search.greedy_search compiles speed_rule.EXPONENT_CAP in: an edit of speed_rule.py
    (search.py untouched) must change the result of the cached kernel.
    """
    pkg = copy_package(uam_guidance, tmp_path)
    code = GREEDY.format(root=str(tmp_path))
    before = run_in_copy(tmp_path, code)
    assert run_in_copy(tmp_path, code) == before          # from the cache: same result
    edit(pkg / 'speed_rule.py', 'EXPONENT_CAP = 500.0', 'EXPONENT_CAP = 1.0')
    after = run_in_copy(tmp_path, code)
    assert after != before
    # capped at N - N_cr = 1: every marginal uses e^1 from the second aircraft on
    assert float(after) < float(before)


def test_dependencies_are_found_transitively():
    files = dict(dependency_files('uam_guidance.search'))
    assert {'uam_guidance.search', 'uam_guidance.speed_rule',
            'uam_common.numba_cache'} <= set(files)
    assert 'numpy' not in files and 'numba' not in files
    assert len(source_fingerprint('uam_guidance.search')) == 64
    assert source_fingerprint('uam_guidance.search') != source_fingerprint(
        'uam_guidance.speed_rule')


def test_no_package_module_uses_numbas_own_file_keyed_cache():
    """Every cached kernel goes through njit_cached: numba's ``cache=True`` keys by one file."""
    import pathlib
    src = pathlib.Path(__file__).resolve().parents[2]
    offenders = [str(path.relative_to(src)) for path in src.glob('*/*/*.py')
                 if path.parent.name == path.parent.parent.name      # package modules
                 and path.name != 'numba_cache.py' and 'cache=True' in path.read_text()]
    assert not offenders, f'use uam_common.numba_cache.njit_cached in {offenders}'
