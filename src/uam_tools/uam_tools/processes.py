"""Start and supervise a group of real OS processes: logs, restarts, stalls, clean shutdown.

No rclpy: the launcher uses this to start the ROS 2 nodes as separate processes (there is no
``ros2 launch`` on a PyPI install of ROS 2).

- **Logs.** Each process's stdout and stderr are read line by line by one thread per process,
  written to ``<log_dir>/<name>.log`` (when given) and shown on the console with a ``[name]``
  prefix. Console output goes through a bounded queue drained by its own thread: a console that
  stops reading (a full pipe, a closed terminal) never blocks a child, nor the supervision loop;
  lines the console could not take are counted and stay in the log files.
- **No child outlives the group.** Each child leads its own process group and asks the kernel
  for SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``), so a ``kill -9`` of the
  supervising process stops every node the way SIGTERM does (cleanly: the recorder finishes its
  file). A watchdog process (its own session, reading a pipe from the supervisor) then sends
  SIGTERM and, after a grace period, SIGKILL to every process group still alive: that covers a
  child that ignores SIGTERM and a child's own children.
- **Supervision.** ``restart='on-failure'`` restarts a process that exits non-zero (a crash, a
  ``kill -9``) from the supervision loop, at once the first time and with a doubling back-off
  when it keeps dying young, up to ``max_restarts`` times; every outage is kept in
  ``outages``. A process stopped by SIGSTOP (state ``T`` in ``/proc``) is reported once per
  stall, with its length when it resumes (``stalls``).
- **Shutdown.** ``stop()`` stops the processes tier by tier (``stop_tier``: the recorder last,
  so it records everything the others published), each with SIGINT, then SIGTERM, then SIGKILL
  after grace periods; ``request_stop()`` (from a signal handler) ends ``wait()``, and a second
  request skips the grace periods.
"""

from collections.abc import Callable
import ctypes
import dataclasses
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from typing import Any, TextIO

PR_SET_PDEATHSIG = 1            # linux/prctl.h
STALL_WARN_S = 1.0              # report a stopped process after this long in state T
YOUNG_DEATH_S = 10.0            # a process dying sooner than this after its start backs off
RESTART_BACKOFF_S = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
CONSOLE_QUEUE_LINES = 10000


@dataclasses.dataclass
class ProcessSpec:
    """One process of a group.

    Attributes:
        name: prefix of its log lines, e.g. ``'sim'``.
        argv: command line; argv[0] an executable path.
        required: its failure (non-zero exit) fails the group (unless it is restarted).
        until_exit: the group is finished when every ``until_exit`` process has exited.
        env: extra environment variables.
        restart: ``'never'`` or ``'on-failure'`` (restart it when it exits non-zero).
        max_restarts: at most this many restarts; then its failure fails the group.
        restart_argv: argv of restart number n (1, 2, ...); default ``argv``.
        stop_tier: ``stop()`` stops lower tiers first (the recorder is stopped last).
        grace_s: wall seconds between SIGINT and SIGTERM at ``stop()``.
    """

    name: str
    argv: list
    required: bool = True
    until_exit: bool = False
    env: dict = dataclasses.field(default_factory=dict)
    restart: str = 'never'
    max_restarts: int = 5
    restart_argv: Callable[[int], list] | None = None
    stop_tier: int = 0
    grace_s: float = 10.0

    def __post_init__(self):
        if self.restart not in ('never', 'on-failure'):
            raise ValueError(f'{self.name}: restart must be never or on-failure, '
                             f'got {self.restart!r}')


def signal_name(returncode: int | None) -> str | None:
    """'SIGKILL' for a return code -9 (killed by a signal), else None."""
    if returncode is None or returncode >= 0:
        return None
    try:
        return signal.Signals(-returncode).name
    except ValueError:
        return f'signal {-returncode}'


def describe_exit(returncode: int | None) -> str:
    """'exit 1', 'killed by SIGKILL', ..."""
    name = signal_name(returncode)
    return f'killed by {name}' if name else f'exit {returncode}'


def process_state(pid: int) -> str | None:
    """The state letter of /proc/<pid>/stat ('R', 'S', 'T' stopped, 'Z', ...); None if gone."""
    try:
        with open(f'/proc/{pid}/stat', encoding='ascii', errors='replace') as stat:
            text = stat.read()
    except OSError:
        return None
    # 'pid (comm) S ...': comm may contain spaces and parentheses; the state follows the last ')'
    tail = text.rpartition(')')[2].split()
    return tail[0] if tail else None


