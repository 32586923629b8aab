"""Process faults of a real ``uam run``, one record each: what it cost and how it ended.

The figures of docs/reliability.md: each fault is injected once into the default scenario (a
lock-step run unless said otherwise) and the launcher's record (launcher.json), the simulator's
summary and the recording give the figures. The test that asserts each outcome is named in
docs/reliability.md; this only measures.
"""

import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from uam_tools.domains import reserved_domain

NAME = 'faults-process'
DESCRIPTION = ('process faults of uam run (launcher signals, kill -9 of a host, guidance or the '
               'recorder, SIGSTOP of a host, two runs at once): outage, steps, misses, '
               'equality with the batch runner')
ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'


def _children(pid):
    out = {}
    for task in pathlib.Path(f'/proc/{pid}/task').iterdir():
        for child in (task / 'children').read_text().split():
            try:
                out[int(child)] = pathlib.Path(f'/proc/{child}/cmdline').read_bytes()
            except OSError:
                pass
    return out


def _running(pid):
    try:
        state = pathlib.Path(f'/proc/{pid}/stat').read_text().rpartition(')')[2].split()[0]
    except OSError:
        return False
    return state != 'Z'


class _Lines:
    def __init__(self, proc):
        self.lines = []
        threading.Thread(target=self._read, args=(proc.stdout,), daemon=True).start()

    def _read(self, stream):
        for line in stream:
            self.lines.append(line)

    def wait_for(self, needle, timeout_s=180):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(needle in line for line in self.lines):
                return
            time.sleep(0.05)
        raise RuntimeError(f'never saw {needle!r}:\n' + ''.join(self.lines[-30:]))


def _launch(env, out_dir, *args, scenario=SCENARIO):
    command = [sys.executable, '-m', 'uam_tools.cli', 'run', str(scenario), '--out',
               str(out_dir), '--timeout', '400', *args]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    return proc, _Lines(proc)


def _sorted(series):
    order = np.lexsort((series['traj_id'], series['traj_step']))
    return (series['traj_step'][order], series['traj_id'][order],
            np.asarray(series['traj_pos'], dtype=np.float64)[order])


_REFERENCE = {}


def _equals_batch(out_dir):
    from uam_sim import batch
    if 'ref' not in _REFERENCE:
        _REFERENCE['ref'] = _sorted(batch.run(str(SCENARIO), out_dir=None,
                                              progress=False).timeseries)
    ref = _REFERENCE['ref']
    try:
        got = _sorted(np.load(out_dir / 'timeseries.npz'))
    except OSError:
        return False
    return (len(got[0]) == len(ref[0]) and bool((got[0] == ref[0]).all())
            and bool((got[1] == ref[1]).all()) and float(np.abs(got[2] - ref[2]).max()) < 1e-6)


def _summary(out_dir):
    path = out_dir / 'summary.json'
    return json.loads(path.read_text()) if path.is_file() else {}


def _launcher_signal(env, out_dir, sig):
    from uam_tools.recording import recording_info
    proc, lines = _launch(env, out_dir, '--mode', 'realtime', '--rate', '1')
    lines.wait_for('steps/s')
    kids = _children(proc.pid)
    sent = time.monotonic()
    proc.send_signal(sig)
    proc.wait(timeout=120)
    while any(_running(p) for p in kids) and time.monotonic() - sent < 30:
        time.sleep(0.02)
    gone_s = time.monotonic() - sent
    left = [p for p in kids if _running(p)]
    for pid in left:
        os.killpg(pid, signal.SIGKILL)
    info = recording_info(out_dir)
    return {'fault': f'{sig.name} to the launcher', 'exit': proc.returncode,
            'left_running': len(left), 'all_gone_s': round(gone_s, 2),
            'bag_complete': bool(info.complete),
            'traffic_recorded': info.topics['/uam/traffic'].message_count}


def _kill_child(env, out_dir, needle, label, *args, at_step=30, scenario=SCENARIO):
    proc, lines = _launch(env, out_dir, *args, scenario=scenario)
    _wait_recorded_step(out_dir, at_step)
    victim = next(pid for pid, cmd in _children(proc.pid).items() if needle.encode() in cmd)
    os.kill(victim, signal.SIGKILL)
    proc.wait(timeout=400)
    if proc.returncode != 0 and '--restart' not in args:
        print(''.join(lines.lines[-40:]), file=sys.stderr)
    info = json.loads((out_dir / 'launcher.json').read_text())
    outage = info['outages'][0] if info['outages'] else {}
    summary = _summary(out_dir)
    record = {'fault': label, 'exit': proc.returncode, 'restart_s': outage.get('down_s'),
              'heard_again_s': outage.get('back_after_s'), 'steps_open': outage.get('steps'),
              'deadline_misses': summary.get('deadline_misses'),
              'steps_at_deadline': summary.get('steps_at_deadline'),
              'trips': f'{summary.get("trips_completed")}/{summary.get("flights_scheduled")}'}
    if 'missed_steps' in outage:
        record['steps_not_recorded'] = outage['missed_steps']
    if scenario == SCENARIO and '--duration' not in args:
        record['equals_batch'] = _equals_batch(out_dir)
    return record


