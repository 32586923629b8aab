"""Shared by system-lockstep and system-realtime: run the launcher, sample each process's RSS."""

import json
import os
import pathlib
import subprocess
import sys
import tempfile
import threading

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


def _sample(pid, peaks, stop, cpu=None):
    """Peak VmRSS [MB] per role over the launcher's process tree (and, into ``cpu``, the latest
    user + system CPU time [s] of every process).
    """
    tick = os.sysconf('SC_CLK_TCK')
    while not stop.is_set():
        for child in _children(pid):
            try:
                cmdline = pathlib.Path(f'/proc/{child}/cmdline').read_bytes().replace(b'\0', b' ')
                status = pathlib.Path(f'/proc/{child}/status').read_text()
                stat = pathlib.Path(f'/proc/{child}/stat').read_text()
            except OSError:
                continue
            rss = [line for line in status.splitlines() if line.startswith('VmRSS:')]
            if not rss:
                continue
            mb = int(rss[0].split()[1]) / 1024
            fields = stat.rsplit(')', 1)[1].split()
            cpu_s = (int(fields[11]) + int(fields[12])) / tick      # utime + stime
            for role, needle in ROLES:
                if needle.encode() in cmdline:
                    key = (role, child)
                    peaks[key] = max(peaks.get(key, 0.0), mb)
                    if cpu is not None:
                        cpu[key] = cpu_s
        stop.wait(0.5)


def run_system(n_aircraft, strategy, steps, hosts, mode, extra_args=(), scenario_data=None,
               cpu=None):
    """One launcher run; returns (summary.json of the sim, {role: max RSS over its processes}).

    Args:
        scenario_data: a scenario dictionary instead of sim-batch's (n_aircraft is then only a
            label).
        cpu: a dict that receives {role: [CPU seconds of each process of that role]}.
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
        peaks, stop, cpu_by_process = {}, threading.Event(), {}
        sampler = threading.Thread(target=_sample, args=(launcher.pid, peaks, stop,
                                                         cpu_by_process), daemon=True)
        sampler.start()
        lines = []
        for line in launcher.stdout:
            lines.append(line)
            if 'steps/s' in line and '[sim]' in line:
                print('  ' + line.rstrip()[-110:], file=sys.stderr)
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
    if cpu is not None:
        for (role, _pid), seconds in cpu_by_process.items():
            cpu.setdefault(role, []).append(seconds)
    return summary, rss


def warm_up():
    """Numba compiles once into its on-disk cache; keep that out of the figures."""
    run_system(250, 'guidance', 3, 1, 'lockstep', ('--no-record',))
