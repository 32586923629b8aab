"""City scale in process: 10 000 aircraft over two layers of 1 519 regions, and the growth of the
step cost with N at constant density.

Scenario: ``config/scenarios/city.yaml`` (two layers of ``rings: 22`` with 25 tubes, all aircraft
airborne from t = 0 on trips >= 2.5 km, a small sustaining inflow, guidance with incremental
replans and a periodic replan of every aircraft each 60 s), scaled to N aircraft by
``city_scenario``: the stream counts and the inflow in proportion to N, the rings so that the
density stays that of the file (about 3.3 aircraft per region, 20 per km^2 and layer).

Every configuration runs in its own process (set-up, numba cache loading and RSS are its own).
Times are wall-clock unless the key says cpu (process CPU time, all threads): on a shared
machine the wall times inflate, the CPU times much less.
"""

import copy
import json
import math
import pathlib
import statistics
import subprocess
import sys
import time

import numpy as np
import yaml

NAME = 'city-scale'
DESCRIPTION = ('10 000 aircraft on two layers of rings 22 in process: set-up, first plan, '
               'median/p99 step, replans, RSS (baseline, guidance, asynchronous guidance); '
               'growth of the step cost N = 1k..20k at constant density')

ROOT = pathlib.Path(__file__).resolve().parents[2]
CITY = ROOT / 'config' / 'scenarios' / 'city.yaml'
PLOT = ROOT / 'docs' / 'city_scale_growth.png'
FILE_N = 10_000          # aircraft of the city.yaml streams (count streams)


def rings_for(n_aircraft: int) -> int:
    """Rings of a layer holding n_aircraft at the density of city.yaml (two layers)."""
    per_region = FILE_N / (2 * (1 + 3 * 22 * 23))
    regions = n_aircraft / (2 * per_region)
    return max(2, int(round((-3 + math.sqrt(9 + 12 * (regions - 1))) / 6)))


def city_tubes(rings: int) -> list[list[int]]:
    """city.yaml's tube pattern for any ring count: the centre and the six corners of rings
    4, 10, 16, ... (region k of layer 0 joined to the same place of layer 1).
    """
    per = 1 + 3 * rings * (rings + 1)
    tubes = [[0, per]]
    for k in range(4, rings + 1, 6):
        first = 1 + 3 * k * (k - 1)
        tubes.extend([first + s * k, first + s * k + per] for s in range(6))
    return tubes


def city_scenario(n_aircraft: int, strategy: str, steps: int, **guidance) -> dict:
    """city.yaml scaled to n_aircraft (module docstring), as a scenario dictionary."""
    data = yaml.safe_load(CITY.read_text())
    data = copy.deepcopy(data)
    rings = 22 if n_aircraft == FILE_N else rings_for(n_aircraft)
    data['name'] = f'city_{n_aircraft}'
    data['strategy'] = strategy
    data['duration_s'] = float(steps)
    data['airspace']['rings'] = rings
    data['airspace']['tubes'] = city_tubes(rings)
    scale = n_aircraft / FILE_N
    counts = [s for s in data['demand']['inflow'] if 'count' in s]
    total = sum(s['count'] for s in counts)
    assigned = 0
    for k, stream in enumerate(counts):
        share = (n_aircraft - assigned if k == len(counts) - 1
                 else int(round(stream['count'] * n_aircraft / total)))
        stream['count'] = share
        assigned += share
    for stream in data['demand']['inflow']:
        if 'rate_per_s' in stream:
            stream['rate_per_s'] = stream['rate_per_s'] * scale
    data['guidance'].update(guidance)
    return data


def _rss_mb() -> tuple[float, float]:
    """(current, peak) resident set size of this process [MB]."""
    status = pathlib.Path('/proc/self/status').read_text().splitlines()
    values = {line.split(':')[0]: int(line.split()[1]) / 1024 for line in status
              if line.startswith(('VmRSS', 'VmHWM'))}
    return values.get('VmRSS', float('nan')), values.get('VmHWM', float('nan'))


