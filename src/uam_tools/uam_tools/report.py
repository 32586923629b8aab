"""``uam report``: the run's metrics and figures from an MCAP recording alone.

Everything comes from the recording: the scenario from ``/uam/scenario``, the aircraft from
``/uam/traffic`` (each step's positions, plus the final positions of the aircraft that arrived,
which the traffic of the next step carries), exclusions from ``/uam/commands``. The figures are
computed by the same ``MetricsRecorder`` the batch runner and the simulator use, so a recording
reproduces the run's numbers exactly. Writes ``report.md``, ``metrics.json`` and PNG figures
(trajectories, regional accumulation over time) into the output directory.
"""

import argparse
import json
import math
import pathlib
import sys

import numpy as np
import yaml

TABLE_KEYS = (
    ('average_min_separation_m', 'Average minimum separation [m]'),
    ('average_travel_speed_mps', 'Average travel speed [m/s]'),
    ('trip_completion_rate_per_s', 'Trip completion rate [trip/s]'),
    ('energy_per_trip_kwh', 'Energy consumption [kWh/trip]'),
    ('steps_per_wall_s', 'Computational efficiency [step/s]'),
    ('trips_completed', 'Trips completed'),
    ('los_events', 'Loss-of-separation events (pairs < 2 r_s)'),
    ('deadline_misses', 'Deadline misses (aircraft-steps)'),
)


class ReportError(ValueError):
    """The recording cannot give a report (the message names the file and what is missing)."""


def metrics_from_recording(path):
    """Replay a recording through MetricsRecorder.

    Returns:
        (summary dict, timeseries dict, scenario) - the same figures as the batch runner.
    """
    from uam_common.airspace import Airspace
    from uam_common.conversions import commands_from_msg, traffic_from_msg
    from uam_sim.metrics import MetricsRecorder
    from uam_sim.scenario import scenario_from_dict
    from uam_tools.recording import read_decoded

    scenario = None
    traffic = []
    excluded_per_step = {}
    answered = set()
    first_wall = last_wall = None
    for topic, log_time_ns, msg in read_decoded(path, topics=['/uam/scenario', '/uam/traffic',
                                                              '/uam/commands']):
        if topic == '/uam/scenario' and scenario is None:
            scenario = scenario_from_dict(yaml.safe_load(msg.data), source=f'{path}:/uam/scenario')
        elif topic == '/uam/traffic':
            if any(t.step == msg.step for t in traffic[-3:]):
                continue        # lock-step sent this step again (its commands were late)
            traffic.append(traffic_from_msg(msg))
            first_wall = log_time_ns if first_wall is None else first_wall
            last_wall = log_time_ns
        elif topic == '/uam/commands':
            step, _ids, _v, excluded = commands_from_msg(msg)
            if (step, msg.sender) in answered:
                continue        # a host answering a re-sent step again, from its cache
            answered.add((step, msg.sender))
            excluded_per_step[step] = excluded_per_step.get(step, 0) + len(excluded)
    if scenario is None:
        raise ReportError(f'{path}: no /uam/scenario message: was the simulator recorded?')
    if len(traffic) < 2:
        raise ReportError(f'{path}: {len(traffic)} /uam/traffic messages; a report needs the '
                          'traffic of at least one step and the state after it')
    traffic.sort(key=lambda t: t.step)
    airspace = Airspace(scenario.airspace)
    recorder = MetricsRecorder(
        n_flights=_flight_count(scenario, traffic), dt_s=scenario.dt_s,
        safety_radius_m=scenario.aircraft.orca.safety_radius_m, n_regions=airspace.n_regions,
        circle_centre_m=scenario.measurement.centre_m,
        circle_radius_m=scenario.measurement.radius_m, energy_model=scenario.energy_model,
        record_trajectories=True)
    gaps = 0
    for now, after in zip(traffic, traffic[1:]):
        if after.step != now.step + 1:
            gaps += 1
            continue
        where = {int(i): p for i, p in zip(after.ids, after.positions)}
        where.update({int(i): p for i, p in zip(after.arrived_ids, after.arrived_positions)})
        missing = [int(i) for i in now.ids if int(i) not in where]
        if missing:
            raise ReportError(f'{path}: step {now.step}: aircraft {missing[:5]} vanished without '
                              'arriving (recording incomplete?)')
        new_positions = np.array([where[int(i)] for i in now.ids]).reshape(-1, 3)
        recorder.update(now.time_s, now.ids, now.positions, new_positions, now.regions,
                        after.arrived_ids, excluded_count=excluded_per_step.get(now.step, 0))
    sim_time_s = (traffic[-1].step) * scenario.dt_s
    wall_s = (last_wall - first_wall) * 1e-9 if last_wall and last_wall > first_wall else None
    summary = recorder.summary(sim_time_s=sim_time_s, wall_s=wall_s)
    summary.update({'scenario': scenario.name, 'strategy': scenario.strategy,
                    'seed': scenario.seed, 'dim': scenario.dim, 'source': str(path),
                    'traffic_messages': len(traffic), 'step_gaps': gaps})
    return summary, recorder.timeseries(), scenario


def _flight_count(scenario, traffic):
    """Number of flight ids (ids are 0..F-1): the scenario's demand plus any submitted."""
    seen = 1 + max((int(t.ids.max()) for t in traffic if len(t.ids)), default=-1)
    try:
        from uam_sim.demand import generate_flights
        drawn = len(generate_flights(scenario))
    except Exception:  # noqa: BLE001 - the traffic tells at least the flown ones
        drawn = 0
    return max(drawn, seen)     # flights submitted during the run continue the ids


