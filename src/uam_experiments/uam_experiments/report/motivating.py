"""Section 1: the motivating example, uniform vs directional OD (paper sec. 1, Fig. 1)."""

import math
from typing import TYPE_CHECKING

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

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    import pathlib

TITLE = '1. Motivating example: uniform vs directional demand'
ROWS = (
    ('average_nearest_neighbour_distance_m', 'Average minimum separation [m], headline: '
     'time-average nearest-neighbour distance', 'average_min_separation_m'),
    ('average_min_separation_m', 'Average minimum separation [m], per-flight minimum',
     'average_min_separation_m'),
    ('average_travel_speed_mps', METRIC_LABELS['average_travel_speed_mps'],
     'average_travel_speed_mps'),
)


def section(out: 'pathlib.Path', fig_dir: 'pathlib.Path', profile: ex.Profile) -> Section:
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
    for key, label, paper_key in ROWS:
        changes[key] = mean_std(paired_changes(uni, dirn, key))
        table.add(label, fmt_ms(mean_std(r.metrics.get(key) for r in uni)),
                  fmt_ms(mean_std(r.metrics.get(key) for r in dirn)),
                  fmt_ms(changes[key], 3, pct=True), f'{paper[paper_key]:+.1f} %',
                  agreement(changes[key][0], paper[paper_key]))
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
    nn = changes['average_nearest_neighbour_distance_m'][0]
    low = changes['average_min_separation_m'][0]
    spd = changes['average_travel_speed_mps'][0]
    if math.isfinite(nn):
        text.append(f'Directional demand changes our time-average nearest-neighbour distance by '
                    f'{nn:+.1f} % and our per-flight minimum separation by {low:+.1f} % (paper: '
                    f'{paper["average_min_separation_m"]:+.1f} %), and our average travel speed '
                    f'by {spd:+.1f} % (paper: {paper["average_travel_speed_mps"]:+.1f} %).')
        discussion.append(
            f'**Motivating example**: our separation change is '
            f'{nn / paper["average_min_separation_m"]:.2f} times the paper\'s with the '
            f'nearest-neighbour reading, {low / paper["average_min_separation_m"]:.2f} times '
            'with the per-flight minimum (which saturates: in the uniform case too, most of the '
            '20 aircraft meet someone once and end near the ORCA boundary); the speed change is '
            f'{spd / paper["average_travel_speed_mps"]:.2f} times the paper\'s.')
    return Section(TITLE, [table], figures, text, discussion)
