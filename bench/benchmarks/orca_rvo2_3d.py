"""Our 3D ORCA against RVO2-3D, interleaved: the 3D circle swap, N = 1000.

RVO2-3D (snape/RVO2-3D, the v1.1 line; checked at commit 8be355e) has no package that carries its
sources, so this benchmark takes them from ``RVO2_3D_SRC``: a directory holding the library's
``src/`` files (Agent.cc, KdTree.cc, RVOSimulator.cc, Vector3.cc, ... and their headers). It
builds our driver ``bench/reference/rvo2_3d_circle.cc`` against them twice into
``runs/rvo2-3d-reference``, with ``g++ -O3 -DNDEBUG`` (the library's own CMake flags; no
``-fopenmp``, so ``doStep``'s OpenMP loop stays on one thread) and with ``-O3 -flto -DNDEBUG``.
At that commit every ``Vector3`` operator is defined out of line in ``Vector3.cc``, so only the
link-time-optimised build inlines them: it is about twice as fast, and is the fair reference.

Ours: ``orca_batch`` in the reference mode (``OrcaParams.rvo2_reference()``) and
``integrate_rvo2``, with 1 and 2 numba threads (bit-identical, checked), on
``orca_circle.circle_scenario(1000, 3)``: altitudes uniform in [450, 550] m, each agent flying to
its antipode at the mirrored altitude, no band (the reference has none); r_s = 50 m,
r_d = 200 m, v_max = 20 m/s, tau = 5 s, 32 neighbours, dt = 1 s; the first ``STEPS`` steps. The
drivers read the same start and goal state.

Each round runs RVO2-3D -O3, RVO2-3D -flto, ours on 1 thread and ours on 2, back to back;
``ROUNDS`` rounds. Figures: per side the median wall time per agent-step [us], and against each
build the ratio of medians and the median of the per-round ratios (a round's sides share the
machine's load of that moment, which on a shared machine moves by tens of percent in a minute).
"""

import os
import pathlib
import shutil
import statistics
import subprocess

import numpy as np

from benchmarks.orca_rvo2 import interleaved, N_AGENTS, ratios, run_ours, run_rvo2, STEPS

NAME = 'orca-rvo2-3d'
DESCRIPTION = ('ORCA vs RVO2-3D v1.1 (C++, -O3 and -O3 -flto, sources from RVO2_3D_SRC), '
               'interleaved: 3D circle N = 1000, us per agent-step, 1 and 2 threads')

ROUNDS = 9
ROOT = pathlib.Path(__file__).resolve().parents[2]
BUILD = ROOT / 'runs' / 'rvo2-3d-reference'
DRIVER = ROOT / 'bench' / 'reference' / 'rvo2_3d_circle.cc'
BUILDS = {'rvo2_3d': ['-O3', '-DNDEBUG'], 'rvo2_3d_lto': ['-O3', '-flto', '-DNDEBUG']}
# RVO2-3D's CMake generates Export.h (generate_export_header); a static build needs no macro.
EXPORT_H = ('#ifndef RVO3D_EXPORT_H_\n#define RVO3D_EXPORT_H_\n#define RVO3D_EXPORT\n'
            '#endif\n')


def sources() -> pathlib.Path:
    """The RVO2-3D source directory named by RVO2_3D_SRC, checked."""
    given = os.environ.get('RVO2_3D_SRC')
    if not given:
        raise SystemExit(f'{NAME}: set RVO2_3D_SRC to a directory with the src/ files of '
                         'RVO2-3D (https://github.com/snape/RVO2-3D, e.g. commit 8be355e); they '
                         'are not part of this repository')
    source = pathlib.Path(given).expanduser().resolve()
    missing = [f for f in ('RVOSimulator.cc', 'RVOSimulator.h', 'Agent.cc', 'KdTree.cc',
                           'Vector3.h') if not (source / f).exists()]
    if missing:
        raise SystemExit(f'{NAME}: RVO2_3D_SRC={source} lacks {", ".join(missing)} (expected '
                         'the src/ directory of RVO2-3D)')
    return source


def build_references() -> dict:
    """{side: executable} of the two builds, made once into runs/rvo2-3d-reference."""
    source = sources()
    compiler = shutil.which('g++') or shutil.which('c++')
    if compiler is None:
        raise SystemExit(f'{NAME}: needs a C++ compiler (g++) to build RVO2-3D')
    generated = BUILD / 'include'
    generated.mkdir(parents=True, exist_ok=True)
    if not (source / 'Export.h').exists():
        (generated / 'Export.h').write_text(EXPORT_H)
    units = sorted(str(p) for p in source.glob('*.cc') if p.name != 'Export.cc')
    newest = max(pathlib.Path(p).stat().st_mtime for p in [*units, str(DRIVER)])
    executables = {}
    for side, flags in BUILDS.items():
        executable = BUILD / side
        if not executable.exists() or executable.stat().st_mtime < newest:
            subprocess.run([compiler, *flags, '-o', str(executable), '-I', str(source), '-I',
                            str(generated), str(DRIVER), *units], check=True)
        executables[side] = executable
    return executables


def run(quick):
    from benchmarks.orca_circle import _warm, circle_scenario
    executables = build_references()
    _warm()
    run_ours(5, 2, dim=3)
    steps = 200 if quick else STEPS
    rounds = 1 if quick else ROUNDS
    _ids, starts, goals, _bands, _radius = circle_scenario(N_AGENTS, 3)
    state = '\n'.join(' '.join(f'{v:.17g}' for v in row) for row in np.c_[starts, goals]) + '\n'
    sides = {side: (lambda exe=exe: run_rvo2(steps, exe, state))
             for side, exe in executables.items()}
    sides['ours_1t'] = lambda: run_ours(steps, 1, dim=3)
    sides['ours_2t'] = lambda: run_ours(steps, 2, dim=3)
    wall_us, cpu_us, finals = interleaved(NAME, sides, rounds)
    record = {'n_agents': N_AGENTS, 'dim': 3, 'steps': steps, 'rounds': rounds,
              # float (RVO2-3D) against double (ours), amplified by the jam at the centre
              'final_position_gap_max_m': float(np.max(np.linalg.norm(
                  finals['rvo2_3d_lto'] - finals['ours_1t'], axis=1)))}
    for side in sides:
        record[f'cpu_us_per_agent_step_{side}'] = statistics.median(cpu_us[side])
    ratios(record, wall_us, sides, list(executables))
    return [record]
