"""Section 1: the motivating example, uniform vs directional OD (paper sec. 1, Fig. 1)."""

import math

from uam_experiments import experiments as ex
from uam_experiments.report.common import (
    agreement,
    airspace_of,
    EN_ROUTE_EXCLUSION_M,
    en_route_min_separation_m,
    Figure,
    figures_module,
    fmt_ms,
    mean_std,
    METRIC_LABELS,
    paired_changes,
    pct_change,
    Section,
    Table,
)
from uam_experiments.report.paper import PAPER

TITLE = '1. Motivating example: uniform vs directional demand'


def section(out, fig_dir, profile) -> Section:
    """Table, trajectory figure and text of the motivating example."""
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
        airspace = airspace_of(uni[0])
        panels = []
        for label, run in (('(a) uniformly distributed OD', uni[0]),
                           ('(b) directionally distributed OD', dirn[0])):
            s = run.series
            panels.append((f'{label}, seed {run.seed}', s['traj_id'], s['traj_pos'],
                           s['flight_origins_m'], s['flight_destinations_m']))
        path = figures_module().trajectory_panels(
            airspace, panels, fig_dir / 'fig_motivating_trajectories.png',
            'Motivating example (ORCA only, 2D)')
        figures.append(Figure('fig_motivating_trajectories.png', 'Motivating example: '
                              'collision-free trajectories of 20 aircraft (paper Fig. 1)', path))
    text, discussion = [], []
    sep, spd = changes['average_min_separation_m'][0], changes['average_travel_speed_mps'][0]
    if math.isfinite(sep):
        text.append(f'Directional demand lowers our average minimum separation by {-sep:.1f} % '
                    f'(paper: {-paper["average_min_separation_m"]:.1f} %) and our average '
                    f'travel speed by {-spd:.1f} % (paper: '
                    f'{-paper["average_travel_speed_mps"]:.1f} %).')
        sep_ratio = sep / paper['average_min_separation_m']
        spd_ratio = spd / paper['average_travel_speed_mps']
        discussion.append(
            f'**Motivating example**: our separation change is {sep_ratio:.2f} times the '
            f"paper's and our speed change {spd_ratio:.2f} times. The per-flight minimum "
            'saturates (see the separation point below): in the uniform case too, most of the '
            '20 aircraft meet someone once, so both OD patterns end up near the ORCA boundary. '
            'The speed effect does not saturate like this.')
    return Section(TITLE, [table], figures, text, discussion)
