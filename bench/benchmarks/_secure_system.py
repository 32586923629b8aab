"""The distributed system started by hand, each process with its secure-run environment.

``uam run`` builds the same processes; until it calls :mod:`uam_tools.security` itself, this
starts them the way it does (its parameter file, its command lines) and adds each process's
environment from :func:`uam_tools.security.prepare_secure_run`, or none for a plain run.
"""

import json
import os
import pathlib
import time

import yaml

from uam_tools import launcher
from uam_tools.executables import executable_path
from uam_tools.processes import ProcessGroup, ProcessSpec
from uam_tools.security import prepare_secure_run


def system_specs(scenario_file, run_dir, hosts=2, record=True, extra_args=()):
    """The launcher's processes for ``scenario_file``: (specs, parsed arguments)."""
    from uam_sim.scenario import load_scenario, with_overrides
    argv = [str(scenario_file), '--hosts', str(hosts), '--out', str(run_dir), *extra_args]
    args = launcher.build_parser().parse_args(argv + ([] if record else ['--no-record']))
    scenario = load_scenario(str(scenario_file))
    if args.duration is not None:
        scenario = with_overrides(scenario, {'duration_s': args.duration})
    args.guidance_sync = scenario.uses_guidance and args.mode == 'lockstep'
    run_dir = pathlib.Path(run_dir).resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    scenario_path = run_dir / 'scenario.yaml'
    scenario_path.write_text(yaml.safe_dump(scenario.to_dict(), sort_keys=False))
    params_path = run_dir / 'params.yaml'
    params_path.write_text(yaml.dump(
        launcher.node_parameters(scenario, args, run_dir, str(scenario_path)),
        Dumper=launcher._NoAliasDumper, sort_keys=False))
    ros = ['--ros-args', '--params-file', str(params_path)]
    specs = []
    if record:
        specs.append(ProcessSpec('recorder', [executable_path('uam_tools', 'recorder')] + ros
                                 + ['-p', f'output:={run_dir / "run.mcap"}']))
    if scenario.uses_guidance:
        specs.append(ProcessSpec('guidance', [executable_path('uam_guidance', 'guidance_node')]
                                 + ros))
    for index in range(hosts):
        specs.append(ProcessSpec(f'avoid{index}', [
            executable_path('uam_avoidance', 'avoidance_host')] + ros + [
            '-r', f'avoidance_host:__node:=avoidance_host_{index}']))
    specs.append(ProcessSpec('sim', [executable_path('uam_sim', 'sim_node')] + ros,
                             until_exit=True))
    return specs, args


def run_system(scenario_file, run_dir, env, secure, hosts=2, record=True, timeout_s=600.0,
               log_stream=None, extra_args=()):
    """Run the system to the simulator's end; returns (outcome, exit codes, summary.json).

    Args:
        scenario_file: scenario YAML.
        run_dir: run directory (created).
        env: base environment of every process (domain, discovery range).
        secure: prepare the run with :func:`prepare_secure_run` and give each process its
            environment; False: a plain run.
        hosts: avoidance host processes.
        record: start the recorder too.
        timeout_s: stop everything after this long [s].
        log_stream: where the processes' prefixed logs go (default a log file in run_dir).
        extra_args: more ``uam run`` options (e.g. ``--deadline 1``).
    """
    specs, _args = system_specs(scenario_file, run_dir, hosts, record, extra_args)
    if secure:
        prepared = prepare_secure_run(run_dir, [spec.name for spec in specs],
                                      domain_id=int(env.get('ROS_DOMAIN_ID') or 0))
    for spec in specs:
        spec.env.update({k: v for k, v in env.items() if os.environ.get(k) != v})
        if secure:
            spec.env.update(prepared.environment(spec.name))
    own_log = None
    if log_stream is None:
        own_log = open(pathlib.Path(run_dir) / 'processes.log', 'w', encoding='utf-8')
    group = ProcessGroup(specs, log_stream=log_stream or own_log, colour=False)
    try:
        group.start()
        outcome = group.wait(timeout_s=timeout_s)
    finally:
        group.stop()
        if own_log is not None:
            own_log.close()
    summary_path = pathlib.Path(run_dir) / 'summary.json'
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return outcome, group.returncodes(), summary


def wall_clock(function, *args, **kwargs):
    """(result, wall seconds) of one call."""
    started = time.monotonic()
    result = function(*args, **kwargs)
    return result, time.monotonic() - started
