"""Section 4: baseline vs proposed at a fixed demand at the critical flow (paper Table 3).

The demand is our own fitted MFD critical point (``uam_experiments.derived``); the table gives
each of the paper's five metrics beside the paper's, and for separation, completion and energy
the readings the paper leaves open, each named, one of them the headline (the row compared
first; why, in the discussion).
"""

import math
from typing import TYPE_CHECKING

import numpy as np

from uam_experiments import derived
from uam_experiments import experiments as ex
from uam_experiments.report.common import (
    agreement,
    EN_ROUTE_EXCLUSION_M,
    en_route_min_separation_m,
    fmt,
    fmt_ms,
    mean_std,
    pct_change,
    Section,
    Table,
)
from uam_experiments.report.paper import PAPER
from uam_sim import energy

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    import pathlib

TITLE = '4. Demand at the critical flow (Table 3)'
SENSITIVITY = ex.SENSITIVITY_SUFFIX
NAME = 'plus_2d_near_critical'

# Table 3's rows: (our metrics key, label, the paper's row it is compared with). The first row
# of each paper metric is its headline reading.
SEPARATION_NN = ('average_nearest_neighbour_distance_m',
                 'Average minimum separation [m], headline: time-average nearest-neighbour '
                 'distance (per aircraft, the mean over its flight of the distance to the '
                 'nearest other aircraft; averaged over aircraft)')
SEPARATION_MIN = ('average_min_separation_m',
                  "Average minimum separation [m], per-flight minimum (each aircraft's closest "
                  'approach over its flight, averaged over aircraft)')
COMPLETION_WINDOW = ('window_trip_completion_rate_per_s',
                     'Trip completion rate [trip/s], headline: trips completed in the fixed '
                     'window of the demand plateau / window length')
COMPLETION_RUN = ('trip_completion_rate_per_s',
                  'Trip completion rate [trip/s], trips completed / simulated time of the run')
ENERGY_ROWS = {
    'safadi': "Energy consumption [kWh/trip], headline: Safadi's model as coded (P_H in level "
              'flight, P_V climbing or hovering; waiting to depart charged P_V), the default',
    'safadi_pv_throughout': 'Energy consumption [kWh/trip], variant safadi_pv_throughout (P_V '
                            'charged every airborne second, plus P_H when moving)',
    'zeng2019': 'Energy consumption [kWh/trip], rotary-wing model of Zeng et al. (2019)',
}


def _value(run: ex.StoredRun, key: str) -> float | None:
    """A metric of a run: a top-level key, or 'energy:<model>' from the per-model energies."""
    if key.startswith('energy:'):
        return (run.metrics.get('energy_per_trip_kwh_by_model') or {}).get(key[7:])
    return run.metrics.get(key)


def _changes(base_runs: list[ex.StoredRun], new_runs: list[ex.StoredRun], key: str) -> list[float]:
    base = {r.seed: _value(r, key) for r in base_runs}
    return [pct_change(_value(r, key), base[r.seed]) for r in new_runs
            if base.get(r.seed) is not None and _value(r, key) is not None]


def _rows() -> list[tuple[str, str, str]]:
    """(key, label, paper metric) of every row, in order."""
    rows = [(SEPARATION_NN[0], SEPARATION_NN[1], 'average_min_separation_m'),
            (SEPARATION_MIN[0], SEPARATION_MIN[1], 'average_min_separation_m'),
            ('average_travel_speed_mps', 'Average travel speed [m/s] (distance flown / time '
             'flown, all aircraft)', 'average_travel_speed_mps'),
            (COMPLETION_WINDOW[0], COMPLETION_WINDOW[1], 'trip_completion_rate_per_s'),
            (COMPLETION_RUN[0], COMPLETION_RUN[1], 'trip_completion_rate_per_s')]
    rows += [(f'energy:{model}', label, 'energy_per_trip_kwh')
             for model, label in ENERGY_ROWS.items()]
    rows.append(('steps_per_wall_s', 'Computational efficiency [step/s]', 'steps_per_wall_s'))
    return rows


