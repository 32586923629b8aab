"""ORCA sensitivity: time horizon, symmetry breaking, goal tie-break, crossing spawn rule.

The circle (N = 100, 250, 1000) and the crossing flows of orca-circle / orca-cross, 2D and 3D:
the horizon tau in (1, 2, 3, 5, 10) s with the default options; plain ORCA (no symmetry
breaking) at the default tau; and the crossing flows with the former inline spawn rule, goal
tie-break off and on, with the default options and in the reference mode (2D also with the
staggered spawn): the figures the default of the tie-break was chosen on (docs/orca.md).
Long: several minutes; figures as in orca-circle.
"""

from benchmarks.orca_circle import _warm, run_circle
from benchmarks.orca_cross import run_cross

NAME = 'orca-sweep'
DESCRIPTION = 'ORCA horizon / symmetry-breaking / tie-break / spawn-rule sweep (long)'

HORIZONS_S = (1.0, 2.0, 3.0, 5.0, 10.0)


def run(quick):
    from uam_avoidance.orca import OrcaParams
    _warm()
    default_tau = OrcaParams().time_horizon_s
    sizes = (100,) if quick else (100, 250, 1000)
    horizons = (1.0, default_tau) if quick else HORIZONS_S
    duration = 200.0 if quick else 600.0
    records = []
    for dim in (2, 3):
        for n in sizes:
            for tau in horizons:
                records.append(run_circle(n, dim, time_horizon_s=tau))
            records.append(run_circle(n, dim, 'plain'))
        for tau in horizons:
            records.append(run_cross(dim, duration_s=duration, time_horizon_s=tau))
        records.append(run_cross(dim, 'plain', duration_s=duration))
        for mode in ('default', 'tie-break'):
            records.append(run_cross(dim, mode, duration_s=duration, spawn='inline'))
        for spawn in ('inline', 'staggered') if dim == 2 else ('inline',):
            for tie in (False, True):
                record = run_cross(dim, 'rvo2-reference', duration_s=duration, spawn=spawn,
                                   goal_tie_break=tie)
                record['goal_tie_break'] = tie
                records.append(record)
    return records
