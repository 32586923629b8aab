"""``uam report``: the run's metrics and figures from a recording alone.

The recording is a bag directory (a run directory is one, however many files it was split
into) or a single MCAP file. Everything comes from it: the scenario from ``/uam/scenario``, the
aircraft from ``/uam/traffic`` (each step's positions, plus the final positions of the aircraft
that arrived, which the traffic of the next step carries), exclusions from ``/uam/commands``,
who guided the run from the bag's ``custom_data`` and ``/uam/paths``. The figures are computed
by the same ``MetricsRecorder`` the batch runner and the simulator use, so a recording
reproduces the run's numbers exactly. An unfinished recording (its recorder was killed) is
reported as far as it is on disk, and the report says so. Writes ``report.md``,
``metrics.json`` and PNG figures (trajectories coloured by altitude, regional accumulation over
time) into the output directory.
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


GUIDANCE_KEY = 'uam.guidance'          # custom_data written by the launcher: ours/external/none
GUIDANCE_COMMAND_KEY = 'uam.guidance_command'


def guidance_label(strategy, custom_data, path_methods):
    """Who guided the run, for titles and tables.

    Args:
        strategy: the scenario's strategy ('baseline', 'guidance', 'exhaustive').
        custom_data: the bag's ``custom_data`` (the launcher says ``uam.guidance``).
        path_methods: the ``method`` of every recorded ``/uam/paths`` message, in order.

    Returns:
        e.g. ``'guidance'``, ``'baseline'``, ``'external guidance: example-detour'`` (with the
        ``method`` its paths name).
    """
    methods = ', '.join(dict.fromkeys(m for m in path_methods if m))
    if custom_data.get(GUIDANCE_KEY) == 'external':
        return f'external guidance: {methods}' if methods else 'external guidance'
    return strategy


def metrics_from_recording(path):
    """Replay a recording through MetricsRecorder.

    Args:
        path: a bag directory or one MCAP file.

    Returns:
        (summary dict, timeseries dict, scenario) - the same figures as the batch runner, and
        in the summary what the recording is: ``recording_complete``, ``recording_damage``,
        ``recorder_starts``, ``recording_files``, ``guidance_label``.
    """
    from uam_common.airspace import Airspace
    from uam_common.conversions import commands_from_msg, traffic_from_msg
    from uam_sim.metrics import MetricsRecorder
    from uam_sim.scenario import scenario_from_dict
    from uam_tools.recording import read_decoded, recording_info

    info = recording_info(path)
    scenario = None
    traffic = {}
    excluded_per_step = {}
    path_methods = []
    answered = set()
    first_wall = last_wall = None
    undecodable = {}

    def skip_old_paths(topic, type_name):
        # Paths give only the planner's method here; recordings made before FlightPaths
        # became flat arrays still report everything else.
        if topic != '/uam/paths':
            raise ReportError(f'{path}: a {topic} message ({type_name}) does not decode with '
                              'the installed uam_interfaces: recorded by another version?')
        undecodable[topic] = undecodable.get(topic, 0) + 1

    for topic, log_time_ns, msg in read_decoded(
            path, topics=['/uam/scenario', '/uam/traffic', '/uam/commands', '/uam/paths'],
            allow_incomplete=True, on_undecodable=skip_old_paths):
        if topic == '/uam/scenario' and scenario is None:
            scenario = scenario_from_dict(yaml.safe_load(msg.data), source=f'{path}:/uam/scenario')
        elif topic == '/uam/paths':
            path_methods.append(str(msg.method))
        elif topic == '/uam/traffic':
            state = traffic_from_msg(msg)
            traffic.setdefault(state.step, state)       # a step sent twice counts once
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
    traffic = [traffic[step] for step in sorted(traffic)]
    airspace = Airspace(scenario.airspace)
    departures, first_step = _departure_queue(scenario, airspace, traffic)
    recorder = MetricsRecorder(
        n_flights=_flight_count(scenario, traffic), dt_s=scenario.dt_s,
        safety_radius_m=scenario.aircraft.orca.safety_radius_m, n_regions=airspace.n_regions,
        circle_centre_m=scenario.measurement.centre_m,
        circle_radius_m=scenario.measurement.radius_m, energy_model=scenario.energy_model,
        record_trajectories=True, charge_waiting=scenario.energy_charges_waiting,
        completion_window_s=scenario.completion_window_s)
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
        # Due but not yet in the air: held on the ground by the departure clearance.
        waiting = np.flatnonzero((departures <= now.time_s + 1e-9 * scenario.dt_s)
                                 & (first_step > now.step))
        recorder.update(now.time_s, now.ids, now.positions, new_positions, now.regions,
                        after.arrived_ids, excluded_count=excluded_per_step.get(now.step, 0),
                        waiting_ids=waiting)
    sim_time_s = (traffic[-1].step) * scenario.dt_s
    wall_s = (last_wall - first_wall) * 1e-9 if last_wall and last_wall > first_wall else None
    summary = recorder.summary(sim_time_s=sim_time_s, wall_s=wall_s)
    summary.update({'scenario': scenario.name, 'strategy': scenario.strategy,
                    'seed': scenario.seed, 'dim': scenario.dim, 'source': str(path),
                    'traffic_messages': len(traffic), 'step_gaps': gaps,
                    'recording_complete': info.complete, 'recording_damage': info.damage,
                    'recorder_starts': info.recorder_starts, 'recording_files': len(info.files),
                    'paths_not_decoded': undecodable.get('/uam/paths', 0),
                    'guidance_label': guidance_label(scenario.strategy, info.custom_data,
                                                     path_methods)})
    return summary, recorder.timeseries(), scenario


def _departure_queue(scenario, airspace, traffic):
    """(departure time [s] of every scheduled flight, first step each is in the traffic).

    The scenario's flight table is drawn again (the demand is deterministic in the seed), so
    the aircraft waiting to depart at a step are the due ones not yet in the traffic; flights
    submitted during the run are not in the table and are never counted as waiting.
    """
    from uam_sim.demand import generate_flights
    flights = generate_flights(scenario, airspace=airspace)
    departures = np.full(len(flights), np.inf)
    departures[np.asarray(flights.ids, dtype=np.int64)] = flights.departure_s
    first_step = np.full(len(departures), np.iinfo(np.int64).max, dtype=np.int64)
    for t in reversed(traffic):
        ids = np.asarray(t.ids, dtype=np.int64)
        ids = ids[ids < len(departures)]
        first_step[ids] = t.step
    return departures, first_step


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


def plot_trajectories(timeseries, scenario, out_path, label=None):
    """Every aircraft's ground track over the hexagons of the lowest layer, coloured by altitude.

    Each track segment takes the colour of its mean altitude [m] on one scale, shown by the
    colour bar; when every aircraft flew at one altitude (a 2D scenario) the tracks are drawn
    in one colour and the title gives that altitude instead.

    Returns:
        What the colour shows, as in the title (``'colour = altitude'``,
        ``'all at altitude 500 m'``).
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize
    import matplotlib.pyplot as plt

    from uam_common.airspace import Airspace
    airspace = Airspace(scenario.airspace)
    fig, ax = plt.subplots(figsize=(7.6, 7))
    for region in range(airspace.n_regions):
        if airspace.region_layer[region] != 0:
            continue
        vertices = airspace.hexagon_vertices(region)
        ax.fill(vertices[:, 0], vertices[:, 1], facecolor='none', edgecolor='0.7', lw=0.8)
        ax.text(*airspace.centres[region, :2], f'R{region}', ha='center', va='center',
                fontsize=7, color='0.5')
    ids, pos = timeseries['traj_id'], np.asarray(timeseries['traj_pos'], dtype=float)
    colour_note = 'no aircraft'
    if len(ids):
        order = np.lexsort((timeseries['traj_step'], ids))
        ids, pos = ids[order], pos[order].reshape(-1, 3)
        # One segment between consecutive samples of the same aircraft.
        same = ids[1:] == ids[:-1]
        segments = np.stack([pos[:-1, :2], pos[1:, :2]], axis=1)[same]
        altitude = 0.5 * (pos[:-1, 2] + pos[1:, 2])[same]
        z_lo, z_hi = float(pos[:, 2].min()), float(pos[:, 2].max())
        if z_hi - z_lo >= 1.0:
            lines = LineCollection(segments, cmap='viridis', norm=Normalize(z_lo, z_hi),
                                   linewidths=0.9, alpha=0.85)
            lines.set_array(altitude)
            ax.add_collection(lines)
            fig.colorbar(lines, ax=ax, shrink=0.8, label='altitude z [m]')
            colour_note = 'colour = altitude'
        else:
            ax.add_collection(LineCollection(segments, colors='tab:blue', linewidths=0.9,
                                             alpha=0.8))
            colour_note = f'all at altitude {0.5 * (z_lo + z_hi):.0f} m'
        ax.autoscale_view()
    ax.set_aspect('equal')
    ax.set_xlabel('x east [m]')
    ax.set_ylabel('y north [m]')
    ax.set_title(f'{scenario.name} ({label or scenario.strategy}): trajectories, {colour_note}')
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
    return colour_note


