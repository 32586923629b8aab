"""The distributed system at city scale: lock-step throughput, real-time latency, and the cost
model's figures per avoidance host (bytes received and CPU per step).

Scenario: ``config/scenarios/city.yaml`` scaled by ``city_scale.city_scenario`` (10 000 aircraft
on two layers of rings 22; ``--quick``: 2 000). Every process is a real OS process over DDS
(sim, guidance, hosts, recorder), as ``uam run`` starts them.

CPU per step of each role comes from two lock-step runs of different lengths: (CPU at the end
of the long run - CPU at the end of the short run) / (difference of steps), so that start-up
(imports, numba cache loading, the first plan) cancels out.
"""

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


def _cpu_per_step(n, strategy, hosts, short, long):
    """Per role: CPU seconds per step (mean over the role's processes), from two runs."""
    ends = {}
    for steps in (short, long):
        cpu = {}
        summary, _ = run_system(n, strategy, steps, hosts, 'lockstep', ('--no-record',),
                                scenario_data=city_scenario(n, strategy, steps), cpu=cpu)
        ends[steps] = ({role: sum(v) / len(v) for role, v in cpu.items()}, summary['steps'])
    (cpu_a, steps_a), (cpu_b, steps_b) = ends[short], ends[long]
    return {role: (cpu_b[role] - cpu_a[role]) / max(steps_b - steps_a, 1) for role in cpu_b
            if role in cpu_a}


def run(quick):
    warm_up()
    n = 2000 if quick else 10_000
    host_counts = [2] if quick else [1, 2, 4]
    lock_steps = 20 if quick else 60
    rt_steps = 30 if quick else 300
    records = []
    for hosts in host_counts:
        print(f'{NAME}: lock-step {n} aircraft, {hosts} host(s)', file=sys.stderr)
        summary, rss = run_system(n, 'guidance', lock_steps, hosts, 'lockstep',
                                  scenario_data=city_scenario(n, 'guidance', lock_steps))
        records.append({
            'n_aircraft': n, 'mode': 'lockstep', 'hosts': hosts, 'steps': summary['steps'],
            'steps_per_s': summary['steps_per_wall_s'],
            'step_p50_ms': summary['step_latency_p50_ms'],
            'step_p99_ms': summary['step_latency_p99_ms'],
            'deadline_misses': summary['deadline_misses'],
            **{f'rss_mb_{role}': round(mb, 1) for role, mb in rss.items()}})
        print(f'{NAME}: {records[-1]}', file=sys.stderr)
    hosts = 2 if quick else 4
    print(f'{NAME}: real time {n} aircraft, {hosts} hosts, {rt_steps} s', file=sys.stderr)
    summary, rss = run_system(n, 'guidance', rt_steps, hosts, 'realtime', ('--rate', '1'),
                              scenario_data=city_scenario(n, 'guidance', rt_steps))
    records.append({
        'n_aircraft': n, 'mode': 'realtime', 'hosts': hosts, 'steps': summary['steps'],
        'step_p50_ms': summary['step_latency_p50_ms'],
        'step_p99_ms': summary['step_latency_p99_ms'],
        'step_max_ms': summary['step_latency_max_ms'],
        'deadline_misses': summary['deadline_misses'],
        **{f'rss_mb_{role}': round(mb, 1) for role, mb in rss.items()}})
    print(f'{NAME}: {records[-1]}', file=sys.stderr)
    # Cost model: bytes and CPU per host per step against the number of hosts.
    size = traffic_bytes(n)
    for hosts in host_counts:
        cpu = _cpu_per_step(n, 'guidance', hosts, 10 if quick else 15, 20 if quick else 45)
        records.append({
            'n_aircraft': n, 'mode': 'cost', 'hosts': hosts,
            'traffic_bytes_per_host_step': size,
            'traffic_bytes_per_step_all_hosts': size * hosts,
            **{f'cpu_ms_per_step_{role}': 1e3 * v for role, v in sorted(cpu.items())}})
        print(f'{NAME}: {records[-1]}', file=sys.stderr)
    return records
