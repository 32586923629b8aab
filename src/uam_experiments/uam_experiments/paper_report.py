"""The reproduction report: tables recomputed from the stored runs, beside the paper's values.

``build_report(out, profile)`` reads ``<out>/runs`` (written by
``uam_experiments.experiments``), draws every figure (``uam_experiments.paper_figures``) into
``<out>/figures``, writes every table as CSV into ``<out>/tables`` and a report
``<out>/report.md`` + ``<out>/report.html`` that shows each table and references each figure.
Nothing in a table is typed in: our numbers come from the stored metrics.json / timeseries.npz /
gap records every time the report is built; the paper's numbers are the constants in
``PAPER`` with the table or section they come from.

Agreement column: for an effect (a relative change) the *direction* agrees when our mean change
has the paper's sign, the *size* agrees when our mean change is within a factor of 2 of the
paper's (0.5 <= ours / paper <= 2); for an absolute value (Table 2) the size agrees within the
same factor, the direction when the value grows with the altitude band as the paper's does.
"""

import csv
import html
import json
import math
import pathlib
import re
import time
import warnings

import numpy as np

from uam_experiments import experiments as ex

# The paper's numbers (Weng et al. 2025), each with where it is stated.
PAPER = {
    'motivating': {
        'cite': 'sec. 1 (motivating example, Fig. 1)',
        'average_min_separation_m': -74.1,      # % directional vs uniform OD
        'average_travel_speed_mps': -53.1,
    },
    'table2': {
        'cite': 'Table 2 (sec. 3.2.1)',
        '2d': {'k_jam_per_km2': 75.0, 'k_cr_per_km2': 13.67, 'q_cr_per_s_km': 0.10},
        '3d_100': {'k_jam_per_km2': 200.0, 'k_cr_per_km2': 27.66, 'q_cr_per_s_km': 0.18},
        '3d_200': {'k_jam_per_km2': 300.0, 'k_cr_per_km2': 40.75, 'q_cr_per_s_km': 0.28},
    },
    'table3': {
        'cite': 'Table 3 (sec. 3.2.1)',
        'average_min_separation_m': (153.3, 303.9, 98.2),
        'average_travel_speed_mps': (11.39, 19.39, 70.2),
        'trip_completion_rate_per_s': (0.083, 0.191, 130.0),
        'energy_per_trip_kwh': (0.0148, 0.0114, -23.0),
        'steps_per_wall_s': (0.91, 4.85, 433.0),
    },
    'two_layer': {
        'cite': 'sec. 3.2.2',
        'average_min_separation_m': 56.3,
        'average_travel_speed_mps': 38.9,
        'trip_completion_rate_per_s': 40.1,
    },
    'gap': {'cite': 'sec. 3.2.4, Fig. 15-16', 'max_gap_pct': 1.5, 'picture_size': 10},
    'mfd': {'cite': 'sec. 3.2.1, Fig. 9-11',
            'claim': 'baseline rises then falls past a critical accumulation; the proposed '
                     'framework shows only the ascending (free-flow) phase'},
    'no_fly': {'cite': 'sec. 3.2.3, Fig. 13-14',
               'claim': 'guidance keeps aircraft out of R0, R1, R4 during [2400, 3000] s; '
                        'the sub-cell zone shortens travel compared with closing hexagons'},
    'heatmap': {'cite': 'sec. 3.2.1, Fig. 8',
                'claim': 'guidance reduces accumulation at the intersection and spreads '
                         'traffic more evenly over the regions'},
}

METRIC_LABELS = {
    'average_min_separation_m': 'Average minimum separation [m]',
    'average_travel_speed_mps': 'Average travel speed [m/s]',
    'trip_completion_rate_per_s': 'Trip completion rate [trip/s]',
    'energy_per_trip_kwh': 'Energy consumption [kWh/trip]',
    'steps_per_wall_s': 'Computational efficiency [step/s]',
}
SIZE_FACTOR = 2.0


# ---------------------------------------------------------------------------------------------
# Statistics and formatting

def mean_std(values) -> tuple[float, float, int]:
    """(mean, sample std (ddof 1; NaN for one value), n) over the finite values."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else math.nan, len(v)


def fmt(value, digits=4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f'{value:.{digits}g}'


def fmt_ms(stats, digits=4, pct=False) -> str:
    mean, std, n = stats
    if n == 0:
        return 'n/a'
    unit = ' %' if pct else ''
    sign = '+' if pct and mean > 0 else ''
    if n == 1 or not math.isfinite(std):
        return f'{sign}{fmt(mean, digits)}{unit} (n=1)'
    return f'{sign}{fmt(mean, digits)} ± {fmt(std, 2)}{unit} (n={n})'


def pct_change(new, old) -> float:
    if old is None or new is None or not math.isfinite(old) or old == 0:
        return math.nan
    return 100.0 * (new - old) / abs(old)


def agreement(ours_pct: float, paper_pct: float) -> str:
    """'direction yes/no, size yes/no' of our mean relative change against the paper's."""
    if not math.isfinite(ours_pct):
        return 'n/a'
    direction = np.sign(ours_pct) == np.sign(paper_pct)
    ratio = ours_pct / paper_pct if paper_pct else math.nan
    size = direction and 1.0 / SIZE_FACTOR <= ratio <= SIZE_FACTOR
    return (f'direction {"yes" if direction else "NO"}, size {"yes" if size else "no"} '
            f'(x{ratio:.2f})')


def paired_changes(base_runs, new_runs, key) -> list[float]:
    """Per seed: 100 (new - base) / base of ``key`` (seeds present in both)."""
    base = {r.seed: r.metrics.get(key) for r in base_runs}
    return [pct_change(r.metrics.get(key), base[r.seed]) for r in new_runs
            if r.seed in base and base[r.seed] is not None and r.metrics.get(key) is not None]


class Table:
    """A table: header, rows of strings, written as CSV and rendered as Markdown."""

    def __init__(self, key, title, header, note=''):
        self.key, self.title, self.header, self.note = key, title, header, note
        self.rows: list[list[str]] = []

    def add(self, *cells):
        self.rows.append([str(c) for c in cells])

    def write_csv(self, directory: pathlib.Path) -> pathlib.Path:
        path = directory / f'{self.key}.csv'
        with open(path, 'w', newline='', encoding='utf-8') as handle:
            writer = csv.writer(handle)
            writer.writerow(self.header)
            writer.writerows(self.rows)
        return path

    def markdown(self) -> str:
        lines = ['| ' + ' | '.join(self.header) + ' |',
                 '|' + '|'.join('---' for _ in self.header) + '|']
        lines += ['| ' + ' | '.join(c.replace('|', '/') for c in row) + ' |'
                  for row in self.rows]
        if not self.rows:
            lines.append('| ' + ' | '.join(['(no stored runs)'] + [''] *
                                           (len(self.header) - 1)) + ' |')
        return '\n'.join(lines)


# ---------------------------------------------------------------------------------------------
# Shared helpers on stored runs

def _airspace(run):
    from uam_common.airspace import Airspace
    return Airspace(run.scenario().airspace)


def _pooled_samples(runs, xkey, ykey):
    x = np.concatenate([np.asarray(r.metrics['mfd']['samples'][xkey], dtype=float)
                        for r in runs] or [np.zeros(0)])
    y = np.concatenate([np.asarray(r.metrics['mfd']['samples'][ykey], dtype=float)
                        for r in runs] or [np.zeros(0)])
    return x, y


