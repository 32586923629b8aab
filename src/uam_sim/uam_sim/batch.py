"""Batch runner: scenario + strategy + seed(s) -> a run directory of metrics and time series.

In-process, no ROS: the same ``Simulation`` and agents the distributed system runs. Each run
writes ``<out>/<scenario>/<strategy>/seed<k>/``:

- ``metrics.json``: the run's figures (metrics.MetricsRecorder.summary, guidance counters, the
  MFD of the measurement circle when it can be fitted) and the resolved scenario;
- ``metrics.csv``: the scalar figures as one header line and one row;
- ``timeseries.npz``: per-step series (time_s, active, region_accumulation (K, R),
  circle_accumulation / circle_distance_m / circle_exits / circle_entries, los_pairs,
  arrivals), per-flight figures, the flight table, and trajectories as rows
  (traj_step, traj_id, traj_pos [m]); ``np.load`` reads it.
- ``scenario.yaml``: the scenario as run (with the overrides applied).

Several seeds write ``<out>/<scenario>/<strategy>/summary.csv`` (one row per seed). ``main`` is
the command line (the ``uam batch`` CLI calls it); the seeds run in local processes
(``--jobs``) or on a Dask cluster (``--scheduler tcp://host:port``), see ``uam_sim.sweep``:

    python -m uam_sim.batch config/scenarios/plus_2d.yaml --strategy baseline \
        --seeds 1 2 3 --jobs 2
"""

import argparse
import csv
from dataclasses import dataclass
import json
import math
import pathlib
import sys
import time
from typing import Any
import warnings

import numpy as np
import yaml

from uam_sim import mfd, sweep
from uam_sim.scenario import load_scenario, Scenario, ScenarioError, STRATEGIES, with_overrides
from uam_sim.simulation import InProcessController, Simulation

DEFAULT_OUT = 'runs/batch'


@dataclass
class RunResult:
    """Outcome of one run."""

    metrics: dict                      # the figures (as in metrics.json, without the scenario)
    run_dir: pathlib.Path | None       # where the files went (None when not written)
    timeseries: dict                   # the arrays of timeseries.npz
    scenario: Scenario | None = None   # the scenario as run (with the overrides applied)


def _mfd_section(scenario: Scenario, series: dict) -> dict:
    """Edie samples of the measurement circle and, when they allow it, the G(N) fit and the
    flow-density capacity figures (K_jam, K_cr, Q(K_cr)) of this one run.
    """
    samples = mfd.edie_samples(scenario.dt_s, series['circle_accumulation'],
                               series['circle_distance_m'], series['circle_exits'],
                               scenario.metrics_window_s, scenario.measurement.area_m2)
    out = {'window_s': scenario.metrics_window_s,
           'circle_radius_m': scenario.measurement.radius_m,
           'samples': {'accumulation': samples.accumulation.tolist(),
                       'outflow_per_s': samples.outflow_per_s.tolist(),
                       'density_per_km2': samples.density_per_km2.tolist(),
                       'flow_per_s_km': samples.flow_per_s_km.tolist()}}
    try:
        fit = mfd.fit_mfd(samples.accumulation, samples.outflow_per_s)
        out['fit'] = {'alpha_per_s': fit.alpha, 'beta': fit.beta, 'n_cr': fit.critical_x,
                      'g_cr_per_s': fit.critical_y, 'rmse_per_s': fit.rmse}
    except ValueError as error:
        out['fit'] = {'error': str(error)}
    try:
        cap = mfd.capacity(samples.density_per_km2, samples.flow_per_s_km)
        out['capacity'] = {'k_jam_per_km2': cap.k_jam_per_km2, 'k_cr_per_km2': cap.k_cr_per_km2,
                           'q_cr_per_s_km': cap.q_cr_per_s_km, 'beta': cap.fit.beta,
                           'rmse_per_s_km': cap.fit.rmse}
    except ValueError as error:
        out['capacity'] = {'error': str(error)}
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (np.floating, np.integer)):
        return _jsonable(value.item())
    return value