def metrics_table(key: str, title: str, b: list[ex.StoredRun], g: list[ex.StoredRun]
                  ) -> tuple[Table, dict]:
    """Table 3 for baseline runs ``b`` and proposed runs ``g``; also {row key: (mean baseline,
    mean proposed, mean change %)} for the text.
    """
    paper = PAPER['table3']
    table = Table(key, title, ['metric', 'baseline (ours)', 'proposed (ours)',
                               'change (ours, paired)', 'baseline (paper)', 'proposed (paper)',
                               'change (paper)', 'agreement'])
    means = {}
    for row_key, label, paper_key in _rows():
        pb, pg, pc = paper[paper_key]
        ch = mean_std(_changes(b, g, row_key))
        sb, sg = mean_std(_value(r, row_key) for r in b), mean_std(_value(r, row_key) for r in g)
        table.add(label, fmt_ms(sb), fmt_ms(sg), fmt_ms(ch, 3, pct=True), fmt(pb), fmt(pg),
                  f'{pc:+.1f} %', agreement(ch[0], pc))
        means[row_key] = (sb[0], sg[0], ch[0])
    en_route = {id(r): en_route_min_separation_m(r.series) for r in b + g}
    base = {r.seed: en_route[id(r)] for r in b}
    ch = mean_std(pct_change(en_route[id(r)], base.get(r.seed)) for r in g)
    pb, pg, pc = paper['average_min_separation_m']
    table.add(f'Average minimum en-route separation [m] (ours only: the per-flight minimum '
              f'with samples within {EN_ROUTE_EXCLUSION_M:g} m of origin/destination '
              'excluded)',
              fmt_ms(mean_std(en_route[id(r)] for r in b)),
              fmt_ms(mean_std(en_route[id(r)] for r in g)), fmt_ms(ch, 3, pct=True),
              f'{fmt(pb)} (all samples)', f'{fmt(pg)} (all samples)', f'{pc:+.1f} %',
              agreement(ch[0], pc))
    return table, means


def _demand_table(out: 'pathlib.Path', level_runs: list[ex.StoredRun]) -> Table:
    """Where the demand of the stored runs came from (derived.py)."""
    values = derived.stored(out) or {}
    near = values.get('near_critical') or {}
    table = Table('table3_demand', 'Table 3\'s demand: the fitted critical point of our "+" 2D '
                  'baseline outflow-accumulation MFD (uam_experiments/derived.py)',
                  ['quantity', 'value'])
    table.add('fitted G(N_cr) of plus_2d baseline, all seeds pooled [aircraft/s]',
              fmt(near.get('critical_outflow_per_s')))
    table.add('fitted N_cr [aircraft in the measurement circle]',
              fmt(near.get('critical_accumulation')))
    table.add('largest observed accumulation [aircraft]',
              fmt(near.get('max_observed_accumulation')))
    table.add("critical point inside the data (else the scenario file's rate is used)",
              'yes' if near.get('inside_data') else 'no')
    table.add('runs fitted', len(near.get('runs') or []))
    rates = sorted({round(sum(s.profile[0][1] for s in r.scenario().demand.inflow), 6)
                    for r in level_runs})
    table.add('total demand of the stored Table 3 runs [aircraft/s]',
              ', '.join(fmt(v) for v in rates) if rates else 'n/a')
    return table


