"""``uam run``: a scenario through the distributed ROS 2 system, recorded, with its report.

Starts separate OS processes - the recorder, guidance (ours, none for the baseline, or the
user's own command), K avoidance hosts and the simulator - with their parameters in a YAML
file written into the run directory; streams their logs with ``[name]`` prefixes; when the
simulator finishes (or on Ctrl-C) stops every process cleanly, so the MCAP file is complete;
then computes the report from the recording alone. Exits non-zero if any process failed.
"""

import argparse
import datetime
import json
import os
import pathlib
import shlex
import sys
import time

import yaml

from uam_tools.executables import executable_path, ExecutableNotFound
from uam_tools.processes import ProcessGroup, ProcessSpec

DEFAULT_SCENARIO = 'config/scenarios/default.yaml'


def find_default_scenario():
    """The default scenario: config/ of the source tree, else the installed share/uam_sim."""
    root = os.environ.get('UAM_ROOT')
    candidates = [pathlib.Path(root) / DEFAULT_SCENARIO] if root else []
    candidates.append(pathlib.Path.cwd() / DEFAULT_SCENARIO)
    for candidate in candidates:
        if candidate.is_file():
            return str(candidate)
    return DEFAULT_SCENARIO


def node_parameters(scenario, args, run_dir, scenario_path):
    """Parameter YAML content for every node, derived from the scenario (one source of truth)."""
    from uam_common.parameters import airspace_parameters, dataclass_parameters
    airspace = airspace_parameters(scenario.airspace)
    aircraft = scenario.aircraft
    guidance = {'use_sim_time': True, 'planner': scenario.planner_method,
                'replan_period_s': float(scenario.guidance.replan_period_s),
                'replan_on_new_flights': bool(scenario.guidance.replan_on_new_flights),
                'planner_params': yaml.safe_dump(scenario.guidance.planner_kwargs(),
                                                 default_flow_style=True).strip(),
                'aircraft_max_speed_mps': float(scenario.aircraft.orca.max_speed_mps),
                **airspace}
    host = {'use_sim_time': True, 'dim': int(scenario.dim), 'host_count': int(args.hosts),
            'agents_per_node': int(args.agents_per_node),
            'guidance_sync': bool(args.guidance_sync),
            'expect_paths': bool(scenario.uses_guidance or args.guidance_cmd),
            'waypoint_capture_radius_m': float(aircraft.waypoint_capture_radius_m),
            'arrival_radius_m': float(aircraft.arrival_radius_m),
            'control_gain_per_s': float(aircraft.control_gain_per_s),
            **dataclass_parameters(aircraft.orca, 'orca'), **airspace}
    lookahead_s = 30.0
    if args.agents_per_node == 1 or args.guidance_cmd:
        # One Node per aircraft: publish every flight plan at the start so that every agent
        # Node exists, and is announced, before step 0. A user's guidance that does not take
        # part in lock-step gets them all before step 0 too (the simulator waits for its first
        # paths), instead of racing the steps for each new flight.
        lookahead_s = float(scenario.duration_s) + 1.0
    sim = {'scenario': scenario_path, 'mode': args.mode, 'rate': float(args.rate),
           'command_deadline_s': float(args.deadline),
           'host_count': int(args.hosts), 'expect_recorder': not args.no_record,
           'expect_guidance': bool(scenario.uses_guidance or args.guidance_cmd),
           'plan_lookahead_s': lookahead_s,
           'closures_via_service': bool(scenario.uses_guidance and scenario.closures),
           'output_dir': str(run_dir), 'strategy': scenario.strategy}
    recorder = {'use_sim_time': False}
    params = {'/uam/guidance': {'ros__parameters': guidance},
              '/uam/sim': {'ros__parameters': sim},
              '/recorder': {'ros__parameters': recorder}}
    for index in range(args.hosts):
        params[f'/avoidance_host_{index}'] = {'ros__parameters': dict(host, host_index=index)}
    return params


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's parameter-file parser refuses YAML anchors/aliases: write every value out."""

    def ignore_aliases(self, data):
        return True


