"""Process supervision (uam_tools.processes) with plain child processes, no ROS: restarts,
stalls, shutdown order, orphans after the supervisor dies, a console that stops reading.
"""

import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from uam_tools import launcher
from uam_tools.processes import process_state, ProcessGroup, ProcessSpec

PY = sys.executable


def alive(pid):
    """Whether ``pid`` runs (a zombie does not count)."""
    state = process_state(pid)
    return state is not None and state != 'Z'


def wait_for(predicate, timeout_s=20.0, poll_s=0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


class Lines:
    """A log stream that keeps the lines."""

    def __init__(self):
        self.text = ''

    def write(self, text):
        self.text += text

    def flush(self):
        pass


def test_a_crashing_process_is_restarted_and_its_outage_kept(tmp_path):
    marker = tmp_path / 'ran-once'
    # Dies with exit 3 the first time, then runs until the end of the group.
    flaky = ProcessSpec('flaky', [PY, '-c', textwrap.dedent(f"""
        import pathlib, sys, time
        marker = pathlib.Path({str(marker)!r})
        if not marker.exists():
            marker.write_text('x')
            sys.exit(3)
        time.sleep(60)""")], restart='on-failure')
    main = ProcessSpec('main', [PY, '-c', 'import time; time.sleep(3)'], until_exit=True)
    log = Lines()
    group = ProcessGroup([flaky, main], log_stream=log, log_dir=tmp_path / 'logs')
    try:
        group.start()
        assert group.wait(timeout_s=30) == 'done'
    finally:
        group.stop(grace_s=2.0)
    assert group.restarts() == {'flaky': 1}
    (outage,) = group.outages
    assert outage['process'] == 'flaky' and outage['returncode'] == 3
    assert outage['new_pid'] != outage['pid'] and outage['down_s'] < 1.0
    assert 'restarting it' in log.text and 'restarted as pid' in log.text
    assert '---- restart 1 ----' in (tmp_path / 'logs' / 'flaky.log').read_text()


def test_without_restart_a_failure_ends_the_wait():
    dies = ProcessSpec('dies', [PY, '-c', 'import os, signal; os.kill(os.getpid(), 9)'])
    main = ProcessSpec('main', [PY, '-c', 'import time; time.sleep(60)'], until_exit=True)
    log = Lines()
    group = ProcessGroup([dies, main], log_stream=log)
    try:
        group.start()
        assert group.wait(timeout_s=30) == 'failed'
    finally:
        group.stop(grace_s=2.0)
    assert group.outages[0]['signal'] == 'SIGKILL'
    assert 'not restarted (restart policy never)' in log.text


def test_restarts_are_bounded():
    dies = ProcessSpec('dies', [PY, '-c', 'raise SystemExit(1)'], restart='on-failure',
                       max_restarts=2)
    main = ProcessSpec('main', [PY, '-c', 'import time; time.sleep(60)'], until_exit=True)
    group = ProcessGroup([dies, main], log_stream=Lines())
    try:
        group.start()
        assert group.wait(timeout_s=30) == 'failed'
    finally:
        group.stop(grace_s=2.0)
    assert group.restarts() == {'dies': 2} and len(group.outages) == 3


def test_a_stopped_process_is_reported_once_per_stall():
    sleeper = ProcessSpec('sleeper', [PY, '-c', 'import time; time.sleep(60)'])
    log = Lines()
    group = ProcessGroup([sleeper], log_stream=log)
    try:
        group.start()
        pid = group.procs['sleeper'].pid
        for stall in range(1, 3):
            os.kill(pid, signal.SIGSTOP)
            assert wait_for(lambda n=stall: group.supervise_once() is None
                            and log.text.count('is stopped') == n, 10)
            time.sleep(0.5)
            group.supervise_once()
            os.kill(pid, signal.SIGCONT)
            assert wait_for(lambda: group.supervise_once() is None
                            and group.stalls[-1]['stopped_s'] is not None, 10)
    finally:
        group.stop(grace_s=2.0)
    time.sleep(0.5)         # the console thread writes asynchronously
    assert len(group.stalls) == 2 and log.text.count('is stopped (state T') == 2
    assert all(s['stopped_s'] >= 1.0 for s in group.stalls)
    assert log.text.count('resumed after being stopped') == 2


def test_stop_goes_tier_by_tier_and_escalates_to_sigkill(tmp_path):
    order = tmp_path / 'order'
    # 'stubborn' ignores SIGINT and SIGTERM: only SIGKILL ends it.
    stubborn = ProcessSpec('stubborn', [PY, '-c', textwrap.dedent("""
        import signal, time
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print('ready', flush=True)
        time.sleep(60)""")], grace_s=0.5)
    last = ProcessSpec('last', [PY, '-c', textwrap.dedent(f"""
        import time
        try:
            time.sleep(60)
        except KeyboardInterrupt:
            open({str(order)!r}, 'a').write('last\\n')""")], stop_tier=1)
    log = Lines()
    group = ProcessGroup([last, stubborn], log_stream=log)
    group.start()
    assert wait_for(lambda: 'ready' in log.text)
    started = time.monotonic()
    group.stop()
    took = time.monotonic() - started
    codes = group.returncodes()
    assert codes['stubborn'] == -signal.SIGKILL
    assert codes['last'] == 0 and order.read_text() == 'last\n'
    assert [e['signal'] for e in group.escalations] == ['SIGTERM', 'SIGKILL']
    assert took < 10.0


def test_a_finished_run_stands_when_only_a_node_other_than_sim_and_recorder_needed_killing():
    """The launcher's rule for the end of a run: a node stuck when a finished run is stopped
    (a user's guidance ignoring SIGINT, ours in the middleware's teardown) is killed and named,
    and the run stands; never for the simulator or the recorder, nor for a run that did not
    finish.
    """
    stuck = textwrap.dedent("""
        import signal, time
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print('ready', flush=True)
        time.sleep(60)""")
    clean = textwrap.dedent("""
        import time
        try:
            print('ready', flush=True)     # SIGINT from here on is a clean stop
            time.sleep(60)
        except KeyboardInterrupt:
            pass""")
    log = Lines()
    group = ProcessGroup([ProcessSpec('guidance', [PY, '-c', stuck], grace_s=0.5),
                          ProcessSpec('recorder', [PY, '-c', stuck], grace_s=0.5),
                          ProcessSpec('avoid0', [PY, '-c', clean], grace_s=0.5)],
                         log_stream=log)
    group.start()
    assert wait_for(lambda: log.text.count('ready') == 3)
    group.stop()
    codes = group.returncodes()
    assert codes['guidance'] == codes['recorder'] == -signal.SIGTERM and codes['avoid0'] == 0
    assert launcher.killed_after_finish('done', codes, group.escalations) == ['guidance']
    assert launcher.killed_after_finish('interrupted', codes, group.escalations) == []
    assert launcher.killed_after_finish('timeout', codes, group.escalations) == []
    assert launcher.killed_after_finish('done', {**codes, 'avoid0': -signal.SIGKILL},
                               group.escalations) == ['guidance']      # not in the stop
    assert launcher.killed_after_finish('done', {'sim': -signal.SIGKILL},
                               [{'signal': 'SIGKILL', 'processes': 'sim'}]) == []


def test_a_console_that_stops_reading_blocks_no_child(tmp_path):
    """The launcher's stdout is a pipe nobody reads: children still run, logs still written."""
    read_end, write_end = os.pipe()
    console = os.fdopen(write_end, 'w')
    chatty = ProcessSpec('chatty', [PY, '-c', 'for i in range(200000): print("x" * 100, i)'],
                         until_exit=True)
    group = ProcessGroup([chatty], log_stream=console, log_dir=tmp_path)
    try:
        group.start()
        assert group.wait(timeout_s=60) == 'done'       # 20 MB through a 64 kB pipe
    finally:
        group.stop(grace_s=1.0)
        os.close(read_end)
    assert (tmp_path / 'chatty.log').read_text().count('\n') == 200000


SUPERVISOR = textwrap.dedent("""
    import sys, time
    from uam_tools.processes import ProcessGroup, ProcessSpec
    specs = [ProcessSpec(f'child{i}', [sys.executable, '-c', 'import time; time.sleep(120)'])
             for i in range(2)]
    # one that ignores SIGTERM: only the watchdog's SIGKILL ends it
    specs.append(ProcessSpec('stubborn', [sys.executable, '-c',
        'import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(120)']))
    group = ProcessGroup(specs, watchdog_grace_s=2.0)
    group.start()
    print(' '.join(str(p.pid) for p in group.procs.values()), flush=True)
    time.sleep(120)
""")


def test_no_child_outlives_a_killed_supervisor():
    supervisor = subprocess.Popen([PY, '-c', SUPERVISOR], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in supervisor.stdout.readline().split()]
        assert len(pids) == 3 and all(alive(p) for p in pids)
        supervisor.kill()
        supervisor.wait(timeout=10)
        # SIGTERM from the kernel (parent-death signal) at once, SIGKILL from the watchdog
        assert wait_for(lambda: not any(alive(p) for p in pids), 15), \
            [p for p in pids if alive(p)]
    finally:
        if supervisor.poll() is None:
            supervisor.kill()


def test_run_directories_are_created_exclusively(tmp_path):
    first = launcher.create_run_dir(tmp_path / 'runs', 'default-guidance-s1-20250101T000000Z')
    second = launcher.create_run_dir(tmp_path / 'runs', 'default-guidance-s1-20250101T000000Z')
    third = launcher.create_run_dir(tmp_path / 'runs', 'default-guidance-s1-20250101T000000Z')
    assert first.name == 'default-guidance-s1-20250101T000000Z'
    assert second.name.endswith('-2') and third.name.endswith('-3')
    assert all(p.is_dir() for p in (first, second, third))


class Args:
    def __init__(self, domain=None):
        self.domain = domain


def test_an_explicit_domain_wins_else_one_is_reserved():
    assert launcher.choose_domain(Args(7), {'ROS_DOMAIN_ID': '9'})[:2] == (7, '--domain')
    assert launcher.choose_domain(Args(), {'ROS_DOMAIN_ID': '9'})[:2] == (9, 'ROS_DOMAIN_ID')
    domain_id, source, reservation = launcher.choose_domain(Args(), {})
    try:
        assert source == 'reserved' and 1 <= domain_id <= 100
        other_id, _, other = launcher.choose_domain(Args(), {})
        other.release()
        assert other_id != domain_id        # held for the whole run
    finally:
        reservation.release()
    for bad in ('x', '300', '-1'):
        with pytest.raises(ValueError, match='domain id'):
            launcher.choose_domain(Args(), {'ROS_DOMAIN_ID': bad})


@pytest.mark.parametrize('values,expected', [
    ([], {'recorder': 'on-failure', 'guidance': 'on-failure', 'avoid0': 'on-failure',
          'avoid1': 'on-failure'}),
    (['never'], {'recorder': 'never', 'guidance': 'never', 'avoid0': 'never',
                 'avoid1': 'never'}),
    (['hosts=never', 'avoid1=on-failure'], {'recorder': 'on-failure', 'guidance': 'on-failure',
                                            'avoid0': 'never', 'avoid1': 'on-failure'}),
])
def test_restart_policies_per_role(values, expected):
    assert launcher.restart_policies(values, 2) == expected


@pytest.mark.parametrize('value,message', [('sometimes', 'policy'), ('sim=on-failure', 'never'),
                                           ('avoid7=never', 'unknown role')])
def test_bad_restart_policies_are_refused(value, message):
    with pytest.raises(ValueError, match=message):
        launcher.restart_policies([value], 2)


def test_process_state_reads_proc():
    assert process_state(os.getpid()) in ('R', 'S')
    assert process_state(2 ** 22 + 12345) is None
    assert pathlib.Path('/proc/self/stat').exists()