def run(scenario: Scenario | str | pathlib.Path, strategy: str | None = None,
        seed: int | None = None, out_dir: str | pathlib.Path | None = DEFAULT_OUT,
        duration_s: float | None = None, progress: bool = True) -> RunResult:
    """Run one scenario with one strategy and seed in-process.

    Args:
        scenario: a Scenario or the path of a scenario file.
        strategy: 'baseline', 'guidance' or 'exhaustive' (default: the scenario's).
        seed: demand seed (default: the scenario's).
        out_dir: root of the run directories; None writes nothing.
        duration_s: overrides the scenario's duration [s].
        progress: show a tqdm bar on stderr.

    Returns:
        RunResult.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    scenario = with_overrides(scenario, {'strategy': strategy, 'seed': seed,
                                         'duration_s': duration_s})
    sim = Simulation(scenario)
    controller = InProcessController(scenario, sim.airspace)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=scenario.n_steps, desc=f'{scenario.name}/{scenario.strategy}/'
                   f'seed{scenario.seed}', unit='step', file=sys.stderr, leave=False)
    started = time.perf_counter()
    while not sim.done:
        sim.step(controller)
        if bar is not None:
            bar.update(1)
            if sim.step_index % 50 == 0:
                bar.set_postfix(active=len(sim.active_ids), arrived=sim.n_arrived)
    wall_s = time.perf_counter() - started
    if bar is not None:
        bar.close()
    metrics = sim.summary(wall_s)
    metrics.update(controller.summary())
    if controller.excluded_reasons:
        metrics['excluded_examples'] = {str(k): v for k, v in
                                        list(controller.excluded_reasons.items())[:10]}
    series = sim.metrics.timeseries()
    series.update({'flight_origins_m': sim.flights.origins,
                   'flight_destinations_m': sim.flights.destinations,
                   'flight_departure_s': sim.flights.departure_s,
                   'region_centres_m': sim.airspace.centres})
    metrics['mfd'] = _mfd_section(scenario, series)
    result = RunResult(metrics=metrics, run_dir=None, timeseries=series, scenario=scenario)
    if out_dir is not None:
        write_run(result, out_dir)
    return result


def write_run(result: RunResult, out_dir: str | pathlib.Path) -> pathlib.Path:
    """Write a run's files into ``<out_dir>/<scenario>/<strategy>/seed<k>/`` (module
    docstring) and set ``result.run_dir``. Separate from ``run`` so that a sweep's workers
    compute and the process that started the sweep writes.
    """
    scenario, metrics, series = result.scenario, result.metrics, result.timeseries
    if scenario is None:
        raise ValueError('write_run needs the RunResult of run() (it carries the scenario)')
    run_dir = (pathlib.Path(out_dir) / scenario.name / scenario.strategy
               / f'seed{scenario.seed}')
    run_dir.mkdir(parents=True, exist_ok=True)
    scalars = {k: _jsonable(v) for k, v in metrics.items()
               if not isinstance(v, (dict, list))}
    document = {k: (_jsonable(v) if not isinstance(v, dict) else v)
                for k, v in metrics.items()}
    document['scenario_source'] = scenario.source
    (run_dir / 'metrics.json').write_text(json.dumps(document, indent=2, default=_jsonable)
                                          + '\n')
    with open(run_dir / 'metrics.csv', 'w', newline='', encoding='utf-8') as handle:
        writer = csv.DictWriter(handle, fieldnames=list(scalars))
        writer.writeheader()
        writer.writerow(scalars)
    np.savez_compressed(run_dir / 'timeseries.npz', **series)
    (run_dir / 'scenario.yaml').write_text(yaml.safe_dump(scenario.to_dict(),
                                                          sort_keys=False))
    result.run_dir = run_dir
    return run_dir


def _simulate(job: tuple) -> RunResult:
    """Worker of a sweep: one run, nothing written (the process that started it writes)."""
    scenario, progress = job
    return run(scenario, out_dir=None, progress=progress)


def _scalars(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if not isinstance(v, (dict, list))}


_SUMMARY_KEYS = ('average_min_separation_m', 'average_travel_speed_mps',
                 'trip_completion_rate_per_s', 'energy_per_trip_kwh', 'steps_per_wall_s',
                 'los_events', 'trips_completed')


def main(argv: list[str] | None = None) -> int:
    """Command line: run a scenario for one or more seeds; prints the figures per seed."""
    parser = argparse.ArgumentParser(
        prog='uam batch', description='Run a scenario in-process (no ROS) and write metrics, '
        'CSV and time series into a run directory.')
    parser.add_argument('scenario', help='scenario YAML file (config/scenarios/*.yaml)')
    parser.add_argument('--strategy', choices=STRATEGIES, help="default: the scenario's")
    parser.add_argument('--seeds', type=int, nargs='+', metavar='SEED',
                        help="demand seeds (default: the scenario's seed)")
    parser.add_argument('--jobs', type=int, default=1, metavar='N',
                        help='run seeds in N parallel processes (default 1; not with --scheduler)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run the seeds on a Dask distributed cluster: the address '
                        '(tcp://host:port) of its scheduler; its workers need this workspace '
                        '(default: local processes, --jobs)')
    parser.add_argument('--out', default=DEFAULT_OUT, metavar='DIR',
                        help=f'root of the run directories (default {DEFAULT_OUT})')
    parser.add_argument('--duration', type=float, metavar='S', help='override duration_s [s]')
    parser.add_argument('--quiet', action='store_true', help='no progress bar, no table')
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error('--jobs must be >= 1')
    try:
        scenario = load_scenario(args.scenario)
        scenario = with_overrides(scenario, {'strategy': args.strategy,
                                             'duration_s': args.duration})
    except ScenarioError as error:
        print(f'uam batch: {error}', file=sys.stderr)
        return 2
    runs = [with_overrides(scenario, {'seed': seed}) for seed in args.seeds or [scenario.seed]]
    # One at a time in this process shows each run's steps; a pool shows finished runs.
    one_by_one = not args.scheduler and (args.jobs == 1 or len(runs) == 1)
    tasks = [sweep.Task(f'{s.name}/{s.strategy}/seed{s.seed}', _simulate,
                        (s, one_by_one and not args.quiet)) for s in runs]
    bar = None

    def write(outcome: sweep.Outcome) -> None:
        try:
            if outcome.ok:
                write_run(outcome.value, args.out)
        finally:
            if bar is not None:
                bar.update(1)

    try:
        with sweep.executor(1 if one_by_one else min(args.jobs, len(runs)),
                            args.scheduler) as pool:
            if not args.quiet and not one_by_one:
                from tqdm import tqdm
                bar = tqdm(total=len(tasks), desc=f'seeds on {pool.where}', unit='run',
                           file=sys.stderr)
            outcomes = sweep.map_runs(tasks, pool, on_done=write)
    except OSError as error:          # the scheduler cannot be reached
        if not args.scheduler:
            raise
        print(f'uam batch: scheduler {args.scheduler}: {error}', file=sys.stderr)
        return 2
    finally:
        if bar is not None:
            bar.close()
    rows = [_scalars(o.value.metrics) for o in outcomes if o.ok]
    failed = [o for o in outcomes if not o.ok]
    for outcome in failed:
        print(f'uam batch: {outcome.name} failed: {outcome.error}', file=sys.stderr)
    base = pathlib.Path(args.out) / scenario.name / scenario.strategy
    if len(rows) > 1:
        with open(base / 'summary.csv', 'w', newline='', encoding='utf-8') as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            for row in rows:
                writer.writerow({k: _jsonable(v) for k, v in row.items()})
    if not args.quiet:
        print(f'# {scenario.name} / {scenario.strategy}: {len(rows)} run(s) in {base}')
        print('seed  ' + '  '.join(f'{k:>28s}' for k in _SUMMARY_KEYS))
        for row in rows:
            print(f'{row["seed"]:4d}  ' + '  '.join(f'{row[k]:28.4g}' for k in _SUMMARY_KEYS))
        if len(rows) > 1:
            for name, fn in (('mean', np.nanmean), ('std', np.nanstd)):
                with warnings.catch_warnings():
                    warnings.simplefilter('ignore', RuntimeWarning)    # all-NaN columns
                    values = [fn(np.array([row[k] for row in rows], dtype=float))
                              for k in _SUMMARY_KEYS]
                print(f'{name:>4s}  ' + '  '.join(f'{v:28.4g}' for v in values))
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
