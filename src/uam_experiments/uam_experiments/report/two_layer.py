"""Section 5: the two-layer network against the single layer (paper sec. 3.2.2, Fig. 13)."""

import math
from typing import Any, TYPE_CHECKING

from uam_experiments import derived
from uam_experiments import experiments as ex
from uam_experiments.report.common import (
    agreement,
    airspace_of,
    Figure,
    figures_module,
    fmt_ms,
    mean_std,
    paired_changes,
    Section,
    Table,
)
from uam_experiments.report.paper import PAPER

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    import pathlib

TITLE = '5. Two-layer vs single-layer network'
SENSITIVITY = ex.SENSITIVITY_SUFFIX
ROWS = (
    ('average_nearest_neighbour_distance_m', 'Average minimum separation [m], headline: '
     'time-average nearest-neighbour distance', 'average_min_separation_m'),
    ('average_min_separation_m', 'Average minimum separation [m], per-flight minimum',
     'average_min_separation_m'),
    ('average_travel_speed_mps', 'Average travel speed [m/s]', 'average_travel_speed_mps'),
    ('window_trip_completion_rate_per_s', 'Trip completion rate [trip/s], headline: in the '
     'fixed window of the demand plateau', 'trip_completion_rate_per_s'),
    ('trip_completion_rate_per_s', 'Trip completion rate [trip/s], trips / simulated time',
     'trip_completion_rate_per_s'),
)


def upper_layer_share_pct(run: ex.StoredRun) -> float:
    """Share of the aircraft-time spent in the regions of the upper layer(s) [%]."""
    acc = run.series['region_accumulation']
    n_layer = len(acc[0]) // max(len(run.scenario().airspace.layers), 1)
    total = acc.sum()
    return 100.0 * acc[:, n_layer:].sum() / total if total > 0 else math.nan


def section(out: 'pathlib.Path', fig_dir: 'pathlib.Path', profile: ex.Profile) -> Section:
    """The two-layer tables, heat maps and trajectories."""
    runs = ex.load_runs(out, 'two_layer')
    paper = PAPER['two_layer']
    tables = []
    level_means = []
    for suffix, what in (
            ('', 'Two-layer vs single-layer network under the same demand (scenario files), '
             'both with guidance'),
            (SENSITIVITY, 'Sensitivity, not in the paper: both at '
             f'{ex.SENSITIVITY_DEMAND_FACTOR:g} x the demand')):
        single = [r for r in runs if r.name == 'single_layer_r10_r16' + suffix]
        double = [r for r in runs if r.name == 'two_layer' + suffix]
        table = Table('table_two_layer' + suffix, f'{what} (paper {paper["cite"]})',
                      ['metric', 'single layer (ours)', 'two layers (ours)',
                       'change (ours, paired)', 'change (paper)', 'agreement'])
        m: dict[str, Any] = {}
        for key, label, paper_key in ROWS:
            ch = mean_std(paired_changes(single, double, key))
            ss = mean_std(r.metrics.get(key) for r in single)
            sd = mean_std(r.metrics.get(key) for r in double)
            table.add(label, fmt_ms(ss), fmt_ms(sd), fmt_ms(ch, 3, pct=True),
                      f'{paper[paper_key]:+.1f} %', agreement(ch[0], paper[paper_key]))
            m[key] = (ss[0], sd[0], ch[0])
        share = [upper_layer_share_pct(r) for r in double]
        table.add('share of aircraft-time in the upper layer [%] (two layers)', '',
                  fmt_ms(mean_std(share), 3), '', 'most traffic redistributed (no number)', '')
        m['upper_share_pct'] = mean_std(share)[0]
        tables.append(table)
        level_means.append(m)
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
        m = level_means[0]
        scn = single[0].scenario()
        rate = sum(stream.profile[0][1] for stream in scn.demand.inflow)
        double_scn = double[0].scenario()
        lower = sum(st.profile[0][1] for st in double_scn.demand.inflow
                    if st.origin.z_m is not None and st.origin.z_m
                    <= double_scn.airspace.layers[0].z_max_m)
        total = sum(st.profile[0][1] for st in double_scn.demand.inflow)
        planner = double_scn.guidance.planner_kwargs()
        near = (derived.stored(out) or {}).get('near_critical') or {}
        critical = near.get('critical_outflow_per_s') if near.get('inside_data') else None
        against = (f' against our fitted critical outflow of {critical:.3g}/s (Table 3)'
                   if critical else '')
        discussion.append(
            f'**Two-layer network** (demand {rate:.3g} aircraft/s in all between R10 and R16, '
            f'{100 * lower / total:.0f} % of it in the lower layer of the two-layer network: '
            'the paper\'s ODs are "randomly generated between regions R10 and R16, with '
            f'altitudes concentrated in the lower layer", sec. 3.2.2){against}: the single layer '
            f'flies at {m["average_travel_speed_mps"][0]:.1f} m/s, over capacity as the paper\'s '
            '(guidance "unable to alleviate traffic accumulation within regions R10 and R16, '
            'where oversaturated demand is directly imposed"); the second layer changes the '
            f'speed by {m["average_travel_speed_mps"][2]:+.1f} %, the completion in the '
            f'window by {m["window_trip_completion_rate_per_s"][2]:+.1f} % and the '
            'nearest-neighbour distance by '
            f'{m["average_nearest_neighbour_distance_m"][2]:+.1f} % (paper '
            f'{paper["average_travel_speed_mps"]:+.1f}, {paper["trip_completion_rate_per_s"]:+.1f}'
            f' and {paper["average_min_separation_m"]:+.1f} %), with {m["upper_share_pct"]:.1f} '
            '% of the aircraft-time in the upper layer. Two guidance readings matter here. '
            'Waypoints are eq. 2\'s, the centroids of the intermediate regions only ("the '
            'centroid of region R_{i,j}, for all j = 1, ..., m_i", Alg. 1), so a flight climbing '
            "at its origin region flies to the tube's head, not first to the foot's centroid "
            f'where every tube user would converge (tube_foot_waypoints: '
            f'{bool(planner.get("tube_foot_waypoints", False))}). And an aircraft that has left '
            "its destination's layer keeps its path at replans (keep_tube_commitments: "
            f'{double_scn.guidance.keep_tube_commitments}): the paper does not replan aircraft '
            'inside the tubes it calls "dedicated corridors for cross-layer transitions", and '
            'replanning them sent climbing aircraft back down.')
    return Section(TITLE, tables, figures, discussion=discussion)
