"""The paper's section-3 experiments: which runs each profile makes, running them, reading them.

Seven experiments, as run definitions over the scenario files in config/scenarios/:

    motivating     1. uniform vs directional OD, 20 aircraft, 2D, ORCA only (paper sec. 1)
    intersections  2.+3. "+", "#", "*" x (2D, [450, 550] m, [400, 600] m), baseline vs guidance
                   under the ramped demand: heat maps, outflow-accumulation MFDs, and the
                   flow-density MFDs / capacity table per altitude band (paper Table 2)
    near_critical  4. demand at the critical flow, baseline vs guidance (paper Table 3); the
                   demand is our own fitted MFD critical point (derived.py)
    two_layer      5. two-layer vs single-layer network, same oversaturated demand (sec. 3.2.2)
    no_fly         6. dynamic no-fly zone R0, R1, R4 during [2400, 3000] s, and the triangular
                   sub-cell no-fly zone vs the union of hexagons (sec. 3.2.3)
    gap            7. fast approximation vs exhaustive search: time and cost gap (sec. 3.2.4)

A profile (config/experiments/<name>.yaml, validated by ``load_profile``) says how many seeds,
how much every time of the long scenarios is compressed (``time_scale``: durations, demand
profile knots, demand windows and closure windows all multiplied by it, so a ramp still reaches
the same peak rate, only faster) and how large the planner comparison is. Nothing else of a
scenario changes between profiles.

Runs go to ``<out>/runs/<experiment>/<scenario>/<strategy>/seed<k>/`` (the batch runner's
layout); a run whose metrics.json and timeseries.npz both exist is not redone. The planner
comparison writes ``<out>/runs/gap/n<N>.json`` per problem size. ``<out>/profile.json`` records
the profile the directory was made with; resuming with a different profile is an error.

Two experiments take a value from our own measurements (``uam_experiments.derived``): the
near-critical demand (the fitted critical point of the "+" 2D baseline MFD) and the planner
comparison's N_cr (our K_cr x hexagon area). ``run_all`` therefore runs in two phases: first
everything else (and the intersection runs these values need, when not chosen), then the
values are derived and kept in ``<out>/derived.json``, then the near-critical runs and the
planner comparison.
"""

from collections.abc import Callable, Sequence
import contextlib
import copy
from dataclasses import asdict, dataclass, field
import json
import pathlib
import time
from typing import Any, TYPE_CHECKING

import numpy as np
import yaml

# The stored runs are read in uam_experiments.stored; the report modules reach them through here.
from uam_experiments.stored import load_gap, load_runs, StoredRun  # noqa: F401

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    from uam_common.airspace import Airspace
    from uam_guidance.planner import PlanResult
    from uam_sim.sweep import Outcome, Pool

REPO_ROOT = pathlib.Path(__file__).resolve().parents[3]
if not (REPO_ROOT / 'config' / 'scenarios').is_dir():     # an installed copy: use the cwd
    REPO_ROOT = pathlib.Path.cwd()
SCENARIO_DIR = REPO_ROOT / 'config' / 'scenarios'
PROFILE_DIR = REPO_ROOT / 'config' / 'experiments'

EXPERIMENTS = ('motivating', 'intersections', 'near_critical', 'two_layer', 'no_fly', 'gap')
ALIASES = {'capacity': 'intersections', 'mfd': 'intersections', 'heatmaps': 'intersections',
           'table2': 'intersections', 'table3': 'near_critical', 'subcell': 'no_fly'}
SHAPES = ('plus', 'hash', 'star')
BANDS = ('2d', '3d_100', '3d_200')
BAND_LABELS = {'2d': 'z = 500 m', '3d_100': 'z in [450, 550] m', '3d_200': 'z in [400, 600] m'}
SHAPE_LABELS = {'plus': '"+"', 'hash': '"#"', 'star': '"*"'}
CLOSED_REGIONS = (0, 1, 4)                   # the paper's dynamic no-fly zone (sec. 3.2.3)
# The spindle of triangular sub-cells (sub-cell s faces 60 s degrees; R1 is east of R0, R4 west):
# R4's east triangle, R0's west and east triangles, R1's west triangle.
SPINDLE_SUBCELLS = ((4, (0,)), (0, (0, 3)), (1, (3,)))

# Wall time of one run at time_scale 0.5 on this 2-core machine [s] (the quick profile, two jobs,
# other jobs beside it): the basis of the estimate printed up front. The near-critical and
# two-layer entries were scaled from a run under heavy load by its ratio to the '2d' entry.
# The cost grows faster than the duration (longer ramps build up more congestion in the
# baseline): measured x2.5..x5.7 from time_scale 0.5 to 1, hence the exponent.
_EST_RUN_S = {'2d': 1.45, '3d_100': 3.1, '3d_200': 4.2, 'plus_2d_near_critical': 1.05,
              'plus_2d_near_critical_x0.5': 0.7, 'two_layer': 2.1, 'two_layer_x0.5': 1.2,
              'single_layer_r10_r16': 2.2, 'single_layer_r10_r16_x0.5': 0.82,
              'no_fly_zone': 1.25, 'no_fly_subcell': 0.5, 'no_fly_hexagons': 0.55,
              'uniform_od_20': 0.05, 'directional_od_20': 0.26}
