"""Section 4: baseline vs proposed at a fixed demand near the critical flow (paper Table 3)."""

import numpy as np

from uam_experiments import experiments as ex
from uam_experiments.report.common import (
    agreement,
    EN_ROUTE_EXCLUSION_M,
    en_route_min_separation_m,
    fmt,
    fmt_ms,
    mean_std,
    METRIC_LABELS,
    paired_changes,
    pct_change,
    Section,
    Table,
)
from uam_experiments.report.paper import PAPER
from uam_sim import energy

TITLE = '4. Demand near the critical flow (Table 3)'
X2 = f'_x{ex.SENSITIVITY_DEMAND_FACTOR:g}'


def section(out, fig_dir, profile) -> Section:
    """Table 3 and its demand-sensitivity twin."""
    paper = PAPER['table3']
    tables = []
    groups = []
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
        groups.append((b, g))
    return Section(TITLE, tables, discussion=_discussion(*groups))


def _mean(runs, key) -> float:
    return mean_std(r.metrics.get(key) for r in runs)[0]


def _discussion(level, sensitivity) -> list[str]:
    """The Table 3 points of "where we disagree", every figure taken from the runs' tables,
    their scenario or the paper's constants.
    """
    b, g = level
    if not b or not g:
        return []
    paper = PAPER['table3']
    scn = b[0].scenario()
    two_rs = 2.0 * scn.aircraft.orca.safety_radius_m
    sep_b, sep_g = _mean(b, 'average_min_separation_m'), _mean(g, 'average_min_separation_m')
    v_b, v_g = _mean(b, 'average_travel_speed_mps'), _mean(g, 'average_travel_speed_mps')
    e_b, e_g = _mean(b, 'energy_per_trip_kwh'), _mean(g, 'energy_per_trip_kwh')
    p_v = energy.safadi_vertical_power_w()
    p_h = energy.safadi_horizontal_power_w(np.array([v_b, v_g]))
    zeng = energy.zeng2019_power_w(np.array([[v_g, 0.0, 0.0]]))[0]
    rate = sum(stream.profile[0][1] for stream in scn.demand.inflow)
    out = [
        f'**Separation** (Table 3: baseline {sep_b:.0f} m, proposed {sep_g:.0f} m; paper '
        f'{paper["average_min_separation_m"][0]:g} and {paper["average_min_separation_m"][1]:g}'
        ' m): the minimum over a flight is set by its closest encounter, and ORCA resolves an '
        f'encounter at the boundary of the protected disc, 2 r_s = {two_rs:g} m, so a single '
        'encounter per flight pins the minimum near it whatever happens in the rest of the '
        f'flight. Flights also depart only once nobody is within '
        f'{scn.demand.departure_clearance_m:g} m of their origin (docs/simulator.md). The '
        "en-route rows (samples within one region radius of an aircraft's own origin or "
        'destination left out) stay there too, so the departure rule is not the cause.',
        f'**Absolute energy per trip** (Table 3, model `{scn.energy_model}`): ours is '
        f"{e_b:.2g} (baseline) and {e_g:.2g} kWh/trip (proposed) against the paper's "
        f'{paper["energy_per_trip_kwh"][0]:g} and {paper["energy_per_trip_kwh"][1]:g}. With '
        "Safadi's model as DESIGN.md gives it, level flight costs only the horizontal power "
        f'P_H(v), {p_h[0]:.0f} W at {v_b:.1f} m/s and {p_h[1]:.0f} W at {v_g:.1f} m/s; the '
        f'vertical (hover) power P_V = {p_v:.0f} W is paid only when climbing or hovering. The '
        f'paper\'s {paper["energy_per_trip_kwh"][0]:g} kWh equals P_V for '
        f'{paper["energy_per_trip_kwh"][0] * energy.J_PER_KWH / p_v:.0f} s, roughly a whole '
        'trip at hover power. The rotary-wing model of Zeng et al. (2019), '
        f'`energy_model: zeng2019`, charges {zeng:.0f} W at {v_g:.1f} m/s.',
        f'**Table 3\'s demand**: the paper says only "a fixed level close to the critical '
        f'flow". Ours is {rate:.3g} aircraft/s in total; the paper\'s baseline speed of '
        f'{paper["average_travel_speed_mps"][0]:g} m/s against our {v_b:.1f} m/s says how '
        'close to congestion each baseline is.',
        f"**Computational efficiency** is steps per wall second of the whole loop. The paper's "
        f'{paper["steps_per_wall_s"][0]:g} vs {paper["steps_per_wall_s"][1]:g} iterations/s '
        'comes from a Python 3.7 implementation where ORCA dominated; here ORCA is compiled '
        "(numba) and cheap, so the planner's cost is not hidden by a saving in collision "
        'avoidance.']
    sb, _ = sensitivity
    if sb:
        out.append(
            f'**Sensitivity at {ex.SENSITIVITY_DEMAND_FACTOR:g} x the demand** (not in the '
            "paper, beside the scenario's level, not instead of it): the factor is fixed in "
            '`experiments.SENSITIVITY_DEMAND_FACTOR` and applied to every stream alike. Our '
            f'baseline speed there is {_mean(sb, "average_travel_speed_mps"):.1f} m/s (paper '
            f'{paper["average_travel_speed_mps"][0]:g} m/s).')
    return out
