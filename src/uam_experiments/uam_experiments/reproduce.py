"""``uam reproduce``: run the paper's section-3 experiments and write the report.

    uam reproduce [--profile quick|full|tiny|FILE] [--out DIR] [--jobs N | --scheduler ADDRESS]
                  [--only EXP ...] [--report-only]

Prints the estimated run time up front (from per-run times measured on this machine), runs
what is not done yet (resumable: finished runs are kept), then draws the figures and writes
``<out>/report.md`` and ``<out>/report.html``. Experiments: see ``uam_experiments.experiments``.
The runs go to local worker processes (``--jobs``) or to a Dask cluster (``--scheduler``), see
``uam_sim.sweep``.
"""

import argparse
from collections.abc import Sequence
import contextlib
import json
import pathlib
import sys
import time
from typing import TYPE_CHECKING

from uam_experiments import experiments

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    from uam_sim.sweep import Pool

DEFAULT_OUT = 'runs/reproduce-{profile}'


def _minutes(seconds: float) -> str:
    return f'{seconds / 60:.1f} min' if seconds >= 90 else f'{seconds:.0f} s'


def _run(args: argparse.Namespace, profile: experiments.Profile, chosen: tuple[str, ...],
         out: pathlib.Path, pool: 'Pool | None') -> int | tuple[int, dict | None, float, float]:
    """Estimate, then run what is left on ``pool``: (status, timing, estimate [s], start) or
    an exit status.
    """
    workers = pool.workers if pool is not None else args.jobs
    where = pool.where if pool is not None else f'--jobs {args.jobs}'
    from uam_experiments import derived
    specs = (experiments.run_specs(profile, chosen, derived.stored(out))
             + experiments.dependency_specs(profile, chosen))
    left_s, whole_s = experiments.estimate_s(profile, specs, out, workers, chosen)
    print(f'uam reproduce: profile {profile.name!r} ({profile.source}) -> {out}')
    print(f'  experiments: {", ".join(chosen)}; {len(specs)} simulation runs'
          + (f' + planner comparison N = {list(profile.gap.sizes)}' if 'gap' in chosen else ''))
    print(f'  estimated run time on {where}: {_minutes(whole_s)} for the whole '
          f'profile, {_minutes(left_s)} for what is not done yet', flush=True)
    started = time.perf_counter()
    status = 0
    if not args.report_only:
        try:
            result = experiments.run_all(profile, out, jobs=args.jobs, experiments=chosen,
                                         log=lambda line: print('  ' + line, flush=True),
                                         pool=pool)
        except experiments.ProfileError as error:
            print(f'uam reproduce: {error}', file=sys.stderr)
            return 2
        print(f'  runs: {len(result["ran"])} done now, {len(result["skipped"])} already done, '
              f'{len(result["failed"])} failed; {_minutes(result["wall_s"])}', flush=True)
        if result['failed']:
            status = 1
        timing = {'profile': profile.name, 'jobs': args.jobs, 'estimated_s': left_s,
                  'measured_runs_s': result['wall_s'], 'ran': len(result['ran']),
                  'skipped': len(result['skipped']), 'failed': result['failed']}
    else:
        timing = None
        timing_path = out / 'timing.json'
        if timing_path.is_file():          # show the measured time of the command that ran
            made = [t for t in json.loads(timing_path.read_text()) if not t.get('report_only')]
            timing = made[-1] if made else None
    return status, timing, left_s, started


def main(argv: Sequence[str] | None = None) -> int:
    """Command line; returns the exit status (0 ok, 1 some run failed, 2 bad arguments)."""
    parser = argparse.ArgumentParser(
        prog='uam reproduce', description="Run the experiments of the paper's section 3 "
        '(resumable) and write a Markdown + HTML report with figures and tables beside the '
        "paper's values.")
    parser.add_argument('--profile', default='quick', metavar='NAME|FILE',
                        help='tiny | quick (< 15 min on 2 cores) | full, or a profile YAML file '
                        '(default quick)')
    parser.add_argument('--out', metavar='DIR',
                        help='output directory (default runs/reproduce-<profile>)')
    parser.add_argument('--jobs', type=int, default=2, metavar='N',
                        help='parallel worker processes (default 2)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run on a Dask distributed cluster: the address (tcp://host:port) '
                        'of its scheduler; its workers need this workspace (default: local '
                        'processes, --jobs)')
    parser.add_argument('--only', nargs='+', metavar='EXP',
                        help=f'run only these experiments: {", ".join(experiments.EXPERIMENTS)}'
                        f' (aliases {", ".join(sorted(experiments.ALIASES))}); the report '
                        'covers whatever is stored')
    parser.add_argument('--report-only', action='store_true',
                        help='run nothing; rebuild figures and report from the stored runs')
    parser.add_argument('--no-gif', action='store_true', help='skip the animation')
    parser.add_argument('--no-report', action='store_true',
                        help='run and store the runs only (build the report later with '
                             '--report-only)')
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error('--jobs must be >= 1')
    if args.no_report and args.report_only:
        parser.error('--no-report and --report-only exclude each other')
    try:
        profile = experiments.load_profile(args.profile)
        chosen = experiments.resolve_experiments(args.only)
    except ValueError as error:
        print(f'uam reproduce: {error}', file=sys.stderr)
        return 2
    out = pathlib.Path(args.out or DEFAULT_OUT.format(profile=profile.name))
    with contextlib.ExitStack() as stack:
        pool = None
        if not args.report_only:
            from uam_sim import sweep
            try:
                pool = stack.enter_context(sweep.executor(args.jobs, args.scheduler))
            except OSError as error:      # the scheduler cannot be reached
                if not args.scheduler:
                    raise
                print(f'uam reproduce: scheduler {args.scheduler}: {error}', file=sys.stderr)
                return 2
        ran = _run(args, profile, chosen, out, pool)
    if isinstance(ran, int):
        return ran
    status, timing, left_s, started = ran
    if args.no_report:
        print(f'  report: not built (--no-report; build it with --report-only --out {out})')
    else:
        from uam_experiments import paper_report
        report = paper_report.build_report(out, profile, gif=not args.no_gif, timing=timing,
                                           total_started=started)
        print(f'  report: {report["markdown"]} and {report["html"]} '
              f'({len(report["figures"])} figures, {len(report["tables"])} tables)')
    wall = time.perf_counter() - started
    print(f'uam reproduce: measured wall time {_minutes(wall)} (estimated {_minutes(left_s)})')
    timing_path = out / 'timing.json'
    history = json.loads(timing_path.read_text()) if timing_path.is_file() else []
    entry = {'profile': profile.name, 'jobs': args.jobs, 'estimated_s': left_s,
             'measured_s': wall, 'report_only': args.report_only, 'experiments': list(chosen)}
    if args.scheduler:
        entry['scheduler'] = args.scheduler
    if not args.report_only and timing is not None:
        entry.update({k: timing[k] for k in ('measured_runs_s', 'ran', 'skipped', 'failed')})
    history.append(entry)
    timing_path.write_text(json.dumps(history, indent=2) + '\n')
    return status


if __name__ == '__main__':
    sys.exit(main())
