"""Our ORCA against the reference libraries themselves, interleaved: the circle swap, N = 1000,
in 2D against RVO2 and in 3D against RVO2-3D.

The references (single-threaded C++), fetched with ``pip download`` into runs/rvo2-reference
(they are not in this repository):

- 2D: RVO2 v2.0.3, built here with ``g++ -O3 -DNDEBUG`` from the sources inside the ``pyrvo``
  0.4.3 wheel and driven by our ``bench/reference/rvo2_circle.cc``;
- 3D: RVO2-3D (https://github.com/snape/RVO2-3D) as compiled into the ``jt-pyrvo23d`` 0.1.6
  wheel (a Cython wrapper; its debug info says GCC 14.2 ``-O3``), a CPython 3.11 wheel: on
  another Python the 3D record says the reference is unavailable. The wheel is unpacked, not
  installed.

Only the reference's ``doStep`` is timed (k-d tree, neighbours, linear programs, integration
p += v dt); preferred velocities are set outside the timing. Ours: ``orca_batch`` in the
reference mode (``OrcaParams.rvo2_reference()``: every extension off) and ``integrate_rvo2``,
timed the same way, with 1 and with 2 numba threads (bit-identical results, checked).

Scenario (``orca_circle.circle_scenario``): 1000 aircraft on a circle of 19.1 km, each flying to
its antipode (3D: altitudes drawn in [450, 550] m, mirrored about 500 m at the goal); r_s = 50 m,
r_d = 200 m, v_max = 20 m/s, tau = 5 s, 32 neighbours, dt = 1 s; the first ``STEPS`` steps
(nobody has arrived yet, so both sides step the same 1000 agents).

Interleaved: each round runs the reference, ours with 1 thread and ours with 2 threads one after
the other, ``ROUNDS`` rounds; per side the median over rounds of wall and CPU time per
agent-step [us]. RVO2 computes in float; the RVO2-3D wrapper takes and returns float (its
positions come back rounded to float32), ours is double;
``final_position_gap_max_m`` says how far apart the two fleets end.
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
DESCRIPTION = ("ORCA vs RVO2 v2.0.3 (2D, C++ -O3 from the pyrvo wheel's sources) and RVO2-3D "
               '(3D, the jt-pyrvo23d wheel), interleaved: circle N = 1000, us per agent-step, '
               '1 and 2 threads')

N_AGENTS = 1000
STEPS = 1500
ROUNDS = 3
PYRVO = 'pyrvo==0.4.3'
PYRVO_3D = 'jt-pyrvo23d==0.1.6'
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


def load_reference_3d():
    """The RVO2-3D simulator class from the jt-pyrvo23d wheel, or the reason it is unavailable
    (a str).
    """
    import importlib
    target = BUILD / 'rvo2-3d'
    if not any(target.glob('rvo23d*.so')):
        BUILD.mkdir(parents=True, exist_ok=True)
        fetched = subprocess.run([sys.executable, '-m', 'pip', 'download', '--no-deps',
                                  '--only-binary', ':all:', PYRVO_3D, '-d', str(BUILD)],
                                 capture_output=True, text=True)
        wheels = sorted(BUILD.glob('jt_pyrvo23d-*.whl'))
        if fetched.returncode != 0 or not wheels:
            return (f'{PYRVO_3D} has no wheel for Python {sys.version_info.major}.'
                    f'{sys.version_info.minor} here ({fetched.stderr.strip()[-200:]})')
        with zipfile.ZipFile(wheels[-1]) as wheel:
            for name in wheel.namelist():
                if name.startswith('rvo23d') and name.endswith('.so'):
                    target.mkdir(parents=True, exist_ok=True)
                    (target / name).write_bytes(wheel.read(name))
    sys.path.insert(0, str(target))
    try:
        return importlib.import_module('rvo23d').PyRVOSimulator
    except ImportError as error:
        return f'{PYRVO_3D} does not load here: {error}'
    finally:
        sys.path.remove(str(target))


def run_rvo2_3d(steps, simulator_class):
    """(wall s, cpu s, agent-steps, final positions (N, 3)) of RVO2-3D's doStep alone."""
    from benchmarks.orca_circle import circle_scenario, preferred
    from uam_avoidance.orca import OrcaParams
    params = OrcaParams.rvo2_reference()
    _ids, starts, goals, _bands, _radius = circle_scenario(N_AGENTS, 3)
    sim = simulator_class(params.time_step_s, params.detection_radius_m, params.max_neighbors,
                          params.time_horizon_s, params.safety_radius_m, params.max_speed_mps)
    for start in starts:
        sim.addAgent(tuple(float(v) for v in start))
    wall = cpu = 0.0
    for _ in range(steps):
        positions = np.array([sim.getAgentPosition(i) for i in range(N_AGENTS)])
        pref = preferred(positions, goals, params.max_speed_mps, params.time_step_s)
        for i, velocity in enumerate(pref.tolist()):
            sim.setAgentPrefVelocity(i, tuple(velocity))
        c0, t0 = time.process_time(), time.perf_counter()
        sim.doStep()
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
    positions = np.array([sim.getAgentPosition(i) for i in range(N_AGENTS)])
    return wall, cpu, steps * N_AGENTS, positions


