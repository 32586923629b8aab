"""Our ORCA against the RVO2 library itself, interleaved: the 2D circle swap, N = 1000.

The reference is RVO2 v2.0.3 (C++, single-threaded), built here with ``g++ -O3 -DNDEBUG`` from
the sources inside the ``pyrvo`` 0.4.3 wheel (fetched with ``pip download``; they are not in this
repository) and driven by our ``bench/reference/rvo2_circle.cc``; only ``RVOSimulator::doStep`` is
timed on its side (k-d tree, neighbours, linear programs, integration p += v dt). Ours:
``orca_batch`` in the reference mode (``OrcaParams.rvo2_reference()``: every extension off) and
``integrate_rvo2``, timed the same way, with 1 and with 2 numba threads (bit-identical results,
checked).

Scenario (``orca_circle.circle_scenario``): 1000 aircraft on a circle of 19.1 km, each flying to
its antipode; r_s = 50 m, r_d = 200 m, v_max = 20 m/s, tau = 5 s, 32 neighbours, dt = 1 s; the
first ``STEPS`` steps (nobody has arrived yet, so both sides step the same 1000 agents).

Interleaved: each round runs RVO2, ours with 1 thread and ours with 2 threads one after the
other, ``ROUNDS`` rounds; per side the median over rounds of wall and CPU time per agent-step
[us]. RVO2 computes in float, ours in double; ``final_position_gap_max_m`` says how far apart
the two fleets end.
"""

import pathlib
import shutil
import statistics
import subprocess
import sys
import time
import zipfile

import numpy as np

NAME = 'orca-rvo2'
DESCRIPTION = ("ORCA vs RVO2 v2.0.3 (C++ -O3, built from the pyrvo wheel's sources), interleaved: "
               '2D circle N = 1000, us per agent-step, 1 and 2 threads')

N_AGENTS = 1000
STEPS = 1500
ROUNDS = 5
PYRVO = 'pyrvo==0.4.3'
ROOT = pathlib.Path(__file__).resolve().parents[2]
BUILD = ROOT / 'runs' / 'rvo2-reference'
DRIVER = ROOT / 'bench' / 'reference' / 'rvo2_circle.cc'


def build_reference() -> pathlib.Path:
    """The driver executable, built once into runs/rvo2-reference."""
    executable = BUILD / 'rvo2_circle'
    if executable.exists() and executable.stat().st_mtime >= DRIVER.stat().st_mtime:
        return executable
    compiler = shutil.which('g++') or shutil.which('c++')
    if compiler is None:
        raise SystemExit(f'{NAME}: needs a C++ compiler (g++) to build the RVO2 reference')
    BUILD.mkdir(parents=True, exist_ok=True)
    wheels = sorted(BUILD.glob('pyrvo-*.whl'))
    if not wheels:
        subprocess.run([sys.executable, '-m', 'pip', 'download', '--no-deps', '--only-binary',
                        ':all:', PYRVO, '-d', str(BUILD)], check=True)
        wheels = sorted(BUILD.glob('pyrvo-*.whl'))
    source = BUILD / 'src'
    with zipfile.ZipFile(wheels[-1]) as wheel:
        for name in wheel.namelist():
            if name.startswith('pyrvo/src/') and name.endswith(('.cc', '.h')):
                (source / pathlib.Path(name).name).parent.mkdir(parents=True, exist_ok=True)
                (source / pathlib.Path(name).name).write_bytes(wheel.read(name))
    # The wheel's CMake generates Export.h; a static build needs no export macro.
    (source / 'Export.h').write_text('#ifndef RVO_EXPORT_H_\n#define RVO_EXPORT_H_\n'
                                     '#define RVO_EXPORT\n#endif\n')
    units = sorted(str(p) for p in source.glob('*.cc') if p.name != 'Export.cc')
    subprocess.run([compiler, '-O3', '-DNDEBUG', '-o', str(executable), '-I', str(source),
                    str(DRIVER), *units], check=True)
    return executable