_LIBC: Any = None


def _child_preexec(sig: int, parent_pid: int) -> Callable[[], None]:
    """preexec_fn for Popen: the kernel sends ``sig`` to the child when its parent dies; the
    child's SIGINT is the default again (a launcher started in the background of a script runs
    with SIGINT ignored, which its children would inherit, so stop()'s SIGINT would not reach
    them).
    """
    global _LIBC
    if _LIBC is None:
        _LIBC = ctypes.CDLL(None, use_errno=True)      # resolved before any fork
    prctl = _LIBC.prctl
    set_disposition = _LIBC.signal

    def preexec() -> None:
        set_disposition(signal.SIGINT, 0)      # SIG_DFL
        prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0)
        if os.getppid() != parent_pid:      # the parent died before prctl took effect
            os.kill(os.getpid(), sig)
    return preexec


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


class _Console:
    """Lines to a text stream from one thread, through a bounded queue (never blocks a caller)."""

    def __init__(self, stream: TextIO):
        self.stream = stream
        self.dropped = 0
        self.broken = False
        self._queue: queue.Queue = queue.Queue(maxsize=CONSOLE_QUEUE_LINES)
        self._thread = threading.Thread(target=self._run, name='console', daemon=True)
        self._thread.start()

    def put(self, line: str) -> None:
        try:
            self._queue.put_nowait(line)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while True:
            line = self._queue.get()
            if line is None:
                return
            if self.broken:
                continue
            try:
                self.stream.write(line + '\n')
                self.stream.flush()
            except (OSError, ValueError):
                self.broken = True      # closed terminal or pipe: keep draining, show nothing

    def close(self, timeout_s: float = 2.0) -> None:
        try:
            self._queue.put(None, timeout=timeout_s)
        except queue.Full:
            return
        self._thread.join(timeout=timeout_s)


class _Watchdog:
    """A separate process that stops every process group still alive once we are gone."""

    def __init__(self, grace_s: float):
        self.proc: subprocess.Popen | None = None
        try:
            self.proc = subprocess.Popen(
                [sys.executable, '-m', 'uam_tools.processes', '--watchdog', str(grace_s)],
                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, start_new_session=True,
                text=True)
        except OSError as error:
            print(f'[launcher] no watchdog process ({error}); the parent-death signal alone '
                  'stops the children if this process dies', file=sys.stderr)

    def send(self, line: str) -> None:
        if self.proc is None or self.proc.stdin is None:
            return
        try:
            self.proc.stdin.write(line + '\n')
            self.proc.stdin.flush()
        except (OSError, ValueError):
            self.proc = None

    def close(self) -> None:
        if self.proc is None:
            return
        self.send('done')
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()
            self.proc.wait(timeout=5.0)
        except (OSError, ValueError, subprocess.TimeoutExpired):
            pass