def _fit(x, y):
    from uam_sim import mfd
    try:
        with warnings.catch_warnings():     # degenerate tiny samples: scipy's step warnings
            warnings.simplefilter('ignore', RuntimeWarning)
            return mfd.fit_mfd(x, y)
    except ValueError:
        return None


def _capacity(k, q):
    from uam_sim import mfd
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)
            return mfd.capacity(k, q)
    except ValueError:
        return None


def _plateau(run) -> tuple[float, float]:
    """The time window of the peak demand rate of the run's (first) ramped stream [s]."""
    data = run.scenario().to_dict()
    stream = data['demand']['inflow'][0]
    knots = stream.get('profile')
    if not knots:
        return 0.0, float(data['duration_s'])
    peak = max(r for _, r in knots)
    times = [t for t, r in knots if r == peak]
    return float(times[0]), float(times[-1])


def _inside_counts(airspace, run, regions, start_s, end_s):
    """Per step in [start_s, end_s): ids of aircraft inside ``regions`` (from trajectories)."""
    s = run.series
    if 'traj_step' not in s or not len(s['traj_step']):
        return None
    dt = run.metrics.get('dt_s', 1.0)
    steps, ids, pos = s['traj_step'], s['traj_id'], s['traj_pos']
    mask = (steps * dt >= start_s) & (steps * dt < end_s)
    reg = airspace.region_of(pos[mask])
    inside = np.isin(reg, list(regions))
    per_step = {}
    for k, i in zip(steps[mask][inside], ids[mask][inside]):
        per_step.setdefault(int(k), set()).add(int(i))
    return per_step


EN_ROUTE_EXCLUSION_M = 250.0     # one region radius around each origin and destination


def en_route_min_separation_m(series: dict, exclusion_m: float = EN_ROUTE_EXCLUSION_M
                              ) -> float:
    """Average minimum separation counting only en-route samples [m].

    Like ``average_min_separation_m`` (per aircraft, the minimum over its flight of the distance
    to the nearest other active aircraft, averaged over aircraft), but an aircraft's samples
    within ``exclusion_m`` of its own origin or destination are left out (neighbours are all
    active aircraft). This separates what the traffic management does from the spacing imposed
    at departure and arrival. NaN without trajectories.
    """
    from scipy.spatial import cKDTree
    steps = series.get('traj_step')
    if steps is None or not len(steps):
        return math.nan
    ids, pos = series['traj_id'], series['traj_pos']
    origins, destinations = series['flight_origins_m'], series['flight_destinations_m']
    best = np.full(len(origins), np.inf)
    order = np.argsort(steps, kind='stable')
    steps, ids, pos = steps[order], ids[order], pos[order]
    bounds = np.flatnonzero(np.diff(steps)) + 1
    for idx in np.split(np.arange(len(steps)), bounds):
        if len(idx) < 2:
            continue
        p, i = pos[idx], ids[idx]
        en_route = ((np.linalg.norm(p - origins[i], axis=1) > exclusion_m)
                    & (np.linalg.norm(p - destinations[i], axis=1) > exclusion_m))
        if not en_route.any():
            continue
        dist, _ = cKDTree(p).query(p[en_route], k=2)
        np.minimum.at(best, i[en_route], dist[:, 1])
    finite = best[np.isfinite(best)]
    return float(finite.mean()) if len(finite) else math.nan


def _depth_m(airspace, positions, regions) -> np.ndarray:
    """Distance of each point inside its region's hexagon from the hexagon's boundary [m]."""
    pts = np.atleast_2d(positions)
    rel = pts[:, :2] - airspace.centres[regions, :2]
    return airspace.apothem_m - np.max(np.abs(rel @ airspace.direction_unit[:3].T), axis=1)


# ---------------------------------------------------------------------------------------------
# Experiment sections: each returns (tables, figures, text)

def section_motivating(out, fig_dir):
    runs = ex.load_runs(out, 'motivating')
    uni = [r for r in runs if r.name == 'uniform_od_20']
    dirn = [r for r in runs if r.name == 'directional_od_20']
    paper = PAPER['motivating']
    table = Table('table_motivating', 'Motivating example: directional vs uniform OD '
                  f'(20 aircraft, 2D, ORCA only; paper {paper["cite"]})',
                  ['metric', 'uniform OD (ours)', 'directional OD (ours)',
                   'change (ours, paired by seed)', 'change (paper)', 'agreement'])
    changes = {}
    for key in ('average_min_separation_m', 'average_travel_speed_mps'):
        ch = paired_changes(uni, dirn, key)
        changes[key] = mean_std(ch)
        table.add(METRIC_LABELS[key], fmt_ms(mean_std(r.metrics.get(key) for r in uni)),
                  fmt_ms(mean_std(r.metrics.get(key) for r in dirn)),
                  fmt_ms(changes[key], 3, pct=True), f'{paper[key]:+.1f} %',
                  agreement(changes[key][0], paper[key]))
    en_route = {id(r): en_route_min_separation_m(r.series) for r in uni + dirn}
    base = {r.seed: en_route[id(r)] for r in uni}
    ch = mean_std(pct_change(en_route[id(r)], base.get(r.seed)) for r in dirn)
    table.add(f'Average minimum en-route separation [m] (ours only: samples within '
              f'{EN_ROUTE_EXCLUSION_M:g} m of origin/destination excluded)',
              fmt_ms(mean_std(en_route[id(r)] for r in uni)),
              fmt_ms(mean_std(en_route[id(r)] for r in dirn)), fmt_ms(ch, 3, pct=True),
              f'{paper["average_min_separation_m"]:+.1f} % (all samples)',
              agreement(ch[0], paper['average_min_separation_m']))
    figures = []
    if uni and dirn:
        airspace = _airspace(uni[0])
        panels = []
        for label, run in (('(a) uniformly distributed OD', uni[0]),
                           ('(b) directionally distributed OD', dirn[0])):
            s = run.series
            panels.append((f'{label}, seed {run.seed}', s['traj_id'], s['traj_pos'],
                           s['flight_origins_m'], s['flight_destinations_m']))
        figures.append(('fig_motivating_trajectories.png', 'Motivating example: collision-free '
                        'trajectories of 20 aircraft (paper Fig. 1)',
                        _figs().trajectory_panels(airspace, panels, fig_dir /
                                                  'fig_motivating_trajectories.png',
                                                  'Motivating example (ORCA only, 2D)')))
    text = []
    sep, spd = changes['average_min_separation_m'][0], changes['average_travel_speed_mps'][0]
    if math.isfinite(sep):
        text.append(f'Directional demand lowers our average minimum separation by {-sep:.1f} % '
                    f'(paper: 74.1 %) and our average travel speed by {-spd:.1f} % (paper: '
                    '53.1 %).')
    return [table], figures, text


