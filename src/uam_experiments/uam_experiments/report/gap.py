"""Section 7: the fast approximation (Alg. 4) against the exhaustive search (paper sec. 3.2.4,
Fig. 15-16): computational time and the cost gap.

The paper's exhaustive search optimises eq. 1 with the travel times of the 4D prediction
(Alg. 2): sec. 3.2.4 is what justifies the fast cost of Alg. 3, so the comparison is scored on
Alg. 2 (the headline) with the exact Alg. 2 optimum ('exhaustive_predictive'); the Alg. 3 gap
(both searches on the cost Alg. 4 minimises) stands beside it.
"""

import math
from typing import TYPE_CHECKING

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

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    import pathlib

TITLE = '7. Fast approximation vs exhaustive search'


def _gap_pct(sets: list[dict], key: str, exact_key: str) -> list[float]:
    return [100.0 * (s[key] - s[exact_key]) / s[exact_key] if s.get(exact_key) else math.nan
            for s in sets if s.get(key) is not None and s.get(exact_key) is not None]


def _differ(sets: list[dict], key: str) -> list[int]:
    return [sum(not (np.shape(a) == np.shape(b) and np.allclose(a, b))
                for a, b in zip(s['fast_paths'], s[key])) for s in sets if s.get(key)]


def _summary(values: list[float]) -> str:
    v = [x for x in values if math.isfinite(x)]
    return f'{fmt(float(np.mean(v)), 3)} / {fmt(float(np.max(v)), 3)}' if v else 'n/a'


