"""ORCA crossing flows: two orthogonal streams through a '+' intersection (2D and 3D).

Stream 1 flies west -> east along y = 0, stream 2 south -> north along x = 0, each from 1500 m
before the intersection to 1500 m after it; one aircraft is due at each stream's entry every
2 s (0.5 aircraft/s per stream) for 600 s, entering with the stream's velocity 20 m/s.

Spawn rule (``spawn='staggered'``, the default): in-line spacing at that rate would be 40 m
< 2 r_s, so consecutive aircraft of a stream enter on three parallel lanes 100 m apart
(offsets -100, 0, +100 m across the stream, in turn): two consecutive ones are
sqrt(40^2 + 100^2) = 108 m apart, the same lane 120 m; and a due aircraft waits while any other
is closer than 2 r_s to its entry point (a queue backing up to the entry). The scenario then
measures avoidance, not aircraft spawned inside each other. ``spawn='inline'`` is the former
rule (every aircraft on the centre line, on time: every stream starts with losses of
separation by construction). 3D: entry altitude uniform in [450, 550] m (seed 11), kept as the
goal altitude, band [450, 550] m. Each aircraft follows its own lane (aiming 200 m ahead of its
projection on it) and leaves on crossing the exit line. Same parameters, modes, tracking and
figures as orca-circle, plus the spawn delays [s].
"""

import sys
import time

import numpy as np

from benchmarks.orca_circle import _warm, mode_params, simulate

NAME = 'orca-cross'
DESCRIPTION = "ORCA '+' crossing flows, 0.5 aircraft/s per stream, 2D and 3D"

HALF_LENGTH_M = 1500.0
INFLOW_PER_S = 0.5
SPEED_MPS = 20.0
LANE_OFFSETS_M = (-100.0, 0.0, 100.0)


def cross_scenario(dim, duration_s, spawn='staggered', seed=11):
    """ids, starts, goals, spawn times, initial velocities, bands, lane directions."""
    per_stream = int(round(duration_s * INFLOW_PER_S))
    spawn_s = np.arange(per_stream) / INFLOW_PER_S
    n = 2 * per_stream
    z = np.full(n, 500.0)
    if dim == 3:
        z = np.random.default_rng(seed).uniform(450.0, 550.0, n)
    lateral = np.zeros(per_stream)
    if spawn == 'staggered':
        lateral = np.resize(LANE_OFFSETS_M, per_stream)
    elif spawn != 'inline':
        raise ValueError(f"spawn: expected 'staggered' or 'inline', got {spawn!r}")
    starts = np.zeros((n, 3))
    goals = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    east = slice(0, per_stream)
    north = slice(per_stream, n)
    starts[east, 0] = -HALF_LENGTH_M
    starts[east, 1] = lateral
    goals[east, 0] = HALF_LENGTH_M
    goals[east, 1] = lateral
    vel[east, 0] = SPEED_MPS
    starts[north, 1] = -HALF_LENGTH_M
    starts[north, 0] = -lateral
    goals[north, 1] = HALF_LENGTH_M
    goals[north, 0] = -lateral
    vel[north, 1] = SPEED_MPS
    starts[:, 2] = z
    goals[:, 2] = z
    bands = np.tile([450.0, 550.0], (n, 1)) if dim == 3 else None
    return (np.arange(n, dtype=np.int64), starts, goals, np.r_[spawn_s, spawn_s], vel, bands,
            vel / SPEED_MPS)


def run_cross(dim, mode='default', duration_s=600.0, spawn='staggered', threads=(1,),
              **overrides):
    params, tracking = mode_params(mode, **overrides)
    ids, starts, goals, spawn_s, vel, bands, lanes = cross_scenario(dim, duration_s, spawn)
    if not params.altitude_band:
        bands = None
    label = f'cross {dim}D {mode} {spawn} tau={params.time_horizon_s}'
    t0 = time.perf_counter()
    figures = simulate(ids, starts, goals, params, dim, bands=bands, spawn_s=spawn_s,
                       initial_velocities=vel, max_steps=int(duration_s) + 3000, label=label,
                       lane_dirs=lanes, tracking=tracking, threads=threads,
                       spawn_clearance_m=(2 * params.safety_radius_m
                                          if spawn == 'staggered' else None))
    print(f'{label}: {figures} ({time.perf_counter() - t0:.1f} s)', file=sys.stderr)
    record = {'dim': dim, 'n_agents': len(ids), 'mode': mode, 'spawn': spawn,
              'time_horizon_s': params.time_horizon_s,
              'symmetry_breaking_rad': params.symmetry_breaking_rad}
    record.update(figures)
    return record


def run(quick):
    _warm()
    duration = 200.0 if quick else 600.0
    records = []
    for dim in (2, 3):
        for mode in ('default', 'tie-break', 'rvo2-reference'):
            records.append(run_cross(dim, mode, duration_s=duration))
    return records