def _wait_recorded_step(out_dir, step, timeout_s=180):
    """Until the simulator has published traffic step ``step`` (it logs every 5 s, so watch
    the recording: the bag is flushed every second).
    """
    from uam_tools.recording import read_decoded
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            steps = [m.step for _t, _n, m in read_decoded(out_dir, topics=['/uam/traffic'],
                                                           allow_incomplete=True)]
        except Exception:           # noqa: BLE001 (a file being written: try again)
            steps = []
        if steps and max(steps) >= step:
            return
        time.sleep(0.2)
    raise RuntimeError(f'no traffic step {step} recorded')


def _stop_host(env, out_dir, stopped_s=20.0):
    proc, lines = _launch(env, out_dir, '--deadline', '5')
    _wait_recorded_step(out_dir, 30)
    host = next(pid for pid, cmd in _children(proc.pid).items()
                if b'avoidance_host_1' in cmd)
    os.kill(host, signal.SIGSTOP)
    time.sleep(stopped_s)
    os.kill(host, signal.SIGCONT)
    proc.wait(timeout=400)
    info = json.loads((out_dir / 'launcher.json').read_text())
    stall = info['stalls'][0] if info['stalls'] else {}
    summary = _summary(out_dir)
    text = ''.join(lines.lines)
    return {'fault': f'SIGSTOP of a host for {stopped_s:.0f} s (deadline 5 s)',
            'exit': proc.returncode, 'warned': 'is stopped (state T' in text,
            'heard_again_s': stall.get('back_after_s'), 'steps_open': stall.get('steps'),
            'deadline_misses': summary.get('deadline_misses'),
            'steps_at_deadline': summary.get('steps_at_deadline'),
            'trips': f'{summary.get("trips_completed")}/{summary.get("flights_scheduled")}'}


def _two_at_once(tmp):
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
    env.update(UAM_ROOT=str(tmp), PYTHONUNBUFFERED='1')
    started = time.monotonic()
    procs = [subprocess.Popen([sys.executable, '-m', 'uam_tools.cli', 'run', str(SCENARIO),
                               '--timeout', '300'], env=env, cwd=tmp, stdout=subprocess.DEVNULL,
                              stderr=subprocess.STDOUT) for _ in range(2)]
    codes = [p.wait(timeout=400) for p in procs]
    wall_s = time.monotonic() - started
    dirs = sorted((pathlib.Path(tmp) / 'runs').iterdir())
    domains = [json.loads((d / 'launcher.json').read_text())['domain_id'] for d in dirs]
    return {'fault': 'two uam run at once, default environment', 'exit': max(codes),
            'domains': '/'.join(map(str, domains)), 'run_dirs': len(set(dirs)),
            'equals_batch': all(_equals_batch(d) for d in dirs), 'wall_s': round(wall_s, 1)}


def run(quick):
    records = []
    with tempfile.TemporaryDirectory(prefix='uam-faults-') as tmp:
        tmp = pathlib.Path(tmp)

        def case(name, function, *args, **kwargs):
            print(f'faults-process: {name}', file=sys.stderr)
            with reserved_domain() as domain_id:
                env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                           ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
                records.append(function(env, tmp / name, *args, **kwargs))
        signals = (signal.SIGTERM,) if quick else (signal.SIGTERM, signal.SIGHUP, signal.SIGKILL)
        for sig in signals:
            case(f'launcher-{sig.name}', _launcher_signal, sig)
        case('host', _kill_child, 'avoidance_host_0', 'kill -9 of a host')
        case('host-never', _kill_child, 'avoidance_host_0', 'kill -9 of a host, --restart never',
             '--restart', 'never')
        if not quick:
            case('guidance', _kill_child, 'guidance_node', 'kill -9 of guidance (plus_2d, 600 s)',
                 '--duration', '600', scenario=ROOT / 'config' / 'scenarios' / 'plus_2d.yaml')
            case('recorder', _kill_child, 'uam_tools/recorder',
                 'kill -9 of the recorder (plus_2d_over_capacity)', at_step=150,
                 scenario=ROOT / 'config' / 'scenarios' / 'plus_2d_over_capacity.yaml')
            case('stop', _stop_host)
            print('faults-process: two runs at once', file=sys.stderr)
            (tmp / 'two').mkdir()
            records.append(_two_at_once(tmp / 'two'))
    return records