def watchdog_main(grace_s: float) -> int:
    """The watchdog: read 'add PGID' / 'forget PGID' / 'done' lines; at EOF stop what is left.

    Runs in its own session (terminal signals do not reach it). EOF on stdin means the
    supervisor is gone; 'done' first means it stopped everything itself.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    groups: set[int] = set()
    clean = False
    for line in sys.stdin:
        command, _, value = line.strip().partition(' ')
        if command == 'add':
            groups.add(int(value))
        elif command == 'forget':
            groups.discard(int(value))
        elif command == 'done':
            clean = True
    alive = sorted(g for g in groups if _group_alive(g))
    if not alive:
        return 0
    if not clean:
        print(f'[watchdog] the launcher is gone; stopping process groups {alive}',
              file=sys.stderr, flush=True)
    for pgid in alive:
        _signal_group(pgid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline and any(_group_alive(g) for g in alive):
        time.sleep(0.1)
    survivors = [g for g in alive if _group_alive(g)]
    for pgid in survivors:
        _signal_group(pgid, signal.SIGKILL)
    if survivors:
        print(f'[watchdog] process groups {survivors} needed SIGKILL', file=sys.stderr,
              flush=True)
    return 0


class _Running:
    """One process of the group and its history."""

    def __init__(self, spec: ProcessSpec, index: int):
        self.spec = spec
        self.index = index
        self.proc: subprocess.Popen | None = None
        self.started = 0.0             # monotonic
        self.restarts = 0
        self.restart_due: float | None = None      # monotonic time of a pending restart
        self.handled_exit = False      # its exit was seen by the supervision loop
        self.stopped_since: float | None = None
        self.stall_reported = False
        self.log_file: TextIO | None = None


class ProcessGroup:
    """A set of processes started together, supervised, and stopped together."""

    def __init__(self, specs, log_stream=None, colour=None, log_dir=None,
                 watchdog_grace_s: float = 10.0):
        self.specs = list(specs)
        self.log_stream = log_stream or sys.stdout
        try:
            tty = self.log_stream.isatty()
        except (AttributeError, ValueError):
            tty = False
        self.colour = tty if colour is None else colour
        self.log_dir = None if log_dir is None else os.fspath(log_dir)
        self.watchdog_grace_s = watchdog_grace_s
        self.procs: dict[str, subprocess.Popen] = {}
        self.outages: list[dict] = []
        self.stalls: list[dict] = []
        self.escalations: list[dict] = []
        self.stop_signal: str | None = None
        self.stop_s: float | None = None        # how long stop() took to end every process
        self._running = {spec.name: _Running(spec, i) for i, spec in enumerate(self.specs)}
        self._threads: list[threading.Thread] = []
        self._log_lock = threading.Lock()
        self._stop_requests = 0
        self._console: _Console | None = None
        self._watchdog: _Watchdog | None = None
        self._t0 = time.monotonic()

    # -- output ----------------------------------------------------------------------------
    def say(self, text: str) -> None:
        """A line of the supervisor itself, ``[launcher] ...``, through the console queue."""
        line = f'[launcher] {text}'
        if self._console is not None:
            self._console.put(line)
        else:
            print(line, file=self.log_stream, flush=True)

    def _pump(self, running: _Running, stream, log_file: TextIO | None) -> None:
        prefix = f'[{running.spec.name}] '
        if self.colour:
            prefix = f'\033[{31 + running.index % 6}m{prefix}\033[0m'
        for raw in iter(stream.readline, b''):
            line = raw.decode('utf-8', 'replace').rstrip('\n')
            if log_file is not None:
                try:
                    log_file.write(line + '\n')
                    log_file.flush()
                except (OSError, ValueError):
                    log_file = None
            if self._console is not None:
                self._console.put(prefix + line)
        stream.close()

    # -- starting --------------------------------------------------------------------------
    def start(self):
        if self._console is None:
            self._console = _Console(self.log_stream)
        if self._watchdog is None:
            self._watchdog = _Watchdog(self.watchdog_grace_s)
        if self.log_dir is not None:
            os.makedirs(self.log_dir, exist_ok=True)
        for running in self._running.values():
            self._spawn(running)

    def _spawn(self, running: _Running) -> None:
        spec = running.spec
        argv = spec.argv
        if running.restarts and spec.restart_argv is not None:
            argv = spec.restart_argv(running.restarts)
        env = dict(os.environ, PYTHONUNBUFFERED='1', **spec.env)
        if self.log_dir is not None and running.log_file is None:
            running.log_file = open(os.path.join(self.log_dir, f'{spec.name}.log'), 'a',
                                    encoding='utf-8')
        if running.log_file is not None and running.restarts:
            running.log_file.write(f'---- restart {running.restarts} ----\n')
            running.log_file.flush()
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env, start_new_session=True,
                                preexec_fn=_child_preexec(signal.SIGTERM, os.getpid()))
        running.proc = proc
        running.started = time.monotonic()
        running.handled_exit = False
        running.stopped_since = None
        running.stall_reported = False
        self.procs[spec.name] = proc
        if self._watchdog is not None:
            self._watchdog.send(f'add {proc.pid}')
        thread = threading.Thread(target=self._pump, args=(running, proc.stdout,
                                                           running.log_file),
                                  name=f'pump-{spec.name}', daemon=True)
        thread.start()
        self._threads.append(thread)

    # -- state -----------------------------------------------------------------------------
    def poll(self):
        """Return {name: returncode or None}."""
        return {name: proc.poll() for name, proc in self.procs.items()}

    def failed(self):
        """Names of required processes that exited non-zero and are not being restarted."""
        out = []
        for running in self._running.values():
            proc = running.proc
            if proc is None or not running.spec.required:
                continue
            code = proc.poll()
            if code not in (None, 0) and running.restart_due is None:
                out.append(running.spec.name)
        return out

    def now_s(self) -> float:
        """Wall seconds since the group was created."""
        return time.monotonic() - self._t0

    def request_stop(self, reason: str = 'interrupted') -> None:
        """End ``wait()`` (safe from a signal handler); a second request skips grace periods."""
        self._stop_requests += 1
        if self.stop_signal is None:
            self.stop_signal = reason

    # -- supervision -----------------------------------------------------------------------
    def _on_exit(self, running: _Running, code: int) -> str | None:
        """A process exited on its own; restart it or say the group failed."""
        running.handled_exit = True
        spec = running.spec
        proc = running.proc
        assert proc is not None
        if self._watchdog is not None:
            self._watchdog.send(f'forget {proc.pid}')
        _signal_group(proc.pid, signal.SIGKILL)        # whatever it left behind
        if code == 0 or spec.until_exit:
            return None
        lived_s = time.monotonic() - running.started
        outage = {'process': spec.name, 'pid': proc.pid, 'returncode': code,
                  'signal': signal_name(code), 'died_s': round(self.now_s(), 3),
                  'died_unix_ns': time.time_ns(), 'lived_s': round(lived_s, 3),
                  'restarted_s': None, 'restarted_unix_ns': None, 'new_pid': None}
        self.outages.append(outage)
        if spec.restart != 'on-failure' or running.restarts >= spec.max_restarts:
            why = ('restart policy never' if spec.restart != 'on-failure'
                   else f'{spec.max_restarts} restarts used')
            self.say(f'{spec.name} (pid {proc.pid}) {describe_exit(code)} after '
                     f'{lived_s:.1f} s; not restarted ({why})')
            return 'failed' if spec.required else None
        young = lived_s < YOUNG_DEATH_S
        step = min(running.restarts, len(RESTART_BACKOFF_S) - 1) if young else 0
        delay = RESTART_BACKOFF_S[step]
        running.restart_due = time.monotonic() + delay
        self.say(f'{spec.name} (pid {proc.pid}) {describe_exit(code)} after {lived_s:.1f} s; '
                 f'restarting it{f" in {delay:.1f} s" if delay else ""} '
                 f'(restart {running.restarts + 1} of at most {spec.max_restarts})')
        return None

    def _restart(self, running: _Running) -> None:
        running.restart_due = None
        running.restarts += 1
        self._spawn(running)
        outage = next(o for o in reversed(self.outages) if o['process'] == running.spec.name)
        assert running.proc is not None
        outage.update(restarted_s=round(self.now_s(), 3), restarted_unix_ns=time.time_ns(),
                      new_pid=running.proc.pid,
                      down_s=round(self.now_s() - outage['died_s'], 3))
        self.say(f'{running.spec.name} restarted as pid {running.proc.pid}, '
                 f'{outage["down_s"]:.1f} s after it died')

    def _check_stall(self, running: _Running) -> None:
        proc = running.proc
        assert proc is not None
        state = process_state(proc.pid)
        now = time.monotonic()
        if state in ('T', 't'):
            if running.stopped_since is None:
                running.stopped_since = now
                self.stalls.append({'process': running.spec.name, 'pid': proc.pid,
                                    'since_s': round(self.now_s(), 3),
                                    'since_unix_ns': time.time_ns(), 'stopped_s': None})
            elif not running.stall_reported and now - running.stopped_since >= STALL_WARN_S:
                running.stall_reported = True
                self.say(f'warning: {running.spec.name} (pid {proc.pid}) is stopped (state '
                         f'{state}, e.g. SIGSTOP) since {now - running.stopped_since:.1f} s: '
                         'it answers nothing until it gets SIGCONT')
        elif running.stopped_since is not None:
            stopped_s = now - running.stopped_since
            stall = next(s for s in reversed(self.stalls) if s['process'] == running.spec.name)
            stall.update(stopped_s=round(stopped_s, 3), resumed_unix_ns=time.time_ns())
            if running.stall_reported:
                self.say(f'{running.spec.name} (pid {proc.pid}) resumed after being stopped '
                         f'for {stopped_s:.1f} s')
            running.stopped_since = None
            running.stall_reported = False

    def supervise_once(self) -> str | None:
        """One pass of supervision: exits, restarts due, stalls. Returns 'failed' or None."""
        outcome = None
        for running in self._running.values():
            proc = running.proc
            if proc is None:
                continue
            if running.restart_due is not None:
                if time.monotonic() >= running.restart_due:
                    self._restart(running)
                continue
            code = proc.poll()
            if code is None:
                self._check_stall(running)
            elif not running.handled_exit:
                if self._on_exit(running, code) == 'failed':
                    outcome = 'failed'
        return outcome

    def wait(self, timeout_s=None, poll_s=0.1):
        """Supervise until every until_exit process has exited, a required process failed for
        good, a stop was requested, or the timeout passed.

        Returns:
            'done', 'failed', 'interrupted' or 'timeout'.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        waiting_for = [r for r in self._running.values() if r.spec.until_exit]
        while True:
            if self._stop_requests:
                return 'interrupted'
            if self.supervise_once() == 'failed' or self.failed():
                return 'failed'
            if waiting_for and all(r.proc is not None and r.proc.poll() is not None
                                   for r in waiting_for):
                return 'done'
            if deadline is not None and time.monotonic() > deadline:
                return 'timeout'
            time.sleep(poll_s)

    # -- stopping --------------------------------------------------------------------------
    def _wait_exit(self, procs, wait_s: float, hurry_at: int) -> None:
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and any(p.poll() is None for p in procs):
            if self._stop_requests > hurry_at:
                return
            time.sleep(0.05)

    def stop(self, grace_s: float | None = None):
        """Stop every process still running, tier by tier: SIGINT, then SIGTERM, then SIGKILL.

        Args:
            grace_s: seconds between SIGINT and SIGTERM; default each spec's ``grace_s``.
        """
        hurry_at = self._stop_requests
        stop_started = time.monotonic()
        for running in self._running.values():
            running.restart_due = None          # no restart during shutdown
        for tier in sorted({r.spec.stop_tier for r in self._running.values()}):
            members = [r for r in self._running.values()
                       if r.spec.stop_tier == tier and r.proc is not None]
            wait_int = max((r.spec.grace_s if grace_s is None else grace_s) for r in members) \
                if members else 0.0
            prev, wait_s_prev = signal.SIGINT, wait_int
            for sig, wait_s in ((signal.SIGINT, wait_int), (signal.SIGTERM, 3.0),
                                (signal.SIGKILL, 2.0)):
                alive = [r for r in members if r.proc is not None and r.proc.poll() is None]
                if not alive:
                    break
                if sig != signal.SIGINT:
                    names = ', '.join(r.spec.name for r in alive)
                    self.escalations.append({'signal': sig.name, 'processes': names})
                    self.say(f'{names} still running {wait_s_prev:.0f} s after '
                             f'{prev.name}: sending {sig.name}')
                for r in alive:
                    assert r.proc is not None
                    _signal_group(r.proc.pid, sig)
                self._wait_exit([r.proc for r in alive], wait_s,
                                hurry_at if sig == signal.SIGINT else 1 << 30)
                prev, wait_s_prev = sig, wait_s
        for running in self._running.values():
            if running.proc is not None and not running.handled_exit:
                # Exited just now: its process group id cannot have been reused yet.
                running.proc.poll()
                running.handled_exit = True
                _signal_group(running.proc.pid, signal.SIGKILL)     # leftover children
                if self._watchdog is not None:
                    self._watchdog.send(f'forget {running.proc.pid}')
        self.stop_s = round(time.monotonic() - stop_started, 3)
        for thread in self._threads:
            thread.join(timeout=2.0)
        for running in self._running.values():
            if running.log_file is not None:
                running.log_file.close()
                running.log_file = None
        if self._watchdog is not None:
            self._watchdog.close()
            self._watchdog = None
        if self._console is not None:
            console = self._console
            self._console = None
            console.close()
            if console.dropped:
                print(f'[launcher] {console.dropped} log lines were not shown (the console '
                      f'did not keep up){"; see " + self.log_dir if self.log_dir else ""}',
                      file=sys.stderr, flush=True)

    def returncodes(self):
        return {name: proc.returncode for name, proc in self.procs.items()}

    def restarts(self) -> dict[str, int]:
        """{name: number of restarts} of the processes that were restarted."""
        return {n: r.restarts for n, r in self._running.items() if r.restarts}

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
        return False


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) == 2 and args[0] == '--watchdog':
        return watchdog_main(float(args[1]))
    print('usage: python -m uam_tools.processes --watchdog GRACE_S', file=sys.stderr)
    return 2


if __name__ == '__main__':
    sys.exit(main())
