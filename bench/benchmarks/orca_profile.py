"""Where the time of an ORCA fleet step goes: neighbour grid, selection, constraints, programs.

States: the circle swap (orca-circle's geometry, default parameters, the simulator's tracking)
at N = 1000, 2D and 3D, one snapshot every 50 steps of the whole run. Each stage below runs the
same kernels as ``orca_batch`` cut off after that stage, over every agent of every snapshot;
the figure of a stage is the difference to the previous one [us per agent], best of 3 CPU times
(one thread):

    wrapper       orca_batch's Python part (validation, copies) = orca_batch - kernel
    grid          build_grid (sorting the fleet into cells)
    gather        candidate rows from the cells around each agent
    select        nearest max_neighbors within r_d, by (distance, id)
    constraints   the ORCA half-planes / half-spaces (and band)
    programs      the linear programs: incremental program, fallback (and tie-break)
"""

import math
import sys
import time

from numba import njit
import numpy as np

from uam_avoidance.neighbours import build_grid, gather_candidates
from uam_avoidance.orca_kernels import _select, build_constraints

NAME = 'orca-profile'
DESCRIPTION = 'ORCA N = 1000 circle: time per agent in grid, selection, constraints, programs'

SNAPSHOT_EVERY = 50


def snapshots(n, dim, params, every=SNAPSHOT_EVERY, max_steps=None):
    """(ids, pos, vel, pref, bands) of the circle run every ``every`` steps."""
    from benchmarks.orca_circle import circle_scenario, preferred, TRACKING_GAIN
    from uam_avoidance.orca import orca_batch
    ids, starts, goals, bands, radius = circle_scenario(n, dim)
    pos = starts.copy()
    vel = np.zeros((n, 3))
    done = np.zeros(n, dtype=bool)
    decay = math.exp(-TRACKING_GAIN * params.time_step_s)
    out = []
    max_steps = max_steps or int(2 * radius / params.max_speed_mps * 3) + 300
    for step in range(max_steps):
        a = np.flatnonzero(~done)
        if not a.size:
            break
        pref = preferred(pos[a], goals[a], params.max_speed_mps, params.time_step_s)
        b = None if bands is None else bands[a]
        if step % every == 0:
            out.append((ids[a].copy(), pos[a].copy(), vel[a].copy(), pref.copy(),
                        None if b is None else b.copy()))
        v_c = orca_batch(ids[a], pos[a], vel[a], pref, params, dim=dim, z_bands=b).velocities
        v_a = vel[a]
        pos[a] = pos[a] + v_c * params.time_step_s + (v_a - v_c) * (1 - decay) / TRACKING_GAIN
        vel[a] = v_c + (v_a - v_c) * decay
        done[a[np.linalg.norm(goals[a] - pos[a], axis=1) < 1.0]] = True
    return out


@njit
def _stages(stage, dim, ids, pos, vel, pref, r_s, r_d, v_max, tau, dt, max_nb, has_band,
            bands):
    valid = np.ones(pos.shape[0], dtype=np.bool_)
    order, sorted_keys, origin, cell, shape, cell_start = build_grid(pos, valid, r_d, dim)
    total = 0
    if stage == 0:
        return order.shape[0]
    k = max_nb + 2
    sel_d = np.empty(max_nb)
    sel_id = np.empty(max_nb, dtype=np.int64)
    sel_j = np.empty(max_nb, dtype=np.int64)
    pp = np.empty((k, 3))
    pn = np.empty((k, 3))
    cand = np.empty(pos.shape[0], dtype=np.int64)
    fence = np.zeros((0, 3))
    for i in range(pos.shape[0]):
        n_cand = gather_candidates(pos, i, order, sorted_keys, origin, cell, shape, cell_start,
                                   dim, cand)
        total += n_cand
        if stage == 1:
            continue
        n_sel = _select(pos, i, pos, ids, cand, n_cand, i, r_d, max_nb, dim, sel_d, sel_id,
                        sel_j)
        total += n_sel
        if stage == 2:
            continue
        z_lo = bands[i, 0] if has_band else 0.0
        z_hi = bands[i, 1] if has_band else 0.0
        total += build_constraints(dim, ids[i], pos, vel, i, ids, pos, vel, sel_j, n_sel, r_s,
                                   tau, dt, v_max, has_band, z_lo, z_hi, fence, False, pp, pn)
    return total


_STAGE_NAMES = ('grid', 'gather', 'select', 'constraints')


def _time(fn, repeats=3):
    """Best of ``repeats`` CPU times of fn() [s] (CPU time: less sensitive to other load)."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def profile(dim, params, snaps):
    """Per-stage us per agent over ``snaps``."""
    from uam_avoidance import orca_kernels
    from uam_avoidance.orca import orca_batch
    agents = sum(len(s[0]) for s in snaps)
    bands0 = np.zeros((0, 2))
    args = (params.safety_radius_m, params.detection_radius_m, params.max_speed_mps,
            params.time_horizon_s, params.time_step_s, params.max_neighbors)

    def run_stage(stage):
        for ids, pos, vel, pref, bands in snaps:
            _stages(stage, dim, ids, pos, vel, pref, *args, bands is not None,
                    bands0 if bands is None else bands)

    def run_kernel():
        for ids, pos, vel, pref, bands in snaps:
            n = len(ids)
            orca_kernels.solve_batch(
                dim, ids, pos, vel, pref, np.ones(n, dtype=bool), np.arange(n), *args[:5],
                args[5], params.symmetry_breaking_rad, params.goal_tie_break, bands is not None,
                bands0 if bands is None else bands, False, np.zeros((1, 0, 3)),
                np.zeros((n, 3)), np.zeros(n, dtype=bool), np.zeros(n, dtype=np.int64),
                np.zeros(n, dtype=bool))

    def run_batch():
        for ids, pos, vel, pref, bands in snaps:
            orca_batch(ids, pos, vel, pref, params, dim=dim, z_bands=bands)

    for stage in range(len(_STAGE_NAMES)):
        run_stage(stage)          # compile
    run_kernel()
    run_batch()
    cumulative = [_time(lambda s=s: run_stage(s)) for s in range(len(_STAGE_NAMES))]
    kernel = _time(run_kernel)
    batch = _time(run_batch)
    record = {'dim': dim, 'tie_break': params.goal_tie_break, 'agents': agents}
    prev = 0.0
    for name, t in zip(_STAGE_NAMES, cumulative):
        record[f'{name}_us'] = (t - prev) * 1e6 / agents
        prev = t
    record['programs_us'] = (kernel - prev) * 1e6 / agents
    record['wrapper_us'] = (batch - kernel) * 1e6 / agents
    record['total_us'] = batch * 1e6 / agents
    return record


def run(quick):
    from uam_avoidance.orca import OrcaParams
    params = OrcaParams()
    records = []
    for dim in (2, 3):
        snaps = snapshots(250 if quick else 1000, dim, params)
        print(f'{dim}D: {len(snaps)} snapshots', file=sys.stderr)
        records.append(profile(dim, params, snaps))
        records.append(profile(dim, OrcaParams(goal_tie_break=True), snaps))
    return records
