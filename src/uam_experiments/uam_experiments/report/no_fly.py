"""Section 6: no-fly zones, dynamic (R0, R1, R4 closed for a while) and of triangular sub-cells
(paper sec. 3.2.3, Fig. 13-14).
"""

import math
from typing import cast, TYPE_CHECKING

import numpy as np

from uam_experiments import experiments as ex
from uam_experiments.report.common import (
    airspace_of,
    depth_m,
    Figure,
    figures_module,
    fmt,
    fmt_ms,
    inside_counts,
    mean_std,
    pct_change,
    Section,
    Table,
)
from uam_experiments.report.paper import PAPER

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    import pathlib

    from uam_common.airspace import Airspace
    from uam_guidance.manager import Closure
    from uam_sim.scenario import Scenario

TITLE = '6. No-fly zones'


def _entries(airspace: 'Airspace', run: ex.StoredRun, closure: 'Closure',
             per_step: dict[int, set[int]], at_close: set[int], start: float, end: float,
             dt: float) -> tuple[set[int], float, list[float]]:
    """Aircraft that entered the closed zone: (ids, deepest entry [m], nearest neighbours [m])."""
    entered = set().union(*per_step.values()) - at_close if per_step else set()
    depth = 0.0
    nearest: list[float] = []
    if entered:
        ts = run.series
        m = (np.isin(ts['traj_id'], list(entered)) & (ts['traj_step'] * dt >= start)
             & (ts['traj_step'] * dt < end))
        p = ts['traj_pos'][m]
        reg = airspace.region_of(p)
        hit = np.isin(reg, list(closure.region_ids))
        depth = float(depth_m(airspace, p[hit], reg[hit]).max()) if hit.any() else 0.0
        # Distance to the nearest other aircraft at each entry (an avoidance manoeuvre when it
        # is about 2 r_s).
        for i in entered:
            k = min(k for k, members in per_step.items() if i in members)
            at_k = ts['traj_step'] == k
            others = ts['traj_pos'][at_k & (ts['traj_id'] != i)]
            own = ts['traj_pos'][at_k & (ts['traj_id'] == i)][0]
            if len(others):
                nearest.append(float(np.min(np.linalg.norm(others - own, axis=1))))
    return entered, depth, nearest


def _dynamic_figures(run: ex.StoredRun, scn: 'Scenario', airspace: 'Airspace',
                     closure: 'Closure', fig_dir: 'pathlib.Path', profile: ex.Profile
                     ) -> list[Figure]:
    figs = figures_module()
    start, end, dt = closure.start_s, closure.end_s, scn.dt_s
    k0, k1 = int(round(start / dt)), int(round(end / dt))
    span = k1 - k0
    time_s = run.series['time_s']
    per_region = {f'R{r}': run.series['region_accumulation'][:, r] for r in closure.region_ids}
    inside = np.zeros(len(time_s))
    full = inside_counts(airspace, run, closure.region_ids, 0.0, scn.duration_s)
    # not None: _dynamic passes runs with trajectories only (inside_counts gave a dict)
    for k, ids in cast('dict[int, set[int]]', full).items():
        if k < len(inside):
            inside[k] = len(ids)
    figures = [Figure('fig_no_fly_timeline.png', 'Dynamic no-fly zone: accumulation in R0, R1, '
                      'R4 and aircraft inside them, closure shaded (paper Fig. 13)',
                      figs.no_fly_timeline(time_s, per_region, inside, (start, end),
                                           fig_dir / 'fig_no_fly_timeline.png',
                                           f'No-fly zone R0, R1, R4 during [{start:.0f}, '
                                           f'{end:.0f}] s (seed {run.seed})'))]
    window = min(profile.heatmap_window_s * profile.time_scale, span)
    times = np.array([start, start + span / 2, end, end + span / 2,
                      min(end + span, scn.duration_s), start - span / 2]) + 0.0
    times = np.sort(np.clip(times, window, scn.duration_s))
    acc_all = run.series['region_accumulation']
    means = np.array([acc_all[int((t - window) / dt):int(t / dt)].mean(axis=0)
                      if int(t / dt) > int((t - window) / dt) else
                      np.zeros(acc_all.shape[1]) for t in times])
    figures.append(Figure('fig_heatmaps_no_fly.png', 'Dynamic no-fly zone: regional '
                          'accumulation before, during and after the closure',
                          figs.heatmap_rows(airspace, [('guidance', means)], times, window,
                                            fig_dir / 'fig_heatmaps_no_fly.png',
                                            'Regional accumulation around the closure')))
    return figures


