"""One ``uam run`` to the simulator's end, plain or ``--secure``, for the security benchmark and
tests: (outcome, exit codes, summary.json) from the launcher's own files.
"""

import json
import os
import pathlib
import subprocess
import sys


def run_system(scenario_file, run_dir, env, secure, hosts=2, record=True, timeout_s=600.0,
               log_stream=None, extra_args=()):
    """Run the system through the launcher; returns (outcome, exit codes, summary.json).

    Args:
        scenario_file: scenario YAML.
        run_dir: run directory (created by the launcher).
        env: environment of the launcher (domain, discovery range).
        secure: pass ``--secure`` (a per-run CA, TLS between every process).
        hosts: avoidance host processes.
        record: start the recorder too.
        timeout_s: stop everything after this long [s].
        log_stream: where the launcher's output goes (default ``launcher.log`` beside the run).
        extra_args: more ``uam run`` options (e.g. ``--duration 60``).
    """
    run_dir = pathlib.Path(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(scenario_file), '--out',
               str(run_dir), '--hosts', str(hosts), '--no-report', '--timeout',
               str(timeout_s), *(['--secure'] if secure else []),
               *([] if record else ['--no-record']), *extra_args]
    own_log = None
    if log_stream is None:
        own_log = open(run_dir.parent / f'{run_dir.name}-launcher.log', 'w', encoding='utf-8')
    try:
        subprocess.run(command, env=dict(os.environ, **env), stdout=log_stream or own_log,
                       stderr=subprocess.STDOUT, timeout=timeout_s + 120, check=False)
    finally:
        if own_log is not None:
            own_log.close()
    info = json.loads((run_dir / 'launcher.json').read_text())
    summary_path = run_dir / 'summary.json'
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    return info['outcome'], info['exit_codes'], summary