def plot_accumulation(timeseries, scenario, out_path, label=None):
    """Aircraft per region over simulation time: one row per region id (integer ticks).

    Returns:
        The region-id ticks of the y axis.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from uam_common.airspace import Airspace
    acc = timeseries['region_accumulation']
    fig, ax = plt.subplots(figsize=(9, 4.5))
    if acc.size:
        image = ax.imshow(acc.T, aspect='auto', origin='lower', cmap='magma_r',
                          extent=(timeseries['time_s'][0],
                                  timeseries['time_s'][-1] + scenario.dt_s,
                                  -0.5, acc.shape[1] - 0.5), interpolation='nearest')
        colour_bar = fig.colorbar(image, ax=ax, label='aircraft in region')
        colour_bar.locator = MaxNLocator(integer=True)
        colour_bar.update_ticks()
        layers = np.asarray(Airspace(scenario.airspace).region_layer)
        for boundary in np.flatnonzero(np.diff(layers)) + 0.5:   # between two layers
            ax.axhline(boundary, color='0.4', lw=0.8, ls='--')
            ax.text(timeseries['time_s'][0], boundary + 0.3,
                    f' layer {layers[int(boundary + 0.5)]} above', fontsize=8, color='0.3',
                    va='bottom')
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel('simulation time [s]')
    ax.set_ylabel('region id')
    ax.set_title(f'{scenario.name} ({label or scenario.strategy}): regional accumulation')
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    ticks = [float(t) for t in ax.get_yticks() if -0.5 <= t <= max(acc.shape[1] - 0.5, 0)]
    plt.close(fig)
    return ticks


def write_report(summary, timeseries, scenario, out_dir, sim_summary=None):
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = {'trajectories.png': plot_trajectories, 'accumulation.png': plot_accumulation}
    label = summary.get('guidance_label') or scenario.strategy
    for name, plot in figures.items():
        plot(timeseries, scenario, out_dir / name, label=label)
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in summary.items()}
    (out_dir / 'metrics.json').write_text(json.dumps(clean, indent=2, default=float) + '\n')
    lines = [f'# Run report: {scenario.name} ({label}, seed {scenario.seed})', '',
             f'Computed from the recording `{summary["source"]}` alone.', '']
    lines += _recording_notes(summary)
    lines += [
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


def _recording_notes(summary):
    """Lines saying what is unusual about the recording: unfinished, restarted, gaps."""
    notes = []
    if not summary.get('recording_complete', True):
        notes.append(f'**Unfinished recording**: {summary.get("recording_damage")}. The report '
                     f'covers what is on disk: {summary["traffic_messages"]} traffic steps.')
    if summary.get('recorder_starts', 1) > 1:
        notes.append(f'The recorder was started {summary["recorder_starts"]} times (restarted '
                     f'after a failure); the bag has {summary.get("recording_files")} files.')
    if summary.get('step_gaps'):
        notes.append(f'{summary["step_gaps"]} gaps in the recorded traffic steps (steps '
                     f'missing from the recording are not in the figures).')
    return [*notes, ''] if notes else []


def main(argv=None):
    parser = argparse.ArgumentParser(prog='uam report', description=__doc__.splitlines()[0])
    parser.add_argument('recording', help='a bag directory (a run directory) or one .mcap '
                        'file written by the recorder')
    parser.add_argument('--out', help='output directory (default: the bag directory, or '
                        'beside the file)')
    args = parser.parse_args(argv)
    path = pathlib.Path(args.recording)
    try:
        summary, timeseries, scenario = metrics_from_recording(path)
    except (ReportError, OSError, ValueError) as exc:
        print(f'uam report: {exc}', file=sys.stderr)
        return 1
    out_dir = pathlib.Path(args.out) if args.out else (path if path.is_dir() else path.parent)
    sim_summary = None
    if (out_dir / 'summary.json').is_file():
        sim_summary = json.loads((out_dir / 'summary.json').read_text())
    report = write_report(summary, timeseries, scenario, out_dir, sim_summary)
    print(f'\n== report of {path} ==')
    for note in _recording_notes(summary)[:-1]:
        print(f'  {note.replace("**", "")}')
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