def section_intersections(out, fig_dir, profile):
    runs = ex.load_runs(out, 'intersections')
    by = {}
    for r in runs:
        by.setdefault((r.name, r.strategy), []).append(r)
    figs = _figs()
    figures, tables, text = [], [], []
    # Heat maps: one file per band, rows (shape x strategy), six snapshots per row.
    for band in ex.BANDS:
        rows, times, window, airspace = [], None, None, None
        for shape in ex.SHAPES:
            for strategy in ('baseline', 'guidance'):
                group = by.get((f'{shape}_{band}', strategy))
                if not group:
                    continue
                run = group[0]
                scn = run.scenario()
                airspace = airspace or _airspace(run)
                window = profile.heatmap_window_s * profile.time_scale
                times, means = figs.snapshot_means(run.series['region_accumulation'], scn.dt_s,
                                                   scn.duration_s, window)
                rows.append((f'{ex.SHAPE_LABELS[shape]} {STRATEGY_NAMES[strategy]}', means))
        if rows:
            name = f'fig_heatmaps_{band}.png'
            figures.append((name, f'Regional accumulation, {ex.BAND_LABELS[band]}: baseline '
                            'and proposed rows per scenario, six snapshots (paper Fig. 8; '
                            f'seed {profile.seeds[0]})',
                            figs.heatmap_rows(airspace, rows, times, min(window, times[0]),
                                              fig_dir / name,
                                              f'Regional accumulation ({ex.BAND_LABELS[band]})'
                                              )))
    # Intersection accumulation and homogeneity during the demand plateau.
    heat = Table('table_intersection_accumulation',
                 'Accumulation at the intersection (R0) and spread over regions during the '
                 f'demand plateau (paper {PAPER["heatmap"]["cite"]}: {PAPER["heatmap"]["claim"]})',
                 ['scenario', 'R0 mean accumulation baseline', 'R0 guidance',
                  'R0 change (paired)', 'CV over regions baseline', 'CV guidance', 'agreement'])
    # MFDs per scenario, panels per band.
    crit = Table('table_mfd_critical_points',
                 'Outflow-accumulation MFD at the intersection circle: fitted critical points '
                 f'(pooled over seeds; paper {PAPER["mfd"]["cite"]}: {PAPER["mfd"]["claim"]})',
                 ['scenario', 'strategy', 'N_cr [aircraft]', 'G(N_cr) [aircraft/s]',
                  'max observed N', 'windows past N_cr [%]', 'N_cr per seed',
                  'descending branch observed', 'agreement'])
    for shape in ex.SHAPES:
        panels = []
        for band in ex.BANDS:
            series = {}
            for strategy in ('baseline', 'guidance'):
                group = by.get((f'{shape}_{band}', strategy), [])
                if not group:
                    continue
                x, y = _pooled_samples(group, 'accumulation', 'outflow_per_s')
                fit = _fit(x, y)
                per_seed = []
                for r in group:
                    f = _fit(*_pooled_samples([r], 'accumulation', 'outflow_per_s'))
                    if f is not None and len(r.metrics['mfd']['samples']['accumulation']):
                        per_seed.append(f.critical_x if f.critical_x <= 3 * max(
                            r.metrics['mfd']['samples']['accumulation']) else math.nan)
                n_max = float(np.nanmax(x)) if len(x) else math.nan
                inside = fit is not None and fit.critical_x < n_max
                past = 100.0 * float(np.mean(x > fit.critical_x)) if fit is not None and len(x) \
                    else math.nan
                expected = strategy == 'baseline'
                verdict = 'n/a' if fit is None else (
                    'yes' if inside == expected else 'NO')
                crit.add(f'{shape}_{band}', strategy,
                         fmt(fit.critical_x) if fit is not None and inside else
                         ('beyond data' if fit is not None else 'n/a'),
                         fmt(fit.critical_y) if fit is not None and inside else 'n/a',
                         fmt(n_max), fmt(past, 3), fmt_ms(mean_std(per_seed)),
                         'yes' if inside else 'no', verdict)
                series[STRATEGY_NAMES[strategy]] = {
                    'x': x, 'y': y, 'fit': fit if inside or fit is None else fit,
                    'style': strategy}
            if series:
                panels.append((ex.BAND_LABELS[band], series))
        for band in ex.BANDS:
            b = by.get((f'{shape}_{band}', 'baseline'), [])
            g = by.get((f'{shape}_{band}', 'guidance'), [])
            if not b or not g:
                continue
            stats = {}
            for strategy, group in (('baseline', b), ('guidance', g)):
                r0, cv = [], []
                for r in group:
                    t0, t1 = _plateau(r)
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
            heat.add(f'{shape}_{band}', fmt_ms(mean_std(stats['baseline'][0])),
                     fmt_ms(mean_std(stats['guidance'][0])), fmt_ms(r0_change, 3, pct=True),
                     fmt_ms(cv_b, 3), fmt_ms(cv_g, 3),
                     'direction yes (size not given by the paper)' if ok else
                     'direction NO' if math.isfinite(r0_change[0]) else 'n/a')
        if panels:
            name = f'fig_mfd_{shape}.png'
            figures.append((name, f'Outflow-accumulation MFD at the intersection, '
                            f'{ex.SHAPE_LABELS[shape]} scenario, all seeds pooled, fitted G(N) '
                            'and critical points (triangles) (paper Fig. 9-11)',
                            figs.mfd_panels(panels, fig_dir / name,
                                            f'{ex.SHAPE_LABELS[shape]} scenario: '
                                            'outflow-accumulation')))
    tables += [heat, crit]
    # Capacity (Table 2): flow-density per band, pooled over scenarios and strategies.
    paper = PAPER['table2']
    cap = Table('table2_capacity', 'Airspace capacity per altitude band from the aggregated '
                f'flow-density MFD (paper {paper["cite"]}); Q in aircraft/(s km) (see note)',
                ['altitude band', 'quantity', 'ours: mean ± std over seeds',
                 'ours: all seeds pooled', 'paper', 'ours / paper',
                 'relative to z = 500 m: ours / paper', 'agreement'])
    panels = []
    band_values = {}
    row_keys = []
    for band in ex.BANDS:
        group = [r for r in runs if r.name.endswith('_' + band)]
        if not group:
            continue
        k, q = _pooled_samples(group, 'density_per_km2', 'flow_per_s_km')
        pooled = _capacity(k, q)
        per_seed = {key: [] for key in ('k_jam_per_km2', 'k_cr_per_km2', 'q_cr_per_s_km')}
        for seed in sorted({r.seed for r in group}):
            c = _capacity(*_pooled_samples([r for r in group if r.seed == seed],
                                           'density_per_km2', 'flow_per_s_km'))
            for key in per_seed:
                per_seed[key].append(getattr(c, key) if c is not None else math.nan)
        band_values[band] = {key: mean_std(v)[0] for key, v in per_seed.items()}
        for key, label in (('k_jam_per_km2', 'K_jam [aircraft/km²]'),
                           ('k_cr_per_km2', 'K_cr [aircraft/km²]'),
                           ('q_cr_per_s_km', 'Q(K_cr) [aircraft/(s km)]')):
            stats = mean_std(per_seed[key])
            ratio = stats[0] / paper[band][key] if math.isfinite(stats[0]) else math.nan
            row_keys.append((band, key))
            cap.add(ex.BAND_LABELS[band], label, fmt_ms(stats),
                    fmt(getattr(pooled, key)) if pooled is not None else 'n/a',
                    fmt(paper[band][key]), fmt(ratio, 3), '', '')
        series = {}
        for strategy in ('baseline', 'guidance'):
            sub = [r for r in group if r.strategy == strategy]
            kk, qq = _pooled_samples(sub, 'density_per_km2', 'flow_per_s_km')
            series[STRATEGY_NAMES[strategy]] = {'x': kk, 'y': qq, 'fit': None,
                                                'style': strategy}
        series['fit, both pooled'] = {'x': np.zeros(0), 'y': np.zeros(0),
                                      'x_max': float(np.nanmax(k)) if len(k) else 0.0,
                                      'fit': pooled.fit if pooled is not None else None,
                                      'style': 'k'}
        panels.append((ex.BAND_LABELS[band], series))
    # Agreement: size within the factor, direction = grows with the band like the paper's.
    for row, (band, key) in zip(cap.rows, row_keys):
        values = [band_values[b][key] for b in ex.BANDS if b in band_values]
        grows = len(values) == 3 and all(np.diff(values) > 0)
        try:
            ratio = float(row[5])
        except ValueError:
            ratio = math.nan
        size = math.isfinite(ratio) and 1 / SIZE_FACTOR <= ratio <= SIZE_FACTOR
        if '2d' in band_values:
            ours_rel = band_values[band][key] / band_values['2d'][key]
            row[6] = f'{ours_rel:.2f} / {paper[band][key] / paper["2d"][key]:.2f}'
        row[7] = (f'grows with band: {"yes" if grows else "NO"}, size '
                  f'{"yes" if size else "no"}') if math.isfinite(ratio) else 'n/a'
    tables.append(cap)
    if panels:
        figures.append(('fig_flow_density.png', 'Aggregated flow-density MFD per altitude '
                        'band (three scenarios, both strategies, all seeds), fit and critical '
                        'point (paper Fig. 12)',
                        figs.mfd_panels(panels, fig_dir / 'fig_flow_density.png',
                                        'Flow-density relationships (aggregated)',
                                        xlabel='density K [aircraft/km²]',
                                        ylabel='flow Q [aircraft/(s km)]')))
    # Trajectories coloured by altitude of one 3D run per strategy (paper Fig. 6 style).
    star = [by.get(('star_3d_200', s), [None])[0] for s in ('baseline', 'guidance')]
    if all(star):
        airspace = _airspace(star[0])
        panels = []
        for run in star:
            s = run.series
            t0, t1 = _plateau(run)
            mask = (s['traj_step'] >= t0) & (s['traj_step'] < t0 + 40)
            panels.append((f'{STRATEGY_NAMES[run.strategy]}, t = {t0:.0f}-{t0 + 40:.0f} s',
                           s['traj_id'][mask], s['traj_pos'][mask], None, None))
        scn = star[0].scenario()
        band = (scn.airspace.layers[0].z_min_m, scn.airspace.layers[0].z_max_m)
        figures.append(('fig_trajectories_star_3d_200.png', '"*" scenario, z in [400, 600] m: '
                        'trajectories during the demand plateau, coloured by altitude '
                        '(paper Fig. 6c style)',
                        figs.trajectory_panels(airspace, panels, fig_dir /
                                               'fig_trajectories_star_3d_200.png',
                                               '"*" scenario, [400, 600] m', z_range=band)))
    return tables, figures, text


