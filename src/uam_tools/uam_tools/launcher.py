"""``uam run``: a scenario through the distributed ROS 2 system, recorded, with its report.

Starts separate OS processes - the recorder, guidance (ours, none for the baseline, or the
user's own command), K avoidance hosts and the simulator - with their parameters in a YAML
file written into the run directory; streams their logs with ``[name]`` prefixes (and into
``logs/<name>.log``); supervises them (``uam_tools.processes``): a crashed or killed avoidance
host, guidance or recorder is restarted (``--restart``), a stopped one reported; when the
simulator finishes, or on SIGINT, SIGTERM or SIGHUP, stops every process cleanly (the recorder
last, so the MCAP file is complete); then computes the report from the recording alone, with
the process faults the run survived. Exits 0 for a finished run, 1 if it was interrupted or a
process failed for good, 2 for bad input.

Isolation: every run gets its own DDS domain, reserved with ``uam_tools.domains`` for the whole
run (an explicit ``ROS_DOMAIN_ID`` or ``--domain`` wins), and its own run directory, created
exclusively (a suffix ``-2``, ``-3``, ... when two runs start in the same second).
"""

import argparse
import datetime
import json
import math
import os
import pathlib
import shlex
import signal
import sys
import time

import yaml

from uam_tools import dds_profile
from uam_tools.domains import DomainReservation, NoFreeDomain
from uam_tools.executables import executable_path, ExecutableNotFound
from uam_tools.processes import describe_exit, ProcessGroup, ProcessSpec
from uam_tools.security import add_secure_argument

DEFAULT_SCENARIO = 'config/scenarios/default.yaml'


