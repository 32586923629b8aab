"""Section 5: the two-layer network against the single layer (paper sec. 3.2.2, Fig. 13)."""

import math

from uam_experiments import experiments as ex
from uam_experiments.report.common import (
    agreement,
    airspace_of,
    Figure,
    figures_module,
    fmt_ms,
    mean_std,
    METRIC_LABELS,
    paired_changes,
    Section,
    Table,
)
from uam_experiments.report.paper import PAPER

TITLE = '5. Two-layer vs single-layer network'
X2 = f'_x{ex.SENSITIVITY_DEMAND_FACTOR:g}'


def upper_layer_share_pct(run) -> float:
    """Share of the aircraft-time spent in the regions of the upper layer(s) [%]."""
    acc = run.series['region_accumulation']
    n_layer = len(acc[0]) // max(len(run.scenario().airspace.layers), 1)
    total = acc.sum()
    return 100.0 * acc[:, n_layer:].sum() / total if total > 0 else math.nan


def section(out, fig_dir, profile) -> Section:
    """The two-layer tables, heat maps and trajectories."""
    runs = ex.load_runs(out, 'two_layer')
    paper = PAPER['two_layer']
    tables = []
    shares = []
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
        share = [upper_layer_share_pct(r) for r in double]
        table.add('share of aircraft-time in the upper layer [%] (two layers)', '',
                  fmt_ms(mean_std(share), 3), '', 'most traffic redistributed (no number)', '')
        tables.append(table)
        shares.append(mean_std(share)[0])
    single = [r for r in runs if r.name == 'single_layer_r10_r16']
    double = [r for r in runs if r.name == 'two_layer']
    figures = []
    figs = figures_module()
    window = profile.heatmap_window_s * profile.time_scale
    for label, group, name in (('single layer', single, 'fig_heatmaps_single_layer.png'),
                               ('two layers', double, 'fig_heatmaps_two_layer.png')):
        if not group:
            continue
        run = group[0]
        scn = run.scenario()
        times, means = figs.snapshot_means(run.series['region_accumulation'], scn.dt_s,
                                           scn.duration_s, window)
        path = figs.heatmap_rows(airspace_of(run), [(label, means)], times,
                                 min(window, times[0]), fig_dir / name,
                                 f'Regional accumulation: {label}')
        figures.append(Figure(name, f'Regional accumulation, {label} (paper Fig. 13; layers '
                              f'side by side, lower layer left; seed {run.seed})', path))
    if double:
        run = double[0]
        s = run.series
        mask = s['traj_step'] < 400 * profile.time_scale + 40
        path = figs.trajectory_panels(airspace_of(run), [('two layers', s['traj_id'][mask],
                                                          s['traj_pos'][mask], None, None)],
                                      fig_dir / 'fig_trajectories_two_layer.png',
                                      'Two-layer network (first part of the run)')
        figures.append(Figure('fig_trajectories_two_layer.png', 'Two-layer network: '
                              'trajectories coloured by altitude (lower layer left, upper right; '
                              'tube climbs between them are not drawn)', path))
    discussion = []
    if single and double:
        speed = mean_std(r.metrics.get('average_travel_speed_mps') for r in single)[0]
        v_max = single[0].scenario().aircraft.orca.max_speed_mps
        discussion.append(
            f'**Two-layer network**: {shares[0]:.1f} % of the aircraft-time is in the upper '
            'layer (last row of the two-layer table). The paper reports most traffic '
            f'redistributed; our single layer flies at {speed:.1f} m/s (v_max {v_max:g} m/s), '
            'so where it is not congested there is little for the second layer to relieve.')
    return Section(TITLE, tables, figures, discussion=discussion)