def section(out: 'pathlib.Path', fig_dir: 'pathlib.Path', profile: ex.Profile) -> Section:
    """Table 3, its demand, and its half-demand twin."""
    tables, groups, means = [], [], []
    for suffix, what in (
            ('', f'Demand at the critical flow (scenario {NAME})'),
            (SENSITIVITY, f'Sensitivity, not in the paper: the same scenario at '
             f'{ex.SENSITIVITY_DEMAND_FACTOR:g} x the demand')):
        runs = ex.load_runs(out, 'near_critical', NAME + suffix)
        b = [r for r in runs if r.strategy == 'baseline']
        g = [r for r in runs if r.strategy == 'guidance']
        table, m = metrics_table('table3_metrics' + suffix, f'{what}, baseline vs proposed '
                                 f'(paper {PAPER["table3"]["cite"]})', b, g)
        tables.append(table)
        groups.append((b, g))
        means.append(m)
    level = groups[0][0] + groups[0][1]
    tables.insert(1, _demand_table(out, level))
    return Section(TITLE, tables, discussion=_discussion(groups, means, out))


def _discussion(groups: list[tuple[list[ex.StoredRun], list[ex.StoredRun]]], means: list[dict],
                out_dir: 'pathlib.Path') -> list[str]:
    """The Table 3 points of "where we disagree", every figure taken from the tables, the runs'
    scenario or the paper's constants.
    """
    (b, g), _ = groups
    if not b or not g:
        return []
    paper = PAPER['table3']
    m, m_half = means
    scn = b[0].scenario()
    r_s, r_d = scn.aircraft.orca.safety_radius_m, scn.aircraft.orca.detection_radius_m
    p_sep = paper['average_min_separation_m']
    nn_b, nn_g, nn_ch = m[SEPARATION_NN[0]]
    mn_b, mn_g, mn_ch = m[SEPARATION_MIN[0]]
    v_b, v_g, v_ch = m['average_travel_speed_mps']
    rate = sum(stream.profile[0][1] for stream in scn.demand.inflow)
    window = scn.completion_window_s
    near = (derived.stored(out_dir) or {}).get('near_critical') or {}
    if near.get('inside_data'):
        source = 'the fitted critical outflow of this profile\'s "+" 2D baseline MFD'
    else:
        source = ("the scenario file's rate (the critical outflow of the quick profile's fit, "
                  "documented in the file), because this profile's fit places the critical "
                  f'point at N = {fmt(near.get("critical_accumulation"))}, beyond the largest '
                  f'observed accumulation, {fmt(near.get("max_observed_accumulation"))}: an '
                  'extrapolated critical point is not a measured one')
    out = [
        f'**Separation: which reading is the headline.** The paper does not define "average '
        f'minimum separation". Read as each flight\'s closest approach (ours: {mn_b:.0f} m '
        f'baseline, {mn_g:.0f} m proposed, {mn_ch:+.1f} %), one ORCA encounter per flight pins '
        f"it near 2 r_s = {2 * r_s:g} m whatever the rest of the flight does, and the paper's "
        f'{p_sep[1]:g} m would mean that its guided aircraft never came within '
        f'{p_sep[1]:g} m of anyone, beyond the detection radius r_d = {r_d:g} m, while its '
        f'congested baseline at {paper["average_travel_speed_mps"][0]:g} m/s kept '
        f'{p_sep[0]:g} m at every closest approach. Read as the time-average of each '
        f"aircraft's nearest-neighbour distance (ours: {nn_b:.0f} m and {nn_g:.0f} m, "
        f'{nn_ch:+.1f} %; paper {p_sep[0]:g} and {p_sep[1]:g} m, {p_sep[2]:+.1f} %) it has the '
        "paper's magnitudes and responds to how the traffic is spread, which is what the "
        'paper credits guidance with; it is the headline row, the per-flight minimum stays '
        'beside it.',
        f"**Table 3's demand** is {rate:.3g} aircraft/s in total, {source} (table "
        '`table3_demand`): the paper says "a fixed level close to the critical flow" (sec. '
        '3.2.1), and the critical point of the fitted MFD is the critical flow in its own '
        f'sense. There our baseline flies at {v_b:.1f} m/s '
        f'(paper {paper["average_travel_speed_mps"][0]:g} m/s) and guidance changes the speed '
        f'by {v_ch:+.1f} % (paper {paper["average_travel_speed_mps"][2]:+.1f} %).']
    if window is not None:
        w_b, w_g, w_ch = m[COMPLETION_WINDOW[0]]
        r_b, r_g, r_ch = m[COMPLETION_RUN[0]]
        out.append(
            f'**Trip completion** is counted in the fixed window [{window[0]:g}, {window[1]:g}] '
            f's of the demand plateau (runs do not stop early): ours {w_ch:+.1f} % (paper '
            f'{paper["trip_completion_rate_per_s"][2]:+.1f} %). Trips over the whole run '
            f'({r_ch:+.1f} %) measure how long the last flights take to drain once every '
            'flight has been served, not the throughput the paper compares.')
    e = {model: m[f'energy:{model}'] for model in ENERGY_ROWS}
    p_e = paper['energy_per_trip_kwh']
    p_v = energy.safadi_vertical_power_w()
    def distance(model: str) -> float:  # |log ours / paper| over both strategies
        b, g = e[model][0], e[model][1]
        if not all(math.isfinite(v) and v > 0 for v in (b, g)):
            return math.inf
        return abs(math.log(b / p_e[0])) + abs(math.log(g / p_e[1]))

    closest = min(e, key=distance)
    p_h = energy.safadi_horizontal_power_w(np.array([v_b, v_g]))
    out.append(
        "**Energy**: Safadi's model as coded (the default) charges level flight only "
        f'P_H(v) ({p_h[0]:.0f} W at {v_b:.1f} m/s, {p_h[1]:.0f} W at {v_g:.1f} m/s) and P_V = '
        f'{p_v:.0f} W only to climbing, hovering or waiting aircraft: {e["safadi"][0]:.2g} and '
        f'{e["safadi"][1]:.2g} kWh/trip ({e["safadi"][2]:+.1f} %). The paper\'s '
        f'{p_e[0]:g} kWh/trip is P_V for {p_e[0] * energy.J_PER_KWH / p_v:.0f} s, a whole trip '
        'at hover power; the variant charging P_V for every airborne second gives '
        f'{e["safadi_pv_throughout"][0]:.2g} and {e["safadi_pv_throughout"][1]:.2g} kWh/trip '
        f'({e["safadi_pv_throughout"][2]:+.1f} %; paper {p_e[0]:g} and {p_e[1]:g}, '
        f'{p_e[2]:+.1f} %); Zeng et al.: {e["zeng2019"][0]:.2g} and {e["zeng2019"][1]:.2g} '
        f'({e["zeng2019"][2]:+.1f} %). Closest to the paper\'s absolute levels (both '
        f'strategies): `{closest}`. The variant '
        "is a reading of how the paper computed its figure, not Safadi's code, so it is never "
        'the default.')
    steps = m['steps_per_wall_s']
    out.append(
        f'**Computational efficiency** is steps per wall second of the whole loop (ours '
        f'{steps[0]:.0f} and {steps[1]:.0f}). The paper\'s {paper["steps_per_wall_s"][0]:g} vs '
        f'{paper["steps_per_wall_s"][1]:g} iterations/s comes from a Python 3.7 implementation '
        "where ORCA dominated; here ORCA is compiled (numba) and cheap, so the planner's cost "
        'is not hidden by a saving in collision avoidance.')
    hb, hg = groups[1]
    if hb and hg:
        h = m_half
        out.append(
            f'**At {ex.SENSITIVITY_DEMAND_FACTOR:g} x the demand** (not in the paper, beside '
            'the critical level, not instead of it) our baseline flies at '
            f'{h["average_travel_speed_mps"][0]:.1f} m/s and the effects shrink (speed '
            f'{h["average_travel_speed_mps"][2]:+.1f} %, nearest-neighbour distance '
            f'{h[SEPARATION_NN[0]][2]:+.1f} %): below the critical flow there is little '
            'congestion for guidance to remove.')
    return out