def section(out: 'pathlib.Path', fig_dir: 'pathlib.Path', profile: ex.Profile) -> Section:
    """The gap table, the time/cost figure and the path-difference picture."""
    records = ex.load_gap(out)
    paper = PAPER['gap']
    limit = paper['max_gap_pct']
    n_cr = sorted({round(r['critical_accumulation'], 3) for r in records
                   if r.get('critical_accumulation') is not None})
    table = Table('table_gap', 'Fast approximation (Alg. 4) vs the exact optimum, scored on '
                  "the 4D prediction (Alg. 2, the paper's objective) and on the fast cost "
                  f'(Alg. 3); N_cr = {", ".join(f"{v:g}" for v in n_cr) or "n/a"} aircraft '
                  f'(paper {paper["cite"]}: gap < {limit} %)',
                  ['N aircraft', 'OD sets', 'fast [ms]', 'exact on Alg. 2 [ms]',
                   'exact on Alg. 3: B&B [ms]', 'enumeration [ms]',
                   'Alg. 2 gap: mean / max [%]', 'Alg. 2 gap: single instance [%]',
                   'Alg. 2 exact complete [%]', 'aircraft differing from the Alg. 2 optimum '
                   '(mean)', 'Alg. 3 gap: mean / max [%]',
                   'Alg. 3 gap with 3 improvement passes: mean / max [%]',
                   f'agreement (mean Alg. 2 gap < {limit:g} %)'])
    sizes: list[int] = []
    times: dict[str, tuple[list, list]] = {'fast (Alg. 4)': ([], []),
                                           'exact on Alg. 2 (B&B)': ([], []),
                                           'exact on Alg. 3 (B&B)': ([], []),
                                           'exact on Alg. 3: plain enumeration': ([], [])}
    gaps2, gaps3, improved_gaps = [], [], []
    picture = None
    single = []
    for rec in records:
        sets = rec['sets']
        if not sets:
            continue
        n = rec['n_aircraft']
        gap2 = _gap_pct(sets, 'fast_predicted_cost_s', 'exact_predicted_cost_s')
        gap3 = _gap_pct(sets, 'fast_cost_s', 'exact_cost_s')
        imp = _gap_pct(sets, 'improved_cost_s', 'exact_cost_s')
        differ = _differ(sets, 'exact_predicted_paths')
        complete = [bool(s.get('exact_predicted_complete')) for s in sets
                    if 'exact_predicted_complete' in s]
        enum = [s['enumerate_ms'] for s in sets if s['enumerate_ms'] is not None]
        sizes.append(n)
        for label, key in (('fast (Alg. 4)', 'fast_ms'),
                           ('exact on Alg. 2 (B&B)', 'exact_predicted_ms'),
                           ('exact on Alg. 3 (B&B)', 'exact_ms')):
            st = mean_std(s.get(key) for s in sets)
            times[label][0].append(st[0])
            times[label][1].append(st[1] if math.isfinite(st[1]) else 0.0)
        st = mean_std(enum) if len(enum) == len(sets) else (math.nan, math.nan, 0)
        times['exact on Alg. 3: plain enumeration'][0].append(st[0])
        times['exact on Alg. 3: plain enumeration'][1].append(st[1] if math.isfinite(st[1])
                                                              else 0.0)
        gaps2.append([g for g in gap2 if math.isfinite(g)])
        gaps3.append(gap3)
        improved_gaps.append(imp)
        first = gap2[0] if gap2 else math.nan          # one random instance, as the paper's
        single.append((n, first))
        mean2 = float(np.nanmean(gap2)) if gap2 else math.nan
        table.add(n, len(sets), fmt_ms(mean_std(s['fast_ms'] for s in sets), 3),
                  fmt_ms(mean_std(s.get('exact_predicted_ms') for s in sets), 3),
                  fmt_ms(mean_std(s['exact_ms'] for s in sets), 3),
                  fmt_ms(st, 3) if st[2] else 'not run (space too large)',
                  _summary(gap2), fmt(first, 3),
                  fmt(100.0 * float(np.mean(complete)), 3) if complete else 'n/a',
                  fmt(float(np.mean(differ)), 3) if differ else 'n/a',
                  _summary(gap3), _summary(imp),
                  ('yes' if mean2 < limit else 'NO') if math.isfinite(mean2) else 'n/a')
        if n == max(r['n_aircraft'] for r in records) and differ:
            # The picture: the set whose solutions differ in the fewest aircraft (> 0), as the
            # paper's (one aircraft at ten); identical solutions only when no set differs.
            ranked = sorted(range(len(differ)), key=lambda i: (differ[i] == 0, differ[i]))
            picture = (n, sets[ranked[0]], differ[ranked[0]], gap2[ranked[0]])
    figures = []
    if sizes:
        path = figures_module().gap_plots(
            sizes, times, {'fast (Alg. 4), Alg. 2 gap': gaps2, 'fast (Alg. 4), Alg. 3 gap': gaps3,
                           'fast + 3 improvement passes, Alg. 3 gap': improved_gaps},
            fig_dir / 'fig_gap_time_and_cost.png')
        figures.append(Figure('fig_gap_time_and_cost.png', 'Computational time vs problem size '
                              'and the cost gap to the exact optimum (paper Fig. 15)', path))
    if picture is not None:
        from uam_common.airspace import Airspace, AirspaceConfig
        n, s, k, g = picture
        path = figures_module().path_difference(Airspace(AirspaceConfig()),
                                                s['exact_predicted_paths'], s['fast_paths'],
                                                s['origins_m'], s['destinations_m'],
                                                fig_dir / 'fig_gap_paths.png',
                                                f'N = {n}: {k} aircraft differ, Alg. 2 gap '
                                                f'{g:.2f} %')
        figures.append(Figure('fig_gap_paths.png', f'Optimal (Alg. 2) vs approximate joint '
                              f'paths at N = {n}: {k} aircraft differ (bold purple), cost gap '
                              f'{g:.2f} % (paper Fig. 16)', path))
    discussion = []
    flat2 = [g for row in gaps2 for g in row]
    flat3 = [g for row in gaps3 for g in row if math.isfinite(g)]
    if flat2:
        under = [n for n, g in single if math.isfinite(g) and g < limit]
        discussion.append(
            "**Cost gap**: scored on the 4D prediction (Alg. 2), the objective of the paper's "
            "exhaustive search, the fast method's gap is "
            f'{np.mean(flat2):.2f} % on average and {np.max(flat2):.2f} % at worst over '
            f'{len(flat2)} random OD sets (on the Alg. 3 cost both searches share: '
            f'{np.mean(flat3):.2f} % and {np.max(flat3):.2f} %). The paper gives one instance '
            f'(ten aircraft, one differing, < {limit:g} %); one random instance per size (the '
            f'"single instance" column) is under {limit:g} % at N = '
            f'{", ".join(str(n) for n in under) or "none"}. N_cr is our measured K_cr x the '
            "hexagon area (uam_experiments/derived.py), not the paper's Table 2 value, whose "
            'much steeper speed rule makes small differences in assignment costly.')
    return Section(TITLE, [table], figures, [], discussion)