_EST_REFERENCE_SCALE = 0.5
_EST_EXPONENT = 2.2
_EST_STARTUP_S = 6.0          # per worker process: imports and numba cache loads [s]
_EST_REPORT_S = 30.0          # figures, GIF and report after the runs [s]


class ProfileError(ValueError):
    """A profile file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class GapSettings:
    """Planner comparison (experiment 7)."""

    sizes: tuple[int, ...] = (2, 3, 4, 5, 6, 7, 8)   # aircraft per problem
    sets_per_size: int = 6                          # random OD sets per size
    enumerate_max_space: float = 2e5   # plain enumeration only while the joint space is this small
    exact_budget_s: float = 120.0      # stop adding sets of one size once exact search took this
    picture_size: int = 10             # the size of the path-difference picture (paper: 10)
    min_od_distance_m: float = 1000.0  # OD pairs at least this far apart
    seed: int = 2025
    critical_accumulation: str = 'measured'   # N_cr: 'measured' (derived.py) or 'paper'
    predictive_max_evaluations: int = 5_000   # prediction budget of the exact Alg. 2 search


@dataclass(frozen=True)
class Profile:
    """How much of each experiment to run (config/experiments/<name>.yaml)."""

    name: str
    description: str = ''
    seeds: tuple[int, ...] = (1, 2, 3)
    time_scale: float = 1.0          # times of the long scenarios x this (1 = as in the files)
    duration_cap_s: float | None = None   # cut every run at this simulated time [s]
    metrics_window_s: float = 60.0   # Edie window of the MFD samples [s]
    heatmap_window_s: float = 300.0  # accumulation averaged over this before each snapshot [s]
                                     # (x time_scale; the paper: 300 s)
    trajectory_seeds: int = 1        # intersection runs keep trajectories for this many seeds
    motivating_count: int = 20       # aircraft of the motivating example (paper: 20)
    gap: GapSettings = GapSettings()
    source: str = ''


_PROFILE_KEYS = {'name', 'description', 'seeds', 'time_scale', 'duration_cap_s',
                 'metrics_window_s', 'heatmap_window_s', 'trajectory_seeds',
                 'motivating_count', 'gap'}
_GAP_KEYS = set(GapSettings.__dataclass_fields__)


def _number(source: str, key: str, value: Any, minimum: float | None = None,
            exclusive: bool = False, integer: bool = False) -> int | float:
    kinds = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds):
        raise ProfileError(f'{source}: {key}: expected {"an integer" if integer else "a number"}'
                           f', got {value!r}')
    if minimum is not None and (value <= minimum if exclusive else value < minimum):
        raise ProfileError(f'{source}: {key}: expected a value {">" if exclusive else ">="} '
                           f'{minimum}, got {value!r}')
    return value


def profile_from_dict(data: Any, source: str = '<dict>') -> Profile:
    """Validate a profile mapping and build the Profile.

    Raises:
        ProfileError naming ``source``, the key and what was expected.
    """
    if not isinstance(data, dict):
        raise ProfileError(f'{source}: <top level>: expected a mapping, got '
                           f'{type(data).__name__}')
    unknown = sorted(set(data) - _PROFILE_KEYS)
    if unknown:
        raise ProfileError(f'{source}: {unknown[0]}: unknown key (known: '
                           f'{", ".join(sorted(_PROFILE_KEYS))})')
    if 'name' not in data or not isinstance(data['name'], str) or not data['name']:
        raise ProfileError(f'{source}: name: expected a non-empty string, got '
                           f'{data.get("name")!r}')
    kwargs: dict[str, Any] = {'name': data['name'], 'source': source}
    if 'description' in data:
        if not isinstance(data['description'], str):
            raise ProfileError(f'{source}: description: expected a string')
        kwargs['description'] = data['description']
    if 'seeds' in data:
        seeds = data['seeds']
        if not isinstance(seeds, list) or not seeds:
            raise ProfileError(f'{source}: seeds: expected a non-empty list of integers, got '
                               f'{seeds!r}')
        for i, s in enumerate(seeds):
            _number(source, f'seeds[{i}]', s, 0, integer=True)
        if len(set(seeds)) != len(seeds):
            raise ProfileError(f'{source}: seeds: expected distinct seeds, got {seeds!r}')
        kwargs['seeds'] = tuple(seeds)
    for key in ('time_scale', 'metrics_window_s', 'heatmap_window_s'):
        if key in data:
            kwargs[key] = float(_number(source, key, data[key], 0.0, exclusive=True))
    if data.get('duration_cap_s') is not None:
        kwargs['duration_cap_s'] = float(_number(source, 'duration_cap_s',
                                                 data['duration_cap_s'], 0.0, exclusive=True))
    for key in ('trajectory_seeds', 'motivating_count'):
        if key in data:
            kwargs[key] = _number(source, key, data[key], 1, integer=True)
    if 'gap' in data:
        gap = data['gap']
        if not isinstance(gap, dict):
            raise ProfileError(f'{source}: gap: expected a mapping')
        unknown = sorted(set(gap) - _GAP_KEYS)
        if unknown:
            raise ProfileError(f'{source}: gap.{unknown[0]}: unknown key (known: '
                               f'{", ".join(sorted(_GAP_KEYS))})')
        g: dict[str, Any] = {}
        if 'sizes' in gap:
            sizes = gap['sizes']
            if not isinstance(sizes, list) or not sizes:
                raise ProfileError(f'{source}: gap.sizes: expected a non-empty list of '
                                   f'integers, got {sizes!r}')
            for i, s in enumerate(sizes):
                _number(source, f'gap.sizes[{i}]', s, 1, integer=True)
            g['sizes'] = tuple(sorted(set(sizes)))
        for key in ('sets_per_size', 'picture_size', 'seed', 'predictive_max_evaluations'):
            if key in gap:
                g[key] = _number(source, f'gap.{key}', gap[key], 1 if key != 'seed' else 0,
                                 integer=True)
        for key in ('enumerate_max_space', 'exact_budget_s', 'min_od_distance_m'):
            if key in gap:
                g[key] = float(_number(source, f'gap.{key}', gap[key], 0.0))
        if 'critical_accumulation' in gap:
            if gap['critical_accumulation'] not in ('measured', 'paper'):
                raise ProfileError(f"{source}: gap.critical_accumulation: expected 'measured' "
                                   f"or 'paper', got {gap['critical_accumulation']!r}")
            g['critical_accumulation'] = gap['critical_accumulation']
        settings = GapSettings(**g)
        if settings.picture_size not in settings.sizes:
            raise ProfileError(f'{source}: gap.picture_size: expected one of gap.sizes '
                               f'{list(settings.sizes)}, got {settings.picture_size}')
        kwargs['gap'] = settings
    return Profile(**kwargs)


def load_profile(name_or_path: str | pathlib.Path) -> Profile:
    """A profile by name (config/experiments/<name>.yaml) or by file path."""
    path = pathlib.Path(name_or_path)
    if not path.suffix:
        path = PROFILE_DIR / f'{name_or_path}.yaml'
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as error:
        known = sorted(p.stem for p in PROFILE_DIR.glob('*.yaml'))
        raise ProfileError(f'{path}: cannot read the profile ({error.strerror}); known '
                           f'profiles: {", ".join(known)}') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ProfileError(f'{path}: not valid YAML: {error}') from None
    return profile_from_dict(data, source=str(path))


def profile_to_dict(profile: Profile) -> dict:
    out = asdict(profile)
    out.pop('source')
    return json.loads(json.dumps(out))


# ---------------------------------------------------------------------------------------------
# Run definitions

@dataclass(frozen=True)
class RunSpec:
    """One simulation run: a scenario (as a dictionary) with a strategy and a seed."""

    experiment: str
    name: str                 # scenario name (directory)
    strategy: str
    seed: int
    data: dict = field(compare=False, hash=False, repr=False)   # scenario mapping as run
    source: str = ''          # the scenario file it came from
    full_duration_s: float = 0.0   # the scenario's duration before the profile's scaling [s]

    def run_dir(self, out: pathlib.Path) -> pathlib.Path:
        return pathlib.Path(out) / 'runs' / self.experiment / self.name / self.strategy / \
            f'seed{self.seed}'

    def done(self, out: pathlib.Path) -> bool:
        run_dir = self.run_dir(out)
        return (run_dir / 'metrics.json').is_file() and (run_dir / 'timeseries.npz').is_file()


def _scenario_dict(file_stem: str) -> dict:
    path = SCENARIO_DIR / f'{file_stem}.yaml'
    return yaml.safe_load(path.read_text(encoding='utf-8'))


def scale_times(data: dict, factor: float) -> dict:
    """A copy of a scenario mapping with every time multiplied by ``factor``: the duration, the
    demand profile knots, demand windows (start_s, end_s, departure_s) and closure windows.

    Rates stay, so a ramp reaches the same peak ``factor`` times faster.
    """
    data = copy.deepcopy(data)
    if factor == 1.0:
        return data
    data['duration_s'] = float(data['duration_s']) * factor
    demand = data.get('demand') or {}
    for stream in demand.get('inflow') or []:
        if 'profile' in stream:
            stream['profile'] = [[float(t) * factor, r] for t, r in stream['profile']]
        for key in ('start_s', 'end_s'):
            if key in stream:
                stream[key] = float(stream[key]) * factor
        if 'departure_s' in stream:
            dep = stream['departure_s']
            stream['departure_s'] = ([float(t) * factor for t in dep] if isinstance(dep, list)
                                     else float(dep) * factor)
    for flight in demand.get('flights') or []:
        flight['departure_s'] = float(flight['departure_s']) * factor
    for closure in data.get('closures') or []:
        closure['start_s'] = float(closure['start_s']) * factor
        closure['end_s'] = float(closure['end_s']) * factor
    _scale_completion_window(data, factor)
    return data


def _scale_completion_window(data: dict, factor: float) -> None:
    window = (data.get('metrics') or {}).get('completion_window_s')
    if window is not None:
        data['metrics']['completion_window_s'] = [float(t) * factor for t in window]


def _prepare(data: dict, profile: Profile, scaled: bool, keep_trajectories: bool = True) -> dict:
    data = scale_times(data, profile.time_scale if scaled else 1.0)
    if profile.duration_cap_s is not None and float(data['duration_s']) > profile.duration_cap_s:
        # Truncate the run; closure windows are compressed into it instead (a closure after
        # the cap would otherwise never happen).
        shrink = profile.duration_cap_s / float(data['duration_s'])
        data['duration_s'] = profile.duration_cap_s
        for closure in data.get('closures') or []:
            closure['start_s'] = float(closure['start_s']) * shrink
            closure['end_s'] = float(closure['end_s']) * shrink
        _scale_completion_window(data, shrink)
    data.setdefault('metrics', {})['window_s'] = profile.metrics_window_s
    data['record_trajectories'] = bool(keep_trajectories)
    return data


SENSITIVITY_DEMAND_FACTOR = 0.5     # the one extra demand level of experiments 4 and 5
SENSITIVITY_SUFFIX = f'_x{SENSITIVITY_DEMAND_FACTOR:g}'


def demand_scaled(data: dict, factor: float, name: str) -> dict:
    """A copy of a scenario mapping with every inflow rate multiplied by ``factor``."""
    data = copy.deepcopy(data)
    data['name'] = name
    data['description'] = f'{data.get("description", "")} [demand x {factor:g}]'
    for stream in data['demand'].get('inflow') or []:
        if 'rate_per_s' in stream:
            stream['rate_per_s'] = float(stream['rate_per_s']) * factor
        if 'profile' in stream:
            stream['profile'] = [[t, float(r) * factor] for t, r in stream['profile']]
    return data


def _subcell_scenarios(profile: Profile) -> list[tuple[str, dict]]:
    """Static no-fly zone through R0, R1, R4 as triangular sub-cells (the spindle) and as the
    union of whole hexagons, with the same demand: OD uniform over the ring-2 regions.
    """
    base = _scenario_dict('no_fly_zone')
    base['duration_s'] = 1500.0
    ring2 = list(range(7, 19))
    base['demand'] = {'inflow': [{
        'name': 'ring2_uniform', 'origin': {'regions': ring2, 'spread_m': 150.0},
        'destination': {'regions': ring2, 'spread_m': 150.0}, 'rate_per_s': 0.06,
        'end_s': 1200.0, 'min_trip_m': 800.0}]}
    spindle = copy.deepcopy(base)
    spindle['name'] = 'no_fly_subcell'
    spindle['description'] = ('Static spindle-shaped no-fly zone of triangular sub-cells '
                              '(R4: 0; R0: 0, 3; R1: 3); OD uniform over ring 2 at 0.06/s')
    spindle['closures'] = [{'regions': [r], 'subcells': list(s), 'start_s': 0.0,
                            'end_s': base['duration_s']} for r, s in SPINDLE_SUBCELLS]
    hexes = copy.deepcopy(base)
    hexes['name'] = 'no_fly_hexagons'
    hexes['description'] = ('Static no-fly zone as the union of the hexagons R0, R1, R4 (the '
                            'comparison of the sub-cell zone); same demand')
    hexes['closures'] = [{'regions': list(CLOSED_REGIONS), 'start_s': 0.0,
                          'end_s': base['duration_s']}]
    return [('no_fly_subcell', spindle), ('no_fly_hexagons', hexes)]


def near_critical_scenario(derived_values: dict | None) -> dict:
    """plus_2d_near_critical with every stream at its share of our fitted critical outflow
    (``derived.near_critical_rate_per_stream``); the file's rate when nothing was derived.
    """
    from uam_experiments import derived
    data = _scenario_dict('plus_2d_near_critical')
    streams = data['demand']['inflow']
    rate = derived.near_critical_rate_per_stream(derived_values, len(streams))
    if rate is not None:
        for stream in streams:
            stream['rate_per_s'] = rate
        data['description'] = (f'{data.get("description", "")} [demand derived: '
                               f'{rate:.4g}/s per stream, {rate * len(streams):.4g}/s in all, '
                               'the fitted critical outflow of the "+" 2D baseline MFD]')
    return data


# The intersection runs each derived value is computed from (derived.py).
DERIVATION_SOURCES = {'near_critical': ('plus_2d',), 'gap': tuple(f'{s}_2d' for s in SHAPES)}


def run_specs(profile: Profile, experiments: Sequence[str] = EXPERIMENTS,
              derived_values: dict | None = None) -> list[RunSpec]:
    """Every simulation run of the chosen experiments (the gap experiment has none).

    Args:
        profile: the profile.
        experiments: canonical experiment names.
        derived_values: ``derived.derive``'s values for the near-critical demand; None = the
            scenario file's rate (enough to list and estimate the runs).
    """
    specs: list[RunSpec] = []
    seeds = profile.seeds

    def add(exp: str, stem_or_data: str | tuple[str, dict] | tuple[str, dict, str],
            strategies: Sequence[str], scaled: bool, trajectories_for: int | None = None
            ) -> None:
        if isinstance(stem_or_data, str):
            data, source = _scenario_dict(stem_or_data), str(SCENARIO_DIR /
                                                            f'{stem_or_data}.yaml')
        elif len(stem_or_data) == 3:
            _name, data, source = stem_or_data
        else:
            (_name, data), source = stem_or_data, '<experiments>'
        for strategy in strategies:
            for k, seed in enumerate(seeds):
                keep = trajectories_for is None or k < trajectories_for
                prepared = _prepare(data, profile, scaled, keep)
                prepared['strategy'] = strategy
                prepared['seed'] = seed
                specs.append(RunSpec(exp, prepared['name'], strategy, seed, prepared, source,
                                     float(data['duration_s'])))

    if 'motivating' in experiments:
        for stem in ('uniform_od_20', 'directional_od_20'):
            data = _scenario_dict(stem)
            total = sum(s.get('count', 0) for s in data['demand']['inflow'])
            if profile.motivating_count != total:
                streams = data['demand']['inflow']
                share = [profile.motivating_count // len(streams)] * len(streams)
                for i in range(profile.motivating_count - sum(share)):
                    share[i] += 1
                for stream, count in zip(streams, share):
                    stream['count'] = count
            add('motivating', (stem, data), ('baseline',), scaled=False)
    if 'intersections' in experiments:
        for shape in SHAPES:
            for band in BANDS:
                add('intersections', f'{shape}_{band}', ('baseline', 'guidance'), scaled=True,
                    trajectories_for=profile.trajectory_seeds)
    x2 = SENSITIVITY_SUFFIX
    if 'near_critical' in experiments:
        near = near_critical_scenario(derived_values)
        add('near_critical', ('plus_2d_near_critical', near,
                              str(SCENARIO_DIR / 'plus_2d_near_critical.yaml')),
            ('baseline', 'guidance'), scaled=True)
        name = 'plus_2d_near_critical' + x2
        add('near_critical', (name, demand_scaled(near, SENSITIVITY_DEMAND_FACTOR, name)),
            ('baseline', 'guidance'), scaled=True)
    if 'two_layer' in experiments:
        for stem in ('single_layer_r10_r16', 'two_layer'):
            add('two_layer', stem, ('guidance',), scaled=True)
            add('two_layer', (stem + x2, demand_scaled(_scenario_dict(stem),
                                                       SENSITIVITY_DEMAND_FACTOR, stem + x2)),
                ('guidance',), scaled=True)
    if 'no_fly' in experiments:
        add('no_fly', 'no_fly_zone', ('guidance',), scaled=True)
        for item in _subcell_scenarios(profile):
            add('no_fly', item, ('guidance',), scaled=True)
    return specs


def resolve_experiments(names: Sequence[str] | None) -> tuple[str, ...]:
    """Experiment names (or aliases) -> the canonical names, in the canonical order."""
    if not names:
        return EXPERIMENTS
    chosen = set()
    for name in names:
        name = ALIASES.get(name, name)
        if name not in EXPERIMENTS:
            raise ValueError(f'unknown experiment {name!r}; known: {", ".join(EXPERIMENTS)} '
                             f'(aliases: {", ".join(sorted(ALIASES))})')
        chosen.add(name)
    return tuple(e for e in EXPERIMENTS if e in chosen)


# ---------------------------------------------------------------------------------------------
# Time estimate

def _estimate_run_s(spec: RunSpec, profile: Profile) -> float:
    band = next((b for b in BANDS if spec.name.endswith('_' + b)), '')
    base = _EST_RUN_S.get(spec.name, _EST_RUN_S.get(band, 2.0))
    if spec.experiment == 'motivating':       # not time-scaled; ends when all have arrived
        return base * min(1.0, float(spec.data['duration_s']) / spec.full_duration_s) + 0.05
    scale = float(spec.data['duration_s']) / max(spec.full_duration_s, 1.0)
    return base * (scale / _EST_REFERENCE_SCALE) ** _EST_EXPONENT + 0.05


def _estimate_gap_s(settings: GapSettings) -> float:
    total = 0.0
    for n in settings.sizes:
        space = 1500.0 * 3.2 ** (n - 6)    # joint space, measured ~1.5e3 at N = 6, ~1.5e5 at 10
        enum_s = 5e-7 * space if space <= settings.enumerate_max_space else 0.0   # ~0.4 us/state
        total += settings.sets_per_size * (0.02 + 2 * enum_s)
    return total


def estimate_s(profile: Profile, specs: list[RunSpec], out: pathlib.Path, jobs: int,
               experiments: Sequence[str] = EXPERIMENTS) -> tuple[float, float]:
    """(estimated wall time of what is left [s], of the whole profile [s]) with ``jobs``,
    including the report.
    """
    left = sum(_estimate_run_s(s, profile) for s in specs if not s.done(out))
    whole = sum(_estimate_run_s(s, profile) for s in specs)
    if 'gap' in experiments:
        gap = _estimate_gap_s(profile.gap)
        whole += gap
        left += sum(gap / len(profile.gap.sizes) for n in profile.gap.sizes
                    if not gap_path(out, n).is_file())
    workers = max(1, min(jobs, len(specs) or 1))
    fixed = _EST_STARTUP_S + _EST_REPORT_S
    return left / workers + fixed, whole / workers + fixed


# ---------------------------------------------------------------------------------------------
# Running

def _execute(spec: RunSpec) -> tuple:
    """Worker: one simulation run -> (batch.RunResult, wall [s]); nothing written here (the
    process that runs the sweep writes, ``_store_run``).
    """
    from uam_sim import batch
    from uam_sim.scenario import scenario_from_dict
    started = time.perf_counter()
    scenario = scenario_from_dict(spec.data, source=spec.source or spec.name)
    result = batch.run(scenario, out_dir=None, progress=False)
    return result, time.perf_counter() - started


def _store_run(spec: RunSpec, out: pathlib.Path, value: tuple) -> float:
    """Write a finished run into its directory; returns its wall time [s]."""
    from uam_sim import batch
    result, wall = value
    batch.write_run(result, pathlib.Path(out) / 'runs' / spec.experiment)
    info = {'experiment': spec.experiment, 'scenario': spec.name, 'strategy': spec.strategy,
            'seed': spec.seed, 'source': spec.source, 'wall_s': wall}
    (spec.run_dir(out) / 'reproduce_run.json').write_text(json.dumps(info, indent=2) + '\n')
    return wall


def _key(spec: RunSpec) -> str:
    return f'{spec.experiment}/{spec.name}/{spec.strategy}/seed{spec.seed}'


def gap_path(out: pathlib.Path, n: int) -> pathlib.Path:
    return pathlib.Path(out) / 'runs' / 'gap' / f'n{n}.json'


def _random_points(airspace: 'Airspace', rng: np.random.Generator, n: int, z_m: float
                   ) -> np.ndarray:
    pts: list = []
    extent = airspace.centres[:, :2].max() + airspace.region_radius_m
    while len(pts) < n:
        p = np.c_[rng.uniform(-extent, extent, (4 * n, 2)), np.full(4 * n, z_m)]
        pts.extend(p[airspace.is_inside(p)].tolist())
    return np.array(pts[:n])


def _od_pairs(airspace: 'Airspace', rng: np.random.Generator, n: int, min_distance_m: float,
              z_m: float) -> tuple[np.ndarray, np.ndarray]:
    o, d = np.zeros((0, 3)), np.zeros((0, 3))
    while o.shape[0] < n:
        a, b = (_random_points(airspace, rng, 4 * n, z_m) for _ in range(2))
        far = np.linalg.norm(a - b, axis=1) >= min_distance_m
        o, d = np.vstack([o, a[far]]), np.vstack([d, b[far]])
    return o[:n], d[:n]


def _gap_job(job: tuple) -> tuple:
    """Worker: the planner comparison at one problem size -> (record, wall [s])."""
    n, settings, critical_accumulation = job
    started = time.perf_counter()
    record = gap_size(n, settings, critical_accumulation)
    return record, time.perf_counter() - started


def _store_gap(n: int, out: pathlib.Path, value: tuple) -> float:
    """Write a planner comparison record into runs/gap/n<N>.json; returns its wall time [s]."""
    record, wall = value
    path = gap_path(out, n)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + '\n')
    return wall


def gap_size(n: int, settings: GapSettings, critical_accumulation: float | None = None
             ) -> dict:
    """Fast approximation (Alg. 4) against the exact optimum of the 4D-prediction objective
    (Alg. 2; 'exhaustive_predictive') and of the fast cost (Alg. 3; branch and bound and, for
    small spaces, plain enumeration) on ``settings.sets_per_size`` random OD sets of ``n``
    aircraft, on the default airspace. Alg. 4's and the Alg. 3 optimum's joint paths are also
    scored by Alg. 2.

    Args:
        n: aircraft per OD set.
        settings: the profile's planner-comparison settings.
        critical_accumulation: N_cr of every region [aircraft]; None = the airspace default
            (the paper's Table 2 K_cr x hexagon area).

    Returns:
        {'n_aircraft', 'critical_accumulation', 'sets': [{origins_m, destinations_m, fast_ms,
        exact_ms, enumerate_ms, improved_ms, fast_cost_s, exact_cost_s, improved_cost_s (Alg. 3
        costs), fast_predicted_cost_s, exact3_predicted_cost_s, exact_predicted_cost_s (Alg. 2
        costs), exact_predicted_ms, exact_predicted_complete, exact_predicted_evaluations,
        joint_space, fast_paths, exact_paths, exact_predicted_paths}]} with paths as lists of
        waypoint lists [m] and costs in s.
    """
    from uam_common.airspace import Airspace, AirspaceConfig
    from uam_guidance.planner import make_planner
    from uam_guidance.prediction import predict_trajectories
    airspace = Airspace(AirspaceConfig(critical_accumulation=critical_accumulation))
    z_m = float(airspace.centres[0, 2])
    fast = make_planner('fast', airspace)
    improved = make_planner('fast', airspace, improvement_passes=3)
    exact = make_planner('exhaustive', airspace)
    enumerate_all = make_planner('exhaustive', airspace, prune=False)
    exact_predicted = make_planner('exhaustive_predictive', airspace,
                                   max_evaluations=settings.predictive_max_evaluations)
    rng = np.random.default_rng(settings.seed + 1000 * n)
    warm_o, warm_d = _od_pairs(airspace, rng, 3, settings.min_od_distance_m, z_m)

    def predicted(result: 'PlanResult') -> float:
        # J of eq. 1 under the 4D prediction (Alg. 2) [s]
        return predict_trajectories(airspace, [result.paths[i].waypoints for i in ids]
                                    ).total_cost_s

    for planner in (fast, improved, exact, enumerate_all, exact_predicted):   # numba first
        planner.plan(np.arange(3), warm_o, warm_d)
    sets = []
    exact_total_s = 0.0
    for _ in range(settings.sets_per_size):
        if exact_total_s > settings.exact_budget_s:
            break
        ids = np.arange(n)
        o, d = _od_pairs(airspace, rng, n, settings.min_od_distance_m, z_m)
        fast.plan(ids, o, d)                 # candidate caches filled: time the search alone
        exact.plan(ids, o, d)
        a = fast.plan(ids, o, d)
        b = improved.plan(ids, o, d)
        e = exact.plan(ids, o, d)
        p = exact_predicted.plan(ids, o, d)
        exact_total_s += (e.plan_ms + p.plan_ms) / 1e3
        if not e.stats.get('complete', True):
            raise RuntimeError(f'exhaustive search incomplete at N={n}')
        enum_ms = None
        if e.stats['joint_space'] <= settings.enumerate_max_space:
            enum_ms = enumerate_all.plan(ids, o, d).plan_ms
        sets.append({
            'origins_m': o.tolist(), 'destinations_m': d.tolist(),
            'fast_ms': a.plan_ms, 'exact_ms': e.plan_ms, 'improved_ms': b.plan_ms,
            'enumerate_ms': enum_ms, 'fast_cost_s': a.cost_s, 'exact_cost_s': e.cost_s,
            'improved_cost_s': b.cost_s, 'joint_space': float(e.stats['joint_space']),
            'fast_paths': [a.paths[i].waypoints.tolist() for i in ids],
            'exact_paths': [e.paths[i].waypoints.tolist() for i in ids],
            'fast_predicted_cost_s': predicted(a), 'exact3_predicted_cost_s': predicted(e),
            'exact_predicted_cost_s': float(p.stats['predicted_cost_s']),
            'exact_predicted_check_s': predicted(p), 'exact_predicted_ms': p.plan_ms,
            'exact_predicted_complete': bool(p.stats['complete']),
            'exact_predicted_evaluations': int(p.stats['evaluations']),
            'exact_predicted_paths': [p.paths[i].waypoints.tolist() for i in ids]})
    return {'n_aircraft': n, 'settings': asdict(settings),
            'critical_accumulation': float(airspace.critical_accumulation[0]), 'sets': sets}


def write_profile_marker(profile: Profile, out: pathlib.Path) -> None:
    """Record the profile in ``out``; a different profile already there is an error."""
    out.mkdir(parents=True, exist_ok=True)
    marker = out / 'profile.json'
    mine = profile_to_dict(profile)
    if marker.is_file():
        theirs = json.loads(marker.read_text())
        if theirs != mine:
            changed = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            raise ProfileError(f'{out}: made with profile {theirs.get("name")!r}, which differs '
                               f'from {profile.name!r} in {", ".join(changed)}; use another '
                               '--out directory')
        return
    marker.write_text(json.dumps(mine, indent=2) + '\n')


def dependency_specs(profile: Profile, experiments: Sequence[str]) -> list[RunSpec]:
    """Intersection runs the derived values of the chosen experiments need (derived.py), when
    the intersections are not chosen themselves.
    """
    if 'intersections' in experiments:
        return []
    wanted = set()
    if 'near_critical' in experiments:
        wanted |= {(name, 'baseline') for name in DERIVATION_SOURCES['near_critical']}
    if 'gap' in experiments:
        wanted |= {(name, strategy) for name in DERIVATION_SOURCES['gap']
                   for strategy in ('baseline', 'guidance')}
    return [s for s in run_specs(profile, ('intersections',)) if (s.name, s.strategy) in wanted]


def run_all(profile: Profile, out: pathlib.Path, jobs: int = 2,
            experiments: Sequence[str] = EXPERIMENTS, log: Callable[[str], None] = print,
            pool: 'Pool | None' = None) -> dict:
    """Run what is not done yet, in two phases (module docstring).

    Args:
        profile: the profile.
        out: output directory.
        jobs: worker processes (1 = in this process); used when ``pool`` is None.
        experiments: canonical experiment names to run.
        log: progress printer (one line per finished run).
        pool: an open ``uam_sim.sweep.executor`` (e.g. on a Dask cluster); None opens a local
            one of ``jobs`` processes.

    Returns:
        {'ran': [keys], 'skipped': [keys], 'failed': {key: error}, 'wall_s': float,
        'derived': the derived values (or None)}.
    """
    from uam_experiments import derived
    from uam_sim import sweep
    out = pathlib.Path(out)
    write_profile_marker(profile, out)
    first = run_specs(profile, [e for e in experiments if e != 'near_critical'])
    first += dependency_specs(profile, experiments)
    started = time.perf_counter()
    ran: list[str] = []
    skipped: list[str] = []
    failed: dict[str, str] = {}
    count = [0]

    def phase(specs: list[RunSpec], gap_sizes: list[tuple[int, float | None]], pool: 'Pool'
              ) -> None:
        todo = [s for s in specs if not s.done(out)]
        skipped.extend(_key(s) for s in specs if s.done(out))
        # Longest first keeps every worker busy to the end.
        todo.sort(key=lambda s: -_estimate_run_s(s, profile))
        tasks = [sweep.Task(_key(s), _execute, s) for s in todo]
        stores = {_key(s): (lambda value, s=s: _store_run(s, out, value)) for s in todo}
        for n, n_cr in gap_sizes:
            tasks.append(sweep.Task(f'gap/n{n}', _gap_job, (n, profile.gap, n_cr)))
            stores[f'gap/n{n}'] = lambda value, n=n: _store_gap(n, out, value)
        total = count[0] + len(tasks)

        def done(outcome: 'Outcome') -> None:     # in this process, as each run finishes
            count[0] += 1
            error = outcome.error
            if not error:
                try:
                    wall = stores[outcome.name](outcome.value)
                except Exception as store_error:   # one run's files; the others go on
                    error = f'storing: {type(store_error).__name__}: {store_error}'
            if error:
                failed[outcome.name] = error
                log(f'[{count[0]}/{total}] FAILED {outcome.name}: {error}')
            else:
                ran.append(outcome.name)
                log(f'[{count[0]}/{total}] {outcome.name} in {wall:.1f} s '
                    f'(elapsed {time.perf_counter() - started:.0f} s)')

        sweep.map_runs(tasks, pool, on_done=done)

    def second_phase_jobs(values: dict | None
                          ) -> tuple[list[RunSpec], list[tuple[int, float | None]]]:
        specs = run_specs(profile, ('near_critical',), values) \
            if 'near_critical' in experiments else []
        gap_sizes = []
        if 'gap' in experiments:
            n_cr = (derived.gap_critical_accumulation(values)
                    if profile.gap.critical_accumulation == 'measured' else None)
            for n in profile.gap.sizes:
                if gap_path(out, n).is_file():
                    skipped.append(f'gap/n{n}')
                else:
                    gap_sizes.append((n, n_cr))
        return specs, gap_sizes

    needs_values = 'near_critical' in experiments or 'gap' in experiments
    with contextlib.ExitStack() as stack:
        if pool is None:
            pool = stack.enter_context(sweep.executor(jobs))
        phase(first, [], pool)
        values = derived.load_or_derive(out) if needs_values else None
        second_specs, gap_sizes = second_phase_jobs(values)
        phase(second_specs, gap_sizes, pool)
    return {'ran': ran, 'skipped': skipped, 'failed': failed,
            'wall_s': time.perf_counter() - started, 'derived': values}