def find_default_scenario():
    """The default scenario: config/ under ``UAM_ROOT`` (set by ``./uam``), else under the
    current directory; else the relative path itself (the scenario loader then names it).
    """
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
                'replan_scope': scenario.replan_scope,
                'affected_by_new_flights': bool(scenario.guidance.affected_by_new_flights),
                'keep_tube_commitments': bool(scenario.guidance.keep_tube_commitments),
                'prefetch_lead_s': float(scenario.guidance.prefetch_lead_s),
                'asynchronous_replans': args.mode == 'realtime',
                'planner_params': yaml.safe_dump(scenario.guidance.planner_kwargs(),
                                                 default_flow_style=True).strip(),
                'aircraft_max_speed_mps': float(scenario.aircraft.orca.max_speed_mps),
                **airspace}
    host = {'use_sim_time': True, 'dim': int(scenario.dim), 'host_count': int(args.hosts),
            'agents_per_node': int(args.agents_per_node),
            'traffic_split': args.traffic_split,
            'guidance_sync': bool(args.guidance_sync),
            'expect_paths': bool(scenario.uses_guidance or args.guidance_cmd),
            'expect_recorder': not args.no_record,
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
           'traffic_split': args.traffic_split,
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


RESTART_POLICIES = ('never', 'on-failure')
# Roles the launcher may restart; the simulator holds the run's state and never is.
RESTARTABLE = ('recorder', 'guidance', 'hosts')
RECORDER_GRACE_S = 30.0         # the recorder finishes its file: give it time
ROS_DOMAIN_MAX = 232            # the largest id with valid default RTPS ports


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
    parser.add_argument('--traffic-split', choices=('broadcast', 'sectors'), default='broadcast',
                        help="broadcast: every host takes the whole traffic and serves the ids "
                        "id %% hosts == i (default); sectors: host i takes only sector i's "
                        'traffic and halo and serves the aircraft in it, passing agents on at '
                        'sector borders (docs/distributed.md, "Spatial split")')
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
    parser.add_argument('--foxglove', type=int, nargs='?', const=8765, metavar='PORT',
                        help='serve the run live to Foxglove (the live_view node) on PORT '
                        '(default 8765)')
    parser.add_argument('--max-bag-size', type=int, default=0, metavar='BYTES',
                        help='split the bag into a new file at this size (0 = never)')
    parser.add_argument('--max-bag-duration', type=float, default=0.0, metavar='S',
                        help='split the bag into a new file after S seconds (0 = never)')
    parser.add_argument('--no-report', action='store_true', help='skip the report at the end')
    add_secure_argument(parser)
    parser.add_argument('--timeout', type=float, default=None,
                        help='stop everything after this many wall seconds (exit 1)')
    parser.add_argument('--restart', action='append', default=[], metavar='[ROLE=]POLICY',
                        help='never | on-failure (default): restart a recorder, guidance or '
                             'avoidance host that crashes or is killed; ROLE=POLICY for one '
                             'role (recorder, guidance, hosts, avoid<i>); repeatable')
    parser.add_argument('--max-restarts', type=int, default=5,
                        help='restarts per process before its failure stops the run (5)')
    parser.add_argument('--domain', type=int, default=None,
                        help='DDS domain id (default: ROS_DOMAIN_ID if set, else a free one '
                             'reserved for the run)')
    parser.add_argument('--prefix', action='append', default=[], metavar='NAME=CMD',
                        help="start process NAME (recorder, guidance, avoid<i>, sim) behind "
                             "CMD, like launch's prefix, e.g. avoid1='ip netns exec ns1'; "
                             'repeatable')
    parser.add_argument('--max-aircraft-steps', type=float, default=None, metavar='N',
                        help='accept a scenario whose estimated aircraft-steps exceed the '
                             'default cap (see docs/reliability.md)')
    return parser


def restart_policies(values, hosts):
    """{process name: policy} from the --restart values.

    Raises:
        ValueError: a bad role or policy (the message says which).
    """
    names = ['recorder', 'guidance'] + [f'avoid{i}' for i in range(hosts)]
    policies = dict.fromkeys(names, 'on-failure')
    for value in values:
        role, _, policy = value.rpartition('=')
        if policy not in RESTART_POLICIES:
            raise ValueError(f'--restart {value}: the policy must be one of '
                             f'{", ".join(RESTART_POLICIES)}')
        if not role:
            targets = names
        elif role == 'hosts':
            targets = [n for n in names if n.startswith('avoid')]
        elif role in names:
            targets = [role]
        elif role == 'sim':
            raise ValueError("--restart sim=...: the simulator holds the run's state and is "
                             'never restarted (its failure ends the run)')
        else:
            raise ValueError(f'--restart {value}: unknown role {role!r}; known: recorder, '
                             f'guidance, hosts, avoid0..avoid{hosts - 1}')
        for name in targets:
            policies[name] = policy
    return policies


def parse_prefixes(values, names):
    """{process name: prefix argv} from the --prefix values."""
    out = {}
    for value in values:
        name, sep, command = value.partition('=')
        if not sep or name not in names or not command.strip():
            raise ValueError(f'--prefix {value!r}: expected NAME=CMD with NAME one of '
                             f'{", ".join(names)}')
        out[name] = shlex.split(command)
    return out


def create_run_dir(parent, name):
    """Create ``parent/name`` exclusively; ``name-2``, ``name-3``, ... when it exists."""
    parent = pathlib.Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    for number in range(1, 10000):
        candidate = parent / (name if number == 1 else f'{name}-{number}')
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return candidate
    raise FileExistsError(f'{parent}: no free run directory name for {name}')


def choose_domain(args, environ):
    """(domain id, how it was chosen, reservation or None).

    Raises:
        ValueError: an explicit id out of range or not a number.
        NoFreeDomain: no free id to reserve.
    """
    if args.domain is not None:
        value, source = args.domain, '--domain'
    elif environ.get('ROS_DOMAIN_ID', '').strip():
        value, source = environ['ROS_DOMAIN_ID'].strip(), 'ROS_DOMAIN_ID'
    else:
        reservation = DomainReservation()
        return reservation.domain_id, 'reserved', reservation
    try:
        domain_id = int(value)
    except ValueError:
        raise ValueError(f'{source}={value!r}: expected an integer domain id') from None
    if not 0 <= domain_id <= ROS_DOMAIN_MAX:
        raise ValueError(f'{source}={domain_id}: expected a domain id in 0..{ROS_DOMAIN_MAX}')
    return domain_id, source, None


def _install_stop_handlers(group):
    """SIGINT, SIGTERM and SIGHUP end the run cleanly; returns the previous handlers."""
    def on_signal(signum, _frame):
        group.request_stop(signal.Signals(signum).name)     # only sets counters: async-safe

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        previous[sig] = signal.signal(sig, on_signal)
    return previous


# Whose output a run's result is: never excused for not stopping cleanly.
RESULT_PROCESSES = ('sim', 'recorder')


def killed_after_finish(outcome: str, codes: dict, escalations: list[dict]) -> list[str]:
    """The processes that had to be killed (SIGTERM or SIGKILL) when a finished run was stopped:
    ``outcome`` 'done', the process named in an escalation of the stop, and neither the
    simulator nor the recorder, whose exits vouch for the run's summary and bag.
    """
    if outcome != 'done':
        return []
    escalated = {name for e in escalations for name in e['processes'].split(', ')}
    return sorted(name for name, code in codes.items()
                  if name in escalated and name not in RESULT_PROCESSES
                  and code in (-signal.SIGTERM, -signal.SIGKILL))


def write_launcher_json(run_dir, info):
    path = pathlib.Path(run_dir) / 'launcher.json'
    tmp = path.with_suffix('.json.tmp')
    tmp.write_text(json.dumps(info, indent=2, default=str) + '\n')
    os.replace(tmp, path)


def main(argv=None):
    args = build_parser().parse_args(argv)
    from uam_sim.scenario import check_run_cost, load_scenario, ScenarioError, with_overrides
    scenario_file = args.scenario or find_default_scenario()
    try:
        scenario = load_scenario(scenario_file)
        overrides = {k: v for k, v in (('strategy', args.strategy), ('seed', args.seed),
                                       ('duration_s', args.duration)) if v is not None}
        if args.max_aircraft_steps is not None:
            overrides['limits.max_aircraft_steps'] = float(args.max_aircraft_steps)
        if overrides:
            scenario = with_overrides(scenario, overrides)
        estimate = check_run_cost(scenario)
    except (ScenarioError, OSError) as exc:
        print(f'uam run: {exc}', file=sys.stderr)
        return 2
    if args.hosts < 1:
        print('uam run: --hosts must be at least 1', file=sys.stderr)
        return 2
    if args.traffic_split == 'sectors' and args.agents_per_node == 1:
        print('uam run: --traffic-split sectors needs --agents-per-node 0 (agents are passed '
              'on between hosts, not between per-aircraft Nodes)', file=sys.stderr)
        return 2
    process_names = (['recorder', 'guidance'] + [f'avoid{i}' for i in range(args.hosts)]
                     + ['sim', 'live_view'])
    try:
        policies = restart_policies(args.restart, args.hosts)
        prefixes = parse_prefixes(args.prefix, process_names)
        if args.max_restarts < 0:
            raise ValueError('--max-restarts must be >= 0')
    except ValueError as exc:
        print(f'uam run: {exc}', file=sys.stderr)
        return 2
    external = bool(args.guidance_cmd)
    use_guidance = scenario.uses_guidance or external
    if args.guidance_sync is None:
        # Lock-step waits for guidance at every step (determinism); in real time the agents
        # never block on the planner: they fly their current path until a new one arrives.
        args.guidance_sync = use_guidance and not external and args.mode == 'lockstep'
    try:
        domain_id, domain_source, reservation = choose_domain(args, os.environ)
    except (ValueError, NoFreeDomain) as exc:
        print(f'uam run: {exc}', file=sys.stderr)
        return 2
    try:
        return _run(args, scenario, scenario_file, estimate, policies, prefixes, external,
                    domain_id, domain_source)
    finally:
        if reservation is not None:
            reservation.release()


def _run(args, scenario, scenario_file, estimate, policies, prefixes, external, domain_id,
         domain_source):
    stamp = datetime.datetime.now(datetime.UTC).strftime('%Y%m%dT%H%M%SZ')
    root = pathlib.Path(os.environ.get('UAM_ROOT', '.'))
    if args.out:
        run_dir = pathlib.Path(args.out)
        run_dir.mkdir(parents=True, exist_ok=True)
    else:
        run_dir = create_run_dir(root / 'runs',
                                 f'{scenario.name}-{scenario.strategy}-s{scenario.seed}-{stamp}')
    scenario_path = run_dir / 'scenario.yaml'
    scenario_path.write_text(yaml.safe_dump(scenario.to_dict(), sort_keys=False))
    params_path = run_dir / 'params.yaml'
    params_path.write_text(yaml.dump(node_parameters(scenario, args, run_dir.resolve(),
                                                     str(scenario_path.resolve())),
                                     Dumper=_NoAliasDumper, sort_keys=False))
    env = {'ROS_DOMAIN_ID': str(domain_id)}
    if domain_source == 'reserved' and not os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE'):
        # A domain found free on this machine says nothing about the rest of the subnet.
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    # Shared memory sized for the run's messages (config/dds/shm_participant.xml says why); a
    # secure run replaces it with its TLS profile, a user's own profile file is kept.
    env.update(dds_profile.environment(run_dir, math.ceil(estimate.flights), os.environ))

    def spec(name, argv, **kwargs):
        argv = prefixes.get(name, []) + argv
        restart_argv = kwargs.pop('restart_argv', None)
        if restart_argv is not None and name in prefixes:
            inner = restart_argv
            restart_argv = lambda n: prefixes[name] + inner(n)      # noqa: E731
        return ProcessSpec(name, argv, env=env, restart=policies.get(name, 'never'),
                           max_restarts=args.max_restarts, restart_argv=restart_argv, **kwargs)
    try:
        specs = []
        ros = ['--ros-args', '--params-file', str(params_path)]
        if not args.no_record:
            # The run directory is the bag; a restarted recorder continues it in a new file
            # (resume), so a restart runs the same command.
            guidance = 'external' if external else 'ours' if scenario.uses_guidance else 'none'
            bag = [f'output:={run_dir}', 'resume:=true', f'max_bag_size:={args.max_bag_size}',
                   f'max_bag_duration_s:={float(args.max_bag_duration)}',
                   f'custom_data:={json.dumps([f"uam.guidance={guidance}"])}']
            specs.append(spec('recorder', [executable_path('uam_tools', 'recorder')] + ros
                              + [a for p in bag for a in ('-p', p)],
                              stop_tier=1, grace_s=RECORDER_GRACE_S))
        if args.foxglove is not None:
            specs.append(spec('live_view', [executable_path('uam_tools', 'live_view'),
                                            '--ros-args', '-p', f'port:={args.foxglove}']))
        if external:
            specs.append(spec('guidance', shlex.split(args.guidance_cmd)))
        elif scenario.uses_guidance:
            specs.append(spec('guidance', [executable_path('uam_guidance', 'guidance_node')]
                              + ros))
        for index in range(args.hosts):
            specs.append(spec(f'avoid{index}', [
                executable_path('uam_avoidance', 'avoidance_host')] + ros + [
                '-r', f'avoidance_host:__node:=avoidance_host_{index}']))
        specs.append(spec('sim', [executable_path('uam_sim', 'sim_node')] + ros,
                          until_exit=True))
    except ExecutableNotFound as exc:
        print(f'uam run: {exc}', file=sys.stderr)
        return 2
    if args.secure:
        from uam_tools.security import prepare_secure_run, SecurityUnavailable
        try:
            secure = prepare_secure_run(run_dir, [s.name for s in specs], domain_id=domain_id)
        except (SecurityUnavailable, ValueError) as exc:
            print(f'uam run: --secure: {exc}', file=sys.stderr)
            return 2
        for process in specs:       # each its own certificate (the specs share one dict)
            process.env = dict(process.env, **secure.environment(process.name))
        print(f'uam run: secured with {secure.backend.kind} ({secure.backend.detail}); '
              f'keystore {secure.keystore}', flush=True)

    restarting = sorted(s.name for s in specs if s.restart == 'on-failure')
    print(f'uam run: scenario {scenario.name!r} ({scenario_file}), strategy '
          f'{scenario.strategy}{" with external guidance" if external else ""}, seed '
          f'{scenario.seed}, {args.hosts} avoidance host(s), {args.mode}; about '
          f'{estimate.aircraft_steps:.3g} aircraft-steps; run directory {run_dir}', flush=True)
    print(f'uam run: ROS_DOMAIN_ID={domain_id} ({domain_source}); restart on failure: '
          f'{", ".join(restarting) or "none"}', flush=True)
    group = ProcessGroup(specs, log_dir=run_dir / 'logs')
    info = {'outcome': 'starting', 'run_dir': str(run_dir), 'domain_id': domain_id,
            'domain_source': domain_source, 'hosts': args.hosts, 'mode': args.mode,
            'external_guidance': args.guidance_cmd, 'secure': bool(args.secure),
            'restart': {s.name: s.restart for s in specs},
            'estimated_aircraft_steps': estimate.aircraft_steps,
            'started_utc': datetime.datetime.now(datetime.UTC).isoformat()}
    write_launcher_json(run_dir, info)
    started = time.monotonic()
    outcome = 'interrupted'
    previous = _install_stop_handlers(group)
    try:
        group.start()
        outcome = group.wait(timeout_s=args.timeout)
        if outcome == 'interrupted':
            group.say(f'{group.stop_signal}: stopping every process')
        elif outcome == 'timeout':
            group.say(f'--timeout {args.timeout:g} s passed: stopping every process')
    finally:
        group.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    codes = group.returncodes()
    wall_s = time.monotonic() - started
    # A node that does not exit when a finished run is stopped is killed and named, but the
    # run stands (its result does not depend on how that node stops): a user's guidance that
    # ignores SIGINT, or one of ours stuck in the middleware's teardown (its log then holds
    # every thread's stack, uam_common.shutdown).
    killed_at_stop = killed_after_finish(outcome, codes, group.escalations)
    for name in killed_at_stop:
        print(f'uam run: warning: {name} did not exit on SIGINT after the run finished and was '
              f'{describe_exit(codes[name])} (its log says where it hung); the finished run '
              'stands', file=sys.stderr, flush=True)
    failed = [name for name, code in codes.items()
              if (code not in (0, -2, 130) or (name == 'sim' and code != 0))
              and name not in killed_at_stop]
    if outcome == 'failed':
        dead = [o for o in group.outages if o.get('restarted_s') is None]
        for o in dead[-1:]:
            print(f'uam run: stopped the run: {o["process"]} {describe_exit(o["returncode"])} '
                  f'and was not restarted (--restart '
                  f'{info["restart"].get(o["process"], "never")})', file=sys.stderr, flush=True)
        if codes.get('sim') not in (0, None) and not dead:
            print(f'uam run: stopped the run: the simulator {describe_exit(codes["sim"])}',
                  file=sys.stderr, flush=True)
    how = f' by {group.stop_signal}' if outcome == 'interrupted' and group.stop_signal else ''
    print(f'uam run: {outcome}{how} after {wall_s:.1f} s; exit codes {codes}'
          + (f'; restarts {group.restarts()}' if group.restarts() else ''), flush=True)
    info.update({'outcome': outcome, 'stop_signal': group.stop_signal, 'exit_codes': codes,
                 'wall_s': wall_s, 'restarts': group.restarts(), 'outages': group.outages,
                 'stalls': group.stalls, 'escalations': group.escalations,
                 'stop_s': group.stop_s, 'killed_after_finish': killed_at_stop})
    recorded = not args.no_record and any(run_dir.glob('*.mcap'))
    if recorded and (group.outages or group.stalls):
        try:
            from uam_tools import outages
            summary_path = run_dir / 'summary.json'
            final_step = (json.loads(summary_path.read_text()).get('steps')
                          if summary_path.is_file() else None)
            outages.annotate(info, run_dir, args.hosts, final_step)
        except Exception as error:      # the faults' steps are extra: never lose the run
            info['fault_analysis_error'] = f'{type(error).__name__}: {error}'
    write_launcher_json(run_dir, info)
    status = 0 if outcome == 'done' and not failed else 1
    if status == 0 and not args.no_record and not args.no_report:
        from uam_tools import report
        status = report.main([str(run_dir), '--out', str(run_dir)]) or 0
        report_md = run_dir / 'report.md'
        if report_md.is_file():
            from uam_tools import outages
            summary_path = run_dir / 'summary.json'
            sim_summary = (json.loads(summary_path.read_text()) if summary_path.is_file()
                           else None)
            with report_md.open('a', encoding='utf-8') as out:
                out.write('\n' + outages.markdown(info, sim_summary))
    for outage in info['outages']:
        print(f'uam run: outage: {outage["process"]} {describe_exit(outage["returncode"])} at '
              f'{outage["died_s"]:.1f} s'
              + (f', back after {outage["down_s"]:.1f} s' if outage.get('down_s') is not None
                 else ', not restarted')
              + (f', heard again after {outage["back_after_s"]:.1f} s'
                 if outage.get('back_after_s') is not None else '')
              + (f', {outage["steps"]} steps open meanwhile' if 'steps' in outage else '')
              + (f', {outage["missed_steps"]} steps not recorded' if 'missed_steps' in outage
                 else ''), flush=True)
    for stall in info['stalls']:
        print(f'uam run: stall: {stall["process"]} stopped at {stall["since_s"]:.1f} s'
              + (f' for {stall["stopped_s"]:.1f} s' if stall.get('stopped_s') is not None
                 else '')
              + (f', heard again after {stall["back_after_s"]:.1f} s'
                 if stall.get('back_after_s') is not None else '')
              + (f', {stall["steps"]} steps open meanwhile' if 'steps' in stall else ''),
              flush=True)
    return status


if __name__ == '__main__':
    sys.exit(main())