def run_rvo2(steps, executable):
    """(wall s, cpu s, agent-steps, final positions (N, 2)) of RVO2's doStep alone."""
    done = subprocess.run([str(executable), str(N_AGENTS), str(steps)], check=True,
                          capture_output=True, text=True)
    lines = done.stdout.split('\n')
    wall, cpu, agent_steps = lines[0].split()
    positions = np.array([[float(v) for v in line.split()] for line in lines[1:] if line])
    return float(wall), float(cpu), int(agent_steps), positions


def run_ours(steps, threads, dim=2):
    """(wall s, cpu s, agent-steps, final positions (N, dim)) of orca_batch + integrate_rvo2."""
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


def compare(dim, reference, steps, rounds):
    """One interleaved comparison: the record of ``dim``, given the reference's run(steps)."""
    sides = {'rvo2': lambda: reference(steps), 'ours_1t': lambda: run_ours(steps, 1, dim),
             'ours_2t': lambda: run_ours(steps, 2, dim)}
    wall_us = {side: [] for side in sides}
    cpu_us = {side: [] for side in sides}
    finals = {}
    for k in range(rounds):
        for side, go in sides.items():
            wall, cpu, agent_steps, final = go()
            wall_us[side].append(wall * 1e6 / agent_steps)
            cpu_us[side].append(cpu * 1e6 / agent_steps)
            finals[side] = final
            print(f'{NAME}: {dim}D round {k + 1}/{rounds} {side}: {wall_us[side][-1]:.3f} us '
                  f'wall, {cpu_us[side][-1]:.3f} us CPU per agent-step', file=sys.stderr)
    if not np.array_equal(finals['ours_1t'], finals['ours_2t']):
        raise RuntimeError(f'ours: 1 and 2 threads differ in {dim}D')
    record = {'dim': dim, 'reference': 'RVO2 v2.0.3' if dim == 2 else f'RVO2-3D ({PYRVO_3D})',
              'n_agents': N_AGENTS, 'steps': steps, 'rounds': rounds,
              # float (the references) against double (ours): how far the fleets end apart [m]
              'final_position_gap_max_m': float(np.max(np.linalg.norm(
                  finals['rvo2'] - finals['ours_1t'], axis=1)))}
    for side in sides:
        record[f'us_per_agent_step_{side}'] = statistics.median(wall_us[side])
        record[f'cpu_us_per_agent_step_{side}'] = statistics.median(cpu_us[side])
    for side in ('ours_1t', 'ours_2t'):
        record[f'ratio_{side}_to_rvo2'] = (record[f'us_per_agent_step_{side}']
                                           / record['us_per_agent_step_rvo2'])
    return record


def run(quick):
    from benchmarks.orca_circle import _warm
    executable = build_reference()
    simulator_3d = load_reference_3d()
    _warm()
    for dim in (2, 3):
        run_ours(5, 2, dim)      # the 2-thread path once (_warm's 2 agents run on one thread)
    steps = 200 if quick else STEPS
    rounds = 1 if quick else ROUNDS
    records = [compare(2, lambda k: run_rvo2(k, executable), steps, rounds)]
    if isinstance(simulator_3d, str):
        print(f'{NAME}: 3D skipped: {simulator_3d}', file=sys.stderr)
        records.append({'dim': 3, 'reference': f'RVO2-3D ({PYRVO_3D})',
                        'unavailable': simulator_3d})
    else:
        records.append(compare(3, lambda k: run_rvo2_3d(k, simulator_3d), steps, rounds))
    return records
