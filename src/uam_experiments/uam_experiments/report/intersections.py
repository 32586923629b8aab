"""Section 2: the corridor intersections under the ramped demand (paper sec. 3.2.1, Fig. 6-11).

Heat maps of the regional accumulation, the accumulation at the intersection and the spread
over regions during the demand plateau, the outflow-accumulation MFDs with their fitted critical
points, and trajectories of one 3D run coloured by altitude.
"""

import math
from typing import Any, cast, TYPE_CHECKING

import numpy as np

from uam_experiments import experiments as ex
from uam_experiments.report.common import (
    airspace_of,
    Figure,
    figures_module,
    fit,
    fmt,
    fmt_ms,
    mean_std,
    pct_change,
    plateau,
    pooled_samples,
    Section,
    STRATEGY_NAMES,
    Table,
)
from uam_experiments.report.paper import PAPER

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    import pathlib

    from uam_sim.scenario import Scenario

TITLE = '2. Intersections: heat maps and outflow-accumulation MFDs'


def _by_scenario(out: 'pathlib.Path') -> dict[tuple[str, str], list[ex.StoredRun]]:
    by: dict = {}
    for r in ex.load_runs(out, 'intersections'):
        by.setdefault((r.name, r.strategy), []).append(r)
    return by


def _heatmaps(by: dict[tuple[str, str], list[ex.StoredRun]], fig_dir: 'pathlib.Path',
              profile: ex.Profile) -> list[Figure]:
    """One file per band, rows (shape x strategy), six snapshots per row."""
    figs = figures_module()
    figures = []
    for band in ex.BANDS:
        rows: list = []
        times: Any = None
        window: Any = None
        airspace: Any = None
        for shape in ex.SHAPES:
            for strategy in ('baseline', 'guidance'):
                group = by.get((f'{shape}_{band}', strategy))
                if not group:
                    continue
                run = group[0]
                scn = run.scenario()
                airspace = airspace or airspace_of(run)
                window = profile.heatmap_window_s * profile.time_scale
                times, means = figs.snapshot_means(run.series['region_accumulation'], scn.dt_s,
                                                   scn.duration_s, window)
                rows.append((f'{ex.SHAPE_LABELS[shape]} {STRATEGY_NAMES[strategy]}', means))
        if rows:
            name = f'fig_heatmaps_{band}.png'
            path = figs.heatmap_rows(airspace, rows, times, min(window, times[0]),
                                     fig_dir / name,
                                     f'Regional accumulation ({ex.BAND_LABELS[band]})')
            figures.append(Figure(name, f'Regional accumulation, {ex.BAND_LABELS[band]}: '
                                  'baseline and proposed rows per scenario, six snapshots '
                                  f'(paper Fig. 8; seed {profile.seeds[0]})', path))
    return figures


def _accumulation_row(heat: Table, name: str, b: list[ex.StoredRun], g: list[ex.StoredRun]
                      ) -> tuple[float, float, int]:
    """One row of the intersection-accumulation table; returns the R0 change statistics."""
    stats = {}
    for strategy, group in (('baseline', b), ('guidance', g)):
        r0, cv = [], []
        for r in group:
            t0, t1 = plateau(r)
            acc = r.series['region_accumulation']
            dt = r.metrics.get('dt_s', 1.0)
            part = acc[int(t0 / dt):int(t1 / dt)]
            if not len(part):
                continue
            mean_regions = part.mean(axis=0)
            r0.append(float(mean_regions[0]))
            cv.append(float(mean_regions.std() / mean_regions.mean())
                      if mean_regions.mean() > 0 else math.nan)
        stats[strategy] = (r0, cv)
    base_r0 = dict(zip([r.seed for r in b], stats['baseline'][0]))
    ch = [pct_change(v, base_r0.get(r.seed)) for r, v in zip(g, stats['guidance'][0])]
    r0_change = mean_std(ch)
    cv_b, cv_g = mean_std(stats['baseline'][1]), mean_std(stats['guidance'][1])
    ok = (math.isfinite(r0_change[0]) and r0_change[0] < 0 and cv_g[0] < cv_b[0])
    heat.add(name, fmt_ms(mean_std(stats['baseline'][0])),
             fmt_ms(mean_std(stats['guidance'][0])), fmt_ms(r0_change, 3, pct=True),
             fmt_ms(cv_b, 3), fmt_ms(cv_g, 3),
             'direction yes (size not given by the paper)' if ok else
             'direction NO' if math.isfinite(r0_change[0]) else 'n/a')
    return r0_change