STRATEGY_NAMES = {'baseline': 'baseline', 'guidance': 'proposed'}


X2 = f'_x{ex.SENSITIVITY_DEMAND_FACTOR:g}'


def section_near_critical(out):
    paper = PAPER['table3']
    tables = []
    for suffix, key_suffix, what in (
            ('', '', 'Demand near the critical flow (scenario plus_2d_near_critical)'),
            (X2, '_x2', f'Sensitivity, not in the paper: the same scenario at '
             f'{ex.SENSITIVITY_DEMAND_FACTOR:g} x the demand')):
        runs = ex.load_runs(out, 'near_critical', 'plus_2d_near_critical' + suffix)
        b = [r for r in runs if r.strategy == 'baseline']
        g = [r for r in runs if r.strategy == 'guidance']
        table = Table('table3_metrics' + key_suffix, f'{what}, baseline vs proposed (paper '
                      f'{paper["cite"]})',
                      ['metric', 'baseline (ours)', 'proposed (ours)', 'change (ours, paired)',
                       'baseline (paper)', 'proposed (paper)', 'change (paper)', 'agreement'])
        for key, (pb, pg, pc) in ((k, v) for k, v in paper.items() if k != 'cite'):
            ch = mean_std(paired_changes(b, g, key))
            table.add(METRIC_LABELS[key], fmt_ms(mean_std(r.metrics.get(key) for r in b)),
                      fmt_ms(mean_std(r.metrics.get(key) for r in g)), fmt_ms(ch, 3, pct=True),
                      fmt(pb), fmt(pg), f'{pc:+.1f} %', agreement(ch[0], pc))
        en_route = {id(r): en_route_min_separation_m(r.series) for r in b + g}
        base = {r.seed: en_route[id(r)] for r in b}
        ch = mean_std(pct_change(en_route[id(r)], base.get(r.seed)) for r in g)
        pb, pg, pc = paper['average_min_separation_m']
        table.add(f'Average minimum en-route separation [m] (ours only: samples within '
                  f'{EN_ROUTE_EXCLUSION_M:g} m of origin/destination excluded)',
                  fmt_ms(mean_std(en_route[id(r)] for r in b)),
                  fmt_ms(mean_std(en_route[id(r)] for r in g)), fmt_ms(ch, 3, pct=True),
                  f'{fmt(pb)} (all samples)', f'{fmt(pg)} (all samples)', f'{pc:+.1f} %',
                  agreement(ch[0], pc))
        tables.append(table)
    return tables, [], []