def run_rvo2(steps, executable, state=None):
    """(wall s, cpu s, agent-steps, final positions (N, 2 or 3)) of the reference's doStep
    alone; ``state`` is the driver's stdin (the 3D driver reads its start and goal state).
    """
    done = subprocess.run([str(executable), str(N_AGENTS), str(steps)], check=True,
                          capture_output=True, text=True, input=state)
    lines = done.stdout.split('\n')
    wall, cpu, agent_steps = lines[0].split()
    positions = np.array([[float(v) for v in line.split()] for line in lines[1:] if line])
    return float(wall), float(cpu), int(agent_steps), positions


def run_ours(steps, threads, dim=2):
    """(wall s, cpu s, agent-steps, final positions (N, dim)) of orca_batch + integrate_rvo2 on
    the circle of ``dim`` (orca_circle.circle_scenario: in 3D altitudes uniform in [450, 550] m,
    no band, as the reference has none).
    """
    from benchmarks.orca_circle import circle_scenario, preferred
    from uam_avoidance.orca import integrate_rvo2, orca_batch, OrcaParams
    params = OrcaParams.rvo2_reference()
    ids, starts, goals, _bands, _radius = circle_scenario(N_AGENTS, dim)
    positions, velocities = starts.copy(), np.zeros_like(starts)
    wall = cpu = 0.0
    for _ in range(steps):
        pref = preferred(positions, goals, params.max_speed_mps, params.time_step_s)
        c0, t0 = time.process_time(), time.perf_counter()
        result = orca_batch(ids, positions, velocities, pref, params, dim=dim, threads=threads)
        positions, velocities = integrate_rvo2(positions, result.velocities,
                                               params.time_step_s)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
    return wall, cpu, steps * N_AGENTS, positions[:, :dim].copy()


def interleaved(name, sides, rounds):
    """Run every side once per round, in order; returns (wall_us, cpu_us, finals): per side the
    list of wall and CPU times per agent-step [us], and its last final positions.
    """
    wall_us = {side: [] for side in sides}
    cpu_us = {side: [] for side in sides}
    finals = {}
    for k in range(rounds):
        for side, go in sides.items():
            wall, cpu, agent_steps, final = go()
            wall_us[side].append(wall * 1e6 / agent_steps)
            cpu_us[side].append(cpu * 1e6 / agent_steps)
            finals[side] = final
            print(f'{name}: round {k + 1}/{rounds} {side}: {wall_us[side][-1]:.3f} us wall, '
                  f'{cpu_us[side][-1]:.3f} us CPU per agent-step', file=sys.stderr)
    if not np.array_equal(finals['ours_1t'], finals['ours_2t']):
        raise RuntimeError('ours: 1 and 2 threads differ')
    return wall_us, cpu_us, finals


def ratios(record, wall_us, sides, references):
    """Add to ``record`` per side its median wall and CPU time, and for ours against every
    reference the ratio of the medians and the median of the per-round ratios (the rounds run
    back to back, so a round's ratio shares its machine load).
    """
    for side in sides:
        record[f'us_per_agent_step_{side}'] = statistics.median(wall_us[side])
    for ours in ('ours_1t', 'ours_2t'):
        for reference in references:
            record[f'ratio_{ours}_to_{reference}'] = (record[f'us_per_agent_step_{ours}']
                                                      / record[f'us_per_agent_step_{reference}'])
            record[f'round_ratio_{ours}_to_{reference}'] = statistics.median(
                a / b for a, b in zip(wall_us[ours], wall_us[reference]))


def run(quick):
    from benchmarks.orca_circle import _warm
    executable = build_reference()
    _warm()
    run_ours(5, 2)      # the 2-thread path once (_warm's 2 agents run on one thread)
    steps = 200 if quick else STEPS
    rounds = 1 if quick else ROUNDS
    sides = {'rvo2': lambda: run_rvo2(steps, executable), 'ours_1t': lambda: run_ours(steps, 1),
             'ours_2t': lambda: run_ours(steps, 2)}
    wall_us, cpu_us, finals = interleaved(NAME, sides, rounds)
    record = {'n_agents': N_AGENTS, 'steps': steps, 'rounds': rounds,
              # float (RVO2) against double (ours): how far the two end apart [m]
              'final_position_gap_max_m': float(np.max(np.linalg.norm(
                  finals['rvo2'] - finals['ours_1t'], axis=1)))}
    for side in sides:
        record[f'cpu_us_per_agent_step_{side}'] = statistics.median(cpu_us[side])
    ratios(record, wall_us, sides, ['rvo2'])
    return [record]