def _critical_point_rows(crit: Table, name: str, strategy: str, group: list[ex.StoredRun]
                         ) -> tuple[dict[str, Any], tuple[bool, bool, bool]]:
    """One row of the MFD critical-point table; returns the panel series of the figure and
    whether the fitted critical point lies inside the data.
    """
    x, y = pooled_samples(group, 'accumulation', 'outflow_per_s')
    fitted = fit(x, y)
    per_seed = []
    for r in group:
        f = fit(*pooled_samples([r], 'accumulation', 'outflow_per_s'))
        if f is not None and len(r.metrics['mfd']['samples']['accumulation']):
            per_seed.append(f.critical_x if f.critical_x <= 3 * max(
                r.metrics['mfd']['samples']['accumulation']) else math.nan)
    n_max = float(np.nanmax(x)) if len(x) else math.nan
    inside = fitted is not None and fitted.critical_x < n_max
    past = 100.0 * float(np.mean(x > fitted.critical_x)) if fitted is not None and len(x) \
        else math.nan
    expected = strategy == 'baseline'
    verdict = 'n/a' if fitted is None else ('yes' if inside == expected else 'NO')
    crit.add(name, strategy,
             fmt(fitted.critical_x) if fitted is not None and inside else
             ('beyond data' if fitted is not None else 'n/a'),
             fmt(fitted.critical_y) if fitted is not None and inside else 'n/a',
             fmt(n_max), fmt(past, 3), fmt_ms(mean_std(per_seed)),
             'yes' if inside else 'no', verdict)
    return {'x': x, 'y': y, 'fit': fitted, 'style': strategy}, (fitted is not None, inside,
                                                                 expected)