def section_two_layer(out, fig_dir, profile):
    runs = ex.load_runs(out, 'two_layer')
    paper = PAPER['two_layer']
    tables = []
    for suffix, key_suffix, what in (
            ('', '', 'Two-layer vs single-layer network under the same demand (scenario '
             'files), both with guidance'),
            (X2, '_x2', f'Sensitivity, not in the paper: both at {ex.SENSITIVITY_DEMAND_FACTOR:g}'
             ' x the demand')):
        single = [r for r in runs if r.name == 'single_layer_r10_r16' + suffix]
        double = [r for r in runs if r.name == 'two_layer' + suffix]
        table = Table('table_two_layer' + key_suffix, f'{what} (paper {paper["cite"]})',
                      ['metric', 'single layer (ours)', 'two layers (ours)',
                       'change (ours, paired)', 'change (paper)', 'agreement'])
        for key in ('average_min_separation_m', 'average_travel_speed_mps',
                    'trip_completion_rate_per_s'):
            ch = mean_std(paired_changes(single, double, key))
            table.add(METRIC_LABELS[key],
                      fmt_ms(mean_std(r.metrics.get(key) for r in single)),
                      fmt_ms(mean_std(r.metrics.get(key) for r in double)),
                      fmt_ms(ch, 3, pct=True), f'{paper[key]:+.1f} %',
                      agreement(ch[0], paper[key]))
        share = []
        for r in double:
            acc = r.series['region_accumulation']
            upper = r.scenario()
            n_layer = len(acc[0]) // max(len(upper.airspace.layers), 1)
            total = acc.sum()
            share.append(100.0 * acc[:, n_layer:].sum() / total if total > 0 else math.nan)
        table.add('share of aircraft-time in the upper layer [%] (two layers)', '',
                  fmt_ms(mean_std(share), 3), '', 'most traffic redistributed (no number)', '')
        tables.append(table)
    single = [r for r in runs if r.name == 'single_layer_r10_r16']
    double = [r for r in runs if r.name == 'two_layer']
    figures = []
    figs = _figs()
    window = profile.heatmap_window_s * profile.time_scale
    for label, group, name in (('single layer', single, 'fig_heatmaps_single_layer.png'),
                               ('two layers', double, 'fig_heatmaps_two_layer.png')):
        if not group:
            continue
        run = group[0]
        scn = run.scenario()
        times, means = figs.snapshot_means(run.series['region_accumulation'], scn.dt_s,
                                           scn.duration_s, window)
        figures.append((name, f'Regional accumulation, {label} (paper Fig. 13; layers side '
                        f'by side, lower layer left; seed {run.seed})',
                        figs.heatmap_rows(_airspace(run), [(label, means)], times,
                                          min(window, times[0]), fig_dir / name,
                                          f'Regional accumulation: {label}')))
    if double:
        run = double[0]
        s = run.series
        mask = s['traj_step'] < 400 * profile.time_scale + 40
        airspace = _airspace(run)
        figures.append(('fig_trajectories_two_layer.png', 'Two-layer network: trajectories '
                        'coloured by altitude (lower layer left, upper right; tube climbs '
                        'between them are not drawn)',
                        figs.trajectory_panels(airspace, [('two layers', s['traj_id'][mask],
                                                           s['traj_pos'][mask], None, None)],
                                               fig_dir / 'fig_trajectories_two_layer.png',
                                               'Two-layer network (first part of the run)')))
    return tables, figures, []


def section_no_fly(out, fig_dir, profile):
    runs = ex.load_runs(out, 'no_fly')
    dyn = [r for r in runs if r.name == 'no_fly_zone']
    figs = _figs()
    tables, figures, text = [], [], []
    table = Table('table_no_fly_dynamic', 'Dynamic no-fly zone R0, R1, R4 (paper '
                  f'{PAPER["no_fly"]["cite"]}): aircraft inside while closed, from the '
                  'trajectories',
                  ['seed', 'closure [s]', 'inside at closing', 'seconds until empty',
                   'max inside after emptied', 'entered while closed',
                   'deepest entry [m]', 'nearest aircraft at the entries [m]',
                   'mean accumulation before / during / after', 'agreement'])
    for run in dyn:
        scn = run.scenario()
        closure = scn.closures[0]
        airspace = _airspace(run)
        start, end = closure.start_s, closure.end_s
        per_step = _inside_counts(airspace, run, closure.region_ids, start, end)
        if per_step is None:
            continue
        dt = scn.dt_s
        k0, k1 = int(round(start / dt)), int(round(end / dt))
        at_close = per_step.get(k0, set())
        counts = np.array([len(per_step.get(k, ())) for k in range(k0, k1)])
        empty = np.flatnonzero(counts == 0)
        clear_s = float(empty[0] * dt) if len(empty) else math.nan
        after = counts[empty[0]:] if len(empty) else counts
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
            depth = float(_depth_m(airspace, p[hit], reg[hit]).max()) if hit.any() else 0.0
            # Distance to the nearest other aircraft at each entry (an avoidance manoeuvre
            # when it is about 2 r_s).
            for i in entered:
                k = min(k for k, members in per_step.items() if i in members)
                at_k = ts['traj_step'] == k
                others = ts['traj_pos'][at_k & (ts['traj_id'] != i)]
                own = ts['traj_pos'][at_k & (ts['traj_id'] == i)][0]
                if len(others):
                    nearest.append(float(np.min(np.linalg.norm(others - own, axis=1))))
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
            time_s = run.series['time_s']
            per_region = {f'R{r}': run.series['region_accumulation'][:, r]
                          for r in closure.region_ids}
            inside = np.zeros(len(time_s))
            full = _inside_counts(airspace, run, closure.region_ids, 0.0, scn.duration_s)
            for k, ids in full.items():
                if k < len(inside):
                    inside[k] = len(ids)
            figures.append(('fig_no_fly_timeline.png', 'Dynamic no-fly zone: accumulation in '
                            'R0, R1, R4 and aircraft inside them, closure shaded (paper Fig. 13)',
                            figs.no_fly_timeline(time_s, per_region, inside, (start, end),
                                                 fig_dir / 'fig_no_fly_timeline.png',
                                                 f'No-fly zone R0, R1, R4 during [{start:.0f},'
                                                 f' {end:.0f}] s (seed {run.seed})')))
            window = min(profile.heatmap_window_s * profile.time_scale, span)
            times = np.array([start, start + span / 2, end, end + span / 2,
                              min(end + span, scn.duration_s), start - span / 2]) + 0.0
            times = np.sort(np.clip(times, window, scn.duration_s))
            acc_all = run.series['region_accumulation']
            means = np.array([acc_all[int((t - window) / dt):int(t / dt)].mean(axis=0)
                              if int(t / dt) > int((t - window) / dt) else
                              np.zeros(acc_all.shape[1]) for t in times])
            figures.append(('fig_heatmaps_no_fly.png', 'Dynamic no-fly zone: regional '
                            'accumulation before, during and after the closure',
                            figs.heatmap_rows(airspace, [('guidance', means)], times, window,
                                              fig_dir / 'fig_heatmaps_no_fly.png',
                                              'Regional accumulation around the closure')))
    tables.append(table)
    # Sub-cells vs hexagons.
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
            airspace = _airspace(r)
            for c in r.scenario().closures:
                if c.subcells is None:
                    airspace.set_region_closed(list(c.region_ids), True)
                else:
                    for rid in c.region_ids:
                        airspace.set_subcells_closed(rid, list(c.subcells), True)
            blocked.append(int(airspace.is_blocked(s['traj_pos']).sum())
                           if len(s['traj_pos']) else 0)
        rows[label] = (dist, blocked)
    if sub and hexes:
        ch = mean_std(pct_change(a, b) for a, b in zip(rows['sub'][0], rows['hex'][0]))
        t2.add('mean distance flown per completed trip [m]', fmt_ms(mean_std(rows['sub'][0])),
               fmt_ms(mean_std(rows['hex'][0])), fmt_ms(ch, 3, pct=True),
               'shorter with sub-cells (no number)',
               'direction yes' if ch[0] < 0 else 'direction NO')
        t2.add('aircraft-steps inside the closed cells', fmt_ms(mean_std(rows['sub'][1])),
               fmt_ms(mean_std(rows['hex'][1])), '', '0 (implied)',
               'yes' if max(rows['sub'][1] + rows['hex'][1]) == 0 else 'NO')
        airspace = _airspace(sub[0])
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
        figures.append(('fig_no_fly_subcells.png', 'Triangular sub-cell no-fly zone: region '
                        'division (red closed, green kept usable vs. closing the hexagons) and '
                        'sampled trajectories with each zone (paper Fig. 14)',
                        figs.subcell_picture(airspace, closed, set(ex.CLOSED_REGIONS), panels,
                                             fig_dir / 'fig_no_fly_subcells.png',
                                             'Sub-cell no-fly zone')))
    tables.append(t2)
    return tables, figures, text