def _fmt(value):
    if isinstance(value, float):
        return 'n/a' if not math.isfinite(value) else f'{value:.4g}'
    return str(value)


def plot_trajectories(timeseries, scenario, out_path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from uam_common.airspace import Airspace
    airspace = Airspace(scenario.airspace)
    fig, ax = plt.subplots(figsize=(7, 7))
    for region in range(airspace.n_regions):
        if airspace.region_layer[region] != 0:
            continue
        vertices = airspace.hexagon_vertices(region)
        ax.fill(vertices[:, 0], vertices[:, 1], facecolor='none', edgecolor='0.7', lw=0.8)
        ax.text(*airspace.centres[region, :2], f'R{region}', ha='center', va='center',
                fontsize=7, color='0.5')
    ids, pos = timeseries['traj_id'], timeseries['traj_pos']
    if len(ids):
        order = np.lexsort((timeseries['traj_step'], ids))
        ids, pos = ids[order], pos[order]
        splits = np.flatnonzero(np.diff(ids)) + 1
        z_lo, z_hi = float(pos[:, 2].min()), float(pos[:, 2].max())
        cmap = plt.get_cmap('viridis')
        for track in np.split(pos, splits):
            z = (track[:, 2].mean() - z_lo) / (z_hi - z_lo) if z_hi > z_lo else 0.5
            ax.plot(track[:, 0], track[:, 1], lw=0.8, color=cmap(z), alpha=0.8)
    ax.set_aspect('equal')
    ax.set_xlabel('x east [m]')
    ax.set_ylabel('y north [m]')
    ax.set_title(f'{scenario.name} ({scenario.strategy}): trajectories, colour = altitude')
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)


def plot_accumulation(timeseries, scenario, out_path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    acc = timeseries['region_accumulation']
    fig, ax = plt.subplots(figsize=(9, 4))
    if acc.size:
        image = ax.imshow(acc.T, aspect='auto', origin='lower', cmap='magma_r',
                          extent=(timeseries['time_s'][0],
                                  timeseries['time_s'][-1] + scenario.dt_s,
                                  -0.5, acc.shape[1] - 0.5), interpolation='nearest')
        fig.colorbar(image, ax=ax, label='aircraft in region')
    ax.set_xlabel('simulation time [s]')
    ax.set_ylabel('region id')
    ax.set_title(f'{scenario.name} ({scenario.strategy}): regional accumulation')
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)


def write_report(summary, timeseries, scenario, out_dir, sim_summary=None):
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = {'trajectories.png': plot_trajectories, 'accumulation.png': plot_accumulation}
    for name, plot in figures.items():
        plot(timeseries, scenario, out_dir / name)
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in summary.items()}
    (out_dir / 'metrics.json').write_text(json.dumps(clean, indent=2, default=float) + '\n')
    lines = [f'# Run report: {scenario.name} ({scenario.strategy}, seed {scenario.seed})', '',
             f'Computed from the recording `{summary["source"]}` alone.', '',
             '| metric | value |' + (' simulator |' if sim_summary else ''),
             '|---|---|' + ('---|' if sim_summary else '')]
    for key, label in TABLE_KEYS:
        if key not in summary and not (sim_summary and key in sim_summary):
            continue
        row = f'| {label} | {_fmt(summary.get(key, float("nan")))} |'
        if sim_summary:
            row += f' {_fmt(sim_summary.get(key, float("nan")))} |'
        lines.append(row)
    lines += ['', f'Energy model: {summary.get("energy_model")}. Steps: {summary["steps"]}, '
              f'simulated time {summary["sim_time_s"]:.0f} s.', '']
    for name in figures:
        lines.append(f'![{name}]({name})')
    (out_dir / 'report.md').write_text('\n'.join(lines) + '\n')
    return out_dir / 'report.md'


def main(argv=None):
    parser = argparse.ArgumentParser(prog='uam report', description=__doc__.splitlines()[0])
    parser.add_argument('recording', help='an MCAP file written by the recorder')
    parser.add_argument('--out', help='output directory (default: beside the recording)')
    args = parser.parse_args(argv)
    path = pathlib.Path(args.recording)
    try:
        summary, timeseries, scenario = metrics_from_recording(path)
    except (ReportError, OSError, ValueError) as exc:
        print(f'uam report: {exc}', file=sys.stderr)
        return 1
    out_dir = pathlib.Path(args.out) if args.out else path.parent
    sim_summary = None
    if (out_dir / 'summary.json').is_file():
        sim_summary = json.loads((out_dir / 'summary.json').read_text())
    report = write_report(summary, timeseries, scenario, out_dir, sim_summary)
    print(f'\n== report of {path} ==')
    for key, label in TABLE_KEYS:
        if key in summary:
            print(f'  {label:44s} {_fmt(summary[key])}')
    if sim_summary:
        print(f'  {"Deadline misses (aircraft-steps)":44s} '
              f'{sim_summary.get("deadline_misses", "n/a")}')
        same = all(_close(summary.get(k), sim_summary.get(k)) for k in
                   ('average_min_separation_m', 'average_travel_speed_mps', 'trips_completed',
                    'energy_per_trip_kwh', 'los_events'))
        print(f'  recording vs simulator summary: {"identical" if same else "DIFFERENT"}')
    print(f'  written: {report} (+ metrics.json, trajectories.png, accumulation.png)')
    return 0


def _close(a, b):
    if a is None or b is None:
        return a == b
    if isinstance(a, float) or isinstance(b, float):
        a, b = float(a), float(b)
        return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-9 * max(1.0, abs(a))
    return a == b


if __name__ == '__main__':
    sys.exit(main())