def _dynamic(runs: list[ex.StoredRun], fig_dir: 'pathlib.Path', profile: ex.Profile
             ) -> tuple[Table, list[Figure], list[int]]:
    dyn = [r for r in runs if r.name == 'no_fly_zone']
    table = Table('table_no_fly_dynamic', 'Dynamic no-fly zone R0, R1, R4 (paper '
                  f'{PAPER["no_fly"]["cite"]}): aircraft inside while closed, from the '
                  'trajectories',
                  ['seed', 'closure [s]', 'inside at closing', 'seconds until empty',
                   'max inside after emptied', 'entered while closed',
                   'deepest entry [m]', 'nearest aircraft at the entries [m]',
                   'mean accumulation before / during / after', 'agreement'])
    figures: list[Figure] = []
    entries = []
    for run in dyn:
        scn = run.scenario()
        closure = scn.closures[0]
        airspace = airspace_of(run)
        start, end = closure.start_s, closure.end_s
        per_step = inside_counts(airspace, run, closure.region_ids, start, end)
        if per_step is None:
            continue
        dt = scn.dt_s
        k0, k1 = int(round(start / dt)), int(round(end / dt))
        at_close = per_step.get(k0, set())
        counts = np.array([len(per_step.get(k, ())) for k in range(k0, k1)])
        empty = np.flatnonzero(counts == 0)
        clear_s = float(empty[0] * dt) if len(empty) else math.nan
        after = counts[empty[0]:] if len(empty) else counts
        entered, depth, nearest = _entries(airspace, run, closure, per_step, at_close, start,
                                           end, dt)
        entries.append(len(entered))
        acc = run.series['region_accumulation'][:, list(closure.region_ids)].sum(axis=1)
        span = k1 - k0
        before = acc[max(0, k0 - span):k0].mean() if k0 > 0 else math.nan
        during = acc[k0:k1].mean()
        after_acc = acc[k1:k1 + span].mean() if len(acc) > k1 else math.nan
        ok = not entered and len(empty) and int(after.max(initial=0)) == 0
        table.add(run.seed, f'{start:.0f}-{end:.0f}', len(at_close), fmt(clear_s),
                  int(after.max(initial=0)), len(entered), fmt(depth, 3),
                  f'{min(nearest):.0f}-{max(nearest):.0f}' if nearest else '',
                  f'{fmt(before, 3)} / {fmt(during, 3)} / {fmt(after_acc, 3)}',
                  'yes (zero after the first replan has emptied it)' if ok else 'NO')
        if run is dyn[0]:
            figures += _dynamic_figures(run, scn, airspace, closure, fig_dir, profile)
    return table, figures, entries