def build_parser():
    parser = argparse.ArgumentParser(prog='uam run', description=__doc__.splitlines()[0])
    parser.add_argument('scenario', nargs='?', help=f'scenario YAML (default {DEFAULT_SCENARIO})')
    parser.add_argument('--strategy', choices=('baseline', 'guidance', 'exhaustive'),
                        help="override the scenario's strategy")
    parser.add_argument('--seed', type=int, help="override the scenario's seed")
    parser.add_argument('--duration', type=float, help='override duration_s [s]')
    parser.add_argument('--hosts', type=int, default=2, help='avoidance host processes (2)')
    parser.add_argument('--agents-per-node', type=int, default=0, choices=(0, 1),
                        help='0: all agents of a host behind one Node; 1: one Node per aircraft')
    parser.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='realtime mode: simulated seconds per wall second')
    parser.add_argument('--deadline', type=float, default=10.0,
                        help="lockstep mode: wall seconds to wait for a step's commands")
    parser.add_argument('--guidance-cmd', metavar='CMD',
                        help='run this command as the guidance node instead of ours (it must '
                             'honour the topic contract in the README)')
    parser.add_argument('--guidance-sync', dest='guidance_sync', action='store_true',
                        default=None, help='hosts wait for /uam/guidance_status each step '
                        '(default: in lock-step mode with our guidance)')
    parser.add_argument('--no-guidance-sync', dest='guidance_sync', action='store_false')
    parser.add_argument('--out', metavar='DIR', help='run directory (default runs/<name>-<time>)')
    parser.add_argument('--no-record', action='store_true', help='do not record to MCAP')
    parser.add_argument('--no-report', action='store_true', help='skip the report at the end')
    parser.add_argument('--timeout', type=float, default=None,
                        help='stop everything after this many wall seconds (exit 1)')
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    from uam_sim.scenario import load_scenario, ScenarioError, with_overrides
    scenario_file = args.scenario or find_default_scenario()
    try:
        scenario = load_scenario(scenario_file)
        overrides = {k: v for k, v in (('strategy', args.strategy), ('seed', args.seed),
                                       ('duration_s', args.duration)) if v is not None}
        if overrides:
            scenario = with_overrides(scenario, overrides)
    except (ScenarioError, OSError) as exc:
        print(f'uam run: {exc}', file=sys.stderr)
        return 2
    if args.hosts < 1:
        print('uam run: --hosts must be at least 1', file=sys.stderr)
        return 2
    external = bool(args.guidance_cmd)
    use_guidance = scenario.uses_guidance or external
    if args.guidance_sync is None:
        # Lock-step waits for guidance at every step (determinism); in real time the agents
        # never block on the planner: they fly their current path until a new one arrives.
        args.guidance_sync = use_guidance and not external and args.mode == 'lockstep'
    stamp = datetime.datetime.now(datetime.UTC).strftime('%Y%m%dT%H%M%SZ')
    root = pathlib.Path(os.environ.get('UAM_ROOT', '.'))
    run_dir = pathlib.Path(args.out or root / 'runs' /
                           f'{scenario.name}-{scenario.strategy}-s{scenario.seed}-{stamp}')
    run_dir.mkdir(parents=True, exist_ok=True)
    scenario_path = run_dir / 'scenario.yaml'
    scenario_path.write_text(yaml.safe_dump(scenario.to_dict(), sort_keys=False))
    params_path = run_dir / 'params.yaml'
    params_path.write_text(yaml.dump(node_parameters(scenario, args, run_dir.resolve(),
                                                     str(scenario_path.resolve())),
                                     Dumper=_NoAliasDumper, sort_keys=False))
    mcap_path = run_dir / 'run.mcap'
    try:
        specs = []
        ros = ['--ros-args', '--params-file', str(params_path)]
        if not args.no_record:
            specs.append(ProcessSpec('recorder', [executable_path('uam_tools', 'recorder')] + ros
                                     + ['-p', f'output:={mcap_path}']))
        if external:
            specs.append(ProcessSpec('guidance', shlex.split(args.guidance_cmd)))
        elif scenario.uses_guidance:
            specs.append(ProcessSpec('guidance', [executable_path('uam_guidance',
                                                                  'guidance_node')] + ros))
        for index in range(args.hosts):
            specs.append(ProcessSpec(f'avoid{index}', [
                executable_path('uam_avoidance', 'avoidance_host')] + ros + [
                '-r', f'avoidance_host:__node:=avoidance_host_{index}']))
        specs.append(ProcessSpec('sim', [executable_path('uam_sim', 'sim_node')] + ros,
                                 until_exit=True))
    except ExecutableNotFound as exc:
        print(f'uam run: {exc}', file=sys.stderr)
        return 2

    print(f'uam run: scenario {scenario.name!r} ({scenario_file}), strategy '
          f'{scenario.strategy}{" with external guidance" if external else ""}, seed '
          f'{scenario.seed}, {args.hosts} avoidance host(s), {args.mode}; run directory '
          f'{run_dir}', flush=True)
    group = ProcessGroup(specs)
    started = time.monotonic()
    outcome = 'interrupted'
    try:
        group.start()
        outcome = group.wait(timeout_s=args.timeout)
    except KeyboardInterrupt:
        print('uam run: interrupted, stopping every process', file=sys.stderr)
    finally:
        group.stop()
    codes = group.returncodes()
    wall_s = time.monotonic() - started
    failed = [name for name, code in codes.items()
              if code not in (0, -2, 130) or (name == 'sim' and code != 0)]
    print(f'uam run: {outcome} after {wall_s:.1f} s; exit codes {codes}', flush=True)
    status = 0 if outcome == 'done' and not failed else 1
    if status == 0 and not args.no_record and not args.no_report:
        from uam_tools import report
        status = report.main([str(mcap_path), '--out', str(run_dir)]) or 0
    (run_dir / 'launcher.json').write_text(json.dumps(
        {'outcome': outcome, 'exit_codes': codes, 'wall_s': wall_s, 'hosts': args.hosts,
         'mode': args.mode, 'external_guidance': args.guidance_cmd}, indent=2))
    return status


if __name__ == '__main__':
    sys.exit(main())
