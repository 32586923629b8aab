"""Shared by system-lockstep and system-realtime: run the launcher, sample each process's RSS."""

import json
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import threading
import time

import yaml

from benchmarks.sim_batch import scenario_dict
from uam_tools.domains import reserved_domain

ROLES = (('sim', 'sim_node'), ('guidance', 'guidance_node'), ('host', 'avoidance_host'),
         ('recorder', 'uam_tools/recorder'))


def _children(pid):
    out, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        try:
            kids = pathlib.Path(f'/proc/{parent}/task/{parent}/children').read_text().split()
        except OSError:
            continue
        for kid in kids:
            out.append(int(kid))
            frontier.append(int(kid))
    return out


def _cpu_by_role(pid):
    """{(role, pid): user + system CPU time [s]} of the launcher's processes now."""
    tick = os.sysconf('SC_CLK_TCK')
    out = {}
    for child in _children(pid):
        try:
            cmdline = pathlib.Path(f'/proc/{child}/cmdline').read_bytes().replace(b'\0', b' ')
            stat = pathlib.Path(f'/proc/{child}/stat').read_text()
        except OSError:
            continue
        fields = stat.rsplit(')', 1)[1].split()
        for role, needle in ROLES:
            if needle.encode() in cmdline:
                out[(role, child)] = (int(fields[11]) + int(fields[12])) / tick
    return out


def _sample(pid, peaks, stop, series=None, period_s=0.5):
    """Peak VmRSS [MB] per role over the launcher's process tree.

    With ``series`` (a list), also appends (monotonic time [s], role, pid, VmRSS [MB]) samples.
    """
    while not stop.is_set():
        for child in _children(pid):
            try:
                cmdline = pathlib.Path(f'/proc/{child}/cmdline').read_bytes().replace(b'\0', b' ')
                status = pathlib.Path(f'/proc/{child}/status').read_text()
            except OSError:
                continue
            rss = [line for line in status.splitlines() if line.startswith('VmRSS:')]
            if not rss:
                continue
            mb = int(rss[0].split()[1]) / 1024
            for role, needle in ROLES:
                if needle.encode() in cmdline:
                    key = (role, child)
                    peaks[key] = max(peaks.get(key, 0.0), mb)
                    if series is not None:
                        series.append((time.monotonic(), role, child, mb))
        stop.wait(period_s)


def run_system(n_aircraft, strategy, steps, hosts, mode, extra_args=(), scenario_data=None,
               cpu=None, rss_series=None, progress=None, sample_period_s=0.5):
    """One launcher run; returns (summary.json of the sim, {role: max RSS over its processes}).

    The summary gets 'steady_steps_per_s': steps per second between the simulator's first and
    last progress report (start-up and the first plan left out).

    Args:
        scenario_data: a scenario dictionary instead of sim-batch's (n_aircraft is then only a
            label).
        cpu: a dict that receives {role: [CPU time per step [s] of each process of that
            role]}, from the processes' CPU times when the simulator reports its progress
            (between its first report and its last one, so that start-up and the first plan do
            not count).
        rss_series: a list that receives (time [s], role, pid, VmRSS [MB]) every
            ``sample_period_s``.
        progress: a list that receives (time [s], step, active aircraft, deadline misses) at
            each progress report of the simulator.
    """
    with tempfile.TemporaryDirectory(prefix='uam-bench-') as tmp, reserved_domain() as domain_id:
        scenario = pathlib.Path(tmp) / 'scenario.yaml'
        data = scenario_data if scenario_data is not None else scenario_dict(n_aircraft, strategy,
                                                                             steps)
        scenario.write_text(yaml.safe_dump(data))
        out = pathlib.Path(tmp) / 'run'
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(scenario), '--out', str(out),
                   '--hosts', str(hosts), '--mode', mode, '--no-report', *extra_args]
        launcher = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, text=True)
        peaks, stop, marks = {}, threading.Event(), []
        sampler = threading.Thread(target=_sample, args=(launcher.pid, peaks, stop, rss_series,
                                                         sample_period_s), daemon=True)
        sampler.start()
        lines = []
        for line in launcher.stdout:
            lines.append(line)
            if 'steps/s' in line and '[sim]' in line:
                print('  ' + line.rstrip()[-110:], file=sys.stderr)
                report = re.search(r'step (\d+)/\d+ .*?(\d+) active, .*?(\d+) deadline misses',
                                   line)
                if report and progress is not None:
                    progress.append((time.monotonic(), int(report.group(1)),
                                     int(report.group(2)), int(report.group(3))))
                progress_step = re.search(r'step (\d+)/\d+', line)
                if progress_step:
                    marks.append((int(progress_step.group(1)), time.monotonic(),
                                  _cpu_by_role(launcher.pid) if cpu is not None else {}))
        launcher.wait()
        stop.set()
        sampler.join()
        if launcher.returncode != 0:
            raise RuntimeError(f'launcher failed ({launcher.returncode}):\n' +
                               ''.join(lines[-40:]))
        summary = json.loads((out / 'summary.json').read_text())
    rss = {}
    for (role, _pid), mb in peaks.items():
        rss[role] = max(rss.get(role, 0.0), mb)
    if len(marks) >= 2 and marks[-1][0] > marks[0][0]:
        # steps per second between the simulator's first and last progress report (the first
        # plan and start-up left out)
        summary['steady_steps_per_s'] = ((marks[-1][0] - marks[0][0])
                                         / max(marks[-1][1] - marks[0][1], 1e-9))
    if cpu is not None and len(marks) >= 2:
        (step_a, _, cpu_a), (step_b, _, cpu_b) = marks[0], marks[-1]
        for key, seconds in cpu_b.items():
            if key in cpu_a and step_b > step_a:
                cpu.setdefault(key[0], []).append((seconds - cpu_a[key]) / (step_b - step_a))
    return summary, rss


def warm_up():
    """Numba compiles once into its on-disk cache; keep that out of the figures."""
    run_system(250, 'guidance', 3, 1, 'lockstep', ('--no-record',))
