"""Real-time mode (wall clock paces dt = 1 s): step latency and deadline misses."""

import sys

from benchmarks._system import run_system, warm_up

NAME = 'system-realtime'
DESCRIPTION = ('distributed real-time run at dt = 1 s: p50/p99 step latency (traffic out -> '
               'last command in) and deadline misses, 250 and 1000 aircraft')


def run(quick):
    warm_up()
    configs = [(250, 2)] if quick else [(250, 2), (1000, 2), (1000, 4)]
    steps = 20 if quick else 90
    records = []
    for n_aircraft, hosts in configs:
        print(f'system-realtime: {n_aircraft} aircraft, {hosts} host(s), {steps} s',
              file=sys.stderr)
        summary, rss = run_system(n_aircraft, 'guidance', steps, hosts, 'realtime',
                                  ('--rate', '1'))
        records.append({
            'n_aircraft': n_aircraft, 'hosts': hosts, 'steps': summary['steps'],
            'step_p50_ms': summary['step_latency_p50_ms'],
            'step_p99_ms': summary['step_latency_p99_ms'],
            'step_max_ms': summary['step_latency_max_ms'],
            'deadline_misses': summary['deadline_misses'],
            'rss_mb_sim': round(rss.get('sim', float('nan')), 1),
            'rss_mb_host': round(rss.get('host', float('nan')), 1)})
    return records
