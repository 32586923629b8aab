"""Lock-step steps per second of the whole distributed system (separate processes over DDS)."""

import sys

from benchmarks._system import run_system, warm_up

NAME = 'system-lockstep'
DESCRIPTION = ('distributed lock-step steps/s at 250 and 1000 aircraft with 1, 2, 4 avoidance '
               'hosts (sim, guidance, hosts, recorder as processes); RSS per process')


def run(quick):
    warm_up()
    configs = [(250, 1), (250, 2)] if quick else [(n, h) for n in (250, 1000) for h in (1, 2, 4)]
    steps = 15 if quick else 60
    records = []
    for n_aircraft, hosts in configs:
        print(f'system-lockstep: {n_aircraft} aircraft, {hosts} host(s)', file=sys.stderr)
        summary, rss = run_system(n_aircraft, 'guidance', steps, hosts, 'lockstep')
        records.append({
            'n_aircraft': n_aircraft, 'hosts': hosts, 'steps': summary['steps'],
            'steps_per_s': summary['steps_per_wall_s'],
            'step_p50_ms': summary['step_latency_p50_ms'],
            'deadline_misses': summary['deadline_misses'],
            'rss_mb_sim': round(rss.get('sim', float('nan')), 1),
            'rss_mb_guidance': round(rss.get('guidance', float('nan')), 1),
            'rss_mb_host': round(rss.get('host', float('nan')), 1),
            'rss_mb_recorder': round(rss.get('recorder', float('nan')), 1)})
    return records
