"""Start and supervise a group of real OS processes: prefixed logs, clean shutdown, exit status.

No rclpy: the launcher uses this to start the ROS 2 nodes as separate processes (there is no
``ros2 launch`` on a PyPI install of ROS 2). Each process's stdout and stderr are streamed line
by line with a ``[name]`` prefix; Ctrl-C (SIGINT) or SIGTERM stops every process (SIGINT first,
then SIGTERM, then SIGKILL after grace periods); the group's status is non-zero if any process
that had to succeed failed.
"""

import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time


@dataclasses.dataclass
class ProcessSpec:
    """One process of a group.

    Attributes:
        name: prefix of its log lines, e.g. ``'sim'``.
        argv: command line; argv[0] an executable path.
        required: its failure (non-zero exit) fails the group.
        until_exit: the group is finished when every ``until_exit`` process has exited.
        env: extra environment variables.
    """

    name: str
    argv: list
    required: bool = True
    until_exit: bool = False
    env: dict = dataclasses.field(default_factory=dict)


class ProcessGroup:
    """A set of processes started together and stopped together."""

    def __init__(self, specs, log_stream=None, colour=None):
        self.specs = list(specs)
        self.log_stream = log_stream or sys.stdout
        self.colour = self.log_stream.isatty() if colour is None else colour
        self.procs = {}
        self._threads = []
        self._lock = threading.Lock()

    def _pump(self, name, stream, index):
        prefix = f'[{name}] '
        if self.colour:
            prefix = f'\033[{31 + index % 6}m{prefix}\033[0m'
        for raw in iter(stream.readline, b''):
            line = raw.decode('utf-8', 'replace').rstrip('\n')
            with self._lock:
                print(prefix + line, file=self.log_stream, flush=True)
        stream.close()

    def start(self):
        for index, spec in enumerate(self.specs):
            env = dict(os.environ, PYTHONUNBUFFERED='1', **spec.env)
            proc = subprocess.Popen(spec.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=env, start_new_session=True)
            self.procs[spec.name] = proc
            thread = threading.Thread(target=self._pump, args=(spec.name, proc.stdout, index),
                                      daemon=True)
            thread.start()
            self._threads.append(thread)

    def poll(self):
        """Return {name: returncode or None}."""
        return {name: proc.poll() for name, proc in self.procs.items()}

    def failed(self):
        """Names of required processes that exited non-zero (before any shutdown we asked for)."""
        return [s.name for s in self.specs
                if s.required and self.procs[s.name].poll() not in (None, 0)]

    def wait(self, timeout_s=None, poll_s=0.1):
        """Wait until every until_exit process has exited, a required process failed, or timeout.

        Returns:
            'done', 'failed' or 'timeout'.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        waiting_for = [s.name for s in self.specs if s.until_exit]
        while True:
            if self.failed():
                return 'failed'
            if waiting_for and all(self.procs[n].poll() is not None for n in waiting_for):
                return 'done'
            if deadline is not None and time.monotonic() > deadline:
                return 'timeout'
            time.sleep(poll_s)

    def stop(self, grace_s=5.0):
        """Stop every process still running: SIGINT, then SIGTERM, then SIGKILL."""
        for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0),
                            (signal.SIGKILL, 2.0)):
            alive = [p for p in self.procs.values() if p.poll() is None]
            if not alive:
                break
            for proc in alive:
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)
        for thread in self._threads:
            thread.join(timeout=1.0)

    def returncodes(self):
        return {name: proc.returncode for name, proc in self.procs.items()}

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
        return False
