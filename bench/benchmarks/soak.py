"""A long real-time run of the distributed system: does it hold for an hour (2 000 aircraft).

2 000 aircraft on the city airspace (``city_scale.city_scenario`` scaled to 2 000: two layers,
tubes, guidance with incremental replans and everyone every 60 s), in real time at
Δt = 1 s with 2 avoidance hosts, every process a real OS process over DDS as ``uam run``
starts them. The fleet starts airborne and is held at its size by the closed-loop demand
(``demand.keep_airborne``): whenever fewer than N aircraft are airborne or waiting to depart,
the simulator adds flights at once, drawn like the city's own (layer 0, layer 1, climbs and
descents in the city's proportions); the city's open-loop stream is dropped. The airborne fleet
is reported (mean and minimum over the second half).

Figures: deadline misses, step latency (p50, p99, max), the airborne fleet (mean and minimum
over the second half), and per role the RSS at the end and its slope [MB/h] (a least-squares
line through each process's samples after the first tenth of the run, the start-up and the
first plan left out; the role's figure is its steepest process). A flat RSS has a slope near
0; a leak of 1 kB per step would show as about 3.5 MB/h.

Duration: one hour (``SOAK_DURATION_S`` to change it), ``--quick`` two minutes. A plot of RSS
and the airborne fleet over time is written to ``SOAK_PLOT`` (default
``runs/bench-soak.png``).
"""

import os
import pathlib
import sys

import numpy as np

from benchmarks._system import run_system, warm_up
from benchmarks.city_scale import city_scenario

NAME = 'soak'
DESCRIPTION = ('1 h real-time distributed run at 2 000 aircraft (--quick: 2 min): misses, '
               'latency, RSS per process and its slope [MB/h]')

N_AIRCRAFT = 2000
HOSTS = 2
ROOT = pathlib.Path(__file__).resolve().parents[2]


def steady_scenario(n_aircraft: int, duration_s: int) -> dict:
    """city_scenario at n_aircraft, the fleet held at its size by refills instead of a rate."""
    data = city_scenario(n_aircraft, 'guidance', duration_s)
    inflow = data['demand']['inflow']
    data['demand']['inflow'] = [s for s in inflow if 'rate_per_s' not in s]
    data['demand']['keep_airborne'] = {
        'aircraft': n_aircraft, 'streams': [s['name'] for s in data['demand']['inflow']]}
    data['stop_when_all_arrived'] = False
    return data


def rss_slopes(samples, started_s: float, skip_s: float) -> dict:
    """{role: (last RSS [MB], steepest slope over its processes [MB/h])}."""
    by_process: dict = {}
    for t, role, pid, mb in samples:
        if t - started_s >= skip_s:
            by_process.setdefault((role, pid), []).append((t, mb))
    out: dict = {}
    for (role, _pid), points in by_process.items():
        if len(points) < 3:
            continue
        t, mb = np.array(points).T
        slope_mb_per_h = float(np.polyfit((t - t[0]) / 3600.0, mb, 1)[0])
        last, steepest = out.get(role, (0.0, -np.inf))
        out[role] = (max(last, float(mb[-1])), max(steepest, slope_mb_per_h))
    return out


def plot(samples, progress, started_s: float, path: pathlib.Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, (rss_axes, fleet_axes) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    by_process: dict = {}
    for t, role, pid, mb in samples:
        by_process.setdefault((role, pid), []).append((t - started_s, mb))
    for (role, pid), points in sorted(by_process.items()):
        t, mb = np.array(points).T
        rss_axes.plot(t / 60.0, mb, label=f'{role} ({pid})')
    rss_axes.set_ylabel('RSS [MB]')
    rss_axes.legend(fontsize='small', ncol=2)
    if progress:
        t, _step, active, misses = np.array(progress, dtype=float).T
        fleet_axes.plot((t - started_s) / 60.0, active, label='airborne aircraft')
        fleet_axes.legend(loc='upper left', fontsize='small')
        miss_axes = fleet_axes.twinx()      # misses are aircraft-steps: another scale
        miss_axes.plot((t - started_s) / 60.0, misses, color='tab:red',
                       label='deadline misses (cumulative aircraft-steps)')
        miss_axes.set_ylabel('aircraft-steps')
        miss_axes.legend(loc='lower right', fontsize='small')
    fleet_axes.set_xlabel('wall time [min]')
    fleet_axes.set_ylabel('aircraft')
    figure.suptitle(f'soak: {N_AIRCRAFT} aircraft, {HOSTS} hosts, real time')
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def run(quick):
    import time

    duration_s = 120 if quick else int(os.environ.get('SOAK_DURATION_S', '3600'))
    warm_up()
    data = steady_scenario(N_AIRCRAFT, duration_s)
    samples, progress = [], []
    started_s = time.monotonic()
    print(f'{NAME}: real time, {N_AIRCRAFT} aircraft, {HOSTS} hosts, {duration_s} s',
          file=sys.stderr)
    summary, _peaks = run_system(N_AIRCRAFT, 'guidance', duration_s, HOSTS, 'realtime',
                                 ('--rate', '1'), scenario_data=data,
                                 rss_series=samples, progress=progress, sample_period_s=5.0)
    wall_s = time.monotonic() - started_s
    slopes = rss_slopes(samples, started_s, skip_s=wall_s / 10)
    second_half = [active for t, _s, active, _m in progress if t - started_s >= wall_s / 2]
    record = {
        'n_aircraft': N_AIRCRAFT, 'hosts': HOSTS, 'duration_s': duration_s,
        'steps': summary['steps'], 'deadline_misses': summary['deadline_misses'],
        'step_p50_ms': summary['step_latency_p50_ms'],
        'step_p99_ms': summary['step_latency_p99_ms'],
        'step_max_ms': summary['step_latency_max_ms'],
        'airborne_mean': float(np.mean(second_half)) if second_half else float('nan'),
        'airborne_min': int(min(second_half)) if second_half else -1,
        'trips_completed': summary.get('trips_completed', -1),
    }
    for role, (last_mb, slope) in sorted(slopes.items()):
        record[f'rss_mb_{role}'] = round(last_mb, 1)
        record[f'rss_slope_mb_per_h_{role}'] = round(slope, 2)
    plot_path = pathlib.Path(os.environ.get('SOAK_PLOT', ROOT / 'runs' / 'bench-soak.png'))
    plot(samples, progress, started_s, plot_path)
    print(f'{NAME}: plot in {plot_path}', file=sys.stderr)
    return [record]
