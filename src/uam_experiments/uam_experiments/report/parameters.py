"""The last section: every parameter of every stored run, shared keys once, then per scenario
the keys that differ, with the resolved defaults.
"""

import json
from typing import Any, TYPE_CHECKING

import numpy as np

from uam_experiments import experiments as ex
from uam_experiments.report.common import airspace_of, Section, Table

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    import pathlib

TITLE = 'Parameters of every run'


def _flatten(data: Any, prefix: str = '') -> dict[str, Any]:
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


def _resolved(run: ex.StoredRun) -> dict:
    """A run's scenario flattened, with the defaults it resolved to."""
    from uam_avoidance.orca import OrcaParams
    scn = run.scenario()
    flat = _flatten(scn.to_dict())
    for key in ('seed', 'strategy', 'description'):
        flat.pop(key, None)
    orca = scn.aircraft.orca
    for field_name in OrcaParams.__dataclass_fields__:
        flat[f'resolved.orca.{field_name}'] = getattr(orca, field_name)
    flat['resolved.demand.departure_clearance_m'] = scn.demand.departure_clearance_m
    flat['resolved.demand.min_spawn_separation_m'] = scn.demand.min_spawn_separation_m
    flat['resolved.stop_when_all_arrived'] = scn.stop_when_all_arrived
    flat['resolved.guidance.planner_params'] = json.dumps(
        scn.guidance.planner_kwargs()) + ' (empty = planner defaults)'
    n_cr = np.unique(np.round(airspace_of(run).critical_accumulation, 4))
    flat['resolved.airspace.critical_accumulation (N_cr of the speed rule)'] = \
        ', '.join(f'{v:g}' for v in n_cr)
    flat['resolved.airspace.max_speed_mps'] = scn.airspace.max_speed_mps
    return flat


def parameter_tables(out: 'pathlib.Path') -> list[Table]:
    """Every parameter the stored runs used: the keys shared by all scenarios once, then per
    scenario the keys that differ (demand, closures, layers...); plus resolved defaults.
    """
    scenarios = {}
    for exp in ex.EXPERIMENTS:
        if exp == 'gap':
            continue
        for run in ex.load_runs(out, exp):
            if (exp, run.name) not in scenarios:
                scenarios[(exp, run.name)] = _resolved(run)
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


def section(out: 'pathlib.Path', fig_dir: 'pathlib.Path', profile: ex.Profile) -> Section:
    """The profile and the parameter tables."""
    intro = ['No parameter was changed per table to approach a paper value. The profile:', '',
            '```', json.dumps(ex.profile_to_dict(profile), indent=1), '```']
    return Section(TITLE, parameter_tables(out), intro=intro)
