"""ORCA circle swap: N aircraft on a circle fly to the antipodal point (2D and 3D).

Geometry: circle radius max(1000 m, N*120/(2 pi)) so neighbours start 120 m apart; 3D:
altitudes uniform in [450, 550] m (seed 7), goal mirrored in altitude, band [450, 550] m
enforced as hard v_z bounds. r_s = 50 m, r_d = 200 m, v_max = 20 m/s, dt = 1 s, 32 neighbours.
Modes (``mode_params``): 'default' = OrcaParams() with the simulator's first-order tracking
dv/dt = -l (v - v_c), l = 5 /s, integrated exactly (v <- v_c + (v - v_c) e^{-l dt}, position
consistently); 'tie-break' = the same with goal_tie_break on; 'rvo2-reference' =
OrcaParams.rvo2_reference() (no band, no symmetry breaking, no tie-break) with the reference's
integration p += v dt. An aircraft within 1 m of its goal lands (is removed).

Figures: median whole-fleet ORCA step [ms]; us per agent-step = total orca_batch wall time
(Python validation, neighbour search, solve) / agent-steps, single-threaded (``_1t``) and with
2 numba threads (``_2t``), both run on every step, interleaved, and checked to agree bit for
bit; the single-threaded CPU time (``cpu_``, less sensitive to other load on the machine);
steps to completion (-1: not all arrived); minimum centre distance ever; distinct pairs ever
closer than 2 r_s; mean path flown per aircraft [km]; share of infeasible agent-steps; at the
largest N the neighbour search alone, our grid vs scipy cKDTree, at the densest step.
"""

import math
import statistics
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

NAME = 'orca-circle'
DESCRIPTION = 'ORCA circle swap, 2D and 3D, N = 100/250/1000: step time, separation, deadlocks'

TRACKING_GAIN = 5.0      # l [1/s] of the first-order velocity tracking
ARRIVAL_RADIUS_M = 1.0


def preferred(positions, goals, v_max, dt):
    """Velocity towards the goal at v_max, slowing to land on it within one step [m/s]."""
    to_goal = goals - positions
    dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
    speed = np.minimum(v_max, dist / dt)
    return np.where(dist > 0, to_goal / np.maximum(dist, 1e-12) * speed, 0.0)


def search_costs(positions, radius_m, dim, repeats=5):
    """Median wall time [us per agent] of the whole-fleet search: grid vs cKDTree."""
    from uam_avoidance.neighbours import neighbours_within
    pts = positions if dim == 3 else positions[:, :2]
    neighbours_within(positions, radius_m, dim)  # compile / warm
    grid, tree = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        neighbours_within(positions, radius_m, dim)
        t1 = time.perf_counter()
        cKDTree(pts).query_ball_point(pts, radius_m)
        t2 = time.perf_counter()
        grid.append(t1 - t0)
        tree.append(t2 - t1)
    n = max(len(positions), 1)
    return statistics.median(grid) * 1e6 / n, statistics.median(tree) * 1e6 / n


