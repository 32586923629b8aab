"""Start the system's nodes as separate processes, one by one, for the fault tests.

``uam run`` supervises its processes as a group; a fault test needs to kill one of them, start
another in its place or put a relay in between. ``Nodes`` writes the parameter file the
launcher would write (``launcher.node_parameters``), starts each node as its own process (logs
to ``<run_dir>/<name>.log``), and stops every process it started, by PID.
"""

import os
import pathlib
import signal
import subprocess
import time

import yaml

from uam_tools.executables import executable_path

EXECUTABLES = {'sim': ('uam_sim', 'sim_node'), 'guidance': ('uam_guidance', 'guidance_node'),
               'recorder': ('uam_tools', 'recorder')}


class Nodes:
    """The processes of one run.

    Args:
        env: environment of the processes (the test's ROS domain).
        run_dir: where the parameter file, logs and outputs go.
        scenario_path: the scenario YAML.
        hosts: avoidance hosts.
        record: start the recorder too.
        sim: extra simulator parameters.
        cli: extra launcher options (e.g. ['--strategy', 'baseline']).
    """

    def __init__(self, env, run_dir, scenario_path, hosts=2, record=False, sim=None, cli=()):
        from uam_sim.scenario import load_scenario
        from uam_tools import launcher
        self.env = env
        self.run_dir = pathlib.Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        args = launcher.build_parser().parse_args(['--hosts', str(hosts), *cli]
                                                  + ([] if record else ['--no-record']))
        scenario = load_scenario(scenario_path)
        if args.guidance_sync is None:
            args.guidance_sync = scenario.uses_guidance and args.mode == 'lockstep'
        self.uses_guidance = scenario.uses_guidance
        params = launcher.node_parameters(scenario, args, self.run_dir.resolve(),
                                          str(pathlib.Path(scenario_path).resolve()))
        params['/uam/sim']['ros__parameters'].update(sim or {})
        self.params_path = self.run_dir / 'params.yaml'
        self.params_path.write_text(yaml.dump(params, Dumper=launcher._NoAliasDumper,
                                              sort_keys=False))
        self.hosts = hosts
        self.record = record
        self.procs = {}
        self.logs = {}

    def argv(self, name, extra=()):
        ros = ['--ros-args', '--params-file', str(self.params_path)]
        if name.startswith('host'):
            index = int(name[4:])
            return [executable_path('uam_avoidance', 'avoidance_host'), *ros, '-r',
                    f'avoidance_host:__node:=avoidance_host_{index}', *extra]
        if name == 'recorder':
            return [executable_path(*EXECUTABLES[name]), *ros, '-p',
                    f'output:={self.run_dir / "run.mcap"}', *extra]
        if name in EXECUTABLES:
            return [executable_path(*EXECUTABLES[name]), *ros, *extra]
        return list(extra)         # any other command line

    def start(self, name, extra=(), env=None):
        """Start (or start again) one process; returns its Popen."""
        count = sum(1 for key in self.logs if key.split('#')[0] == name)
        log_name = name if count == 0 else f'{name}#{count}'
        log = open(self.run_dir / f'{log_name.replace("#", "-")}.log', 'w')
        self.logs[log_name] = log
        proc = subprocess.Popen(self.argv(name, extra), env=dict(self.env, **(env or {})),
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
        self.procs[log_name] = proc
        return proc

    def start_all(self, host_extra=None):
        """Recorder, guidance, hosts, then the simulator (the launcher's order)."""
        host_extra = host_extra or {}
        if self.record:
            self.start('recorder')
        if self.uses_guidance:
            self.start('guidance')
        for index in range(self.hosts):
            self.start(f'host{index}', host_extra.get(index, ()))
        self.start('sim')

    def latest(self, name):
        """The Popen of the latest process started under ``name``."""
        keys = [k for k in self.procs if k.split('#')[0] == name]
        return self.procs[keys[-1]]

    def log(self, name):
        keys = [k for k in self.logs if k.split('#')[0] == name]
        if not self.logs[keys[-1]].closed:
            self.logs[keys[-1]].flush()
        return (self.run_dir / f'{keys[-1].replace("#", "-")}.log').read_text()

    def wait_for_log(self, name, text, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log(name):
                return True
            time.sleep(0.1)
        return False

    def wait_sim(self, timeout_s):
        """Wait for the simulator to exit; returns its exit status (None on timeout)."""
        try:
            return self.latest('sim').wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, sig=signal.SIGINT, grace_s=15.0):
        """Stop every process still running (``sig``, then SIGKILL); returns their statuses."""
        for proc in self.procs.values():
            if proc.poll() is None:
                os.kill(proc.pid, sig)
        deadline = time.monotonic() + grace_s
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for log in self.logs.values():
            log.close()
        return {name: proc.returncode for name, proc in self.procs.items()}
