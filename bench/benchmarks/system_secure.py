"""What securing a run costs: lock-step steps/s with and without TLS, runs interleaved."""

import os
import pathlib
import sys
import tempfile

from benchmarks._secure_system import run_system
from uam_tools.domains import reserved_domain

NAME = 'system-secure'
DESCRIPTION = ('lock-step steps/s of the default scenario (guidance, 2 hosts, recorder, sim as '
               'processes) plain (UDP/shared memory) and secured (TLS over TCP), interleaved')

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'


def run(quick):
    rounds = 1 if quick else 3
    extra = ('--duration', '60') if quick else ()
    records = []
    with tempfile.TemporaryDirectory(prefix='uam-bench-secure-') as tmp, \
            reserved_domain() as domain_id:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        for round_index in range(rounds):
            for secure in (False, True):
                label = 'tls' if secure else 'plain'
                print(f'system-secure: round {round_index + 1}/{rounds}, {label}',
                      file=sys.stderr)
                run_dir = pathlib.Path(tmp) / f'{label}-{round_index}'
                outcome, codes, summary = run_system(SCENARIO, run_dir, env, secure,
                                                     extra_args=extra)
                if outcome != 'done' or codes.get('sim') != 0:
                    raise RuntimeError(f'{label} run: {outcome}, exit codes {codes}; see '
                                       f'{run_dir.parent / (run_dir.name + "-launcher.log")}')
                records.append({
                    'transport': label, 'round': round_index + 1, 'steps': summary['steps'],
                    'steps_per_s': summary['steps_per_wall_s'],
                    'step_p50_ms': summary['step_latency_p50_ms'],
                    'deadline_misses': summary['deadline_misses'],
                    'trips': summary.get('trips_completed')})
    return records