def section_gap(out, fig_dir):
    records = ex.load_gap(out)
    paper = PAPER['gap']
    table = Table('table_gap', 'Fast approximation (Alg. 4) vs exact search on the Alg. 3 '
                  f'cost (paper {paper["cite"]}: gap < {paper["max_gap_pct"]} %)',
                  ['N aircraft', 'OD sets', 'fast [ms]', 'exact B&B [ms]', 'enumeration [ms]',
                   'gap mean [%]', 'gap max [%]', 'sets with a gap [%]',
                   'aircraft differing (mean)', 'fast + 3 improvement passes: gap mean / max [%]',
                   'agreement (mean gap < 1.5 %)'])
    sizes, times, gaps, improved_gaps = [], {'fast (Alg. 4)': ([], []),
                                             'exact: branch and bound': ([], []),
                                             'exact: plain enumeration': ([], [])}, [], []
    picture = None
    for rec in records:
        sets = rec['sets']
        if not sets:
            continue
        n = rec['n_aircraft']
        gap = [100.0 * (s['fast_cost_s'] - s['exact_cost_s']) / s['exact_cost_s']
               if s['exact_cost_s'] > 0 else 0.0 for s in sets]
        imp = [100.0 * (s['improved_cost_s'] - s['exact_cost_s']) / s['exact_cost_s']
               if s['exact_cost_s'] > 0 else 0.0 for s in sets]
        differ = [sum(not (np.shape(a) == np.shape(b) and np.allclose(a, b))
                      for a, b in zip(s['fast_paths'], s['exact_paths'])) for s in sets]
        enum = [s['enumerate_ms'] for s in sets if s['enumerate_ms'] is not None]
        sizes.append(n)
        for label, key in (('fast (Alg. 4)', 'fast_ms'), ('exact: branch and bound', 'exact_ms')):
            st = mean_std(s[key] for s in sets)
            times[label][0].append(st[0])
            times[label][1].append(st[1] if math.isfinite(st[1]) else 0.0)
        st = mean_std(enum) if len(enum) == len(sets) else (math.nan, math.nan, 0)
        times['exact: plain enumeration'][0].append(st[0])
        times['exact: plain enumeration'][1].append(st[1] if math.isfinite(st[1]) else 0.0)
        gaps.append(gap)
        improved_gaps.append(imp)
        table.add(n, len(sets), fmt_ms(mean_std(s['fast_ms'] for s in sets), 3),
                  fmt_ms(mean_std(s['exact_ms'] for s in sets), 3),
                  fmt_ms(st, 3) if st[2] else 'not run (space too large)',
                  fmt(float(np.mean(gap)), 3), fmt(float(np.max(gap)), 3),
                  fmt(100.0 * float(np.mean(np.array(gap) > 1e-9)), 3),
                  fmt(float(np.mean(differ)), 3),
                  f'{fmt(float(np.mean(imp)), 3)} / {fmt(float(np.max(imp)), 3)}',
                  'yes' if np.mean(gap) < paper['max_gap_pct'] else 'NO')
        if n == max(r['n_aircraft'] for r in records):
            # The picture: the set whose solutions differ in the fewest aircraft (> 0), as the
            # paper's (one aircraft at ten); identical solutions only when no set differs.
            ranked = sorted(range(len(sets)), key=lambda i: (differ[i] == 0, differ[i]))
            picture = (n, sets[ranked[0]], differ[ranked[0]], gap[ranked[0]])
    figures = []
    if sizes:
        figures.append(('fig_gap_time_and_cost.png', 'Computational time vs problem size and '
                        'the cost gap to the exact optimum (paper Fig. 15)',
                        _figs().gap_plots(sizes, times, {'fast (Alg. 4)': gaps,
                                                         'fast + 3 improvement passes':
                                                         improved_gaps},
                                          fig_dir / 'fig_gap_time_and_cost.png')))
    if picture is not None:
        from uam_common.airspace import Airspace, AirspaceConfig
        n, s, k, g = picture
        figures.append(('fig_gap_paths.png', f'Optimal vs approximate joint paths at N = {n}: '
                        f'{k} aircraft differ (bold purple), cost gap {g:.2f} % (paper Fig. 16)',
                        _figs().path_difference(Airspace(AirspaceConfig()), s['exact_paths'],
                                                s['fast_paths'], s['origins_m'],
                                                s['destinations_m'],
                                                fig_dir / 'fig_gap_paths.png',
                                                f'N = {n}: {k} aircraft differ, gap {g:.2f} %')))
    return [table], figures, []


def _figs():
    from uam_experiments import paper_figures
    return paper_figures


# ---------------------------------------------------------------------------------------------
# Parameters

def _flatten(data, prefix=''):
    out = {}
    if isinstance(data, dict):
        for k, v in data.items():
            out.update(_flatten(v, f'{prefix}{k}.'))
    elif isinstance(data, list) and data and all(isinstance(v, dict) for v in data):
        for i, v in enumerate(data):
            out.update(_flatten(v, f'{prefix}{i}.'))
    else:
        out[prefix[:-1]] = json.dumps(data) if isinstance(data, (list, dict)) else data
    return out


def parameter_tables(out) -> list[Table]:
    """Every parameter the stored runs used: the keys shared by all scenarios once, then per
    scenario the keys that differ (demand, closures, layers...); plus resolved defaults.
    """
    from uam_avoidance.orca import OrcaParams
    scenarios = {}
    for exp in ex.EXPERIMENTS[:-1]:
        for run in ex.load_runs(out, exp):
            if (exp, run.name) not in scenarios:
                scn = run.scenario()
                flat = _flatten(scn.to_dict())
                for key in ('seed', 'strategy', 'description'):
                    flat.pop(key, None)
                orca = scn.aircraft.orca
                for field_name in OrcaParams.__dataclass_fields__:
                    flat[f'resolved.orca.{field_name}'] = getattr(orca, field_name)
                flat['resolved.demand.departure_clearance_m'] = scn.demand.departure_clearance_m
                flat['resolved.demand.min_spawn_separation_m'] = \
                    scn.demand.min_spawn_separation_m
                flat['resolved.stop_when_all_arrived'] = scn.stop_when_all_arrived
                flat['resolved.guidance.planner_params'] = json.dumps(
                    scn.guidance.planner_kwargs()) + ' (empty = planner defaults)'
                n_cr = np.unique(np.round(_airspace(run).critical_accumulation, 4))
                flat['resolved.airspace.critical_accumulation (N_cr of the speed rule)'] = \
                    ', '.join(f'{v:g}' for v in n_cr)
                flat['resolved.airspace.max_speed_mps'] = scn.airspace.max_speed_mps
                scenarios[(exp, run.name)] = flat
    common = Table('parameters_common', 'Parameters shared by every run (resolved defaults '
                   'included)', ['key', 'value'])
    varying = Table('parameters_per_scenario', 'Parameters that differ between scenarios',
                    ['experiment / scenario', 'key', 'value'])
    if scenarios:
        keys = sorted(set().union(*scenarios.values()))
        for key in keys:
            values = {json.dumps(f.get(key), default=str) for f in scenarios.values()}
            if len(values) == 1 and all(key in f for f in scenarios.values()):
                common.add(key, next(iter(scenarios.values()))[key])
        shared = {row[0] for row in common.rows}
        for (exp, name), flat in sorted(scenarios.items()):
            for key in sorted(k for k in flat if k not in shared):
                varying.add(f'{exp} / {name}', key, flat[key])
    return [common, varying]


