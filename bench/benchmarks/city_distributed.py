"""The distributed system at city scale: lock-step throughput, real-time latency, and the cost
model's figures per avoidance host (bytes received and CPU per step).

Scenario: ``config/scenarios/city.yaml`` scaled by ``city_scale.city_scenario`` (10 000 aircraft
on two layers of rings 22; ``--quick``: 2 000). Every process is a real OS process over DDS
(sim, guidance, hosts, recorder), as ``uam run`` starts them.

CPU per step of each role (mean over its processes) comes from the real-time runs: the
processes' CPU times are read whenever the simulator reports its progress, and the difference
between the first and the last report is divided by the steps between them (start-up and the
first plan do not count). In real time a step is 1 s of wall clock, so CPU per step is also the
share of a core each process needs.

``CITY_TRAFFIC_SPLIT=sectors`` runs every configuration with ``--traffic-split sectors`` (each
host takes its sector's traffic and halo instead of the whole fleet; docs/distributed.md,
"Spatial split"); the records say which (``traffic_split``).
"""

import os
import sys

from benchmarks._system import run_system, warm_up
from benchmarks.city_scale import city_scenario

NAME = 'city-distributed'
DESCRIPTION = ('distributed lock-step steps/s and real-time p99 latency at 10 000 aircraft with '
               '4 avoidance hosts; bytes and CPU per host per step (cost model)')


def traffic_bytes(n_aircraft: int) -> int:
    """Serialised size of one /uam/traffic message of n_aircraft [bytes]."""
    import numpy as np
    from rclpy.serialization import serialize_message

    from uam_interfaces.msg import Traffic
    msg = Traffic()
    msg.aircraft_ids = np.arange(n_aircraft, dtype=np.uint32).tolist()
    msg.positions = np.zeros(3 * n_aircraft).tolist()
    msg.velocities = np.zeros(3 * n_aircraft).tolist()
    msg.region_ids = np.zeros(n_aircraft, dtype=np.int32).tolist()
    return len(serialize_message(msg))


def run(quick):
    split = os.environ.get('CITY_TRAFFIC_SPLIT', 'broadcast')
    if split not in ('broadcast', 'sectors'):
        raise SystemExit(f"{NAME}: CITY_TRAFFIC_SPLIT={split!r}: expected 'broadcast' or "
                         "'sectors'")
    split_args = ('--traffic-split', split)
    warm_up()
    n = 2000 if quick else 10_000
    records = []
    # Lock-step: a deadline long enough for the first plan of the whole fleet on a loaded
    # machine, so that lock-step stays lock-step (no deadline miss).
    for hosts in ([2] if quick else [1, 4]):
        steps = 20 if quick else 40
        print(f'{NAME}: lock-step {n} aircraft, {hosts} host(s)', file=sys.stderr)
        summary, rss = run_system(n, 'guidance', steps, hosts, 'lockstep',
                                  ('--deadline', '300', *split_args),
                                  scenario_data=city_scenario(n, 'guidance', steps))
        records.append({
            'n_aircraft': n, 'mode': 'lockstep', 'hosts': hosts, 'traffic_split': split,
            'steps': summary['steps'],
            'steps_per_s': summary['steps_per_wall_s'],
            'steady_steps_per_s': summary.get('steady_steps_per_s', float('nan')),
            'step_p50_ms': summary['step_latency_p50_ms'],
            'step_p99_ms': summary['step_latency_p99_ms'],
            'deadline_misses': summary['deadline_misses'],
            **{f'rss_mb_{role}': round(mb, 1) for role, mb in rss.items()}})
        print(f'{NAME}: {records[-1]}', file=sys.stderr)
    size = traffic_bytes(n)
    runs = [(2, 30)] if quick else [(4, 300), (2, 120), (1, 120)]
    for hosts, steps in runs:
        print(f'{NAME}: real time {n} aircraft, {hosts} hosts, {steps} s', file=sys.stderr)
        cpu = {}
        summary, rss = run_system(n, 'guidance', steps, hosts, 'realtime',
                                  ('--rate', '1', *split_args),
                                  scenario_data=city_scenario(n, 'guidance', steps), cpu=cpu)
        records.append({
            'n_aircraft': n, 'mode': 'realtime', 'hosts': hosts, 'traffic_split': split,
            'steps': summary['steps'],
            'step_p50_ms': summary['step_latency_p50_ms'],
            'step_p99_ms': summary['step_latency_p99_ms'],
            'step_max_ms': summary['step_latency_max_ms'],
            'deadline_misses': summary['deadline_misses'],
            # the cost model: what each host receives and spends per step
            # (split: a sector's share, tabulated in docs/distributed.md, "Spatial split")
            'traffic_bytes_per_host_step': size if split == 'broadcast' else None,
            **{f'cpu_ms_per_step_{role}': 1e3 * sum(v) / len(v)
               for role, v in sorted(cpu.items())},
            **{f'rss_mb_{role}': round(mb, 1) for role, mb in rss.items()}})
        print(f'{NAME}: {records[-1]}', file=sys.stderr)
    return records
