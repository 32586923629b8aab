"""Our ORCA against the RVO2 library itself, interleaved: the 2D circle swap, N = 1000.

The reference is RVO2 v2.0.3 (C++, single-threaded: the build has no OpenMP) as shipped
compiled in the ``pyrvo`` 0.4.3 wheel (``pip install pyrvo==0.4.3``; the benchmark says so
when it is missing). Only ``RVOSimulator::doStep`` is timed on its side (k-d tree, neighbours,
linear programs, integration p += v dt); preferred velocities are set outside the timed part.
Ours: ``orca_batch`` in the reference mode (``OrcaParams.rvo2_reference()``: every extension
off) and ``integrate_rvo2``, timed the same way, with 1 and with 2 numba threads (bit-identical
results, checked).

Scenario (``orca_circle.circle_scenario``): 1000 aircraft on a circle of 19.1 km, each flying to
its antipode; r_s = 50 m, r_d = 200 m, v_max = 20 m/s, tau = 5 s, 32 neighbours, dt = 1 s; the
first ``STEPS`` steps (nobody has arrived yet, so both sides step the same 1000 agents).

Interleaved: each round runs RVO2, ours with 1 thread and ours with 2 threads one after the
other, ``ROUNDS`` rounds; per side the median over rounds of wall and CPU time per agent-step
[us]. RVO2 computes in float, ours in double.
"""

import statistics
import sys
import time

import numpy as np

NAME = 'orca-rvo2'
DESCRIPTION = ('ORCA vs the RVO2 v2.0.3 library (pyrvo wheel), interleaved: 2D circle '
               'N = 1000, us per agent-step, 1 and 2 threads')

N_AGENTS = 1000
STEPS = 1500
ROUNDS = 3
PYRVO = 'pyrvo==0.4.3'


def _pyrvo():
    try:
        import pyrvo
    except ImportError:
        raise SystemExit(f'{NAME}: needs the RVO2 reference: .venv/bin/pip install {PYRVO}') \
            from None
    return pyrvo


def run_rvo2(steps):
    """(wall s, cpu s, agent-steps, final positions (N, 2)) of RVO2's doStep alone."""
    from benchmarks.orca_circle import circle_scenario, preferred
    from uam_avoidance.orca import OrcaParams
    pyrvo = _pyrvo()
    params = OrcaParams.rvo2_reference()
    _ids, starts, goals, _bands, _radius = circle_scenario(N_AGENTS, 2)
    sim = pyrvo.RVOSimulator(params.time_step_s, params.detection_radius_m,
                             params.max_neighbors, params.time_horizon_s,
                             params.time_horizon_s, params.safety_radius_m,
                             params.max_speed_mps)
    for p in starts:
        sim.add_agent((float(p[0]), float(p[1])))
    positions = starts.copy()
    wall = cpu = 0.0
    for _ in range(steps):
        pref = preferred(positions, goals, params.max_speed_mps, params.time_step_s)
        for i, (vx, vy) in enumerate(pref[:, :2].tolist()):
            sim.set_agent_pref_velocity(i, (vx, vy))
        c0, t0 = time.process_time(), time.perf_counter()
        sim.do_step()
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        for i in range(N_AGENTS):
            position = sim.get_agent_position(i)
            positions[i, 0], positions[i, 1] = position.x, position.y
    return wall, cpu, steps * N_AGENTS, positions[:, :2].copy()


def run_ours(steps, threads):
    """(wall s, cpu s, agent-steps, final positions (N, 2)) of orca_batch + integrate_rvo2."""
    from benchmarks.orca_circle import circle_scenario, preferred
    from uam_avoidance.orca import integrate_rvo2, orca_batch, OrcaParams
    params = OrcaParams.rvo2_reference()
    ids, starts, goals, _bands, _radius = circle_scenario(N_AGENTS, 2)
    positions, velocities = starts.copy(), np.zeros_like(starts)
    wall = cpu = 0.0
    for _ in range(steps):
        pref = preferred(positions, goals, params.max_speed_mps, params.time_step_s)
        c0, t0 = time.process_time(), time.perf_counter()
        result = orca_batch(ids, positions, velocities, pref, params, dim=2, threads=threads)
        positions, velocities = integrate_rvo2(positions, result.velocities,
                                               params.time_step_s)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
    return wall, cpu, steps * N_AGENTS, positions[:, :2].copy()


def run(quick):
    from benchmarks.orca_circle import _warm
    _pyrvo()
    _warm()
    steps = 200 if quick else STEPS
    rounds = 1 if quick else ROUNDS
    sides = {'rvo2': lambda: run_rvo2(steps), 'ours_1t': lambda: run_ours(steps, 1),
             'ours_2t': lambda: run_ours(steps, 2)}
    wall_us = {side: [] for side in sides}
    cpu_us = {side: [] for side in sides}
    finals = {}
    for k in range(rounds):
        for side, go in sides.items():
            wall, cpu, agent_steps, final = go()
            wall_us[side].append(wall * 1e6 / agent_steps)
            cpu_us[side].append(cpu * 1e6 / agent_steps)
            finals[side] = final
            print(f'{NAME}: round {k + 1}/{rounds} {side}: {wall_us[side][-1]:.3f} us wall, '
                  f'{cpu_us[side][-1]:.3f} us CPU per agent-step', file=sys.stderr)
    if not np.array_equal(finals['ours_1t'], finals['ours_2t']):
        raise RuntimeError('ours: 1 and 2 threads differ')
    record = {'n_agents': N_AGENTS, 'steps': steps, 'rounds': rounds,
              # float (RVO2) against double (ours): how far the two end apart [m]
              'final_position_gap_max_m': float(np.max(np.linalg.norm(
                  finals['rvo2'] - finals['ours_1t'], axis=1)))}
    for side in sides:
        record[f'us_per_agent_step_{side}'] = statistics.median(wall_us[side])
        record[f'cpu_us_per_agent_step_{side}'] = statistics.median(cpu_us[side])
    for side in ('ours_1t', 'ours_2t'):
        record[f'ratio_{side}_to_rvo2'] = (record[f'us_per_agent_step_{side}']
                                           / record['us_per_agent_step_rvo2'])
    return [record]