# ---------------------------------------------------------------------------------------------
# The report

def _markdown_to_html(markdown: str, title: str) -> str:
    """Enough Markdown for this report: headings, tables, images, lists, paragraphs."""
    body: list[str] = []
    table: list[str] = []
    para: list[str] = []
    items: list[str] = []

    def inline(text):
        text = html.escape(text)
        text = re.sub(r'`([^`]+)`', r'<code>\1</code>', text)
        text = re.sub(r'\*\*([^*]+)\*\*', r'<b>\1</b>', text)
        return re.sub(r'\[([^\]]+)\]\(([^)]+)\)', r'<a href="\2">\1</a>', text)

    def flush():
        if table:
            rows = [r for r in table if not re.match(r'^\|[-|: ]+\|$', r)]
            cells = [[c.strip() for c in r.strip('|').split('|')] for r in rows]
            out = ['<table>', '<tr>' + ''.join(f'<th>{inline(c)}</th>' for c in cells[0]) +
                   '</tr>']
            out += ['<tr>' + ''.join(f'<td>{inline(c)}</td>' for c in r) + '</tr>'
                    for r in cells[1:]]
            body.append('\n'.join(out + ['</table>']))
            table.clear()
        if para:
            body.append('<p>' + inline(' '.join(para)) + '</p>')
            para.clear()
        if items:
            body.append('<ul>' + ''.join(f'<li>{inline(i)}</li>' for i in items) + '</ul>')
            items.clear()

    code: list[str] | None = None
    for line in markdown.splitlines():
        if line.startswith('```'):
            if code is None:
                flush()
                code = []
            else:
                body.append('<pre>' + html.escape('\n'.join(code)) + '</pre>')
                code = None
            continue
        if code is not None:
            code.append(line)
            continue
        image = re.match(r'^!\[([^\]]*)\]\(([^)]+)\)$', line)
        heading = re.match(r'^(#{1,4}) (.*)$', line)
        if line.startswith('|'):
            if para or items:
                flush()
            table.append(line)
        elif image:
            flush()
            body.append(f'<figure><img src="{html.escape(image.group(2))}" '
                        f'alt="{html.escape(image.group(1))}" style="max-width:100%">'
                        f'<figcaption>{inline(image.group(1))}</figcaption></figure>')
        elif heading:
            flush()
            level = len(heading.group(1))
            body.append(f'<h{level}>{inline(heading.group(2))}</h{level}>')
        elif items and line.startswith('  ') and line.strip():
            items[-1] += ' ' + line.strip()      # continuation of a list item
        elif line.startswith('- '):
            if para or table:
                flush()
            items.append(line[2:])
        elif not line.strip():
            flush()
        else:
            if table or items:
                flush()
            para.append(line)
    flush()
    style = ('body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}'
             'table{border-collapse:collapse;margin:1em 0;font-size:0.85em}'
             'td,th{border:1px solid #bbb;padding:3px 6px}th{background:#eee}'
             'figcaption{font-size:0.85em;color:#444}')
    return (f'<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>{html.escape(title)}'
            f'</title><style>{style}</style></head><body>\n' + '\n'.join(body) +
            '\n</body></html>\n')


DISCUSSION = """\
- **Why our separation numbers sit near 100 m for both strategies** (Tables 1, 3, two-layer):
  the minimum over a flight is set by its closest encounter, and ORCA resolves an encounter at
  the boundary of the protected disc, 2 r_s = 100 m, so a single encounter per flight pins the
  minimum near 100 m whatever happens in the rest of the flight. Flights also depart only once
  nobody is within 2 r_s of their origin (docs/simulator.md). The en-route rows (samples
  within one region radius of an aircraft's own origin or destination left out) stay near
  100 m too, so the departure rule is not the cause: opposing streams share a corridor, and
  guided paths pass through the same region waypoints in both directions, so nearly every
  flight meets someone. The paper's proposed-framework value of 303.9 m means that most of
  its flights never come within 300 m of another aircraft; we cannot tell from the paper how
  its demand or avoidance produce that. We did not change any rule to hit the number.
- **Motivating example**: the direction agrees, and the size is smaller, for the reason given
  in the first point. In the uniform case too, most of the 20 aircraft meet someone once, so
  both OD patterns end up near the ORCA boundary. The speed effect, which does not saturate
  like this, is closer to the paper's.
- **Dynamic no-fly zone entries**: guidance never plans a path into a closed region, and the
  avoidance layer treats closed hexagons and sub-cells as hard velocity limits (a geofence,
  docs/orca.md), so an avoidance manoeuvre near a closed edge cannot push an aircraft in.
  Aircraft caught inside when a region closes get no fence until they are out and are
  replanned out by the shortest way (`allow_closed_origin` in the no-fly scenario); the
  "seconds until empty" column says how long that takes. The "deepest entry" and "nearest
  aircraft at the entries" columns stay as the check (before the geofence, aircraft deflected
  by a neighbour grazed up to ~20 m into the closed hexagons in some seeds). The geofence is
  horizontal only: a closed region's column is not protected against vertical entry.
- **Absolute energy per trip** (Table 3): ours is about 0.0008 kWh/trip against the paper's
  0.0148. With Safadi's model as DESIGN.md gives it (our default `safadi`), level flight costs
  only the horizontal power P_H(v) = ½C_D A ρ v³ + W²/(ρ v b²), 19-29 W at 11-19 m/s, so a
  trip of 1.5-2 km costs about 0.0007 kWh; the vertical (hover) power P_V = (W g)^1.5/√(2ρA)
  ≈ 290 W is paid only when climbing or hovering. The paper's 0.0148 kWh equals P_V for about
  180 s, i.e. roughly a whole trip at hover power: its computation likely charges P_V
  throughout. The rotary-wing model of Zeng et al. (2019), `energy_model: zeng2019`, charges
  about 160 W at 18 m/s and would give about 0.004 kWh/trip here. The relative change between
  strategies is what the table compares; the absolute level depends on this choice.
- **Table 3's demand**: the paper says only "a fixed level close to the critical flow". Ours
  (`plus_2d_near_critical`, 0.16 aircraft/s in total) is set from our own measured critical
  inflow (docs/simulator.md); at it our baseline is close to free flow, so effects are small.
  The paper's baseline speed of 11.39 m/s (57 % of v_max) indicates a more congested point.
- **Sensitivity at twice the demand** (tables `table3_metrics_x2`, `table_two_layer_x2`; not
  in the paper, and reported beside, not instead of, the scenario files' level): the factor 2
  is fixed in `experiments.SENSITIVITY_DEMAND_FACTOR` and applied to every stream alike. It
  shows how strongly our effects depend on where the demand sits relative to capacity; compare
  our baseline speed there with the paper's 11.39 m/s to see which level is closer to theirs.
- **Two-layer network**: the share of aircraft-time in the upper layer (last row of the
  two-layer tables) shows how much traffic the planner moves up through the tubes. The paper
  reports most traffic redistributed; where our share is small, the planner's cost (Alg. 3
  with the speed rule) sees no saving in climbing 200 m and back for OD pairs sitting on the
  tube regions themselves unless the lower layer is well past N_cr, and where the single layer
  still flies near v_max there is nothing to relieve.
- **Computational efficiency** is steps per wall second of the whole loop. The paper's 0.91 vs
  4.85 iterations/s comes from a Python 3.7 implementation where ORCA dominated; here ORCA is
  compiled (numba) and cheap, so the planner's cost is not hidden by a saving in collision
  avoidance, and the proposed framework can be slower per step.
- **Capacity (Table 2)**: our densities are Edie measurements in the measurement cylinder
  (radius 400 m) around the intersection, pooled over the three scenarios and both strategies;
  the paper's measurement area for the aggregated MFD is not stated. K_jam is extrapolated (the
  fitted curve never reaches zero; defined where Q falls to 5 % of Q(K_cr)) and depends on how
  far past the critical point the samples go, so it is the least reliable figure. Because
  the absolute densities depend on the measurement area, the comparable figure is each value
  relative to the z = 500 m value (the column "relative to z = 500 m"). It cancels the area
  and tests the paper's finding that capacity grows with the altitude range.
- **MFD descending branch**: ORCA at Δt = 1 s lets aircraft squeeze through each other with
  deep penetrations instead of jamming completely (docs/orca.md), so the baseline's outflow
  tends to flatten rather than fall; where the fitted critical point lies beyond the observed
  accumulation, the table says "beyond data".
- **Cost gap**: the gap is computed on the Alg. 3 cost both searches minimise. The paper
  quotes < 1.5 % for the instance it draws (ten aircraft, one differing); over random OD sets
  the mean and the worst case are both reported, and the optional improvement passes after
  Alg. 4 (not in the paper) are shown separately.
"""