def section(out: 'pathlib.Path', fig_dir: 'pathlib.Path', profile: ex.Profile) -> Section:
    """Heat maps, intersection accumulation, MFD critical points and 3D trajectories."""
    by = _by_scenario(out)
    figs = figures_module()
    figures = _heatmaps(by, fig_dir, profile)
    heat = Table('table_intersection_accumulation',
                 'Accumulation at the intersection (R0) and spread over regions during the '
                 f'demand plateau (paper {PAPER["heatmap"]["cite"]}: {PAPER["heatmap"]["claim"]})',
                 ['scenario', 'R0 mean accumulation baseline', 'R0 guidance',
                  'R0 change (paired)', 'CV over regions baseline', 'CV guidance', 'agreement'])
    crit = Table('table_mfd_critical_points',
                 'Outflow-accumulation MFD at the intersection circle: fitted critical points '
                 f'(pooled over seeds; paper {PAPER["mfd"]["cite"]}: {PAPER["mfd"]["claim"]})',
                 ['scenario', 'strategy', 'N_cr [aircraft]', 'G(N_cr) [aircraft/s]',
                  'max observed N', 'windows past N_cr [%]', 'N_cr per seed',
                  'descending branch observed', 'agreement'])
    r0_changes = []
    verdicts = []
    for shape in ex.SHAPES:
        panels = []
        for band in ex.BANDS:
            series = {}
            for strategy in ('baseline', 'guidance'):
                group = by.get((f'{shape}_{band}', strategy), [])
                if not group:
                    continue
                panel, verdict = _critical_point_rows(crit, f'{shape}_{band}', strategy, group)
                series[STRATEGY_NAMES[strategy]] = panel
                verdicts.append(verdict)
            if series:
                panels.append((ex.BAND_LABELS[band], series))
        for band in ex.BANDS:
            b = by.get((f'{shape}_{band}', 'baseline'), [])
            g = by.get((f'{shape}_{band}', 'guidance'), [])
            if b and g:
                r0_changes.append(_accumulation_row(heat, f'{shape}_{band}', b, g)[0])
        if panels:
            name = f'fig_mfd_{shape}.png'
            path = figs.mfd_panels(panels, fig_dir / name,
                                   f'{ex.SHAPE_LABELS[shape]} scenario: outflow-accumulation')
            figures.append(Figure(name, 'Outflow-accumulation MFD at the intersection, '
                                  f'{ex.SHAPE_LABELS[shape]} scenario, all seeds pooled, fitted '
                                  'G(N) and critical points (triangles) (paper Fig. 9-11)', path))
    figures += _star_trajectories(by, fig_dir)
    text, discussion = [], []
    finite = [c for c in r0_changes if math.isfinite(c)]
    if finite:
        text.append(f'Guidance changes the plateau accumulation at the intersection by '
                    f'{min(finite):+.0f} to {max(finite):+.0f} % over the {len(finite)} '
                    'scenarios (mean over seeds).')
    baseline_fits = [v for v in verdicts if v[0] and v[2]]
    if baseline_fits:
        beyond = sum(not inside for _, inside, _ in baseline_fits)
        scenario = run_scenario(by)
        dt = f'{scenario.dt_s:g} s' if scenario is not None else 'the step'
        discussion.append(
            f'**MFD descending branch**: in {beyond} of the {len(baseline_fits)} baseline '
            'scenarios the fitted critical point lies beyond the observed accumulation ("beyond '
            f'data"). ORCA at Δt = {dt} lets aircraft squeeze through each other with deep '
            "penetrations instead of jamming completely (docs/orca.md), so the baseline's "
            'outflow tends to flatten rather than fall.')
    return Section(TITLE, [heat, crit], figures, text, discussion)


def run_scenario(by: dict[tuple[str, str], list[ex.StoredRun]]) -> 'Scenario | None':
    """The scenario of any stored intersection run (None without runs)."""
    for group in by.values():
        if group:
            return group[0].scenario()
    return None


def _star_trajectories(by: dict[tuple[str, str], list[ex.StoredRun]], fig_dir: 'pathlib.Path'
                       ) -> list[Figure]:
    """Trajectories coloured by altitude of one 3D run per strategy (paper Fig. 6 style)."""
    star = [by.get(('star_3d_200', s), [None])[0] for s in ('baseline', 'guidance')]
    if not all(star):
        return []
    # all(star): no None in star from here on
    airspace = airspace_of(cast(ex.StoredRun, star[0]))
    panels = []
    for run in cast('list[ex.StoredRun]', star):
        s = run.series
        t0, _ = plateau(run)
        mask = (s['traj_step'] >= t0) & (s['traj_step'] < t0 + 40)
        panels.append((f'{STRATEGY_NAMES[run.strategy]}, t = {t0:.0f}-{t0 + 40:.0f} s',
                       s['traj_id'][mask], s['traj_pos'][mask], None, None))
    scn = cast(ex.StoredRun, star[0]).scenario()
    band = (scn.airspace.layers[0].z_min_m, scn.airspace.layers[0].z_max_m)
    path = figures_module().trajectory_panels(airspace, panels,
                                              fig_dir / 'fig_trajectories_star_3d_200.png',
                                              '"*" scenario, [400, 600] m', z_range=band)
    return [Figure('fig_trajectories_star_3d_200.png', '"*" scenario, z in [400, 600] m: '
                   'trajectories during the demand plateau, coloured by altitude '
                   '(paper Fig. 6c style)', path)]