def simulate(ids, starts, goals, params, dim, bands=None, spawn_s=None, max_steps=10000,
             initial_velocities=None, measure_search=False, label='', lane_dirs=None,
             lookahead_m=200.0, tracking='first-order', threads=(1,),
             spawn_clearance_m=None):
    """Run ORCA on a scenario; return the figures as a dict.

    Args:
        ids, starts, goals: (N,), (N, 3), (N, 3) [m].
        params: OrcaParams. dim: 2 or 3. bands: (N, 2) [m] or None.
        spawn_s: (N,) spawn times [s] (default all at 0).
        initial_velocities: (N, 3) [m/s] at spawn (default zero).
        lane_dirs: (N, 3) unit directions, or None. With lanes an aircraft follows the line
            from its start along its direction (aiming ``lookahead_m`` ahead of its projection
            on it, so it returns to the lane after avoiding) and leaves on crossing the plane
            through its goal normal to the lane; without lanes it flies to its goal point and
            lands within 1 m of it.
        tracking: 'first-order' (the simulator's dv/dt = -l (v - v_c)) or 'rvo2' (the
            reference's: v = v_c, p += v dt; uam_avoidance.orca.integrate_rvo2).
        threads: every step runs orca_batch once per entry (e.g. (1, 2)), timed separately
            and interleaved; the commands must agree bit for bit (else RuntimeError).
        spawn_clearance_m: a due aircraft waits while another is closer than this to its
            start [m] (None: spawn on time regardless).
    """
    from uam_avoidance.orca import integrate_rvo2, orca_batch
    n = len(ids)
    dt = params.time_step_s
    spawn_s = np.zeros(n) if spawn_s is None else np.asarray(spawn_s)
    starts = np.asarray(starts, dtype=float)
    pos = starts.copy()
    vel = np.zeros((n, 3)) if initial_velocities is None else np.array(initial_velocities, float)
    spawned = np.zeros(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    path_m = np.zeros(n)
    spawn_delay_s = np.zeros(n)
    decay = math.exp(-TRACKING_GAIN * dt)
    step_times = {t: [] for t in threads}
    cpu_time = 0.0
    agent_steps, infeasible = 0, 0
    min_dist = math.inf
    los_pairs = set()
    two_rs = 2 * params.safety_radius_m
    densest = (0, None)
    steps = 0
    while steps < max_steps:
        t = steps * dt
        due = np.flatnonzero(~spawned & (spawn_s <= t + 1e-9))
        if spawn_clearance_m is None:
            spawned[due] = True
        else:
            for i in due:
                here = np.flatnonzero(spawned & ~done)
                gap = np.linalg.norm(pos[here] - starts[i], axis=1) if here.size else [np.inf]
                if np.min(gap) >= spawn_clearance_m:
                    spawned[i] = True
                    spawn_delay_s[i] = t - spawn_s[i]
        active = np.flatnonzero(spawned & ~done)
        if not active.size:
            if spawned.all():
                break
            steps += 1
            continue
        p_a = pos[active]
        if lane_dirs is None:
            pref = preferred(p_a, goals[active], params.max_speed_mps, dt)
        else:
            d_a = lane_dirs[active]
            along = np.einsum('ij,ij->i', p_a - starts[active], d_a)
            aim = starts[active] + (along + lookahead_m)[:, None] * d_a
            pref = preferred(p_a, aim, params.max_speed_mps, dt)
        res = None
        for n_threads in threads:
            c0 = time.process_time()
            t0 = time.perf_counter()
            r = orca_batch(ids[active], p_a, vel[active], pref, params, dim=dim,
                           z_bands=None if bands is None else bands[active], threads=n_threads)
            step_times[n_threads].append(time.perf_counter() - t0)
            if n_threads == 1:
                cpu_time += time.process_time() - c0
            if res is None:
                res = r
            elif not np.array_equal(r.velocities, res.velocities):
                raise RuntimeError(f'{label}: {n_threads} threads differ from {threads[0]}')
        agent_steps += active.size
        infeasible += int((~res.feasible).sum())
        if res.excluded:
            raise RuntimeError(f'{label}: excluded {res.excluded}')
        v_c = res.velocities
        v_a = vel[active]
        if tracking == 'rvo2':
            pos[active], vel[active] = integrate_rvo2(p_a, v_c, dt)
        else:
            pos[active] = p_a + v_c * dt + (v_a - v_c) * (1 - decay) / TRACKING_GAIN
            vel[active] = v_c + (v_a - v_c) * decay
        path_m[active] += np.linalg.norm(pos[active] - p_a, axis=1)
        steps += 1
        # separation over the aircraft in the air after the step
        p_now = pos[active]
        if active.size > 1:
            tree = cKDTree(p_now)
            d, _ = tree.query(p_now, k=2)
            min_dist = min(min_dist, float(d[:, 1].min()))
            for a, b in tree.query_pairs(two_rs * (1 - 1e-12)):
                ia, ib = ids[active[a]], ids[active[b]]
                los_pairs.add((min(ia, ib), max(ia, ib)))
            if measure_search:
                mean_nb = float(res.n_neighbours.mean())
                if mean_nb > densest[0]:
                    densest = (mean_nb, p_now.copy())
        if lane_dirs is None:
            arrived = np.linalg.norm(goals[active] - p_now, axis=1) < ARRIVAL_RADIUS_M
        else:
            arrived = np.einsum('ij,ij->i', p_now - goals[active], lane_dirs[active]) >= 0
        done[active[arrived]] = True
        if steps % 500 == 0:
            print(f'  {label}: step {steps}, {int((~done & spawned).sum())} in the air',
                  file=sys.stderr)
    completed = bool(done.all())
    per_agent = 1e6 / max(agent_steps, 1)
    out = {
        'step_ms': statistics.median(step_times[threads[0]]) * 1e3 if agent_steps else 0.0,
    }
    for n_threads in threads:
        out[f'us_per_agent_step_{n_threads}t'] = sum(step_times[n_threads]) * per_agent
    out['cpu_us_per_agent_step_1t'] = cpu_time * per_agent if 1 in threads else math.nan
    out.update({
        'steps': steps if completed else -1,
        'min_distance_m': min_dist,
        'los_pairs': len(los_pairs),
        'path_km_per_aircraft': float(path_m[done].mean()) / 1e3 if done.any() else math.nan,
        'infeasible_pct': 100.0 * infeasible / max(agent_steps, 1),
        'completed': completed,
    })
    if spawn_clearance_m is not None:
        out['spawn_delay_s_mean'] = float(spawn_delay_s[spawned].mean())
        out['spawn_delay_s_max'] = float(spawn_delay_s[spawned].max())
    if measure_search and densest[1] is not None:
        grid_us, tree_us = search_costs(densest[1], params.detection_radius_m, dim)
        out['search_grid_us'] = grid_us
        out['search_kdtree_us'] = tree_us
    return out


def circle_scenario(n, dim, seed=7):
    """ids, starts, goals, bands of the circle swap."""
    radius = max(1000.0, n * 120.0 / (2 * math.pi))
    angle = 2 * math.pi * np.arange(n) / n
    starts = np.c_[radius * np.cos(angle), radius * np.sin(angle), np.full(n, 500.0)]
    goals = np.c_[-starts[:, 0], -starts[:, 1], np.full(n, 500.0)]
    bands = None
    if dim == 3:
        z = np.random.default_rng(seed).uniform(450.0, 550.0, n)
        starts[:, 2] = z
        goals[:, 2] = 1000.0 - z  # mirrored about 500 m
        bands = np.tile([450.0, 550.0], (n, 1))
    return np.arange(n, dtype=np.int64), starts, goals, bands, radius


MODES = ('default', 'tie-break', 'rvo2-reference')


def mode_params(mode, **overrides):
    """OrcaParams and tracking of a benchmark mode: 'default' (OrcaParams()), 'tie-break'
    (the default with goal_tie_break on), 'rvo2-reference' (OrcaParams.rvo2_reference() with
    the reference's integration p += v dt), 'plain' (the default without symmetry breaking).
    """
    from uam_avoidance.orca import OrcaParams
    if mode == 'rvo2-reference':
        return OrcaParams.rvo2_reference(**overrides), 'rvo2'
    extra = {'tie-break': {'goal_tie_break': True}, 'plain': {'symmetry_breaking_rad': 0.0},
             'default': {}}[mode]
    return OrcaParams(**{**extra, **overrides}), 'first-order'


def run_circle(n, dim, mode='default', threads=(1,), measure_search=False, **overrides):
    params, tracking = mode_params(mode, **overrides)
    ids, starts, goals, bands, radius = circle_scenario(n, dim)
    if not params.altitude_band:
        bands = None
    max_steps = int(2 * radius / params.max_speed_mps * 3) + 300
    label = f'circle {dim}D N={n} {mode} tau={params.time_horizon_s}'
    t0 = time.perf_counter()
    figures = simulate(ids, starts, goals, params, dim, bands=bands, max_steps=max_steps,
                       measure_search=measure_search, label=label, tracking=tracking,
                       threads=threads)
    print(f'{label}: {figures} ({time.perf_counter() - t0:.1f} s)', file=sys.stderr)
    record = {'dim': dim, 'n_agents': n, 'mode': mode, 'time_horizon_s': params.time_horizon_s,
              'symmetry_breaking_rad': params.symmetry_breaking_rad}
    record.update(figures)
    return record


def _warm():
    from uam_avoidance.orca import orca_batch, OrcaParams
    z = np.zeros((2, 3))
    z[1, 0] = 10.0
    for dim in (2, 3):
        for threads in (1, 2):
            orca_batch(np.arange(2), z, z * 0, z * 0, OrcaParams(), dim=dim,
                       z_bands=np.tile([0.0, 1.0], (2, 1)) if dim == 3 else None,
                       threads=threads)


def run(quick):
    _warm()
    records = []
    sizes = (100, 250) if quick else (100, 250, 1000)
    for dim in (2, 3):
        for n in sizes:
            records.append(run_circle(n, dim, 'default', threads=(1, 2),
                                      measure_search=(n == sizes[-1])))
            records.append(run_circle(n, dim, 'tie-break'))
        records.append(run_circle(sizes[-1], dim, 'rvo2-reference', threads=(1, 2)))
    return records