def _subcells(runs: list[ex.StoredRun], fig_dir: 'pathlib.Path') -> tuple[Table, list[Figure]]:
    sub = [r for r in runs if r.name == 'no_fly_subcell']
    hexes = [r for r in runs if r.name == 'no_fly_hexagons']
    t2 = Table('table_no_fly_subcells', 'Triangular sub-cell no-fly zone vs closing the '
               f'whole hexagons R0, R1, R4 (same demand; paper {PAPER["no_fly"]["cite"]})',
               ['metric', 'sub-cells (ours)', 'hexagons (ours)', 'change (ours, paired)',
                'paper', 'agreement'])
    rows = {}
    for label, group in (('sub', sub), ('hex', hexes)):
        dist, blocked = [], []
        for r in group:
            s = r.series
            done = np.isfinite(s['flight_arrival_time_s'])
            dist.append(float(s['flight_flown_m'][done].mean()) if done.any() else math.nan)
            airspace = airspace_of(r)
            for c in r.scenario().closures:
                if c.subcells is None:
                    airspace.set_region_closed(list(c.region_ids), True)
                else:
                    for rid in c.region_ids:
                        airspace.set_subcells_closed(rid, list(c.subcells), True)
            blocked.append(int(airspace.is_blocked(s['traj_pos']).sum())
                           if len(s['traj_pos']) else 0)
        rows[label] = (dist, blocked)
    figures = []
    if sub and hexes:
        ch = mean_std(pct_change(a, b) for a, b in zip(rows['sub'][0], rows['hex'][0]))
        t2.add('mean distance flown per completed trip [m]', fmt_ms(mean_std(rows['sub'][0])),
               fmt_ms(mean_std(rows['hex'][0])), fmt_ms(ch, 3, pct=True),
               'shorter with sub-cells (no number)',
               'direction yes' if ch[0] < 0 else 'direction NO')
        t2.add('aircraft-steps inside the closed cells', fmt_ms(mean_std(rows['sub'][1])),
               fmt_ms(mean_std(rows['hex'][1])), '', '0 (implied)',
               'yes' if max(rows['sub'][1] + rows['hex'][1]) == 0 else 'NO')
        airspace = airspace_of(sub[0])
        closed = [(r, s) for r, subs in ex.SPINDLE_SUBCELLS for s in subs]
        panels = []
        for label, run, subcells, regions in (
                ('sampled trajectories, sub-cell zone', sub[0], closed, ()),
                ('sampled trajectories, hexagon zone', hexes[0], (), ex.CLOSED_REGIONS)):
            s = run.series
            ids = s['traj_id']
            uniq = np.unique(ids)
            rng = np.random.default_rng(0)
            chosen = rng.choice(uniq, size=min(25, len(uniq)), replace=False) if len(uniq) \
                else uniq
            mask = np.isin(ids, chosen)
            panels.append((label, ids[mask], s['traj_pos'][mask], subcells, regions))
        figures.append(Figure('fig_no_fly_subcells.png', 'Triangular sub-cell no-fly zone: '
                              'region division (red closed, green kept usable vs. closing the '
                              'hexagons) and sampled trajectories with each zone (paper Fig. 14)',
                              figures_module().subcell_picture(
                                  airspace, closed, set(ex.CLOSED_REGIONS), panels,
                                  fig_dir / 'fig_no_fly_subcells.png', 'Sub-cell no-fly zone')))
    return t2, figures


def section(out: 'pathlib.Path', fig_dir: 'pathlib.Path', profile: ex.Profile) -> Section:
    """The dynamic no-fly zone table and figures, and the sub-cell comparison."""
    runs = ex.load_runs(out, 'no_fly')
    table, figures, entries = _dynamic(runs, fig_dir, profile)
    t2, sub_figures = _subcells(runs, fig_dir)
    discussion = []
    if entries:
        discussion.append(
            f'**Dynamic no-fly zone entries** ({sum(e > 0 for e in entries)} of {len(entries)} '
            'seeds with an entry): guidance never plans a path into a closed region, and the '
            'avoidance layer treats closed hexagons and sub-cells as hard velocity limits (a '
            'geofence, docs/orca.md), so an avoidance manoeuvre near a closed edge cannot push '
            'an aircraft in. Aircraft caught inside when a region closes get no fence until '
            'they are out and are replanned out by the shortest way (`allow_closed_origin` in '
            'the no-fly scenario); the "seconds until empty" column says how long that takes. '
            'The "deepest entry" and "nearest aircraft at the entries" columns stay as the '
            "check. The geofence is horizontal only: a closed region's column is not "
            'protected against vertical entry.')
    return Section(TITLE, [table, t2], figures + sub_figures, [], discussion)