def one_run(config: dict) -> dict:
    """One configuration, in this process (the parent runs each in a child process)."""
    from uam_sim.scenario import scenario_from_dict
    from uam_sim.simulation import InProcessController, Simulation

    n, strategy, steps = config['n_aircraft'], config['strategy'], config['steps']
    asynchronous = bool(config.get('asynchronous', False))
    data = city_scenario(n, strategy, steps, **config.get('guidance', {}))
    started = time.perf_counter()
    scenario = scenario_from_dict(data, source=f'<city {n}>')
    sim = Simulation(scenario)
    controller = InProcessController(scenario, sim.airspace, asynchronous_guidance=asynchronous)
    setup_ms = (time.perf_counter() - started) * 1e3
    wall, cpu, replans = [], [], []
    guidance = controller.guidance
    seen_result = None
    while not sim.done:
        w0, c0 = time.perf_counter(), time.process_time()
        sim.step(controller)
        wall.append((time.perf_counter() - w0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
        if guidance is not None and guidance.last_result is not None \
                and guidance.last_result is not seen_result:
            seen_result = guidance.last_result
            replans.append({'step': sim.step_index - 1, 'reasons': guidance.replan_reasons,
                            'aircraft': guidance.replanned_aircraft,
                            'plan_ms': seen_result.plan_ms,
                            'new_pairs': seen_result.stats.get('cache_misses', 0)})
    record = {'n_aircraft': n, 'rings': scenario.airspace.rings,
              'regions': sim.airspace.n_regions, 'strategy': strategy,
              'mode': 'async' if asynchronous else 'sync', 'steps': len(wall),
              'active_at_end': int(len(sim.active_ids)), 'setup_ms': setup_ms,
              'first_step_ms': wall[0]}
    later = wall[1:] or wall
    later_cpu = cpu[1:] or cpu
    record.update({
        'step_median_ms': statistics.median(later),
        'step_p99_ms': float(np.percentile(later, 99)), 'step_mean_ms': statistics.fmean(later),
        'step_cpu_median_ms': statistics.median(later_cpu),
        'step_cpu_mean_ms': statistics.fmean(later_cpu)})
    if guidance is not None:
        full = [r for r in replans if {'first plan', 'period', 'request'} & set(r['reasons'])]
        first = full[0] if full else None
        periodic = [r for r in full if 'period' in r['reasons']]
        incremental = [r for r in replans if r not in full]
        record['first_plan_ms'] = first['plan_ms'] if first else float('nan')
        record['first_plan_step'] = first['step'] if first else -1
        record['periodic_replan_ms'] = periodic[0]['plan_ms'] if periodic else float('nan')
        record['periodic_new_pairs'] = periodic[0]['new_pairs'] if periodic else -1
        record['incremental_replans'] = len(incremental)
        record['incremental_median_ms'] = (statistics.median(r['plan_ms'] for r in incremental)
                                           if incremental else float('nan'))
        if not asynchronous:
            # Two replans of every aircraft after the last step, from the same positions: the
            # first finds the pairs of the aircraft's current regions, the second has them all
            # cached (the planning cost without Alg. 1).
            traffic = sim.traffic()
            for key in ('final_replan', 'cached_replan'):
                guidance.request_replan()
                result = guidance.update(sim.time_s, traffic.ids, traffic.positions)
                record[f'{key}_ms'] = result.plan_ms if result else float('nan')
                record[f'{key}_new_pairs'] = result.stats.get('cache_misses', -1) \
                    if result else -1
    if config.get('exercise') and guidance is not None:
        # Warm-up only: an incremental replan (a flight submitted during the run) loads its
        # kernels too.
        submitted = sim.submit_flight(sim.flights.origins[0], sim.flights.destinations[0])
        for _ in range(3):
            sim.step(controller)
        record['exercised_flight'] = submitted
    controller.close()
    record['rss_mb'], record['rss_peak_mb'] = _rss_mb()
    return record


def _child(config: dict) -> dict:
    code = ('import json, sys; sys.path.insert(0, sys.argv[1]); '
            'from benchmarks.city_scale import one_run; '
            'print("RESULT " + json.dumps(one_run(json.loads(sys.argv[2]))))')
    done = subprocess.run([sys.executable, '-c', code, str(ROOT / 'bench'), json.dumps(config)],
                          capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        raise RuntimeError(f'city-scale child {config} failed:\n{done.stderr[-3000:]}')
    line = [x for x in done.stdout.splitlines() if x.startswith('RESULT ')][-1]
    return json.loads(line[len('RESULT '):])


def growth_slope(sizes, times) -> float:
    """Least-squares slope of log(time) against log(N)."""
    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])


def _plot(growth: list[dict], path: pathlib.Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for strategy, marker in (('baseline', 'o'), ('guidance', 's')):
        rows = [r for r in growth if r['strategy'] == strategy]
        if not rows:
            continue
        n = np.array([r['n_aircraft'] for r in rows], dtype=float)
        for key, style in (('step_median_ms', '-'), ('step_cpu_median_ms', ':')):
            t = np.array([r[key] for r in rows])
            label = f'{strategy}, {"wall" if key == "step_median_ms" else "CPU"} ' \
                    f'(slope {growth_slope(n, t):.2f})'
            ax.loglog(n, t, style, marker=marker, label=label)
    n_ref = np.array([1e3, 2e4])
    base = [r for r in growth if r['strategy'] == 'baseline']
    if base:
        t0 = base[0]['step_cpu_median_ms']
        ax.loglog(n_ref, t0 * n_ref / base[0]['n_aircraft'], color='grey', lw=0.8,
                  label='O(N) reference')
    ax.set_xlabel('aircraft N (area grows with N: constant density)')
    ax.set_ylabel('median step [ms]')
    ax.set_title('In-process step cost, city airspace (two layers)')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(quick):
    if quick:
        main_n, main_steps = 1000, 15
        sizes, growth_steps = [500, 1000, 2000], 10
    else:
        main_n, main_steps = 10_000, 120
        sizes, growth_steps = [1000, 2000, 5000, 10_000, 20_000], 30
    # Warm-up: numba compiles into its disk cache once; keep that out of the figures.
    _child({'n_aircraft': 300, 'strategy': 'guidance', 'steps': 3, 'exercise': True})
    _child({'n_aircraft': 300, 'strategy': 'guidance', 'steps': 3, 'asynchronous': True})
    records = []
    for strategy, asynchronous in (('baseline', False), ('guidance', False),
                                   ('guidance', True)):
        config = {'n_aircraft': main_n, 'strategy': strategy, 'steps': main_steps,
                  'asynchronous': asynchronous}
        print(f'{NAME}: {config}', file=sys.stderr)
        record = _child(config)
        record['table'] = 'main'
        print(f'{NAME}: {record}', file=sys.stderr)
        records.append(record)
    growth = []
    for n in sizes:
        for strategy in ('baseline', 'guidance'):
            config = {'n_aircraft': n, 'strategy': strategy, 'steps': growth_steps}
            print(f'{NAME}: growth {config}', file=sys.stderr)
            record = _child(config)
            record['table'] = 'growth'
            growth.append(record)
    records.extend(growth)
    for strategy in ('baseline', 'guidance'):
        rows = [r for r in growth if r['strategy'] == strategy]
        n = [r['n_aircraft'] for r in rows]
        records.append({
            'table': 'slope', 'strategy': strategy, 'n_aircraft': f'{n[0]}..{n[-1]}',
            'slope_wall': growth_slope(n, [r['step_median_ms'] for r in rows]),
            'slope_cpu': growth_slope(n, [r['step_cpu_median_ms'] for r in rows])})
    path = PLOT if not quick else pathlib.Path('/tmp') / 'city_scale_growth_quick.png'
    _plot(growth, path)
    print(f'{NAME}: growth plot written to {path}', file=sys.stderr)
    return records
