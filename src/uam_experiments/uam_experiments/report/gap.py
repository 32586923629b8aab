"""Section 7: the fast approximation (Alg. 4) against the exhaustive search (paper sec. 3.2.4,
Fig. 15-16): computational time and the cost gap.
"""

import math

import numpy as np

from uam_experiments import experiments as ex
from uam_experiments.report.common import (
    Figure,
    figures_module,
    fmt,
    fmt_ms,
    mean_std,
    Section,
    Table,
)
from uam_experiments.report.paper import PAPER

TITLE = '7. Fast approximation vs exhaustive search'


def _gap_pct(sets, key):
    return [100.0 * (s[key] - s['exact_cost_s']) / s['exact_cost_s']
            if s['exact_cost_s'] > 0 else 0.0 for s in sets]


def section(out, fig_dir, profile) -> Section:
    """The gap table, the time/cost figure and the path-difference picture."""
    records = ex.load_gap(out)
    paper = PAPER['gap']
    table = Table('table_gap', 'Fast approximation (Alg. 4) vs exact search on the Alg. 3 '
                  f'cost (paper {paper["cite"]}: gap < {paper["max_gap_pct"]} %)',
                  ['N aircraft', 'OD sets', 'fast [ms]', 'exact B&B [ms]', 'enumeration [ms]',
                   'gap mean [%]', 'gap max [%]', 'sets with a gap [%]',
                   'aircraft differing (mean)', 'fast + 3 improvement passes: gap mean / max [%]',
                   'agreement (mean gap < 1.5 %)'])
    sizes: list[int] = []
    times: dict[str, tuple[list, list]] = {'fast (Alg. 4)': ([], []),
                                           'exact: branch and bound': ([], []),
                                           'exact: plain enumeration': ([], [])}
    gaps, improved_gaps = [], []
    picture = None
    for rec in records:
        sets = rec['sets']
        if not sets:
            continue
        n = rec['n_aircraft']
        gap = _gap_pct(sets, 'fast_cost_s')
        imp = _gap_pct(sets, 'improved_cost_s')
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
        path = figures_module().gap_plots(sizes, times, {'fast (Alg. 4)': gaps,
                                                         'fast + 3 improvement passes':
                                                         improved_gaps},
                                          fig_dir / 'fig_gap_time_and_cost.png')
        figures.append(Figure('fig_gap_time_and_cost.png', 'Computational time vs problem size '
                              'and the cost gap to the exact optimum (paper Fig. 15)', path))
    if picture is not None:
        from uam_common.airspace import Airspace, AirspaceConfig
        n, s, k, g = picture
        path = figures_module().path_difference(Airspace(AirspaceConfig()), s['exact_paths'],
                                                s['fast_paths'], s['origins_m'],
                                                s['destinations_m'],
                                                fig_dir / 'fig_gap_paths.png',
                                                f'N = {n}: {k} aircraft differ, gap {g:.2f} %')
        figures.append(Figure('fig_gap_paths.png', f'Optimal vs approximate joint paths at '
                              f'N = {n}: {k} aircraft differ (bold purple), cost gap {g:.2f} % '
                              '(paper Fig. 16)', path))
    discussion = [
        '**Cost gap**: the gap is computed on the Alg. 3 cost both searches minimise. The paper '
        f'quotes < {paper["max_gap_pct"]:g} % for the instance it draws (ten aircraft, one '
        'differing); over random OD sets the mean and the worst case are both reported, and '
        'the optional improvement passes after Alg. 4 (not in the paper) are shown separately.']
    return Section(TITLE, [table], figures, [], discussion)
