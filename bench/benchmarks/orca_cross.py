"""ORCA crossing flows: two orthogonal streams through a '+' intersection (2D and 3D).

Stream 1 flies west -> east along y = 0, stream 2 south -> north along x = 0, each from 1500 m
before the intersection to 1500 m after it; one aircraft enters each stream every 2 s
(0.5 aircraft/s per stream) for 600 s, at the entry point with the stream's velocity 20 m/s.
In-stream spacing is then 40 m < 2 r_s: the demand is over capacity on purpose, so the streams
must spread sideways. 3D: entry altitude uniform in [450, 550] m (seed 11), kept as the goal
altitude, band [450, 550] m. Each aircraft follows its stream's centre line (aiming 200 m ahead
of its projection on it) and leaves on crossing the exit line; a shared goal point would make
the whole stream jam around it. Same parameters, tracking and figures as orca-circle.
"""

import sys
import time

import numpy as np

from benchmarks.orca_circle import _warm, DEFAULT_SWEEP_S, simulate

NAME = 'orca-cross'
DESCRIPTION = "ORCA '+' crossing flows, 0.5 aircraft/s per stream, 2D and 3D"

HALF_LENGTH_M = 1500.0
INFLOW_PER_S = 0.5


def cross_scenario(dim, duration_s, seed=11):
    """ids, starts, goals, spawn times, initial velocities, bands."""
    per_stream = int(round(duration_s * INFLOW_PER_S))
    spawn = np.arange(per_stream) / INFLOW_PER_S
    n = 2 * per_stream
    z = np.full(n, 500.0)
    if dim == 3:
        z = np.random.default_rng(seed).uniform(450.0, 550.0, n)
    starts = np.zeros((n, 3))
    goals = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    east = slice(0, per_stream)
    north = slice(per_stream, n)
    starts[east, 0] = -HALF_LENGTH_M
    goals[east, 0] = HALF_LENGTH_M
    vel[east, 0] = 20.0
    starts[north, 1] = -HALF_LENGTH_M
    goals[north, 1] = HALF_LENGTH_M
    vel[north, 1] = 20.0
    starts[:, 2] = z
    goals[:, 2] = z
    bands = np.tile([450.0, 550.0], (n, 1)) if dim == 3 else None
    return (np.arange(n, dtype=np.int64), starts, goals, np.r_[spawn, spawn], vel, bands)


def run_cross(dim, horizon_s, duration_s=600.0, symmetry_breaking_rad=None):
    from uam_avoidance.orca import OrcaParams
    kw = {} if symmetry_breaking_rad is None else {
        'symmetry_breaking_rad': symmetry_breaking_rad}
    params = OrcaParams(time_horizon_s=horizon_s, **kw)
    ids, starts, goals, spawn, vel, bands = cross_scenario(dim, duration_s)
    label = f'cross {dim}D tau={horizon_s}'
    t0 = time.perf_counter()
    figures = simulate(ids, starts, goals, params, dim, bands=bands, spawn_s=spawn,
                       initial_velocities=vel, max_steps=int(duration_s) + 3000, label=label,
                       lane_dirs=vel / 20.0)
    print(f'{label}: {figures} ({time.perf_counter() - t0:.1f} s)', file=sys.stderr)
    record = {'dim': dim, 'n_agents': len(ids), 'time_horizon_s': horizon_s,
              'symmetry_breaking_rad': params.symmetry_breaking_rad}
    record.update(figures)
    return record


def run(quick):
    from uam_avoidance.orca import OrcaParams
    _warm()
    default_tau = OrcaParams().time_horizon_s
    if quick:
        return [run_cross(dim, default_tau, duration_s=200.0) for dim in (2, 3)]
    records = []
    for dim in (2, 3):
        for tau in DEFAULT_SWEEP_S:
            records.append(run_cross(dim, tau))
        records.append(run_cross(dim, default_tau, symmetry_breaking_rad=0.0))
    return records