def build_report(out, profile, gif: bool = True, timing: dict | None = None,
                 total_started: float | None = None) -> dict:
    """Draw every figure, write every table and the report from the stored runs in ``out``.

    Returns:
        {'markdown': path, 'html': path, 'figures': [paths], 'tables': [paths]}.
    """
    out = pathlib.Path(out)
    fig_dir, table_dir = out / 'figures', out / 'tables'
    fig_dir.mkdir(parents=True, exist_ok=True)
    table_dir.mkdir(parents=True, exist_ok=True)
    sections = [
        ('1. Motivating example: uniform vs directional demand', section_motivating(out,
                                                                                    fig_dir)),
        ('2.-3. Intersections: heat maps, MFDs and capacity (Table 2)',
         section_intersections(out, fig_dir, profile)),
        ('4. Demand near the critical flow (Table 3)', section_near_critical(out)),
        ('5. Two-layer vs single-layer network', section_two_layer(out, fig_dir, profile)),
        ('6. No-fly zones', section_no_fly(out, fig_dir, profile)),
        ('7. Fast approximation vs exhaustive search', section_gap(out, fig_dir)),
    ]
    figures, tables = [], []
    gif_path = None
    if gif:
        gif_path = _animation(out, fig_dir, profile)
    lines = [f'# Reproduction of Weng et al. (2025), section 3 — profile `{profile.name}`', '',
             f'Profile: {profile.description}', '',
             'Every number in the tables below is recomputed from the stored runs under '
             '`runs/` each time this report is built (`uam reproduce --report-only`); the '
             "paper's values are constants in `uam_experiments/paper_report.py` with their "
             'table or '
             'section. Spread is the sample standard deviation over seeds (the paper reports '
             'single runs). Changes are paired by seed (same demand realisation). '
             f'Agreement: direction = same sign as the paper; size = within a factor of '
             f"{SIZE_FACTOR:g} of the paper's value.", '']
    if profile.time_scale != 1.0 or profile.duration_cap_s is not None:
        lines += [f'**Shortened by this profile**: every time of the long scenarios (ramped '
                  f'intersections, near-critical, two-layer, no-fly zones) is multiplied by '
                  f'{profile.time_scale:g} (durations, ramp knots, demand windows, closure '
                  'windows; rates unchanged, so the ramps reach the same peak faster)'
                  + (f', and every run is cut at {profile.duration_cap_s:g} s'
                     if profile.duration_cap_s else '') + '. The heat-map window is scaled '
                  'the same way. The `full` profile runs the scenario files as they are.', '']
    if timing:
        measured = timing.get('measured_s')
        lines += ['Run time on this 2-core machine (shared with other jobs): '
                  + (f'the command took {measured:.0f} s in all, ' if measured else '')
                  + f'{timing.get("measured_runs_s", math.nan):.0f} s of it for '
                  f'{timing.get("ran", "?")} runs with {timing.get("jobs", "?")} jobs '
                  f'({timing.get("skipped", 0)} runs reused from an earlier invocation); '
                  f'estimated up front: {timing.get("estimated_s", math.nan):.0f} s.', '']
    for title, (sec_tables, sec_figures, sec_text) in sections:
        lines += [f'## {title}', '']
        for table in sec_tables:
            tables.append(table.write_csv(table_dir))
            lines += [f'**{table.title}** ([{table.key}.csv](tables/{table.key}.csv))', '',
                      table.markdown(), '']
        for name, caption, path in sec_figures:
            figures.append(path)
            lines += [f'![{caption}](figures/{name})', '']
        lines += sec_text + ([''] if sec_text else [])
    if gif_path is not None:
        figures.append(gif_path)
        lines += ['## Animation', '', f'![Animated run: aircraft over the hexagonal airspace, '
                  f'coloured by altitude](figures/{gif_path.name})', '']
    lines += ['## Where we disagree with the paper, and why we think so', '', DISCUSSION, '',
              '## Parameters of every run', '',
              'No parameter was changed per table to approach a paper value. The profile:',
              '', '```', json.dumps(ex.profile_to_dict(profile), indent=1), '```', '']
    for table in parameter_tables(out):
        tables.append(table.write_csv(table_dir))
        lines += [f'**{table.title}** ([{table.key}.csv](tables/{table.key}.csv))', '',
                  table.markdown(), '']
    if total_started is not None:
        lines += [f'Report built in {time.perf_counter() - total_started:.0f} s after the '
                  'command started.', '']
    markdown = '\n'.join(lines)
    md_path = out / 'report.md'
    md_path.write_text(markdown, encoding='utf-8')
    html_path = out / 'report.html'
    html_path.write_text(_markdown_to_html(markdown,
                                           f'Reproduction ({profile.name})'), encoding='utf-8')
    return {'markdown': md_path, 'html': html_path, 'figures': figures, 'tables': tables}


def _animation(out, fig_dir, profile):
    """GIF of the '+' [400, 600] m runs with trajectories, baseline beside proposed."""
    name = 'plus_3d_200'
    runs = [ex.load_runs(out, 'intersections', name, strategy) for strategy in
            ('baseline', 'guidance')]
    runs = [group[0] for group in runs if group and len(group[0].series.get('traj_step', ()))]
    if not runs:
        return None
    scn = runs[0].scenario()
    panels = [(STRATEGY_NAMES[r.strategy], r.series['traj_step'], r.series['traj_id'],
               r.series['traj_pos']) for r in runs]
    return _figs().animation_gif(_airspace(runs[0]), panels, scn.dt_s,
                                 fig_dir / f'anim_{name}.gif',
                                 f'"+" scenario, z in [400, 600] m, seed {runs[0].seed}')
